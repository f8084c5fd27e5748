"""Read a robot description (URDF, xacro, MJCF, or a Gepetto URDF + YAML folder) into a Mechanism.

The file is an ordinary URDF tree plus two kinds of element other tools ignore:

- ``<transmission>`` (ROS convention) marks the actuated joints, in file order;
- ``<loop_closure name type="3d|6d">`` with ``<frame1 link xyz rpy/>`` and
  ``<frame2 .../>`` declares a closed loop.

A folder holding a URDF and a YAML file in the format of Gepetto's
example-parallel-robots loads the same way, read as that project's
``completeRobotLoader`` reads it: ``closed_loop: [[frameA, frameB], ...]``
(frame names), ``type: ['3d'|'6d', ...]`` (case-insensitive, 6d when the key
is absent), ``name_mot: [joint, ...]`` and ``joint_name`` / ``joint_type``, the
joints rebuilt as spherical, fixed or universal joints before the loops are
closed (:mod:`mc_pin.rebuild`).  The layout of that loader's earlier releases
loads too: ``name_mot: PATTERN`` (the joints whose name contains it, in model
order, are the actuated ones), ``rotule_name: PATTERN`` (those joints are
made spherical), ``joint_type: CARDAN`` (``UJOINT_XY``); its ``Lidmot`` /
``Lidvmot`` (indices derived from those) are not read.  The folder's files are ``robot.urdf`` and
``robot.yaml``, or its only URDF and its only YAML file.  A URDF may rebuild
joints itself with ``<joint_type joint="NAME" type="SPHERICAL"/>``.

A MuJoCo MJCF file (root ``<mujoco>``) is read by :mod:`mc_pin.mjcf`: its
``connect`` and ``weld`` equality constraints are 3d and 6d closures, its
``<actuator>`` joints the actuated ones.

Encoder offsets are read from ``<calibration rising="OFFSET"/>`` on actuated
joints (the convention of ROS robot_calibration): true value = reading + offset.

Everything is validated before Pinocchio sees it: Pinocchio's parser silently
ignores unknown elements and builds a wrong model for a link with two parents.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from .assembly import ASSEMBLY_STATE, read_assembly
from .closure import Closure
from .exceptions import (
    ClosureTypeError,
    MalformedXMLError,
    MissingFileError,
    MultipleParentsError,
    RobotFileError,
    UnknownFrameError,
    UnknownJointError,
)
from .mimic import MimicSet, apply_mimics, read_mimics
from .mjcf import is_mjcf, mjcf_to_urdf
from .rebuild import REBUILD_ALIASES, REBUILD_TYPES, is_axis_chain, rebuild_joints, universal_names

#: A decimal number as urdfdom reads it (no hex, underscores or non-ASCII digits).
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.ASCII | re.IGNORECASE)

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
CLOSURE_TYPES = ("3d", "6d")
#: robot.yaml keys read: Gepetto's loader's, and its earlier releases' (``Lidmot`` / ``Lidvmot`` are accepted, not read).
SIDECAR_KEYS = ("closed_loop", "type", "name_mot", "joint_name", "joint_type", "rotule_name", "Lidmot", "Lidvmot")
#: Top-level URDF elements of the URDF format, and mc-pin's own (a name close to one of these is refused as a misspelling).
URDF_ELEMENTS = ("link", "joint", "material", "gazebo")
MC_PIN_ELEMENTS = ("loop_closure", "transmission", "joint_type")


@dataclass(frozen=True)
class Description:
    """A validated robot description, before kinematic analysis.

    Attributes:
        source: Path of the file or folder it came from (for messages).
        urdf: The URDF text, xacro already expanded.
        model: The Pinocchio model.
        closures: The loop closures.
        actuated: Names of the actuated joints, in file order.
        offsets: Encoder offsets by actuated joint name (m or rad).
        named_closures: True when the closures come from a Gepetto sidecar:
            they name existing frames and have no placement of their own.
        rebuilt: Joints rebuilt before the loops close, name -> type in
            lower case (:data:`mc_pin.rebuild.REBUILD_TYPES`).
        notes: What was read but not used (a sidecar entry naming a joint the
            URDF does not have, which Gepetto's loader passes over too).
        fixed_transmissions: Joints named by a transmission (or ``name_mot``)
            but fixed, or rebuilt as fixed (a gripper's transmission on a fixed
            finger joint): not actuated, listed as ignored.
        mimics: The ``<mimic>`` joints (:mod:`mc_pin.mimic`): those of
            ``mimics.mimics`` are ``JointModelMimic`` joints of ``model``.
    """

    source: str
    urdf: str
    model: pin.Model
    closures: list[Closure]
    actuated: list[str]
    offsets: dict[str, float]
    named_closures: bool = False
    rebuilt: dict[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    fixed_transmissions: tuple[str, ...] = ()
    mimics: MimicSet = field(default_factory=MimicSet)
    #: The configuration the loops are assembled from, the file's ``<group_state name="assembly">``
    #: (:mod:`mc_pin.assembly`), or None.
    assembly: np.ndarray | None = None


def read(path: str | Path, xacro_args: dict[str, str] | None = None) -> Description:
    """Read and validate a robot file or folder.

    Raises:
        MissingFileError, MalformedXMLError, UnknownFrameError,
        UnknownJointError, MultipleParentsError, ClosureTypeError.
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError(str(path), "no such file or folder")
    sidecar = None
    if path.is_dir():
        urdf_path = _folder_file(path, "robot.urdf", (".urdf",))
        yaml_path = _folder_file(path, "robot.yaml", (".yaml", ".yml"))
        text = _read_text(urdf_path)
        sidecar = _read_sidecar(yaml_path)
        source = str(urdf_path)
    elif is_mjcf(path):
        text = mjcf_to_urdf(path)
        source = str(path)
    elif path.name.endswith(".xacro"):
        from .inputs import check_readable

        text = expand_xacro(check_readable(path), xacro_args or {})
        source = str(path)
    else:
        text = _read_text(path)
        source = str(path)
    return parse(text, source, sidecar)


def _folder_file(folder: Path, name: str, suffixes: tuple[str, ...]) -> Path:
    """``folder/name``, else the folder's only file ending in one of ``suffixes``."""
    if (folder / name).is_file():
        return folder / name
    found = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes)
    if len(found) == 1:
        return found[0]
    what = f"{len(found)} {suffixes[0][1:].upper()} files ({', '.join(p.name for p in found)})" if found else f"no {name}"
    hint = f"rename the one to use {name}" if found else f"add {name}, or give a robot file itself: a URDF with <loop_closure> and <transmission>"
    raise MissingFileError(str(folder / name), f"a robot folder needs a URDF and a YAML file: {what}", hint)


