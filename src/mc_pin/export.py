"""Calibrated URDF export: the robot file with the calibrated geometry written back.

A calibrated mechanism (typically ``ParameterSet(nominal).apply(delta)``) keeps
the URDF text it was read from (``mech.description.urdf``, xacro expanded) but
carries a modified Pinocchio model, closures and encoder offsets.  The export
edits that text's XML tree with lxml (yourdfpy would drop the loop closures)
and rewrites only what changed:

- every joint ``<origin>``.  Pinocchio merges fixed joints: a movable joint's
  placement is ``P_j = B_L * O_j`` with ``O_j`` its URDF origin and ``B_L`` the
  placement of its parent link L in the last movable joint (the composition of
  the fixed joints in between), so ``O_j = B_L^-1 * P_j``.  Fixed joints are
  rewritten so that every link keeps its calibrated placement: the tool link
  gets the calibrated tool frame, and links below a moved one are compensated
  (the calibrated mechanism leaves them where they were);
- each ``<loop_closure>``'s ``<frame1>`` and ``<frame2>``: ``frame_to_joint =
  B_L * O``, ``O = B_L^-1 * frame_to_joint`` written as xyz/rpy;
- each actuated joint's ``<calibration rising="OFFSET"/>`` (the convention of
  ROS robot_calibration: true value = reading + offset), created or updated;
- a mechanism with loops: its assembled home configuration as the SRDF-style
  ``<group_state name="assembly">`` (:mod:`mc_pin.assembly`), which
  ``mc_pin.load`` assembles the loops from, so that the calibrated file closes
  on the branch the fit used.

Everything else (transmissions, limits, visuals, inertials, comments, unknown
elements) is kept as it is.  Numbers are written with full precision
(``repr``), so ``mc_pin.load`` of the result reproduces the calibrated
mechanism to round-off; the export checks this itself before writing.

Not representable, so refused with :class:`~mc_pin.exceptions.OutputError`: a
changed tool placement when the tool is a joint frame, the root link or the
child link of a movable joint (URDF has no place for it), and changed closure
frames of a Gepetto ``robot.yaml`` model (its closure frames are links of the
URDF, named in the YAML file, not placements).  The closures and actuators of
such a model are written into the exported URDF as ``<loop_closure>`` and
``<transmission>`` elements, so that it loads on its own.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from . import __version__
from .assembly import ASSEMBLY_STATE, assembly_values
from .description import build_model, origin_placement, parse
from .exceptions import McPinError, OutputError
from .mechanism import Mechanism
from .mimic import is_mimic
from .outputs import check_not_input, write_text
from .rebuild import is_axis_chain, universal_names

#: Largest accepted difference (homogeneous matrix entries, m or 1) between the
#: calibrated mechanism and the model read back from the exported text.
VERIFY_TOLERANCE = 1e-12

_COMMENT_PREFIX = " Calibrated by mc-pin"

#: An origin that differs from the file's by less than this (homogeneous matrix
#: entries) is round-off of the composition with a base written at the root: kept as written.
ROUND_OFF = 1e-14


def write_urdf(mech: Mechanism, path: str | Path, inputs: Iterable[str | Path] = ()) -> Path:
    """Write the calibrated URDF of ``mech`` to ``path``, atomically.

    Args:
        mech: The calibrated mechanism.
        path: Destination file.
        inputs: Files that must not be overwritten (the robot file and the data
            file); the mechanism's own source file is always refused too.

    Raises:
        OutputError: ``path`` is an input, or the calibration cannot be written
            as URDF (see the module docstring).
    """
    refused = [*inputs, mech.source] if mech.source else list(inputs)
    check_not_input(path, refused)  # before the work, not only after it
    return write_text(path, to_urdf(mech), refused)


def to_urdf(mech: Mechanism) -> str:
    """The calibrated URDF text of ``mech`` (see the module docstring).

    Raises:
        OutputError: the calibration cannot be written as URDF.
    """
    text = mech.description.urdf
    source = mech.source
    parser = etree.XMLParser(remove_comments=False, resolve_entities=False, no_network=True)
    try:
        root = etree.fromstring(text.encode("utf-8"), parser)
    except etree.XMLSyntaxError as error:  # pragma: no cover - the text was parsed on loading
        raise OutputError(source, f"the mechanism's URDF text is not XML: {error.msg}") from error
    try:
        nominal = build_model(text, mech.description.rebuilt)
    except (RuntimeError, ValueError) as error:  # pragma: no cover - idem
        raise OutputError(source, f"Pinocchio cannot rebuild the model from the URDF text: {error}") from error
    calibrated = mech.model
    _check_same_structure(nominal, calibrated, source)

    joints = [e for e in root.findall("joint") if e.get("name")]
    by_name = {e.get("name"): e for e in joints}
    targets, new_tool = _link_targets(mech, nominal, by_name)
    _write_base(mech, root, joints, targets)
    actuated = {j.name for j in mech.actuated}  # an encoder offset needs a <joint> of its own
    driven = {n for n, k in mech.description.rebuilt.items() if is_axis_chain(k) and actuated & set(universal_names(n, k))}
    written_out = _rewrite_joint_origins(root, joints, nominal, calibrated, targets, mech.description.rebuilt, driven)
    kept = {name: kind for name, kind in mech.description.rebuilt.items() if name not in written_out}
    by_name = {e.get("name"): e for e in root.findall("joint") if e.get("name")}
    if new_tool is not None:
        _add_tool_link(root, mech.tool_name, *new_tool, targets)

    intermediate = _serialise(root)
    rebuilt = build_model(intermediate, kept)
    xml_closures = list(root.iter("loop_closure"))
    if xml_closures:
        _rewrite_xml_closures(mech, xml_closures, nominal, rebuilt)
    elif mech.closures:
        _check_named_closures(mech, rebuilt)
    if mech.closures and not xml_closures:
        _declare_named_closures(mech, root)
    _declare_rebuilt_joints(kept, root)
    _write_offsets(mech, root, by_name)
    _write_assembly(mech, root)
    _provenance(root, source)
    result = _serialise(root)
    _verify(mech, result, targets, mech.tool_name + TOOL_SUFFIX if new_tool is not None else None)
    return result


def _declare_named_closures(mech: Mechanism, root: etree._Element) -> None:
    """Write a Gepetto sidecar's closures as ``<loop_closure>`` elements.

    The exported URDF then stands alone: ``mc_pin.load`` needs no robot.yaml
    beside it, and the transmissions written by ``_write_offsets`` replace
    ``name_mot``.
    """
    for closure in mech.closures:
        element = _append_child(root, "loop_closure")
        element.set("name", closure.name)
        element.set("type", closure.kind)
        for tag, link in (("frame1", closure.link1), ("frame2", closure.link2)):
            frame = _append_child(element, tag)
            frame.set("link", link)
            frame.set("xyz", "0 0 0")
            frame.set("rpy", "0 0 0")


def _declare_rebuilt_joints(rebuilt: dict[str, str], root: etree._Element) -> None:
    """Write a sidecar's rebuilt joints as ``<joint_type>`` elements (those the text does not declare)."""
    declared = {e.get("joint", "").strip() for e in root.iter("joint_type")}
    for joint, kind in rebuilt.items():
        if joint not in declared:
            element = _append_child(root, "joint_type")
            element.set("joint", joint)
            element.set("type", kind.upper())


