"""Measurement files: reading and writing the CSV of one data set.

One row per measured pose, comma-separated, UTF-8 (a byte-order mark is
accepted), first line the header.  Columns, in any order:

- ``pose`` (optional): the pose id, any non-blank one-line string, unique in
  the file (surrounding spaces are dropped).  Without it the poses are named
  after their row number (the header is row 1), FIGAROH's layout;
- one column per actuated joint, named after the joint: the encoder reading
  a_v (m for prismatic, rad for revolute joints; true value = reading + offset);
- the measured tool position in the world (measurement) frame (m): ``x, y, z``,
  or markers ``x1, y1, z1``, ``x2, y2, z2``, ... (numbered from 1 without
  gaps).  Marker 1 is the tool frame's origin; markers 2, 3, ... are other
  points rigidly on the tool (their offsets are estimated).  Three or more
  markers make the orientation observable without orientation columns;
- the measured tool orientation in the world frame (optional, one layout, all
  its columns or none): ``qw, qx, qy, qz`` (unit quaternion, scalar first),
  ``roll, pitch, yaw`` or FIGAROH's ``phix1, phiy1, phiz1`` (rad,
  ``pin.rpy.rpyToMatrix``: R = Rz(yaw) Ry(pitch) Rx(roll)), or ``rx, ry, rz``
  (rotation vector, axis times angle, rad).  Without orientation columns the
  data set is position-only (a laser tracker, motion-capture markers);
- ``sd_pos`` (m) and ``sd_rot`` (rad), optional: the standard deviation of
  each row's position and orientation measurement (the weights).  ``sd_rot``
  needs orientation columns.

With ``read(..., arm_joints=[...])`` columns named after those arm joints are
allowed too (rad or m, e.g. target poses for ``compensate``).  Any other
column is an error, so a misspelt joint name is never silently ignored; so is
a header that mixes layouts (``x`` and ``x1``, quaternion and roll-pitch-yaw).

Rows are numbered like the lines of a spreadsheet: the header is row 1.
Every error is a :class:`~mc_pin.exceptions.MeasurementError` whose place is
``file:row N``, ``file: column 'x'`` or ``file:row N, column 'x'``.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import MeasurementError
from .outputs import write_text

#: The pose id column.
POSE = "pose"
#: Tool position in the world frame (m).
POSITION = ("x", "y", "z")
#: Tool orientation in the world frame, unit quaternion, scalar first.
QUATERNION = ("qw", "qx", "qy", "qz")
#: Orientation layouts: name -> columns.  ``rpy`` and ``figaroh`` are
#: roll-pitch-yaw (``pin.rpy.rpyToMatrix``), ``rotation_vector`` axis x angle.
ORIENTATIONS = {
    "quaternion": QUATERNION,
    "rpy": ("roll", "pitch", "yaw"),
    "figaroh": ("phix1", "phiy1", "phiz1"),
    "rotation_vector": ("rx", "ry", "rz"),
}
#: Optional per-row standard deviations: position (m) and rotation (rad).
SD_POS, SD_ROT = "sd_pos", "sd_rot"

#: Accepted standard deviations: 1 nm to 1 m, 1 nrad to pi rad.  Smaller ones
#: overflow the weights (1/SD^2), larger ones are not a measurement.
SD_LIMITS = {SD_POS: (1e-9, 1.0), SD_ROT: (1e-9, math.pi)}


def check_sd(name: str, value: float, where: str) -> None:
    """Refuse a standard deviation outside :data:`SD_LIMITS` (m or rad).

    Raises:
        MeasurementError: naming ``where`` and the column.
    """
    low, high = SD_LIMITS[name]
    if not value > 0.0:
        raise MeasurementError(f"{where}, column '{name}'", f"standard deviation {value:.6g} is not positive")
    if not low <= value <= high:
        unit = "m" if name == SD_POS else "rad"
        raise MeasurementError(
            f"{where}, column '{name}'", f"standard deviation {value:.6g} {unit} is not in [{low:g}, {high:.6g}] {unit}"
        )
RESERVED = (POSE, *POSITION, *(c for cols in ORIENTATIONS.values() for c in cols), SD_POS, SD_ROT)
#: Numbered marker columns x1, y1, z1, x2, ...
_MARKER = re.compile(r"([xyz])([1-9][0-9]*)", re.ASCII)

#: Largest accepted |x|, |y|, |z| (m): beyond it the file is taken to be in millimetres.
MAX_POSITION = 50.0
#: Largest accepted deviation of a quaternion norm from 1; smaller ones are normalised.
QUATERNION_TOLERANCE = 1e-6
#: Quaternions closer than this to unit norm are kept bit for bit (exact round trips).
_UNIT_EXACT = 1e-12

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_LINE_BREAK = re.compile(rb"\r\n|\r|\n")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


@dataclass
class Measurements:
    """One data set of measured poses.

    Attributes:
        source: The file it was read from (for messages).
        pose_ids: Pose ids, one per row, unique.
        readings: (K, m) encoder readings a_v (m or rad), columns in the order
            of ``actuated``.
        positions: (K, 3) measured tool positions (marker 1) in the world frame (m).
        quaternions: (K, 4) measured tool orientations in the world frame,
            unit quaternions [qw, qx, qy, qz]; None for position-only data.
        sd_pos: (K,) position standard deviations (m), or None.
        sd_rot: (K,) rotation standard deviations (rad), or None.
        actuated: Names of the actuated joints, the columns of ``readings``.
        arm_joints: Names of the arm-joint columns present (see ``read``).
        arm_values: (K, len(arm_joints)) arm joint values (m or rad), or None.
        other_markers: (K, M - 1, 3) positions of markers 2..M in the world
            frame (m), points rigidly on the tool; None for one marker.
        orientation_layout: How the file gave the orientations (a key of
            ``ORIENTATIONS``), or None.
    """

    source: str
    pose_ids: list[str]
    readings: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray | None = None
    sd_pos: np.ndarray | None = None
    sd_rot: np.ndarray | None = None
    actuated: list[str] = field(default_factory=list)
    arm_joints: list[str] = field(default_factory=list)
    arm_values: np.ndarray | None = None
    other_markers: np.ndarray | None = None
    orientation_layout: str | None = None

    @property
    def position_only(self) -> bool:
        """True when the data set has no orientations (3 equations per marker and row)."""
        return self.quaternions is None

    @property
    def marker_count(self) -> int:
        """Measured points per pose (marker 1 is the tool frame's origin)."""
        return 1 if self.other_markers is None else 1 + self.other_markers.shape[1]

    @property
    def rows_per_pose(self) -> int:
        """Scalar measurements per row: 3 per marker, plus 3 with orientations."""
        return 3 * self.marker_count + (0 if self.position_only else 3)

    @property
    def marker_positions(self) -> np.ndarray:
        """(K, M, 3) every measured point of every pose, marker 1 first (m)."""
        first = self.positions[:, None, :]
        return first if self.other_markers is None else np.concatenate([first, self.other_markers], axis=1)

    def __len__(self) -> int:
        return len(self.pose_ids)

    def tool_poses(self) -> list[pin.SE3]:
        """The measured ``tool_to_world`` placements (m) of marker 1.

        Position-only data has no orientation: the rotations are the identity
        and must not be used.
        """
        poses = []
        for k in range(len(self)):
            if self.quaternions is None:
                rotation = np.eye(3)
            else:
                w, x, y, z = self.quaternions[k]
                rotation = pin.Quaternion(w, x, y, z).toRotationMatrix()
            poses.append(pin.SE3(rotation, self.positions[k].copy()))
        return poses

    def subset(self, indices: Sequence[int] | np.ndarray) -> Measurements:
        """The rows ``indices`` (integer positions, or a boolean mask of length K), in that order."""
        index = np.asarray(indices)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        index = index.astype(int).reshape(-1)

        def pick(array: np.ndarray | None) -> np.ndarray | None:
            return None if array is None else array[index].copy()

        return Measurements(
            source=self.source,
            pose_ids=[self.pose_ids[i] for i in index],
            readings=self.readings[index].copy(),
            positions=self.positions[index].copy(),
            quaternions=pick(self.quaternions),
            sd_pos=pick(self.sd_pos),
            sd_rot=pick(self.sd_rot),
            actuated=list(self.actuated),
            arm_joints=list(self.arm_joints),
            arm_values=pick(self.arm_values),
            other_markers=pick(self.other_markers),
            orientation_layout=self.orientation_layout,
        )


# ----------------------------------------------------------------------- read


@dataclass(frozen=True)
class Layout:
    """Which columns of a measurement file hold what (see the module docstring).

    Attributes:
        columns: Column name -> index in the header.
        markers: Per marker, its (x, y, z) column names; marker 1 first.
        orientation: The orientation layout (a key of ``ORIENTATIONS``), or None.
        has_pose: True when the file has a ``pose`` column.
    """

    columns: dict[str, int]
    markers: list[tuple[str, str, str]]
    orientation: str | None
    has_pose: bool


def read(
    path: str | Path, actuated: Sequence[str], arm_joints: Sequence[str] = (), ignored: Sequence[str] = ()
) -> Measurements:
    """Read and validate a measurement CSV.

    Args:
        path: The CSV file.
        actuated: Names of the actuated joints; each must have a column.
        arm_joints: Names of arm joints whose columns are allowed (all present
            or none); names already in ``actuated`` are ignored here.
        ignored: Names of joints that cannot move the tool
            (``Mechanism.ignored``): their columns are allowed and not read.

    Returns:
        The measurements, readings in the order of ``actuated``, orientations
        as quaternions whatever the file's layout.

    Raises:
        MeasurementError: naming the file, and the row and column at fault.
    """
    path = Path(path)
    source = str(path)
    actuated = [str(name) for name in actuated]
    optional = [str(name) for name in arm_joints if str(name) not in actuated]
    _check_joint_names(source, actuated, optional)
    header_row, header, records = read_table(path)
    skipped = [str(name) for name in ignored if str(name) not in actuated + optional and str(name) not in RESERVED]
    layout = _header(header, source, header_row, actuated, optional, skipped)
    present_arm = [name for name in optional if name in layout.columns]
    values: dict[str, list[float]] = {c: [] for c in layout.columns if c != POSE}
    quaternions: list[list[float]] = []
    first_row: dict[str, int] = {}  # pose id -> its row
    pose_ids = [_read_row(cells, row, len(header), layout, source, first_row, values, quaternions) for row, cells in records]

    def column(names: Sequence[str], width: int) -> np.ndarray:
        return np.array([values[n] for n in names], dtype=float).T.reshape(len(pose_ids), width)

    markers = [column(names, 3) for names in layout.markers]
    return Measurements(
        source=source,
        pose_ids=pose_ids,
        readings=column(actuated, len(actuated)),
        positions=markers[0],
        quaternions=np.array(quaternions, dtype=float).reshape(-1, 4) if layout.orientation else None,
        sd_pos=np.array(values[SD_POS], dtype=float) if SD_POS in values else None,
        sd_rot=np.array(values[SD_ROT], dtype=float) if SD_ROT in values else None,
        actuated=actuated,
        arm_joints=present_arm,
        arm_values=column(present_arm, len(present_arm)) if present_arm else None,
        other_markers=np.stack(markers[1:], axis=1) if len(markers) > 1 else None,
        orientation_layout=layout.orientation,
    )


def _read_row(
    cells: list[str],
    row: int,
    width: int,
    layout: Layout,
    source: str,
    first_row: dict[str, int],
    values: dict[str, list[float]],
    quaternions: list[list[float]],
) -> str:
    """One data row: its pose id (the row number without a pose column), new in ``first_row``; its numbers
    appended to ``values`` (per column) and its orientation, as a quaternion, to ``quaternions``, each checked."""
    if len(cells) != width:
        raise MeasurementError(f"{source}:row {row}", f"{len(cells)} cells, but the header has {width} columns")
    cell = {name: cells[index] for name, index in layout.columns.items()}
    pose = _pose_id(cell[POSE] if layout.has_pose else str(row), f"{source}:row {row}, column '{POSE}'")
    if pose in first_row:
        raise MeasurementError(f"{source}:row {row}, column '{POSE}'", f"duplicate pose id '{pose}' (first in row {first_row[pose]})")
    first_row[pose] = row
    for name in values:
        values[name].append(parse_number(cell[name], f"{source}:row {row}, column '{name}'"))
    _check_row(values, layout, f"{source}:row {row}")
    if layout.orientation is not None:
        components = ORIENTATIONS[layout.orientation]
        quaternions.append(_quaternion(layout.orientation, [values[n][-1] for n in components], f"{source}:row {row}"))
    return pose


def _check_joint_names(source: str, actuated: list[str], optional: list[str]) -> None:
    """Joint names that can be columns: none a reserved column name, none listed twice."""
    for name in actuated + optional:
        if name in RESERVED or _MARKER.fullmatch(name):
            raise MeasurementError(f"{source}: column '{name}'", f"joint '{name}' has the name of a reserved column", "rename the joint")
    for names in (actuated, optional):
        for name in names:
            if names.count(name) > 1:
                raise MeasurementError(f"{source}: column '{name}'", f"joint '{name}' is listed twice")


def _pose_id(text: str, where: str) -> str:
    pose = text.strip()
    if not pose:
        raise MeasurementError(where, "blank pose id")
    if "\n" in pose or "\r" in pose:
        raise MeasurementError(where, f"pose id {pose!r} has a line break")
    return pose


def _check_row(values: dict[str, list[float]], layout: Layout, where: str) -> None:
    """Positions in metres, positive standard deviations (the row just parsed)."""
    for names in layout.markers:
        for name in names:
            if abs(values[name][-1]) > MAX_POSITION:
                raise MeasurementError(
                    f"{where}, column '{name}'",
                    f"{name} = {values[name][-1]:.6g} looks like millimetres, positions must be in metres",
                    "divide the positions by 1000",
                )
    for name in (SD_POS, SD_ROT):
        if name in values:
            check_sd(name, values[name][-1], where)


def _quaternion(layout: str, values: list[float], where: str) -> list[float]:
    """[qw, qx, qy, qz] of one row's orientation columns."""
    if layout == "quaternion":
        return unit_quaternion(values, where)
    if layout == "rotation_vector":
        rotation = pin.exp3(np.array(values))
    else:
        rotation = pin.rpy.rpyToMatrix(*values)
    x, y, z, w = pin.Quaternion(rotation).normalized().coeffs()
    return [float(w), float(x), float(y), float(z)]


def read_table(path: Path) -> tuple[int, list[str], list[tuple[int, list[str]]]]:
    """The header row number, the header cells, and the (row, cells) of each data row of a CSV file.

    Shared with compensation's target files.  Refuses unreadable, non-UTF-8,
    empty and header-only files.
    """
    from .inputs import read_bytes

    source = str(path)
    data = read_bytes(path, MeasurementError)
    text = decode_text(data, source)
    if text.lstrip().startswith(("{", "[")):
        raise MeasurementError(source, f"not a CSV file: it starts with '{text.lstrip()[0]}' (JSON?)", "expected a header line and one row per pose")
    records = csv_records(text, source)
    if not records:
        raise MeasurementError(source, "empty file", "expected a header line and one row per pose")
    header_row, header = records[0]
    if len(records) == 1:
        raise MeasurementError(f"{source}:row {header_row}", "no data rows: the file has a header only")
    _check_not_truncated(text, header, records[1:], source)
    return header_row, header, records[1:]


def _digits(cell: str) -> int:
    return sum(character.isdigit() for character in cell)


def _check_not_truncated(text: str, header: list[str], rows: list[tuple[int, list[str]]], source: str) -> None:
    """Refuse a file that ends inside its last value: a copy or download cut short.

    The sign is two facts together: the text has no line end after its last
    row, and that row's last cell has fewer digits than the same column of
    every other row (a cut row keeps its cell count, so no other check sees
    it, and ``-0.89`` or ``-0.`` still parse as numbers).  A hand-written file
    whose numbers are all short is not refused: its other rows are short too.
    """
    if text.endswith(("\n", "\r")) or len(rows) < 3:
        return
    row, cells = rows[-1]
    column = len(cells) - 1
    others = [_digits(other[column]) for _, other in rows[:-1] if len(other) > column]
    if not others or _digits(cells[column]) >= min(others):
        return
    name = header[column].strip() if column < len(header) and header[column].strip() else f"column {column + 1}"
    raise MeasurementError(
        f"{source}:row {row}, column '{name}'",
        f"the file ends inside this row, with no line end, and its last value '{cells[column].strip()}' has "
        f"{_digits(cells[column])} digit(s) where every other row has at least {min(others)}: the file looks truncated",
        "restore the complete file; if this row is intact, end the file with a line break",
    )


def decode_text(data: bytes, source: str) -> str:
    """(Shared with compensation's target files.)  UTF-8 (with or without BOM) text, or an error naming the row (and column) of the first bad byte."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise MeasurementError(f"{source}:row 1", "the file is UTF-16 text, not UTF-8", "save it as UTF-8 (CSV UTF-8)")
    if b"\x00" in data:
        row = len(_LINE_BREAK.findall(data, 0, data.index(b"\x00"))) + 1
        raise MeasurementError(
            f"{source}:row {row}", "NUL bytes: the file is not UTF-8 text (UTF-16?)", "save it as UTF-8 (CSV UTF-8)"
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        breaks = list(_LINE_BREAK.finditer(data, 0, error.start))
        row = len(breaks) + 1
        place = f"{source}:row {row}"
        try:  # name the column too: count the cells before the bad byte
            line_start = breaks[-1].end() if breaks else 0
            prefix = data[line_start : error.start].decode("utf-8-sig", errors="replace")
            index = len(next(csv.reader([prefix]))) - 1 if prefix else 0
            first_line = _LINE_BREAK.split(data, 1)[0]
            header = next(csv.reader([first_line.decode("utf-8-sig", errors="replace")]), [])
            if row > 1 and 0 <= index < len(header) and header[index].strip():
                place += f", column '{header[index].strip()}'"
            else:
                place += f", column {index + 1}"
        except csv.Error:
            pass
        raise MeasurementError(
            place,
            f"not UTF-8 text (byte 0x{data[error.start]:02x} at offset {error.start})",
            "save the file as UTF-8; Latin-1 or Windows-1252 text must be converted",
        ) from error


def csv_records(text: str, source: str) -> list[tuple[int, list[str]]]:
    """Non-blank CSV records with the row (line) number each starts on."""
    records = []
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    start = 1
    while True:
        try:
            cells = next(reader)
        except StopIteration:
            break
        except csv.Error as error:
            raise MeasurementError(f"{source}:row {start}", f"not valid CSV: {error}") from error
        if any(cell.strip() for cell in cells):
            records.append((start, cells))
        start = reader.line_num + 1
    return records


def column_index(header: list[str], source: str, row: int, allowed: list[str], hint: str) -> dict[str, int]:
    """Column name -> index, refusing blank, duplicate and unknown column names (shared with compensation)."""
    columns: dict[str, int] = {}
    for index, raw in enumerate(header):
        name = raw.strip()
        if not name:
            raise MeasurementError(f"{source}:row {row}, column {index + 1}", "blank column name")
        if name in columns:
            raise MeasurementError(f"{source}: column '{name}'", f"duplicate column '{name}'")
        if name not in allowed:
            if len(header) == 1 and (";" in name or "\t" in name):
                hint = "the file must be comma-separated, with '.' as the decimal point"
            raise MeasurementError(f"{source}: column '{name}'", f"unknown column '{name}'", hint)
        columns[name] = index
    return columns


def _header(
    header: list[str], source: str, row: int, actuated: list[str], optional: list[str], skipped: Sequence[str] = ()
) -> Layout:
    """The file's layout, after checking for unknown, duplicate, missing and mixed columns; ``skipped`` columns left out."""
    numbered = [c.strip() for c in header if _MARKER.fullmatch(c.strip())]
    orientation_columns = [c for cols in ORIENTATIONS.values() for c in cols]
    allowed = [POSE, *actuated, *optional, *skipped, *POSITION, *orientation_columns, SD_POS, SD_ROT, *numbered]
    expected = (
        ", ".join(["[pose]", *actuated, "x, y, z (or x1, y1, z1, x2, ...)"])
        + ", [qw, qx, qy, qz | roll, pitch, yaw | phix1, phiy1, phiz1 | rx, ry, rz], [sd_pos], [sd_rot]"
    )
    columns = column_index(header, source, row, allowed, f"expected {expected}")
    columns = {name: index for name, index in columns.items() if name not in skipped}
    markers = _markers(columns, numbered, source, expected)
    for name in actuated:
        if name not in columns:
            raise MeasurementError(f"{source}: column '{name}'", f"missing column '{name}'", f"expected {expected}")
    orientation = _orientation(columns, source)
    if SD_ROT in columns and orientation is None:
        raise MeasurementError(f"{source}: column '{SD_ROT}'", "sd_rot needs orientation columns (qw, qx, qy, qz or another layout)")
    arm_present = [name for name in optional if name in columns]
    if arm_present and len(arm_present) != len(optional):
        missing = [name for name in optional if name not in columns]
        raise MeasurementError(
            f"{source}: column '{missing[0]}'", f"missing column '{missing[0]}': arm joint columns must be all or none"
        )
    return Layout(columns, markers, orientation, POSE in columns)


def _markers(columns: dict[str, int], numbered: list[str], source: str, expected: str) -> list[tuple[str, str, str]]:
    """The (x, y, z) column names of each marker: ``x, y, z`` or ``x1, y1, z1, x2, ...`` without gaps."""
    plain = [name for name in POSITION if name in columns]
    if plain and numbered:
        raise MeasurementError(
            f"{source}: columns '{plain[0]}' and '{numbered[0]}'",
            "ambiguous positions: both plain (x, y, z) and numbered marker columns (x1, y1, z1, ...)",
            "keep one layout",
        )
    if not numbered:
        for name in POSITION:
            if name not in columns:
                raise MeasurementError(f"{source}: column '{name}'", f"missing column '{name}'", f"expected {expected}")
        return [POSITION]
    count = max(int(match.group(2)) for match in map(_MARKER.fullmatch, numbered) if match is not None)
    markers = []
    for k in range(1, count + 1):
        names = (f"x{k}", f"y{k}", f"z{k}")
        missing = [name for name in names if name not in columns]
        if missing:
            raise MeasurementError(
                f"{source}: column '{missing[0]}'",
                f"missing column '{missing[0]}': markers are numbered 1..{count}, each with x, y and z",
            )
        markers.append(names)
    return markers


def _orientation(columns: dict[str, int], source: str) -> str | None:
    """The one orientation layout present (all its columns), or None; refuses partial and mixed layouts."""
    found = []
    for layout, names in ORIENTATIONS.items():
        present = [name for name in names if name in columns]
        if present and len(present) != len(names):
            missing = [name for name in names if name not in columns]
            raise MeasurementError(
                f"{source}: column '{missing[0]}'",
                f"missing column '{missing[0]}': orientation columns must be all of {', '.join(names)} or none",
            )
        if present:
            found.append(layout)
    if len(found) > 1:
        shown = " and ".join("(" + ", ".join(ORIENTATIONS[name]) + ")" for name in found)
        first = [ORIENTATIONS[name][0] for name in found]
        raise MeasurementError(
            f"{source}: columns '{first[0]}' and '{first[1]}'",
            f"two orientation layouts {shown}",
            "keep one: a quaternion, roll-pitch-yaw or a rotation vector",
        )
    return found[0] if found else None


def parse_number(text: str, where: str) -> float:
    """A finite decimal number (no hex, no underscores, no NaN or inf)."""
    cell = text.strip()
    if not cell:
        raise MeasurementError(where, "blank cell")
    if _NON_FINITE.fullmatch(cell):
        raise MeasurementError(where, f"'{cell}' is not a finite number")
    if not _NUMBER.fullmatch(cell):
        shown = cell if len(cell) <= 40 else cell[:37] + "..."
        raise MeasurementError(where, f"'{shown}' is not a number", "use '.' as the decimal point, no units")
    value = float(cell)
    if not math.isfinite(value):
        raise MeasurementError(where, f"'{cell}' is out of range (not a finite number)")
    return value


def unit_quaternion(q: list[float], where: str) -> list[float]:
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise MeasurementError(
            f"{where}, column 'qw'",
            f"quaternion (qw, qx, qy, qz) has norm {norm:.9g}, not 1 (tolerance {QUATERNION_TOLERANCE:g})",
        )
    if abs(norm - 1.0) > _UNIT_EXACT:
        q = [v / norm for v in q]
    return q


# --------------------------------------------------------------------- checks


def check_enough(measurements: Measurements, n_parameters: int) -> None:
    """Refuse a data set with fewer scalar measurements than parameters to identify.

    Each row gives 3 (position only) or 6 equations.

    Raises:
        MeasurementError: ``rows * (3 or 6) < n_parameters``.
    """
    per_row = measurements.rows_per_pose
    equations = len(measurements) * per_row
    if equations < n_parameters:
        needed = -(-int(n_parameters) // per_row)
        raise MeasurementError(
            measurements.source,
            f"fewer rows than the {n_parameters} identifiable parameters need: {len(measurements)} rows x "
            f"{per_row} = {equations} equations",
            f"measure at least {needed} poses; several times more for a good estimate",
        )


# ---------------------------------------------------------------------- write


def write(
    path: str | Path,
    pose_ids: Sequence[str],
    actuated: Sequence[str],
    readings: np.ndarray,
    tool_poses: Sequence[pin.SE3],
    position_only: bool,
    sd_pos: np.ndarray | Sequence[float] | None = None,
    sd_rot: np.ndarray | Sequence[float] | None = None,
    inputs: Iterable[str | Path] = (),
    arm_joints: Sequence[str] = (),
    arm_values: np.ndarray | None = None,
) -> Path:
    """Write a measurement CSV atomically, full precision (``read`` gives back the same numbers).

    Args:
        path: Destination; refused when it is one of ``inputs``.
        pose_ids: Unique, non-blank ids without surrounding spaces.
        actuated: Actuated joint names, the columns of ``readings``.
        readings: (K, m) encoder readings (m or rad).
        tool_poses: K measured ``tool_to_world`` placements (m).
        position_only: Leave out the quaternion columns.
        sd_pos: (K,) position standard deviations (m), or None.
        sd_rot: (K,) rotation standard deviations (rad), or None; not with
            ``position_only``.
        inputs: Files that must not be overwritten.
        arm_joints: Names of extra arm-joint columns, and ``arm_values`` (K, n).

    Raises:
        MeasurementError: values ``read`` would refuse (non-finite, millimetres...).
        OutputError: ``path`` is an input or its folder does not exist.
    """
    count = len(pose_ids)
    if len(tool_poses) != count:
        raise MeasurementError(str(path), f"{count} pose ids but {len(tool_poses)} tool poses")
    positions = np.array([np.asarray(p.translation, dtype=float) for p in tool_poses]).reshape(count, 3)
    quaternions = None
    if not position_only:
        quaternions = np.zeros((count, 4))
        for k, placement in enumerate(tool_poses):
            x, y, z, w = pin.Quaternion(placement.rotation).normalized().coeffs()
            quaternions[k] = w, x, y, z
    return _write(
        path, pose_ids, actuated, readings, positions, quaternions, sd_pos, sd_rot, inputs, arm_joints, arm_values
    )


def save(path: str | Path, measurements: Measurements, inputs: Iterable[str | Path] = ()) -> Path:
    """Write a :class:`Measurements` bit for bit (``read(save(m))`` equals ``m``)."""
    return _write(
        path,
        measurements.pose_ids,
        measurements.actuated,
        measurements.readings,
        measurements.positions,
        measurements.quaternions,
        measurements.sd_pos,
        measurements.sd_rot,
        inputs,
        measurements.arm_joints,
        measurements.arm_values,
        measurements.other_markers,
    )


def _write(
    path: str | Path,
    pose_ids: Sequence[str],
    actuated: Sequence[str],
    readings: np.ndarray,
    positions: np.ndarray,
    quaternions: np.ndarray | None,
    sd_pos: np.ndarray | Sequence[float] | None,
    sd_rot: np.ndarray | Sequence[float] | None,
    inputs: Iterable[str | Path],
    arm_joints: Sequence[str],
    arm_values: np.ndarray | None,
    other_markers: np.ndarray | None = None,
) -> Path:
    """The CSV of :func:`write` and :func:`save`: the columns laid out (:func:`_columns`), each row checked as ``read`` would."""
    source = str(path)
    pose_ids = [str(p) for p in pose_ids]
    actuated = [str(a) for a in actuated]
    arm_joints = [str(a) for a in arm_joints]
    columns = _columns(source, len(pose_ids), actuated, readings, positions, quaternions, sd_pos, sd_rot, arm_joints, arm_values, other_markers)
    for name in actuated + arm_joints:
        if name in RESERVED or (actuated + arm_joints).count(name) > 1:
            raise MeasurementError(f"{source}: column '{name}'", f"joint column '{name}' is reserved or repeated")
    if not pose_ids:
        raise MeasurementError(source, "no poses to write")
    table = np.hstack(columns.blocks)
    seen: set[str] = set()
    lines = [columns.header]
    for k, pose in enumerate(pose_ids):
        row = f"{source}:row {k + 2}"
        if not pose.strip() or pose != pose.strip() or any(c in pose for c in "\r\n\x00"):
            raise MeasurementError(
                f"{row}, column '{POSE}'", f"pose id {pose!r} is blank, has surrounding spaces, a line break or a NUL"
            )
        if pose in seen:
            raise MeasurementError(f"{row}, column '{POSE}'", f"duplicate pose id '{pose}'")
        seen.add(pose)
        _check_written_row(columns, table[k], row)
        lines.append([pose] + [repr(float(v)) for v in table[k]])
    buffer = io.StringIO(newline="")
    csv.writer(buffer, lineterminator="\n").writerows(lines)
    return write_text(path, buffer.getvalue(), inputs)


@dataclass(frozen=True)
class _Columns:
    """The columns of a CSV to write: ``header`` (pose first), the (K, c) ``blocks`` of values in header order
    after the pose, the position column names (checked in metres) and whether orientations are written."""

    header: list[str]
    blocks: list[np.ndarray]
    position_names: set[str]
    oriented: bool


def _columns(
    source: str,
    count: int,
    actuated: list[str],
    readings: np.ndarray,
    positions: np.ndarray,
    quaternions: np.ndarray | None,
    sd_pos: np.ndarray | Sequence[float] | None,
    sd_rot: np.ndarray | Sequence[float] | None,
    arm_joints: list[str],
    arm_values: np.ndarray | None,
    other_markers: np.ndarray | None,
) -> _Columns:
    """pose, actuators, arm joints, x y z (or x1 y1 z1 ... per marker), qw qx qy qz, sd_pos, sd_rot: those given."""
    blocks = [np.asarray(readings, dtype=float).reshape(count, len(actuated))]
    header = [POSE, *actuated]
    if arm_joints:
        blocks.append(np.asarray(arm_values, dtype=float).reshape(count, len(arm_joints)))
        header += arm_joints
    blocks.append(np.asarray(positions, dtype=float).reshape(count, 3))
    if other_markers is None:
        header += list(POSITION)
        position_names = set(POSITION)
    else:
        others = np.asarray(other_markers, dtype=float).reshape(count, -1, 3)
        blocks.append(others.reshape(count, -1))
        header += [f"{axis}{k}" for k in range(1, others.shape[1] + 2) for axis in POSITION]
        position_names = {name for name in header if _MARKER.fullmatch(name)}
    if quaternions is not None:
        blocks.append(np.asarray(quaternions, dtype=float).reshape(count, 4))
        header += list(QUATERNION)
    elif sd_rot is not None:
        raise MeasurementError(f"{source}: column '{SD_ROT}'", "sd_rot needs orientations (position_only is set)")
    for name, array in ((SD_POS, sd_pos), (SD_ROT, sd_rot)):
        if array is not None:
            blocks.append(np.asarray(array, dtype=float).reshape(count, 1))
            header.append(name)
    return _Columns(header=header, blocks=blocks, position_names=position_names, oriented=quaternions is not None)


def _check_written_row(columns: _Columns, values: np.ndarray, row: str) -> None:
    """One row's values as ``read`` checks them: finite, positions in metres, SDs in range, a unit quaternion."""
    header = columns.header
    for name, value in zip(header[1:], values):
        if not math.isfinite(value):
            raise MeasurementError(f"{row}, column '{name}'", f"value {value} is not finite")
        if name in columns.position_names and abs(value) > MAX_POSITION:
            raise MeasurementError(f"{row}, column '{name}'", "looks like millimetres, positions must be in metres")
        if name in (SD_POS, SD_ROT):
            check_sd(name, value, row)
    if columns.oriented:
        unit_quaternion(list(values[header.index("qw") - 1 : header.index("qz")]), row)


__all__ = ["Measurements", "read", "write", "save", "check_enough", "MeasurementError"]