def expand_xacro(path: Path, args: dict[str, str]) -> str:
    """Expand a xacro file in-process (``xacro.process_file``; values are strings)."""
    import xacro  # imported here: 0.1 s, only xacro files need it

    mappings = {str(k): str(v) for k, v in args.items()}
    try:
        return xacro.process_file(str(path), mappings=mappings).toxml()
    except Exception as error:  # xacro raises XacroException, ExpatError, OSError...
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise MalformedXMLError(str(path), f"xacro failed: {first}") from error


def parse(text: str, source: str, sidecar: dict | None = None) -> Description:
    """Validate URDF text (and an optional Gepetto sidecar) and build the model."""
    root = _parse_xml(text, source)
    _check_top_level(root, source)
    links = _links(root, source)
    joints = _joints(root, source, links)
    _check_tree(links, joints, source)
    try:
        model = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as error:
        raise MalformedXMLError(source, f"Pinocchio cannot build the model: {error}") from error
    rebuilt, notes = _rebuild_kinds(root, sidecar, joints, source)
    model = rebuild_joints(model, rebuilt)
    mimics = read_mimics(root, source, joints, rebuilt, model)
    model = _with_mimics(model, mimics, source)
    movable = set(model.names[1:])  # after the rebuild: a universal joint's two names, no joint made fixed
    if sidecar is None:
        closures = [_xml_closure(element, model, source) for element in root.iter("loop_closure")]
        actuated = _transmissions(root, source, joints, movable)
    else:
        closures, actuated = _sidecar_closures(sidecar, model, source, joints, movable)
    names = [c.name for c in closures]
    for name in names:
        if names.count(name) > 1:
            raise MalformedXMLError(f"{source}: loop_closure '{name}'", "duplicate closure name")
    fixed = tuple(name for name in actuated if name not in movable)
    # A transmission on a mimic joint drives its leader: the mimic is no actuator of its own.
    actuated = [name for name in actuated if name in movable and name not in mimics.mimics]
    offsets = _offsets(root, source, movable)
    return Description(
        source, text, model, closures, actuated, offsets, named_closures=sidecar is not None, rebuilt=rebuilt, notes=notes,
        fixed_transmissions=fixed, mimics=mimics, assembly=_assembly(model, text, source),
    )