# --------------------------------------------------------------------- joints


def _check_same_structure(nominal: pin.Model, calibrated: pin.Model, source: str) -> None:
    if (
        list(nominal.names) != list(calibrated.names)
        or list(nominal.parents) != list(calibrated.parents)
        or [f.name for f in nominal.frames] != [f.name for f in calibrated.frames]
    ):
        raise OutputError(
            source,
            "the mechanism's model does not have the joints and frames of its URDF text",
            "export mechanisms made by ParameterSet.apply from a loaded robot",
        )


def _body_frame(model: pin.Model, link: str) -> int:
    return model.getFrameId(link, pin.BODY)


#: A calibrated tool that is not the child link of a fixed joint (a link whose
#: parent joint moves, a joint frame) is written as a new link named after it,
#: ``<tool>`` + TOOL_SUFFIX, on a new fixed joint ``<tool>`` + TOOL_SUFFIX +
#: ``_joint``: load the calibrated file with ``--tool <tool>_calibrated``.
TOOL_SUFFIX = "_calibrated"


def calibrated_tool_name(model: pin.Model, tool: str) -> str:
    """The tool frame to use on a calibrated file: ``<tool>_calibrated`` when the export wrote it, else ``tool``."""
    return tool + TOOL_SUFFIX if model.existFrame(tool + TOOL_SUFFIX, pin.BODY) else tool


