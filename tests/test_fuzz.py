"""Property-based fuzzing of the two file readers users feed: robot files and measurement CSVs.

The only outcomes allowed are a valid object (a Mechanism, a Measurements) or
a project exception (McPinError) whose message names the file.  Any other
exception is a bug.

The number of examples per test comes from ``MC_PIN_FUZZ_EXAMPLES`` (default
100: about 300 examples and well under a minute for ``make test``;
``make fuzz`` runs 3000 per test).  At the end of the module the counts of
examples tried and of their outcomes are printed and written to
``.hypothesis/fuzz_counts.json`` (``fuzz_counts.<worker>.json`` under xdist).
"""

from __future__ import annotations

import codecs
import copy
import csv
import functools
import io
import json
import os
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree

import mc_pin
from mc_pin import measurements
from mc_pin.description import expand_xacro
from mc_pin.exceptions import McPinError, MeasurementError
from mc_pin.mechanism import Mechanism
from mc_pin.paper.multicraft import XACRO

pytestmark = [
    pytest.mark.fuzz,
    # Lengths like 1e308 overflow inside the closure solver before it reports the failure.
    pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning"),
    pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning"),
]

EXAMPLES = int(os.environ.get("MC_PIN_FUZZ_EXAMPLES", "100"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    print_blob=True,
)

#: outcome counts by target ("robot", "csv"): tried, valid, project_error, by_class...
COUNTS: dict[str, Counter] = defaultdict(Counter)


@pytest.fixture(scope="module", autouse=True)
def fuzz_counts(request: pytest.FixtureRequest):
    """Print and write the outcome counts when the module is done."""
    started = time.perf_counter()
    yield
    if not COUNTS:
        return
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    totals = dict(COUNTS)
    csv_targets = [c for t, c in COUNTS.items() if t.startswith("csv")]
    if len(csv_targets) > 1:
        totals["csv (all)"] = sum(csv_targets, Counter())
    summary = {
        "examples_per_test": EXAMPLES,
        "seconds": round(time.perf_counter() - started, 1),
        **{target: dict(sorted(counts.items())) for target, counts in sorted(totals.items())},
    }
    folder = Path(request.config.rootpath) / ".hypothesis"
    folder.mkdir(exist_ok=True)
    name = f"fuzz_counts.{worker}.json" if worker else "fuzz_counts.json"
    (folder / name).write_text(json.dumps(summary, indent=2) + "\n")
    lines = [
        f"fuzz {target}: {c['tried']} tried, {c['valid']} valid, {c['project_error']} project errors"
        + (f" ({c['usage error']} usage errors)" if "usage error" in c else "")
        for target, c in sorted(totals.items())
        if "tried" in c
    ]
    if "cli options" in totals:
        lines.append(f"fuzz cli options: {len(totals['cli options'])} options fuzzed, {sum(totals['cli options'].values())} values")
    lines.append(f"fuzz counts written to {folder / name}")
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():
            reporter.write_line("")
            for line in lines:
                reporter.write_line(line)


def record(target: str, outcome: str, detail: str = "") -> None:
    COUNTS[target]["tried"] += 1
    COUNTS[target][outcome] += 1
    if detail:
        COUNTS[target][detail] += 1


def check_project_error(error: McPinError, path: Path, target: str) -> None:
    """A project error must name the file and say what is wrong."""
    message = str(error)
    assert str(path) in error.where, f"the place {error.where!r} does not name {path}"
    assert error.what.strip(), f"no description in {message!r}"
    specific = error.where.strip() != str(path)
    record(target, "project_error", f"{type(error).__name__}{'' if specific else ' (file only)'}")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


# =============================================================== robot files


@functools.cache
def multicraft_urdf() -> bytes:
    """The expanded MultiCraft URDF (n = 5), the seed of every mutated robot file."""
    return expand_xacro(XACRO, {"wrist_rotation": "false"}).encode("utf-8")


BAD_NUMBERS = [
    "", " ", "abc", "nan", "inf", "-inf", "NaN NaN NaN", "1e400", "1e308", "-1e308 1e308 0", "1e-320", "1 2",
    "1,2,3", "0x1", "0 0 0 0", "1e30 0 0", "0 0 0", "0 0 1", "1e6 -1e6 1e6", "3.4.5", "- 1 2", "1e2 1e2 1e2",
    "0.0 0.0 1e-30", "\u0661 2 3", "10 10 10", "-0 -0 -0", "1_0 2 3", "+1 -2 +3",
]
JOINT_TYPES = ["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "spherical", "Revolute", "", "x"]
CLOSURE_TYPES = ["3d", "6d", "3D", "6D", "2d", "", " 3d ", "planar", "9d", "3"]
TAGS = ["link", "joint", "parent", "child", "origin", "axis", "limit", "frame1", "frame2", "loop_closure",
        "transmission", "robot", "calibration", "mimic", "unknown"]
NUMERIC_ATTRIBUTES = ("xyz", "rpy", "lower", "upper", "effort", "velocity", "rising")


def _elements(root: etree._Element) -> list[etree._Element]:
    return [e for e in root.iter() if isinstance(e.tag, str)]


def _pick(data, items: list, label: str):
    return items[data.draw(st.integers(0, len(items) - 1), label=label)] if items else None


def m_delete_attribute(root, data) -> None:
    element = _pick(data, [e for e in _elements(root) if e.attrib], "element")
    if element is not None:
        del element.attrib[_pick(data, sorted(element.attrib), "attribute")]


def m_rename_link(root, data) -> None:
    links = [e.get("name") for e in root.findall("link") if e.get("name") is not None]  # a mutation may have deleted one
    element = _pick(data, [e for e in _elements(root) if "link" in e.attrib or e.tag == "link"], "element")
    if element is None:
        return
    new = data.draw(st.sampled_from(["no_such_link", "", " ", "tool", "base", *links]), label="name")
    element.set("name" if element.tag == "link" else "link", new)


def m_swap_tags(root, data) -> None:
    elements = _elements(root)[1:]
    first, second = _pick(data, elements, "first"), _pick(data, elements, "second")
    if first is None:
        return
    if data.draw(st.booleans(), label="swap"):
        first.tag, second.tag = second.tag, first.tag
    else:
        first.tag = data.draw(st.sampled_from(TAGS), label="tag")


def m_bad_number(root, data) -> None:
    candidates = [(e, a) for e in _elements(root) for a in NUMERIC_ATTRIBUTES if a in e.attrib]
    if not candidates:
        return
    element, attribute = _pick(data, candidates, "attribute")
    value = data.draw(
        st.one_of(
            st.sampled_from(BAD_NUMBERS),
            st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=4).map(
                lambda values: " ".join(repr(v) for v in values)
            ),
        ),
        label="value",
    )
    element.set(attribute, value)


def m_duplicate_joint(root, data) -> None:
    joint = _pick(data, root.findall("joint"), "joint")
    if joint is None:
        return
    twin = copy.deepcopy(joint)
    if data.draw(st.booleans(), label="rename"):
        twin.set("name", twin.get("name", "") + "_twin")
    if data.draw(st.booleans(), label="new child"):
        child = twin.find("child")
        links = [e.get("name", "") for e in root.findall("link")]
        if child is not None and links:
            child.set("link", _pick(data, links, "child"))
    root.insert(data.draw(st.integers(0, len(root)), label="position"), twin)


def m_delete_element(root, data) -> None:
    element = _pick(data, _elements(root)[1:], "element")
    if element is not None:
        element.getparent().remove(element)


def m_closure_type(root, data) -> None:
    closure = _pick(data, root.findall("loop_closure"), "closure")
    if closure is None:
        return
    if data.draw(st.booleans(), label="delete"):
        closure.attrib.pop("type", None)
    else:
        closure.set("type", data.draw(st.sampled_from(CLOSURE_TYPES), label="type"))


def m_joint_type(root, data) -> None:
    joint = _pick(data, root.findall("joint"), "joint")
    if joint is None:
        return
    joint.set("type", data.draw(st.sampled_from(JOINT_TYPES), label="type"))


def m_move_element(root, data) -> None:
    elements = _elements(root)[1:]
    element, target = _pick(data, elements, "element"), _pick(data, _elements(root), "target")
    if element is None:
        return
    ancestors = set(target.iterancestors()) | {target}
    if element not in ancestors:
        element.getparent().remove(element)
        target.append(element)


def m_swap_limits(root, data) -> None:
    limit = _pick(data, [e for e in root.iter("limit") if "lower" in e.attrib and "upper" in e.attrib], "limit")
    if limit is None:
        return
    lower, upper = limit.get("lower"), limit.get("upper")
    choice = data.draw(st.sampled_from(["swap", "equal", "wide", "narrow"]), label="limits")
    if choice == "swap":
        limit.set("lower", upper), limit.set("upper", lower)
    elif choice == "equal":
        limit.set("upper", lower)
    elif choice == "wide":
        limit.set("lower", "-1e300"), limit.set("upper", "1e300")
    else:
        try:
            mid = 0.5 * (float(lower) + float(upper))
        except ValueError:
            return
        limit.set("lower", repr(mid)), limit.set("upper", repr(mid + 1e-9))


SNIPPETS = [
    '<calibration rising="{n}"/>', '<calibration rising="0.001"/>', '<mimic joint="leg1_u1" multiplier="{n}"/>',
    '<mimic joint="nope"/>', '<loop_closure name="extra" type="3d"><frame1 link="tool"/><frame2 link="base"/></loop_closure>',
    '<loop_closure name="leg1" type="6d"><frame1 link="leg1_rod"/><frame2 link="tube" xyz="{n}"/></loop_closure>',
    '<transmission name="t"><joint name="arm_theta1"/></transmission>', '<transmission name="t"><joint/></transmission>',
    '<transmission name="t"><joint name="leg1_u1"/><joint name="leg2_u1"/></transmission>',
    '<link name="tool"/>', '<link name="new"/>', '<joint name="j" type="fixed"><parent link="tool"/><child link="new"/></joint>',
    '<joint name="j" type="revolute"><parent link="tool"/><child link="base"/><limit effort="1" velocity="1"/></joint>',
    '<frame1 link="base"/>', '<origin xyz="{n}"/>', '<axis xyz="{n}"/>', '<limit lower="{n}" upper="1" effort="1" velocity="1"/>',
    '<inertial><mass value="{n}"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>',
    '<robot name="inner"/>', '<parent link="base"/>', '<child link="tool"/>',
]


def m_insert_snippet(root, data) -> None:
    target = _pick(data, _elements(root), "target")
    snippet = data.draw(st.sampled_from(SNIPPETS), label="snippet")
    snippet = snippet.replace("{n}", data.draw(st.sampled_from(BAD_NUMBERS), label="number"))
    try:
        element = etree.fromstring(snippet)
    except etree.XMLSyntaxError:
        return
    target.insert(data.draw(st.integers(0, len(target)), label="position"), element)


def m_random_attribute(root, data) -> None:
    element = _pick(data, _elements(root), "element")
    name = data.draw(st.sampled_from(["name", "type", "link", "xyz", "rpy", "lower", "upper", "joint", "effort"]))
    value = data.draw(st.text(st.characters(blacklist_categories=["Cs", "Cc"]), max_size=12), label="value")
    element.set(name, value)


TREE_MUTATIONS = [
    m_delete_attribute, m_rename_link, m_swap_tags, m_bad_number, m_duplicate_joint, m_delete_element,
    m_closure_type, m_joint_type, m_move_element, m_swap_limits, m_insert_snippet, m_random_attribute,
]


def t_truncate(text: bytes, data) -> bytes:
    return text[: data.draw(st.integers(0, len(text)), label="truncate at")]


def t_splice(text: bytes, data) -> bytes:
    at = data.draw(st.integers(0, len(text)), label="at")
    junk = data.draw(st.sampled_from([b"<", b">", b"\"", b"&", b"<!--", b"\x00", b"\xe9", b"\xff\xfe", b"]]>",
                                      b"<link name=\"tool\"/>", b"&amp;", b"&undefined;", b"<?xml?>"]), label="junk")
    return text[:at] + junk + text[at:]


def t_encoding(text: bytes, data) -> bytes:
    encoding = data.draw(st.sampled_from(["utf-16", "utf-16-le", "latin-1", "utf-8-sig"]), label="encoding")
    return text.decode("utf-8").replace('name="tool"', 'name="t\u00f6\u00f6l"').encode(encoding, errors="replace")


TEXT_MUTATIONS = [t_truncate, t_splice, t_encoding]


def check_mechanism(mechanism: Mechanism) -> None:
    assert isinstance(mechanism, Mechanism)
    assert np.all(np.isfinite(mechanism.q_home))
    if mechanism.closures:
        assert np.max(np.abs(mechanism.system.residual(mechanism.q_home))) < 1e-9
    mechanism.describe()


@FUZZ
@given(data=st.data())
def test_loader_on_mutated_robot_files(workdir: Path, data) -> None:
    root = etree.fromstring(multicraft_urdf())
    for mutation in data.draw(st.lists(st.sampled_from(TREE_MUTATIONS), min_size=1, max_size=3), label="tree"):
        mutation(root, data)
    text = etree.tostring(root, xml_declaration=True, encoding="utf-8")
    for mutation in data.draw(st.lists(st.sampled_from(TEXT_MUTATIONS), max_size=1), label="text"):
        text = mutation(text, data)
    path = workdir / "robot.urdf"
    path.write_bytes(text)
    try:
        mechanism = mc_pin.load(path)
    except McPinError as error:
        check_project_error(error, path, "robot")
        return
    check_mechanism(mechanism)
    record("robot", "valid")


# ================================================================= CSV files

ACTUATED = ["leg1_length", "leg2_length", "leg3_length", "leg4_length", "leg5_length"]
GOOD_NUMBERS = st.floats(-2.0, 2.0, allow_nan=False).map(repr)
BAD_CELLS = st.sampled_from([
    "", " ", "nan", "NaN", "inf", "-inf", "1e999", "-1e400", "1e308", "1200.5", "-830", "abc", "0,5", "1 mm", "0x1f",
    "1_0", "\u0661", "\ufeff1", "1e", ".", "-", "+", "\"", "\"\"", "'1'", "1;2", "\t1\t", "1.0.0", "\u00e9", "\x00",
    "\r", "\n", "\x85", "\u2028", "0" * 500, "9" * 400, "-0", "1e-400", "\u00a01",
])
JUNK_COLUMNS = st.sampled_from(["", " ", "X", "pose ", "leg6_length", "theta1", "q w", "sd_pos", "sd_rot", "qw",
                                "qx", "qy", "qz", "pose", "x", "\u00e9", "sd", "leg1_length;x"])
ENCODINGS = ["utf-8", "utf-8", "utf-8", "utf-8-sig", "latin-1", "cp1252", "utf-16", "utf-16-le", "utf-32"]


def _unit_quaternion(rng_values: list[float]) -> list[str]:
    q = np.array(rng_values, dtype=float)
    norm = np.linalg.norm(q)
    q = np.array([1.0, 0.0, 0.0, 0.0]) if norm < 1e-3 else q / norm
    return [repr(float(v)) for v in q]


@st.composite
def tables(draw) -> tuple[list[str], list[list[str]]]:
    """A valid measurement table (header and rows of cells), then up to 4 mutations."""
    header, rows = _valid_table(draw)
    for _ in range(draw(st.integers(0, 4), label="mutations")):
        kind = draw(st.sampled_from(["cell", "cell", "cell", "drop column", "add column", "rename column",
                                     "duplicate id", "drop cell", "add cell", "quaternion", "scale", "blank row"]))
        r = draw(st.integers(0, len(rows) - 1))
        c = draw(st.integers(0, len(header) - 1))
        MUTATIONS[kind](draw, header, rows, r, c)
    return header, rows


def _valid_table(draw) -> tuple[list[str], list[list[str]]]:
    """A valid table: pose ids, readings, positions [, unit quaternions] [, SDs], columns in any order."""
    orientation = draw(st.booleans(), label="orientation")
    header = ["pose", *ACTUATED, "x", "y", "z"]
    if orientation:
        header += ["qw", "qx", "qy", "qz"]
    header += [c for c in ("sd_pos", "sd_rot") if draw(st.booleans()) and (c == "sd_pos" or orientation)]
    count = draw(st.integers(1, 6), label="rows")
    rows = []
    for k in range(count):
        row = {"pose": draw(st.sampled_from([f"p{k}", f"pose {k}", f"{k}", f"é{k}", f"a,{k}", f"\"{k}\""]))}
        for name in header[1:]:
            row[name] = draw(GOOD_NUMBERS)
        if orientation:
            q = _unit_quaternion([float(row[n]) for n in ("qw", "qx", "qy", "qz")])
            row.update(zip(("qw", "qx", "qy", "qz"), q))
        for name in ("sd_pos", "sd_rot"):
            if name in row:
                row[name] = repr(draw(st.floats(1e-9, 1.0)))
        rows.append([row[n] for n in header])
    permutation = draw(st.permutations(range(len(header))), label="column order")
    return [header[i] for i in permutation], [[r[i] for i in permutation] for r in rows]


# --- mutations of a table (in place): (draw, header, rows, row index r, column index c)


def _bad_cell(draw, header, rows, r, c) -> None:
    if c < len(rows[r]):
        rows[r][c] = draw(BAD_CELLS)


def _drop_column(draw, header, rows, r, c) -> None:
    if len(header) > 1:
        del header[c]
        for row in rows:
            if c < len(row):
                del row[c]


def _add_column(draw, header, rows, r, c) -> None:
    header.insert(c, draw(JUNK_COLUMNS))
    for row in rows:
        row.insert(c, draw(st.one_of(GOOD_NUMBERS, BAD_CELLS)))


def _rename_column(draw, header, rows, r, c) -> None:
    header[c] = draw(JUNK_COLUMNS)


def _duplicate_id(draw, header, rows, r, c) -> None:
    if len(rows) > 1 and "pose" in header:
        at = header.index("pose")
        if at < len(rows[r]) and at < len(rows[0]):
            rows[r][at] = rows[0][at]


def _drop_cell(draw, header, rows, r, c) -> None:
    if c < len(rows[r]):
        del rows[r][c]


def _add_cell(draw, header, rows, r, c) -> None:
    rows[r].append(draw(GOOD_NUMBERS))


def _off_unit_quaternion(draw, header, rows, r, c) -> None:
    if "qw" in header and header.index("qw") < len(rows[r]):
        try:
            qw = header.index("qw")
            rows[r][qw] = repr(float(rows[r][qw]) + draw(st.floats(-1e-5, 1e-5)))
        except ValueError:
            pass


def _scale(draw, header, rows, r, c) -> None:  # millimetres, or a column in the wrong unit
    if c < len(rows[r]):
        try:
            rows[r][c] = repr(float(rows[r][c]) * draw(st.sampled_from([1000.0, 1e-3, -1.0, 1e300])))
        except ValueError:
            pass


def _blank_row(draw, header, rows, r, c) -> None:
    rows.insert(r, [""] * draw(st.integers(0, len(header))))


MUTATIONS = {
    "cell": _bad_cell,
    "drop column": _drop_column,
    "add column": _add_column,
    "rename column": _rename_column,
    "duplicate id": _duplicate_id,
    "drop cell": _drop_cell,
    "add cell": _add_cell,
    "quaternion": _off_unit_quaternion,
    "scale": _scale,
    "blank row": _blank_row,
}


def _csv_bytes(header: list[str], rows: list[list[str]], encoding: str, draw) -> bytes:
    buffer = io.StringIO(newline="")
    terminator = draw(st.sampled_from(["\n", "\r\n", "\r"]), label="line terminator")
    csv.writer(buffer, lineterminator=terminator).writerows([header, *rows])
    return buffer.getvalue().encode(encoding, errors="replace")


def check_measurements(result: measurements.Measurements, path: Path) -> None:
    assert isinstance(result, measurements.Measurements)
    k = len(result)
    assert k >= 1 and len(set(result.pose_ids)) == k and all(p.strip() for p in result.pose_ids)
    assert result.source == str(path)
    assert result.readings.shape == (k, len(ACTUATED)) and result.positions.shape == (k, 3)
    assert np.all(np.isfinite(result.readings)) and np.all(np.abs(result.positions) <= measurements.MAX_POSITION)
    if result.quaternions is not None:
        assert result.quaternions.shape == (k, 4)
        assert np.allclose(np.linalg.norm(result.quaternions, axis=1), 1.0, atol=1e-12)
    for sd in (result.sd_pos, result.sd_rot):
        assert sd is None or (sd.shape == (k,) and np.all(sd > 0) and np.all(np.isfinite(sd)))
    assert len(result.tool_poses()) == k


def read_csv(path: Path, data: bytes, target: str) -> None:
    path.write_bytes(data)
    try:
        result = measurements.read(path, ACTUATED)
    except MeasurementError as error:
        check_project_error(error, path, target)
        return
    check_measurements(result, path)
    record(target, "valid")


@FUZZ
@given(table=tables(), data=st.data())
def test_csv_reader_on_mutated_tables(workdir: Path, table, data) -> None:
    header, rows = table
    encoding = data.draw(st.sampled_from(ENCODINGS), label="encoding")
    raw = _csv_bytes(header, rows, encoding, data.draw)
    if data.draw(st.integers(0, 9), label="corrupt") == 0:
        at = data.draw(st.integers(0, len(raw)), label="at")
        raw = raw[:at] + data.draw(st.binary(min_size=1, max_size=4), label="bytes") + raw[at:]
    if data.draw(st.integers(0, 9), label="truncate") == 0:
        raw = raw[: data.draw(st.integers(0, len(raw)), label="truncate at")]
    read_csv(workdir / "data.csv", raw, "csv tables")


@FUZZ
@given(
    raw=st.one_of(
        st.binary(max_size=300),
        st.text(alphabet=st.sampled_from(list("pose,leg12345_lnthxyzqwsdr\n\r\"' .-+e0123456789naif\u00e9\x00")),
                max_size=400).map(lambda t: t.encode("utf-8")),
        st.tuples(st.text(max_size=200), st.sampled_from(["utf-8", "utf-16", "latin-1", "utf-32", "cp1252"])).map(
            lambda pair: pair[0].encode(pair[1], errors="replace")
        ),
    )
)
def test_csv_reader_on_random_bytes(workdir: Path, raw: bytes) -> None:
    read_csv(workdir / "random.csv", raw, "csv bytes")


def test_codecs_used_exist() -> None:
    for encoding in ENCODINGS:
        codecs.lookup(encoding)


# =============================================================== command-line options

#: Examples of the command-line fuzz (each runs a command): few in ``make test``, more in
#: ``make fuzz`` (MC_PIN_FUZZ_CLI_EXAMPLES).
CLI_EXAMPLES = int(os.environ.get("MC_PIN_FUZZ_CLI_EXAMPLES", "25"))
#: Options not fuzzed: a scheduler address makes the run wait for a connection.
NOT_FUZZED = {("paper-study", "--dask-scheduler")}
#: Values of a count option that a valid run can afford; others are drawn out of range.
SMALL = st.integers(-3, 3)


@pytest.fixture(scope="module")
def cli_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Small real inputs for every command (UR5: cheap), made once by the CLI itself."""
    from mc_pin import cli

    folder = tmp_path_factory.mktemp("cli_fuzz")
    for argv in (
        ["simulate", "ur5", "--poses", "12", "--out", folder / "data.csv", "--truth", folder / "truth.json"],
        ["calibrate", "ur5", folder / "data.csv", "--out", folder / "cal.urdf", "--report", folder / "report.json"],
    ):
        with pytest.raises(SystemExit) as exit:
            cli.main([str(a) for a in argv])
        assert exit.value.code == 0
    (folder / "targets.csv").write_text("pose,x,y,z\nt0,0.3,0.2,0.4\n")
    (folder / "out").mkdir()
    return folder


def cli_base(name: str, w: Path) -> list[str]:
    """Minimal valid, cheap arguments of each command."""
    return {
        "info": ["info", "ur5"],
        "jacobians": ["jacobians", "ur5", "--poses", "1"],
        "simulate": ["simulate", "ur5", "--poses", "2", "--out", f"{w}/out/s.csv", "--truth", f"{w}/out/s.json"],
        "calibrate": ["calibrate", "ur5", f"{w}/data.csv", "--out", f"{w}/out/c.urdf"],
        "validate": ["validate", "ur5", f"{w}/cal.urdf", "--truth", f"{w}/truth.json", "--poses", "2"],
        "crossval": ["crossval", "ur5", f"{w}/data.csv", "--folds", "2"],
        "compensate": ["compensate", f"{w}/cal.urdf", f"{w}/targets.csv", "--out", f"{w}/out/k.csv"],
        "sensitivity": ["sensitivity", "ur5", "--poses", "2"],
        "plan": ["plan", "ur5", "--poses", "2", "--candidates", "6"],
        "report": ["report", f"{w}/report.json", "--html", f"{w}/out/r.html"],
        "paper-study": ["paper-study", "--no-plan"],
    }[name]


def option_value(option, w: Path):
    """A strategy of values for one option: valid and cheap, or of the wrong type, not
    finite, out of range, misspelt."""
    if option.type is bool:
        return st.just(None)
    if option.type is int:
        if option.name == "--seed":
            return st.one_of(st.integers(-(2**70), 2**70).map(str), st.sampled_from(["abc", "1.5", "", "nan"]))
        if option.name in ("--seeds", "--candidates"):  # valid values would run for long
            return st.sampled_from(["0", "-1", "abc", "1e3", "", str(2**70), "100001"])
        beyond = [str(int(option.high) + 1)] if option.high is not None else []
        return st.one_of(SMALL.map(str), st.sampled_from(["abc", "1.5", "", "nan", "0x10", str(2**70), *beyond]))
    if option.type is float:
        floats = st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr)
        return st.one_of(floats, st.floats(0, 0.01).map(repr), st.sampled_from(["abc", "1e999", "-0", "1e-320", "", "1,5"]))
    if option.type is Path:
        return st.sampled_from(["-", f"{w}/out/x.json", f"{w}/out/x.png", f"{w}/out/x.pdf", f"{w}/out/x.jpg",
                                f"{w}/nowhere/x.json", f"{w}/data.csv", f"{w}/out", "/dev/null", "", f"{w}/cal.urdf"])
    known = {
        "--tool": ["tool0", "effector", "", "no_frame"],
        "--method": ["lm", "linear", "LM", ""],
        "--loss": ["linear", "soft_l1", "huber", "cauchy"],
        "--criterion": ["O1", "O3", "D", "E"],
        "--exact": ["base", "tool", "a_v", "a_f", "j_f", "bse"],
        "--range": ["shoulder_pan_joint=-1:1", "j=1:0", "j=nan:1", "=0:1", "j", "wrist_3_joint=0:1e308"],
        "--params": ["*", "base.*", "nothing*", "", "[", "tool.rx"],
    }.get(option.name, [""])
    return st.one_of(st.sampled_from(known), st.text(max_size=6))


@settings(max_examples=CLI_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), print_blob=True)
@given(data=st.data())
def test_command_line_options(cli_world: Path, capsys, data) -> None:
    """Every command with random values of up to 4 of its options: exit 0, or exit 2 with
    one ``mc-pin: error:`` line; never a traceback, never a changed input."""
    from test_hostile import OPTIONS

    from mc_pin import cli

    files = {p: p.read_bytes() for p in cli_world.iterdir() if p.is_file()}
    name = data.draw(st.sampled_from(sorted({o.command for o in OPTIONS})), label="command")
    options = [o for o in OPTIONS if o.command == name and (o.command, o.name) not in NOT_FUZZED]
    chosen = data.draw(st.lists(st.sampled_from(options), unique=True, max_size=4), label="options") if options else []
    if name == "paper-study" and not any(o.name == "--seeds" for o in chosen):
        chosen.append(next(o for o in options if o.name == "--seeds"))  # the default, 20 seeds, runs for minutes
    argv = cli_base(name, cli_world)
    inputs = [p for p in files if str(p) in argv]  # what this command reads
    for option in chosen:
        value = data.draw(option_value(option, cli_world), label=option.name)
        argv += [option.name] if value is None else [option.name, value]
        COUNTS["cli options"][f"{name} {option.name}"] += 1  # examples per option
    capsys.readouterr()
    try:
        cli.main([str(a) for a in argv])
        code = 0
    except SystemExit as exit:
        code = exit.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code == 0:
        record("cli", "valid")
    else:
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 2 and len(lines) == 1 and lines[0].startswith("mc-pin: error: "), (code, lines[-3:])
        record("cli", "project_error", "usage error" if "--help" in lines[0] else "project error")
    changed = [p.name for p in inputs if p.read_bytes() != files[p]]
    for path, content in files.items():  # another command's input may be this one's output
        if not path.is_file() or path.read_bytes() != content:
            path.write_bytes(content)
    assert changed == [], f"inputs changed: {changed}"