def balls_as_revolutes(description: Description, names: list[str]) -> Description:
    """The description with its spherical joints ``names`` rebuilt as three revolute joints each (SPHERICAL_XYZ,
    :mod:`mc_pin.rebuild`): the closures and the assembly configuration follow (a ball's quaternion as its XYZ
    Euler angles).  What a mechanism makes of spherical joints on the tool's path, whose joints are
    one-degree-of-freedom coordinates."""
    kinds = {name: "spherical_xyz" for name in names}
    before = description.model
    model = rebuild_joints(before, kinds)

    def renamed(joint: int) -> int:
        name = before.names[joint]
        return model.getJointId(universal_names(name, kinds[name])[-1] if name in kinds else name)

    closures = [replace(c, joint1=renamed(c.joint1), joint2=renamed(c.joint2)) for c in description.closures]
    assembly = None if description.assembly is None else _balls_configuration(before, model, description.assembly, kinds)
    return replace(description, model=model, closures=closures, rebuilt={**description.rebuilt, **kinds}, assembly=assembly)


def _balls_configuration(before: pin.Model, model: pin.Model, q: np.ndarray, kinds: dict[str, str]) -> np.ndarray:
    """Configuration ``q`` of ``before`` on ``model``, its balls rebuilt: each joint's coordinates by name, a ball's
    rotation R = Rx(a) Ry(b) Rz(c) as (a, b, c)."""
    out = pin.neutral(model)
    for j in range(1, before.njoints):
        joint, name = before.joints[j], before.names[j]
        values = q[joint.idx_q : joint.idx_q + joint.nq]
        if name in kinds:
            rotation = pin.Quaternion(values[3], *values[:3]).normalized().matrix()
            angles = (
                np.arctan2(-rotation[1, 2], rotation[2, 2]),
                np.arcsin(np.clip(rotation[0, 2], -1.0, 1.0)),
                np.arctan2(-rotation[0, 1], rotation[0, 0]),
            )
            for axis_name, angle in zip(universal_names(name, kinds[name]), angles):
                out[model.joints[model.getJointId(axis_name)].idx_q] = angle
        else:
            target = model.joints[model.getJointId(name)]
            out[target.idx_q : target.idx_q + target.nq] = values
    return out


def _assembly(model: pin.Model, text: str, source: str) -> np.ndarray | None:
    """The file's assembly configuration (:func:`mc_pin.assembly.read_assembly`), its errors naming the element."""
    try:
        return read_assembly(model, text)
    except (RuntimeError, ValueError) as error:
        raise RobotFileError(
            f"{source}: <group_state name=\"{ASSEMBLY_STATE}\">", f"Pinocchio cannot read the assembly configuration: {error}"
        ) from error


def build_model(text: str, rebuilt: dict[str, str]) -> pin.Model:
    """The Pinocchio model of validated URDF text with the joints ``rebuilt`` (see :mod:`mc_pin.rebuild`)
    and its ``<mimic>`` joints following their leaders (see :mod:`mc_pin.mimic`)."""
    root = _parse_xml(text, "URDF text")
    model = rebuild_joints(pin.buildModelFromXML(text), rebuilt)
    joints = _joints(root, "URDF text", _links(root, "URDF text"))
    mimics = read_mimics(root, "URDF text", joints, rebuilt, model)
    return apply_mimics(model, mimics.mimics)


def _with_mimics(model: pin.Model, mimics: MimicSet, source: str) -> pin.Model:
    try:
        return apply_mimics(model, mimics.mimics)
    except (RuntimeError, ValueError) as error:
        raise MalformedXMLError(source, f"Pinocchio cannot build the mimic joints: {str(error).strip().splitlines()[-1]}") from error