def exported_tool_name(mech: Mechanism) -> str:
    """The ``--tool`` under which the file :func:`write_urdf` writes for ``mech`` gives its calibrated tool:
    ``<tool>_calibrated`` when the export adds a link for it (a changed tool on a moving link), else the tool's own name."""
    tool = mech.model.frames[mech.tool_frame]
    nominal = build_model(mech.description.urdf, mech.description.rebuilt).frames[mech.tool_frame]
    if _fixed_tool_link(mech, tool) is not None or _equal(tool.placement, nominal.placement):
        return mech.tool_name
    return mech.tool_name + TOOL_SUFFIX


def check_tool_exportable(mech: Mechanism) -> None:
    """Before a fit: the calibrated tool can be written (its new link's name is free when one is needed).

    Raises:
        OutputError: the tool needs a new link whose name the file already uses.
    """
    frame = mech.model.frames[mech.tool_frame]
    if _fixed_tool_link(mech, frame) is None and mech.model.existFrame(mech.tool_name + TOOL_SUFFIX):
        raise OutputError(
            f"{mech.source}: tool frame '{mech.tool_name}'",
            f"the calibrated tool would be written as link '{mech.tool_name + TOOL_SUFFIX}', which the file already has",
            f"calibrate with --tool {mech.tool_name + TOOL_SUFFIX}",
        )


def _fixed_tool_link(mech: Mechanism, tool: pin.Frame) -> str | None:
    """The link whose fixed joint's origin carries the tool frame, or None (a moving link, a joint frame)."""
    by_child = {}
    root = etree.fromstring(mech.description.urdf.encode("utf-8"))
    for element in root.findall("joint"):
        child = element.find("child")
        if child is not None:
            by_child[child.get("link")] = element
    if tool.type == pin.BODY:
        owner = by_child.get(tool.name)
        return tool.name if owner is not None and _is_fixed(owner, mech.description.rebuilt) else None
    if tool.type == pin.FIXED_JOINT:
        element = next((e for e in root.findall("joint") if e.get("name") == tool.name), None)
        return element.find("child").get("link") if element is not None else None
    return None


def _add_tool_link(root: etree._Element, tool: str, parent_link: str, tool_in_joint: pin.SE3, targets: dict) -> None:
    """The calibrated tool as link ``<tool>_calibrated`` on a fixed joint from ``parent_link``."""
    name = tool + TOOL_SUFFIX
    link = _append_child(root, "link")
    link.set("name", name)
    joint = _append_child(root, "joint")
    joint.set("name", name + "_joint")
    joint.set("type", "fixed")
    _append_child(joint, "parent").set("link", parent_link)
    _append_child(joint, "child").set("link", name)
    _set_origin(joint, targets[parent_link].inverse() * tool_in_joint)
    targets[name] = tool_in_joint.copy()


#: A base correction is written once, at the root: into the root link's only
#: child joint when that joint is fixed, else on a new fixed joint
#: ``calibrated_base_joint`` from the root link to a new link BASE_LINK that
#: carries every former child of the root link.
BASE_LINK = "calibrated_base"


