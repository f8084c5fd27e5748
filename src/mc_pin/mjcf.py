"""MuJoCo MJCF files: the kinematic tree, its equality constraints as loop closures, its actuators.

Pinocchio reads the tree and the equality section
(``pin.buildModelAndConstraintsFromMJCF``): a ``<connect>`` becomes a
``PointAnchorConstraintModel`` (a ``3d`` closure: the anchor, in body1's frame,
and the point of body2 that coincides with it in the reference configuration
``qpos0``), a ``<weld>`` a ``FrameAnchorConstraintModel`` (a ``6d`` closure:
body2 at ``relpose`` in body1, or at their relative pose in ``qpos0`` when
``relpose`` is not given), both as placements in the frames of the joints
carrying the bodies.  The actuated joints are those named by the ``joint``
attribute of the children of ``<actuator>`` (``motor``, ``position``,
``general``...), in file order; that section is read here (Pinocchio does not).
A joint with a ``stiffness`` and no actuator is a spring (Cassie's shin and
heel springs): a kinematic calibration has no load to deflect it, so it is
rigid at its reference pose, as written (rebuilt FIXED; its compliance is not
calibrated).  A ``<freejoint>`` becomes a floating joint: a free body closed
by the loops, or a floating base (fix it for a calibration: the tool's path
must start at a fixed base).

The mechanism is then written as URDF text with ``<loop_closure>`` and
``<transmission>`` elements (one link per joint, its frame the joint frame;
a body or site off its joint frame as a fixed joint) and read like any URDF:
the same validation, and ``calibrate`` writes a calibrated URDF.  Angles are
in radians, lengths in metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from .exceptions import MalformedXMLError, RobotFileError

#: Pinocchio joint models that a URDF writes as revolute, prismatic or continuous, with their axis.
_AXES = {"X": "1 0 0", "Y": "0 1 0", "Z": "0 0 1"}


def is_mjcf(path: Path) -> bool:
    """A file whose root element is ``<mujoco>``."""
    if path.suffix.lower() not in (".xml", ".mjcf"):
        return False
    try:
        return etree.parse(str(path)).getroot().tag == "mujoco"
    except (etree.XMLSyntaxError, OSError):
        return False


def mjcf_to_urdf(path: Path) -> str:
    """URDF text (with loop closures and transmissions) of the MJCF file ``path``.

    Raises:
        MalformedXMLError: Pinocchio cannot read the file, or an actuator names no joint.
        RobotFileError: a joint type URDF cannot carry.
    """
    source = str(path)
    try:
        model, points, frames = pin.buildModelAndConstraintsFromMJCF(source)
    except (RuntimeError, ValueError) as error:
        raise MalformedXMLError(source, f"Pinocchio cannot build the MJCF model: {str(error).strip()}") from error
    links = _link_names(model)
    root = etree.Element("robot", name=model.name or path.stem)
    for name in dict.fromkeys(links.values()):
        etree.SubElement(root, "link", name=name)
    for j in range(1, model.njoints):
        _joint(root, model, j, links, source)
    for frame in model.frames:
        if frame.type in (pin.BODY, pin.OP_FRAME) and frame.name not in links.values():
            etree.SubElement(root, "link", name=frame.name)
            _fixed(root, f"{frame.name}_frame", links[frame.parentJoint], frame.name, frame.placement)
    names = _equality_names(path)
    constraints = [("3d", c, "connect") for c in points] + [("6d", c, "weld") for c in frames]
    for k, (kind, constraint, tag) in enumerate(constraints):
        count = sum(t == tag for _, _, t in constraints[:k])
        written = names[tag][count] if len(names[tag]) == sum(t == tag for _, _, t in constraints) else ""
        closure = etree.SubElement(root, "loop_closure", name=constraint.name or written or f"{tag}_{count}", type=kind)
        for tag, joint, placement in (
            ("frame1", constraint.joint1_id, constraint.joint1_placement),
            ("frame2", constraint.joint2_id, constraint.joint2_placement),
        ):
            etree.SubElement(closure, tag, link=links[joint], **_origin(placement))
    _actuators_and_springs(root, path, model)
    return etree.tostring(root, pretty_print=True, encoding="unicode")


def _actuators_and_springs(root: etree._Element, path: Path, model: pin.Model) -> None:
    """A ``<transmission>`` per actuated joint, and the springs that are not actuated rebuilt FIXED."""
    actuated = actuated_joints(path, model)
    for joint in actuated:
        transmission = etree.SubElement(root, "transmission", name=f"{joint}_transmission")
        etree.SubElement(transmission, "joint", name=joint)
    for joint in spring_joints(path):
        if joint not in actuated and model.existJointName(joint):
            etree.SubElement(root, "joint_type", joint=joint, type="FIXED")


def spring_joints(path: Path) -> list[str]:
    """Names of the joints written with a positive ``stiffness`` (springs), in file order."""
    springs = []
    for element in etree.parse(str(path)).getroot().iter("joint"):
        try:
            stiffness = float(element.get("stiffness", "0").split()[0])
        except (ValueError, IndexError):
            raise MalformedXMLError(f"{path}: joint '{element.get('name', '')}'", f"stiffness '{element.get('stiffness')}' is not a number") from None
        if stiffness > 0 and element.get("name"):
            springs.append(str(element.get("name")))
    return springs


def actuated_joints(path: Path, model: pin.Model) -> list[str]:
    """Joints named by the ``<actuator>`` section's elements, in file order.

    Raises:
        MalformedXMLError: an actuator names a joint the model does not have.
    """
    names: list[str] = []
    for section in etree.parse(str(path)).getroot().iter("actuator"):
        for element in section:
            joint = element.get("joint") if isinstance(element.tag, str) else None
            if joint is None:
                continue
            if not model.existJointName(joint):
                raise MalformedXMLError(f"{path}: actuator '{element.get('name', element.tag)}'", f"unknown joint '{joint}'")
            if joint not in names:
                names.append(joint)
    return names


def _equality_names(path: Path) -> dict[str, list[str]]:
    """The ``name`` of each ``<connect>`` and ``<weld>`` of the equality section, in file order ("" when unnamed)."""
    names: dict[str, list[str]] = {"connect": [], "weld": []}
    for section in etree.parse(str(path)).getroot().iter("equality"):
        for element in section:
            if element.tag in names:
                names[str(element.tag)].append(element.get("name", ""))
    return names


def _link_names(model: pin.Model) -> dict[int, str]:
    """Per joint, the link that carries its frame: the body whose frame is the joint frame, else ``<joint>_link``."""
    names = {}
    for j in range(model.njoints):
        bodies = [f.name for f in model.frames if f.type == pin.BODY and f.parentJoint == j and f.placement.isIdentity(1e-12)]
        names[j] = bodies[0] if bodies else ("world" if j == 0 else f"{model.names[j]}_link")
    return names


def _joint(root: etree._Element, model: pin.Model, j: int, links: dict[int, str], source: str) -> None:
    joint, name = model.joints[j], model.names[j]
    short = joint.shortname()
    if short.startswith("JointModelRUB"):
        kind, axis = "continuous", _AXES[short[-1]]
    elif short.startswith("JointModelR") and short[-1] in _AXES:
        kind, axis = "revolute", _AXES[short[-1]]
    elif short.startswith("JointModelP") and short[-1] in _AXES:
        kind, axis = "prismatic", _AXES[short[-1]]
    elif short in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        kind, axis = ("revolute" if "Revolute" in short else "prismatic"), " ".join(repr(float(a)) for a in joint.extract().axis)
    elif short == "JointModelSpherical":
        kind, axis = "revolute", "0 0 1"  # rebuilt as spherical by <joint_type>
        etree.SubElement(root, "joint_type", joint=name, type="SPHERICAL")
    elif short == "JointModelFreeFlyer":
        kind, axis = "floating", None
    else:
        raise RobotFileError(f"{source}: joint '{name}'", f"a {short} joint cannot be written as a URDF joint")
    element = etree.SubElement(root, "joint", name=name, type=kind)
    etree.SubElement(element, "origin", **_origin(model.jointPlacements[j]))
    etree.SubElement(element, "parent", link=links[model.parents[j]])
    etree.SubElement(element, "child", link=links[j])
    if axis is None:  # a floating joint: no axis, no limits
        return
    etree.SubElement(element, "axis", xyz=axis)
    limits = {"effort": "1", "velocity": "1"}
    if kind in ("revolute", "prismatic") and joint.nq == 1:
        lower, upper = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
        if np.isfinite(lower) and np.isfinite(upper) and lower < upper:
            limits |= {"lower": repr(float(lower)), "upper": repr(float(upper))}
    etree.SubElement(element, "limit", **limits)


def _fixed(root: etree._Element, name: str, parent: str, child: str, placement: pin.SE3) -> None:
    element = etree.SubElement(root, "joint", name=name, type="fixed")
    etree.SubElement(element, "origin", **_origin(placement))
    etree.SubElement(element, "parent", link=parent)
    etree.SubElement(element, "child", link=child)


def _origin(placement: pin.SE3) -> dict[str, str]:
    rpy = pin.rpy.matrixToRpy(placement.rotation)
    return {"xyz": " ".join(repr(float(v)) for v in placement.translation), "rpy": " ".join(repr(float(v)) for v in rpy)}


__all__ = ["is_mjcf", "mjcf_to_urdf", "actuated_joints", "spring_joints"]