def _rebuild_kinds(
    root: etree._Element, sidecar: dict | None, joints: dict[str, dict], source: str
) -> tuple[dict[str, str], tuple[str, ...]]:
    """Joints to rebuild, name -> type in lower case, from the sidecar's joint_name / joint_type or ``<joint_type>``.

    Also returns the notes on sidecar keys not read and on sidecar entries
    naming joints the URDF does not have.
    """
    rebuilt: dict[str, str] = {}
    ignored: list[str] = []
    for name, kind, where in _rebuild_entries(root, sidecar, source):
        kind = REBUILD_ALIASES.get(kind.strip().lower(), kind.strip().lower())
        if kind not in REBUILD_TYPES:
            accepted = ", ".join(t.upper() for t in (*REBUILD_TYPES, *REBUILD_ALIASES))
            raise MalformedXMLError(where, f"joint type '{kind.upper()}' of '{name}' is not one of {accepted}")
        if name not in joints:
            if where.endswith("<joint_type>"):
                raise UnknownJointError(where, f"unknown joint '{name}'")
            # Gepetto's loader rebuilds the joints the URDF has and passes over the others.
            ignored.append(f"{where}: no joint '{name}' in the URDF, its {kind.upper()} entry is ignored")
        elif _rebuilds(name, kind, where, joints, rebuilt):
            rebuilt[name] = kind
    unread = sidecar.get("__unread__", []) if sidecar is not None else []
    return rebuilt, tuple(unread + ignored)


def _rebuild_entries(root: etree._Element, sidecar: dict | None, source: str) -> list[tuple[str, str, str]]:
    """(joint, type as written, where) of every rebuild entry: the sidecar's joint_name / joint_type lists, then ``<joint_type>`` elements."""
    entries = []
    if sidecar is not None:
        where = sidecar["__path__"]
        names, kinds = sidecar.get("joint_name") or [], sidecar.get("joint_type") or []
        if not isinstance(names, list) or not isinstance(kinds, list):
            raise MalformedXMLError(where, "joint_name and joint_type must be lists")
        if len(names) != len(kinds):
            raise MalformedXMLError(where, f"{len(names)} joint_name entries but {len(kinds)} joint_type entries")
        entries = [(str(n), str(k), f"{where}: joint_name[{i}]") for i, (n, k) in enumerate(zip(names, kinds))]
        entries += _pattern_entries(sidecar, "rotule_name", _movable_urdf_joints(root), "spherical")
    for element in root.iter("joint_type"):
        where = f"{source}: <joint_type>"
        entries.append((_attribute(element, "joint", where), _attribute(element, "type", where), where))
    return entries


def _movable_urdf_joints(root: etree._Element) -> list[str]:
    """Names of the URDF's joints that are not fixed, in file order."""
    return [str(element.get("name")) for element in root.findall("joint") if element.get("type") != "fixed"]


def _pattern_entries(sidecar: dict, key: str, joints: list[str], kind: str) -> list[tuple[str, str, str]]:
    """Rebuild entries of the earlier robot.yaml layout: ``key: PATTERN``, every joint whose name contains it.

    Earlier releases of Gepetto's loader wrote ``rotule_name: to_rotule`` and
    made every joint whose name matches it (``re.search``) spherical; a
    pattern no joint matches rebuilds none (that loader wrote the key by default).
    """
    pattern = sidecar.get(key)
    if pattern is None:
        return []
    where = f"{sidecar['__path__']}: {key}"
    return [(name, kind, where) for name in _matching_joints(pattern, joints, where, required=False)]


def _matching_joints(pattern: object, joints: list[str], where: str, required: bool = True) -> list[str]:
    """The joints whose name contains the regular expression ``pattern`` (``re.search``), in the order given.

    UnknownJointError when none does and ``required``.
    """
    if not isinstance(pattern, str) or not pattern:
        raise MalformedXMLError(where, f"expected a joint name pattern (a string), got {pattern!r}")
    try:
        expression = re.compile(pattern)
    except re.error as error:
        raise MalformedXMLError(where, f"'{pattern}' is not a regular expression: {error}") from error
    found = [name for name in joints if expression.search(name)]
    if not found and required:
        raise UnknownJointError(where, f"no joint name contains '{pattern}'")
    return found


def _rebuilds(name: str, kind: str, where: str, joints: dict[str, dict], rebuilt: dict[str, str]) -> bool:
    """Whether the URDF joint ``name`` is rebuilt as ``kind`` (False: fixed already); MalformedXMLError when it cannot be."""
    if name in rebuilt:
        raise MalformedXMLError(where, f"joint '{name}' is rebuilt twice")
    if joints[name]["type"] == "fixed":
        if kind == "fixed":
            return False  # already fixed in the URDF
        raise MalformedXMLError(where, f"joint '{name}' is fixed in the URDF, it cannot become {kind.upper()}")
    if is_axis_chain(kind) and any(n in joints for n in universal_names(name, kind)):
        raise MalformedXMLError(where, f"the rebuilt joint's names {' and '.join(universal_names(name, kind))} are taken")
    return True