def _write_base(mech: Mechanism, root: etree._Element, joints: list[etree._Element], targets: dict[str, pin.SE3]) -> None:
    """The base correction ``mech.world_to_root`` at the root (see BASE_LINK); nothing when there is none."""
    if _equal(mech.world_to_root, pin.SE3.Identity()):
        return
    children = {e.find("child").get("link") for e in joints}
    root_link = next(link.get("name") for link in root.findall("link") if link.get("name") not in children)
    below = [e for e in joints if e.find("parent").get("link") == root_link]
    if len(below) == 1 and _is_fixed(below[0], mech.description.rebuilt):
        return  # the walker composes the base into that joint's origin
    if any(link.get("name") == BASE_LINK for link in root.findall("link")):
        raise OutputError(f"{mech.source}: link '{BASE_LINK}'", "the base correction's link name is taken", "rename that link")
    _append_child(root, "link").set("name", BASE_LINK)
    joint = _append_child(root, "joint")
    joint.set("name", BASE_LINK + "_joint")
    joint.set("type", "fixed")
    _append_child(joint, "parent").set("link", root_link)
    _append_child(joint, "child").set("link", BASE_LINK)
    for element in below:
        element.find("parent").set("link", BASE_LINK)
    joints.append(joint)
    targets[BASE_LINK] = mech.world_to_root.copy()


def _nominal_link(nominal: pin.Model, link: str) -> pin.SE3 | None:
    """A link's placement in its joint frame in the nominal model (None for a link the export adds)."""
    return nominal.frames[_body_frame(nominal, link)].placement if nominal.existFrame(link, pin.BODY) else None


def _link_targets(
    mech: Mechanism, nominal: pin.Model, by_name: dict[str, etree._Element]
) -> tuple[dict[str, pin.SE3], tuple[str, pin.SE3] | None]:
    """Calibrated placement of every link in its joint frame (what the exported file must give).

    Also returns, when the calibrated tool needs a new link, its parent link and
    its placement in the joint frame.
    """
    calibrated = mech.model
    targets = {}
    for frame in calibrated.frames:
        if frame.type == pin.BODY:
            targets[frame.name] = frame.placement.copy()
    tool = calibrated.frames[mech.tool_frame]
    tool_nominal = nominal.frames[mech.tool_frame]
    changed = not _equal(tool.placement, tool_nominal.placement)
    link = _fixed_tool_link(mech, tool)
    if link is not None:
        targets[link] = tool.placement.copy()
        return targets, None
    if not changed:
        return targets, None
    check_tool_exportable(mech)
    parent_link = tool.name if tool.type == pin.BODY else _child_link(by_name, tool.name)
    if tool.type == pin.BODY:  # the link stays; the calibrated tool goes on the new link
        targets[tool.name] = tool_nominal.placement.copy()
    return targets, (parent_link, tool.placement.copy())


def _child_link(by_name: dict[str, etree._Element], joint: str) -> str:
    """The child link of a (movable) joint's element: where a joint-frame tool's new link goes."""
    return by_name[joint].find("child").get("link")