# --- XML helpers -------------------------------------------------------------


def _read_text(path: Path) -> str:
    from .inputs import read_bytes

    try:
        return read_bytes(path).decode("utf-8")
    except UnicodeDecodeError as error:
        line = error.object[: error.start].count(b"\n") + 1
        raise MalformedXMLError(f"{path}:{line}", f"not UTF-8 text: {error.reason}") from error
    except OSError as error:
        raise MissingFileError(str(path), f"cannot read: {error.strerror}") from error


def _read_sidecar(path: Path) -> dict:
    import yaml  # imported here: 50 ms, only sidecar files need it

    try:
        data = yaml.safe_load(_read_text(path))
    except yaml.YAMLError as error:
        raise MalformedXMLError(str(path), f"not valid YAML: {error}".splitlines()[0]) from error
    if not isinstance(data, dict):
        raise MalformedXMLError(str(path), "expected a mapping with closed_loop, type and name_mot")
    unread = []
    for key in data:
        if key not in SIDECAR_KEYS:
            # Gepetto's loader passes over keys it does not read: so does mc-pin (with a note),
            # unless the key is a misspelling of one it reads (the entry would be lost).
            close = difflib.get_close_matches(str(key), SIDECAR_KEYS, n=1, cutoff=0.8)
            if close:
                known = ", ".join(SIDECAR_KEYS)
                raise MalformedXMLError(f"{path}: {key}", f"unknown key '{key}'", f"did you mean '{close[0]}'? the keys read are {known}")
            unread.append(f"{path}: key '{key}' is not read (the keys read are {', '.join(SIDECAR_KEYS)})")
    return data | {"__path__": str(path), "__unread__": unread}


def _check_top_level(root: etree._Element, source: str) -> None:
    """Refuse a top-level element whose name is close to one of mc-pin's own (a misspelt ``<loop_closure>``
    would silently leave the robot a tree); other tools' elements (``<gazebo>``, ``<ros2_control>``...) pass."""
    for element in root:
        tag = element.tag if isinstance(element.tag, str) else ""
        if tag in URDF_ELEMENTS or tag in MC_PIN_ELEMENTS:
            continue
        close = difflib.get_close_matches(tag, MC_PIN_ELEMENTS, n=1, cutoff=0.75)
        if close or any(word in tag.lower() for word in ("loop", "closure")):
            meant = close[0] if close else "loop_closure"
            raise MalformedXMLError(
                f"{source}: <{tag}>",
                f"unknown element <{tag}>, close to mc-pin's <{meant}>",
                f"write <{meant}>; mc-pin's elements: {', '.join(MC_PIN_ELEMENTS)}",
            )


def _parse_xml(text: str, source: str) -> etree._Element:
    parser = etree.XMLParser(remove_comments=True, resolve_entities=False, no_network=True)
    try:
        root = etree.fromstring(text.encode("utf-8"), parser)
    except etree.XMLSyntaxError as error:
        line = error.lineno if error.lineno is not None else "?"
        raise MalformedXMLError(f"{source}:{line}", f"malformed XML: {error.msg}") from error
    if root.tag != "robot":
        raise MalformedXMLError(source, f"the root element is <{root.tag}>, expected <robot>")
    _attribute(root, "name", f"{source}: <robot>")
    return root


def _attribute(element: etree._Element, name: str, where: str) -> str:
    value = element.get(name)
    if value is None or not value.strip():
        raise MalformedXMLError(where, f"missing attribute '{name}' on <{element.tag}>")
    return value.strip()


def floats(text: str | None, count: int, where: str, default: tuple[float, ...] | None = None) -> np.ndarray:
    """Parse ``count`` finite numbers separated by spaces."""
    if text is None:
        if default is None:
            raise MalformedXMLError(where, f"missing {count} numbers")
        return np.array(default, dtype=float)
    parts = text.split()
    if not all(_NUMBER.fullmatch(p) for p in parts):
        raise MalformedXMLError(where, f"not a number in '{text}'")
    values = np.array([float(p) for p in parts], dtype=float)
    if values.size != count:
        raise MalformedXMLError(where, f"expected {count} numbers, got '{text}'")
    if not np.all(np.isfinite(values)):
        raise MalformedXMLError(where, f"non-finite number in '{text}'")
    return values


def origin_placement(element: etree._Element | None, where: str) -> pin.SE3:
    """The placement of an ``<origin xyz rpy>`` (or any element with xyz/rpy attributes)."""
    if element is None:
        return pin.SE3.Identity()
    xyz = floats(element.get("xyz"), 3, f"{where} xyz", (0.0, 0.0, 0.0))
    rpy = floats(element.get("rpy"), 3, f"{where} rpy", (0.0, 0.0, 0.0))
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _links(root: etree._Element, source: str) -> list[str]:
    names = []
    for element in root.findall("link"):
        name = _attribute(element, "name", f"{source}: <link>")
        if name in names:
            raise MalformedXMLError(f"{source}: link '{name}'", "duplicate link name")
        names.append(name)
        _check_link_numbers(element, f"{source}: link '{name}'")
    if not names:
        raise MalformedXMLError(source, "no <link> element")
    return names


#: Numeric attributes urdfdom parses in a link (it prints its own complaints
#: on stderr before failing, so they are checked here first).
_LINK_NUMBERS = (
    ("inertial/mass", "value", 1),
    ("inertial/inertia", "ixx", 1),
    ("inertial/inertia", "ixy", 1),
    ("inertial/inertia", "ixz", 1),
    ("inertial/inertia", "iyy", 1),
    ("inertial/inertia", "iyz", 1),
    ("inertial/inertia", "izz", 1),
    ("*/geometry/box", "size", 3),
    ("*/geometry/cylinder", "radius", 1),
    ("*/geometry/cylinder", "length", 1),
    ("*/geometry/sphere", "radius", 1),
    ("*/geometry/mesh", "scale", 3),
)


def _check_link_numbers(link: etree._Element, where: str) -> None:
    for path, attribute, count in _LINK_NUMBERS:
        for element in link.findall(path):
            value = element.get(attribute)
            if value is not None or attribute != "scale":  # a mesh scale is optional, the rest required
                floats(value, count, f"{where} <{element.tag} {attribute}>")
    for tag in ("inertial", "visual", "collision"):
        for element in link.findall(tag):
            origin_placement(element.find("origin"), f"{where} <{tag}><origin>")


def _joints(root: etree._Element, source: str, links: list[str]) -> dict[str, dict]:
    """Every ``<joint>``, name -> {type, parent, child}, checked as urdfdom would (it refuses the whole file otherwise)."""
    joints: dict[str, dict] = {}
    for element in root.findall("joint"):
        name = _attribute(element, "name", f"{source}: <joint>")
        where = f"{source}: joint '{name}'"
        if name in joints:
            raise MalformedXMLError(where, "duplicate joint name")
        joints[name] = _joint(element, where, links)
    return joints


def _joint(element: etree._Element, where: str, links: list[str]) -> dict:
    """One ``<joint>``: its type, parent and child links (defined), origin, axis (not zero), limit and numbers checked."""
    kind = _attribute(element, "type", where)
    if kind not in JOINT_TYPES:
        raise MalformedXMLError(where, f"unknown joint type '{kind}'", "one of " + ", ".join(JOINT_TYPES))
    ends = {end: _joint_end(element, end, where, links) for end in ("parent", "child")}
    origin_placement(element.find("origin"), f"{where} <origin>")
    axis = element.find("axis")
    if axis is not None and kind in ("revolute", "continuous", "prismatic"):
        vector = floats(axis.get("xyz"), 3, f"{where} <axis>", (1.0, 0.0, 0.0))
        if np.linalg.norm(vector) < 1e-9:
            raise MalformedXMLError(f"{where} <axis>", "zero axis")
    _check_limit(element.find("limit"), kind, where)
    for tag, attributes in (("calibration", ("rising", "falling")), ("mimic", ("multiplier", "offset"))):
        for child in element.findall(tag):  # urdfdom refuses the whole file for a bad number here
            for attribute in attributes:
                if child.get(attribute) is not None:
                    floats(child.get(attribute), 1, f"{where} <{tag} {attribute}>")
    return {"type": kind, **ends}


def _joint_end(element: etree._Element, end: str, where: str, links: list[str]) -> str:
    """The link of a joint's ``<parent>`` or ``<child>`` (``end``), which must be defined."""
    child = element.find(end)
    if child is None:
        raise MalformedXMLError(where, f"missing <{end}>")
    link = _attribute(child, "link", f"{where} <{end}>")
    if link not in links:
        raise UnknownFrameError(where, f"{end} link '{link}' is not defined")
    return link