def _rewrite_joint_origins(
    root: etree._Element,
    joints: list[etree._Element],
    nominal: pin.Model,
    calibrated: pin.Model,
    targets: dict[str, pin.SE3],
    rebuilt: dict[str, str],
    driven: set[str],
) -> set[str]:
    """Walk the tree from the root link: O = B_parent^-1 * (joint placement or link target).

    Joints rebuilt as fixed are fixed joints here; a universal joint's origin
    is its first revolute joint's placement.  The second one sits on the first
    with the identity placement in the file; when the calibration moved it, or
    the joint is in ``driven`` (an actuated half needs its own element for its
    encoder offset), the universal joint is written out as its two revolute
    joints and the link between them (:func:`_write_out_universal`).  Returns
    the names of those.
    """
    children: dict[str, list[etree._Element]] = {}
    child_links = set()
    for element in joints:
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:  # pragma: no cover - validated on loading
            continue
        children.setdefault(parent.get("link"), []).append(element)
        child_links.add(child.get("link"))
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in child_links]
    placement = {name: pin.SE3.Identity() for name in roots}  # link -> placement in the rebuilt model
    unchanged = {name: True for name in roots}  # placement equals the nominal one exactly
    nominal_at = {name: pin.SE3.Identity() for name in roots}  # link -> its nominal placement (added links: their parent's)
    stack = list(reversed(roots))
    written_out: set[str] = set()
    while stack:
        link = stack.pop()
        for element in children.get(link, []):
            name = element.get("name")
            child = element.find("child").get("link")
            child_nominal = _nominal_link(nominal, child)
            if _is_fixed(element, rebuilt):
                target, before = targets[child], child_nominal
                child_placement = target
            else:
                kind = rebuilt.get(name, "")
                joint_id = calibrated.getJointId(universal_names(name, kind)[0] if is_axis_chain(kind) else name)
                if kind.startswith("ujoint_"):  # a ball's (SPHERICAL_XYZ) inner placements are no parameters: identity
                    inner = calibrated.jointPlacements[calibrated.getJointId(universal_names(name, kind)[1])]
                    if name in driven or _distance(inner, pin.SE3.Identity()) > ROUND_OFF:
                        _write_out_universal(root, element, kind, inner)
                        written_out.add(name)
                target, before = calibrated.jointPlacements[joint_id], nominal.jointPlacements[joint_id]
                child_placement = pin.SE3.Identity()
            origin = placement[link].inverse() * target
            # Kept when the placement is the nominal one, or the origin is (below a base written at the root).
            keep = before is not None and (
                (unchanged[link] and _equal(target, before)) or _distance(origin, nominal_at[link].inverse() * before) < ROUND_OFF
            )
            if not keep:
                _set_origin(element, origin)
            placement[child] = child_placement.copy()
            unchanged[child] = child_nominal is not None and _equal(child_placement, child_nominal)
            nominal_at[child] = child_nominal if child_nominal is not None else nominal_at[link]
            stack.append(child)
    return written_out


_AXES = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _write_out_universal(root: etree._Element, element: etree._Element, kind: str, inner: pin.SE3) -> None:
    """The rebuilt universal joint ``element`` as two revolute URDF joints, named and placed as the rebuild does.

    The first (``<joint>_X`` for UJOINT_XY, about the joint frame's first
    axis) keeps the element and its origin and ends on a new link; the second
    (about the second axis) goes from that link to the joint's child, with
    origin ``inner`` (the calibrated placement the file had as identity).
    Position limits are dropped, as the rebuild drops them; a ``<joint_type>``
    declaring the joint is removed.
    """
    name, axes = element.get("name", ""), kind.split("_")[1]
    first, second = universal_names(name, kind)
    links = {link.get("name") for link in root.iter("link")}
    middle = f"{first}_link"
    while middle in links:
        middle += "_"
    child = element.find("child")
    assert child is not None  # validated on loading
    end = child.get("link", "")
    element.set("name", first)
    child.set("link", middle)
    for limit in element.findall("limit"):
        for bound in ("lower", "upper"):
            limit.attrib.pop(bound, None)
    axis = element.find("axis")
    if axis is None:
        axis = _append_child(element, "axis")
    axis.set("xyz", _AXES[axes[0]])
    twin = copy.deepcopy(element)
    twin.set("name", second)
    twin.find("parent").set("link", middle)
    twin.find("child").set("link", end)
    twin.find("axis").set("xyz", _AXES[axes[1]])
    _set_origin(twin, inner)
    link = etree.Element("link")
    link.set("name", middle)
    link.tail, twin.tail = element.tail, element.tail
    element.addnext(twin)
    element.addnext(link)
    for declared in list(root.iter("joint_type")):
        if declared.get("joint", "").strip() == name:
            declared.getparent().remove(declared)


def _is_fixed(element: etree._Element, rebuilt: dict[str, str]) -> bool:
    """A URDF fixed joint, or a joint rebuilt as fixed."""
    return element.get("type") == "fixed" or rebuilt.get(element.get("name", "")) == "fixed"


def _set_origin(element: etree._Element, origin: pin.SE3) -> None:
    node = element.find("origin")
    if node is None:
        node = _append_child(element, "origin", first=True)
    _set_xyz_rpy(node, origin)


def _set_xyz_rpy(node: etree._Element, placement: pin.SE3) -> None:
    node.set("xyz", _numbers(placement.translation))
    node.set("rpy", _numbers(pin.rpy.matrixToRpy(placement.rotation)))


# -------------------------------------------------------------------- closures


def _frame_on(model: pin.Model, name: str) -> int | None:
    """The frame a closure end names: a link's body frame, else any frame of that name (as on loading)."""
    if model.existFrame(name, pin.BODY):
        return model.getFrameId(name, pin.BODY)
    if model.existFrame(name):
        return model.getFrameId(name)
    return None


def _rewrite_xml_closures(
    mech: Mechanism, elements: list[etree._Element], nominal: pin.Model, rebuilt: pin.Model
) -> None:
    closures = {c.name: c for c in mech.closures}
    elements = [e for e in elements if e.get("name", "").strip() not in mech.ignored_closures]  # kept as they are
    names = [e.get("name", "").strip() for e in elements]
    if sorted(names) != sorted(closures):
        raise OutputError(
            f"{mech.source}: loop closures",
            f"the mechanism's closures ({', '.join(sorted(closures)) or 'none'}) are not the file's "
            f"({', '.join(sorted(names)) or 'none'})",
        )
    for element, name in zip(elements, names):
        closure = closures[name]
        for tag, joint, target in (
            ("frame1", closure.joint1, closure.frame1_to_joint1),
            ("frame2", closure.joint2, closure.frame2_to_joint2),
        ):
            node = element.find(tag)
            where = f"{mech.source}: loop_closure '{name}' <{tag}>"
            link = (node.get("link") or "").strip()
            frame_new, frame_nom = _frame_on(rebuilt, link), _frame_on(nominal, link)
            if frame_new is None or rebuilt.frames[frame_new].parentJoint != joint:
                raise OutputError(where, f"'{link}' is not on the closure's joint in the exported model")
            old = origin_placement(node, where)
            base_new = rebuilt.frames[frame_new].placement
            base_nom = nominal.frames[frame_nom].placement
            if _equal(base_new, base_nom) and _equal(target, base_nom * old):
                continue
            _set_xyz_rpy(node, base_new.inverse() * target)


def _check_named_closures(mech: Mechanism, rebuilt: pin.Model) -> None:
    """Gepetto robot.yaml closures are named frames: they must not have moved."""
    for closure in mech.closures:
        for tag, link, joint, target in (
            ("frame1", closure.link1, closure.joint1, closure.frame1_to_joint1),
            ("frame2", closure.link2, closure.joint2, closure.frame2_to_joint2),
        ):
            frame = _frame_on(rebuilt, link)
            placement = rebuilt.frames[frame].placement if frame is not None else None
            if placement is None or rebuilt.frames[frame].parentJoint != joint or _distance(placement, target) > VERIFY_TOLERANCE:
                raise OutputError(
                    f"{mech.source}: closure '{closure.name}' {tag} '{link}'",
                    "the calibrated closure frame cannot be written: robot.yaml names frames, it has no placements",
                    f"calibrate without the {closure.name}.frame2.* parameters, or declare the loop as a <loop_closure> in the URDF",
                )


# -------------------------------------------------------------------- assembly


def _write_assembly(mech: Mechanism, root: etree._Element) -> None:
    """A mechanism with loops: its assembled home configuration as ``<group_state name="assembly">``
    (:mod:`mc_pin.assembly`), so that the file loads on the branch the calibration used (replacing one the file has)."""
    for element in root.findall("group_state"):
        if element.get("name") == ASSEMBLY_STATE:
            root.remove(element)
    if not mech.closures:
        return
    state = _append_child(root, "group_state")
    state.set("name", ASSEMBLY_STATE)
    state.set("group", "all")
    joints = [j for j in range(1, mech.model.njoints) if not is_mimic(mech.model, j)]
    for name, value in assembly_values(mech.model, joints, mech.q_home).items():
        node = _append_child(state, "joint")
        node.set("name", name)
        node.set("value", value)