def _check_limit(limit: etree._Element | None, kind: str, where: str) -> None:
    """A joint's ``<limit>``: effort and velocity present and not negative, every bound a number; required by revolute and prismatic joints."""
    if limit is None:
        if kind in ("revolute", "prismatic"):
            raise MalformedXMLError(where, f"a {kind} joint needs a <limit>")
        return
    for attribute in ("effort", "velocity"):  # urdfdom requires them
        _attribute(limit, attribute, f"{where} <limit>")
    for attribute in ("lower", "upper", "effort", "velocity"):
        if limit.get(attribute) is not None:
            value = floats(limit.get(attribute), 1, f"{where} <limit {attribute}>")[0]
            if attribute in ("effort", "velocity") and value < 0:
                raise MalformedXMLError(f"{where} <limit {attribute}>", f"negative {attribute} {value:g}")


def _check_tree(links: list[str], joints: dict[str, dict], source: str) -> None:
    parent_joint: dict[str, str] = {}
    for name, joint in joints.items():
        child = joint["child"]
        if child in parent_joint:
            raise MultipleParentsError(
                f"{source}: link '{child}'",
                f"is the child of two joints, '{parent_joint[child]}' and '{name}'",
                "a URDF is a tree: declare the extra connection as a <loop_closure>",
            )
        if joint["parent"] == child:
            raise MalformedXMLError(f"{source}: joint '{name}'", "parent and child are the same link")
        parent_joint[child] = name
    roots = [link for link in links if link not in parent_joint]
    if len(roots) != 1:
        raise MalformedXMLError(source, f"expected one root link, found {len(roots)}: {', '.join(roots) or 'none'}")
    children: dict[str, list[str]] = {}
    for joint in joints.values():
        children.setdefault(joint["parent"], []).append(joint["child"])
    reached, stack = set(), [roots[0]]
    while stack:
        link = stack.pop()
        reached.add(link)
        stack.extend(children.get(link, []))
    unreachable = [link for link in links if link not in reached]
    if unreachable:
        raise MalformedXMLError(f"{source}: link '{unreachable[0]}'", "not reachable from the root link (a cycle?)")


def _frame_on_link(model: pin.Model, link: str, where: str) -> tuple[int, pin.SE3]:
    """Joint and placement (in the joint frame) of a link's body frame, or of any named frame."""
    if model.existFrame(link, pin.BODY):
        frame = model.frames[model.getFrameId(link, pin.BODY)]
    elif model.existFrame(link):
        frame = model.frames[model.getFrameId(link)]
    else:
        raise UnknownFrameError(where, f"unknown link or frame '{link}'")
    return frame.parentJoint, frame.placement.copy()


def _xml_closure(element: etree._Element, model: pin.Model, source: str) -> Closure:
    name = _attribute(element, "name", f"{source}: <loop_closure>")
    where = f"{source}: loop_closure '{name}'"
    written = element.get("type", "").strip()
    kind = written.lower()
    if kind not in CLOSURE_TYPES:
        raise ClosureTypeError(where, f"type '{written}' is not 3d or 6d (in either case)")
    ends = []
    for tag in ("frame1", "frame2"):
        frame = element.find(tag)
        if frame is None:
            raise MalformedXMLError(where, f"missing <{tag}>")
        link = _attribute(frame, "link", f"{where} <{tag}>")
        joint, link_to_joint = _frame_on_link(model, link, f"{where} <{tag}>")
        ends.append((link, joint, link_to_joint * origin_placement(frame, f"{where} <{tag}>")))
    (link1, joint1, frame1), (link2, joint2, frame2) = ends
    if joint1 == joint2:
        raise MalformedXMLError(where, "both frames are on the same body: the closure closes no loop")
    return Closure(name, kind, joint1, frame1, joint2, frame2, link1, link2)


def _transmissions(root: etree._Element, source: str, joints: dict[str, dict], movable: set[str]) -> list[str]:
    actuated: list[str] = []
    for element in root.iter("transmission"):
        name = element.get("name", "?")
        for joint in element.findall("joint"):
            joint_name = _attribute(joint, "name", f"{source}: transmission '{name}' <joint>")
            _check_actuated(joint_name, f"{source}: transmission '{name}'", joints, movable, fixed_ok=True)
            if joint_name in actuated:
                raise MalformedXMLError(f"{source}: transmission '{name}'", f"joint '{joint_name}' is actuated twice")
            actuated.append(joint_name)
    return actuated