# --------------------------------------------------------------------- offsets


def _write_offsets(mech: Mechanism, root: etree._Element, by_name: dict[str, etree._Element]) -> None:
    """``<calibration rising>`` on each actuated joint; a transmission where the file has none.

    A serial arm without transmissions has its arm joints as motors: a
    SimpleTransmission is added for each, so that ``mc_pin.load`` reads the
    offsets back (it reads them on actuated joints only).
    """
    declared = {j.get("name") for t in root.iter("transmission") for j in t.findall("joint")}
    for joint, offset in zip(mech.actuated, mech.offsets):
        if joint.name not in declared:
            _add_transmission(root, joint.name)
        element = by_name.get(joint.name)
        if element is None:  # pragma: no cover - actuated joints come from the file
            raise OutputError(f"{mech.source}: joint '{joint.name}'", "actuated joint not found in the URDF text")
        node = element.find("calibration")
        if node is None:
            if float(offset) == 0.0:
                continue
            node = _append_child(element, "calibration")
        node.set("rising", _number(offset))


def _add_transmission(root: etree._Element, joint: str) -> None:
    names = {t.get("name") for t in root.iter("transmission")}
    name = f"{joint}_drive"
    while name in names:
        name += "_"
    transmission = _append_child(root, "transmission")
    transmission.set("name", name)
    kind = _append_child(transmission, "type")
    kind.text = "transmission_interface/SimpleTransmission"
    node = _append_child(transmission, "joint")
    node.set("name", joint)
    _append_child(node, "hardwareInterface").text = "hardware_interface/PositionJointInterface"
    actuator = _append_child(transmission, "actuator")
    actuator.set("name", f"{joint}_motor")
    _append_child(actuator, "mechanicalReduction").text = "1"


# ----------------------------------------------------------------- XML helpers


def _append_child(element: etree._Element, tag: str, first: bool = False) -> etree._Element:
    """A new child element, indented like its siblings."""
    node = etree.Element(tag)
    children = [c for c in element if isinstance(c.tag, str)]
    inner = (element.text or "") if element.text and not element.text.strip() else None
    if not children:
        indent = _indent_of(element)
        element.text = "\n" + indent + "  "
        node.tail = "\n" + indent
        element.append(node)
    elif first:
        node.tail = inner if inner is not None else None
        element.insert(0, node)
    else:
        last = element[-1]
        node.tail = last.tail
        last.tail = inner if inner is not None else last.tail
        element.append(node)
    return node


def _indent_of(element: etree._Element) -> str:
    previous = element.getprevious()
    holder = previous.tail if previous is not None else (element.getparent().text if element.getparent() is not None else "")
    match = re.search(r"\n([ \t]*)$", holder or "")
    return match.group(1) if match else ""


def _provenance(root: etree._Element, source: str) -> None:
    """One comment at the top of <robot> saying what was rewritten (replacing an earlier one)."""
    for node in list(root):
        if isinstance(node, etree._Comment) and (node.text or "").startswith(_COMMENT_PREFIX):
            root.remove(node)
    comment = etree.Comment(
        f"{_COMMENT_PREFIX} {__version__} from {Path(source).name if source else 'a robot file'}: joint origins, "
        "loop closure frames and encoder offsets (calibration rising) hold the calibrated values "
    )
    comment.tail = root.text if root.text and not root.text.strip() else None
    root.insert(0, comment)


def _serialise(root: etree._Element) -> str:
    """The document as text: the nodes around <robot> (comments) one per line, as they were written."""
    tree = root.getroottree()
    if tree.docinfo.internalDTD is not None or tree.docinfo.doctype:  # rare in URDF: let lxml write it all
        return etree.tostring(tree, xml_declaration=True, encoding="UTF-8").decode("utf-8") + "\n"
    before: list[float] = []
    after: list[float] = []
    node = root.getprevious()
    while node is not None:
        before.insert(0, node)
        node = node.getprevious()
    node = root.getnext()
    while node is not None:
        after.append(node)
        node = node.getnext()
    parts = ['<?xml version="1.0" encoding="utf-8"?>']
    parts += [etree.tostring(n, encoding="unicode", with_tail=False) for n in before]
    parts.append(etree.tostring(root, encoding="unicode", with_tail=False))
    parts += [etree.tostring(n, encoding="unicode", with_tail=False) for n in after]
    return "\n".join(parts) + "\n"