def _check_actuated(joint: str, where: str, joints: dict[str, dict], movable: set[str], fixed_ok: bool = False) -> None:
    """An actuated joint must exist and move; with ``fixed_ok`` (a URDF transmission) a fixed one is
    kept for the caller to set apart (a gripper's transmission on a fixed finger joint)."""
    if joint in movable:
        return
    if joint not in joints:
        raise UnknownJointError(where, f"unknown actuated joint '{joint}'")
    if not (fixed_ok and joints[joint].get("type") == "fixed"):
        raise UnknownJointError(where, f"actuated joint '{joint}' is rebuilt as fixed or as a universal joint")


def _sidecar_closures(
    sidecar: dict, model: pin.Model, source: str, joints: dict[str, dict], movable: set[str]
) -> tuple[list[Closure], list[str]]:
    where = sidecar["__path__"]
    pairs = sidecar.get("closed_loop") or []
    # Gepetto's loader closes loops in 6d unless told 3d; without a type list every loop is 6d.
    kinds = sidecar.get("type", ["6d"] * len(pairs) if isinstance(pairs, list) else []) or []
    motors = sidecar.get("name_mot") or []
    if isinstance(motors, str):  # earlier layout: the joints whose name contains it, in model order
        motors = _matching_joints(motors, [n for n in model.names[1:] if n in movable], f"{where}: name_mot")
    if not isinstance(pairs, list) or not isinstance(kinds, list) or not isinstance(motors, list):
        raise MalformedXMLError(where, "closed_loop, type and name_mot must be lists")
    if len(kinds) != len(pairs):
        raise MalformedXMLError(where, f"{len(pairs)} closed_loop pairs but {len(kinds)} types")
    joints = {name: {} for name in model.names[1:]}
    closures = []
    for index, (pair, kind) in enumerate(zip(pairs, kinds), start=1):
        name = f"loop{index}"
        at = f"{where}: closed_loop[{index - 1}]"
        if not isinstance(pair, list) or len(pair) != 2:
            raise MalformedXMLError(at, "expected a pair of frame names")
        written, kind = str(kind).strip(), str(kind).strip().lower()
        if kind not in CLOSURE_TYPES:
            raise ClosureTypeError(at, f"type '{written}' is not 3d or 6d (in either case)")
        (joint1, frame1), (joint2, frame2) = (_frame_on_link(model, str(frame), at) for frame in pair)
        if joint1 == joint2:
            raise MalformedXMLError(at, "both frames are on the same body: the closure closes no loop")
        closures.append(Closure(name, kind, joint1, frame1, joint2, frame2, str(pair[0]), str(pair[1])))
    _check_motors(motors, bool(closures), where, joints, movable)
    return closures, [str(m) for m in motors]


def _check_motors(motors: list, loops: bool, where: str, joints: dict[str, dict], movable: set[str]) -> None:
    """robot.yaml's ``name_mot``: present when there are loops, each joint known, movable and listed once.

    Raises:
        MalformedXMLError, UnknownJointError: naming robot.yaml and the key.
    """
    if loops and not motors:
        raise MalformedXMLError(
            f"{where}: name_mot", "no actuated joints: the key is missing or empty", "list the motor joints, name_mot: [joint, ...]"
        )
    for index, motor in enumerate(motors):
        _check_actuated(str(motor), f"{where}: name_mot", joints, movable)
        if str(motor) in [str(m) for m in motors[:index]]:
            raise MalformedXMLError(f"{where}: name_mot[{index}]", f"joint '{motor}' is listed twice")


def _offsets(root: etree._Element, source: str, movable: set[str]) -> dict[str, float]:
    """``<calibration rising>`` of every movable joint (the mechanism takes those of its actuators)."""
    offsets = {}
    for element in root.findall("joint"):
        name = element.get("name")
        calibration = element.find("calibration")
        if name in movable and calibration is not None and calibration.get("rising") is not None:
            value = floats(calibration.get("rising"), 1, f"{source}: joint '{name}' <calibration rising>")[0]
            offsets[name] = float(value)
    return offsets


def is_finite_range(lower: float, upper: float) -> bool:
    """True when [lower, upper] is a usable joint range (finite, non-empty)."""
    return math.isfinite(lower) and math.isfinite(upper) and upper > lower and upper - lower < 1e10


__all__ = ["Description", "read", "parse", "build_model", "expand_xacro", "RobotFileError"]