def _number(value: float) -> str:
    return repr(float(value) + 0.0)  # + 0.0: no "-0.0"


def _numbers(values) -> str:
    return " ".join(_number(v) for v in np.asarray(values, dtype=float).reshape(-1))


def _equal(a: pin.SE3, b: pin.SE3) -> bool:
    return bool(np.array_equal(a.homogeneous, b.homogeneous))


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max()) if np.shape(a) == np.shape(b) else np.inf


def _distance(a: pin.SE3, b: pin.SE3) -> float:
    return float(np.abs(a.homogeneous - b.homogeneous).max())


# ------------------------------------------------------------------- checking


def _verify(mech: Mechanism, text: str, targets: dict[str, pin.SE3], tool_link: str | None = None) -> None:
    """Read the exported text back as mc_pin.load would and compare with the calibrated mechanism.

    ``tool_link``: the new link carrying the calibrated tool, when the export added one.
    """
    source = mech.source
    try:
        description = parse(text, source)
    except McPinError as error:  # pragma: no cover - a bug of this module
        raise OutputError(source, f"the exported URDF does not load: {error}") from error
    model, calibrated = description.model, mech.model
    for j in range(1, calibrated.njoints):
        _check_placement(source, f"joint '{calibrated.names[j]}'", model.jointPlacements[j], calibrated.jointPlacements[j])
    for frame in calibrated.frames:
        if frame.type == pin.BODY:
            _check_placement(source, f"link '{frame.name}'", model.frames[model.getFrameId(frame.name, pin.BODY)].placement, targets[frame.name])
    own = calibrated.frames[mech.tool_frame]
    written = model.frames[model.getFrameId(tool_link, pin.BODY) if tool_link else model.getFrameId(own.name, own.type)].placement
    _check_placement(source, f"tool frame '{mech.tool_name}'", written, own.placement)
    _check_closures(mech, description)
    if mech.closures and (description.assembly is None or _gap(description.assembly, mech.q_home) > VERIFY_TOLERANCE):
        raise OutputError(f"{source}: <group_state name=\"{ASSEMBLY_STATE}\">", "the assembly configuration does not survive the export")
    for joint, offset in zip(mech.actuated, mech.offsets):
        if description.offsets.get(joint.name, 0.0) != float(offset):
            raise OutputError(f"{source}: joint '{joint.name}'", "the encoder offset does not survive the export")


def _check_placement(source: str, what: str, got: pin.SE3, expected: pin.SE3) -> None:
    """The exported placement is the calibrated one within VERIFY_TOLERANCE."""
    error = _distance(got, expected)
    if not error <= VERIFY_TOLERANCE:
        raise OutputError(
            f"{source}: {what}",
            f"the calibrated placement cannot be written as URDF (the exported file is {error:.3g} off)",
            "only joint placements, the tool frame, closure frames and encoder offsets can be exported",
        )


def _check_closures(mech: Mechanism, description) -> None:
    """Every closure survives the export: same joints and kind, both frames within VERIFY_TOLERANCE."""
    exported = {c.name: c for c in description.closures}
    for closure in mech.closures:
        other = exported.get(closure.name)
        if other is None or (other.joint1, other.joint2, other.kind) != (closure.joint1, closure.joint2, closure.kind):
            raise OutputError(f"{mech.source}: closure '{closure.name}'", "the closure does not survive the export")
        _check_placement(mech.source, f"closure '{closure.name}' frame1", other.frame1_to_joint1, closure.frame1_to_joint1)
        _check_placement(mech.source, f"closure '{closure.name}' frame2", other.frame2_to_joint2, closure.frame2_to_joint2)


__all__ = ["write_urdf", "to_urdf", "exported_tool_name", "calibrated_tool_name"]
