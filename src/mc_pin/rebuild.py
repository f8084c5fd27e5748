"""Rebuilt joints: a URDF joint replaced by a spherical, a fixed or a universal joint.

URDF has no spherical or universal joint, so robot files written for
closed-loop tools name the joints to rebuild beside the URDF: Gepetto's
``robot.yaml`` (``joint_name: [...]``, ``joint_type: [...]``), or mc-pin's
``<joint_type joint="NAME" type="TYPE"/>`` element in the URDF itself.  The
types, case-insensitive, are those of Gepetto's example-parallel-robots loader:

- ``SPHERICAL``: the joint becomes a spherical joint (3 rotations, nq = 4)
  at the same placement;
- ``FIXED``: the joint is locked at its neutral value (0 rad or 0 m), so its
  child link becomes part of its parent body (``pin.buildReducedModel``);
- ``UJOINT_XY``, ``_YZ``, ``_ZX``, ``_ZY``: two revolute joints about the
  joint frame's first and second axis, named ``<joint>_X`` and ``<joint>_Y``
  (and so on); the first takes the joint's placement, the second sits on it
  with the identity placement and carries the child link, its frames and
  every joint below.  ``CARDAN``, the name earlier releases of that loader
  gave it, is ``UJOINT_XY``.
- ``SPHERICAL_XYZ`` (mc-pin's own): a spherical joint as three revolute
  joints about the joint frame's x, y and z axes, ``<joint>_X``, ``_Y``,
  ``_Z``, built as the universal joint is (the axes meet at the joint's
  origin).  A mechanism makes this of a spherical joint on the tool's path,
  where every joint is a one-degree-of-freedom coordinate
  (:func:`balls_as_revolutes`); its angles are XYZ Euler angles, singular
  where the second is +-90 deg.

The joints are rebuilt before the loops are closed, the fixed ones last.
Inertias, frames and the limits of the joints kept are carried over.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

#: Joint types a robot file may ask for, in lower case.
REBUILD_TYPES = ("spherical", "fixed", "ujoint_xy", "ujoint_yz", "ujoint_zx", "ujoint_zy", "spherical_xyz")

#: Names earlier releases of Gepetto's loader gave those types (lower case).
REBUILD_ALIASES = {"cardan": "ujoint_xy"}

_REVOLUTE = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}


def universal_names(joint: str, kind: str) -> tuple[str, ...]:
    """Names of the revolute joints a universal (or SPHERICAL_XYZ) joint rebuilt from ``joint`` is made of, root first."""
    return tuple(f"{joint}_{axis.upper()}" for axis in kind.split("_")[1])


def is_axis_chain(kind: str) -> bool:
    """Whether a rebuild type makes revolute joints about the joint frame's axes (universal, SPHERICAL_XYZ)."""
    return kind.startswith("ujoint_") or kind == "spherical_xyz"


def rebuild_joints(model: pin.Model, kinds: dict[str, str]) -> pin.Model:
    """A copy of ``model`` with the joints named in ``kinds`` rebuilt (types in lower case).

    ``kinds`` maps joint names of ``model`` to one of :data:`REBUILD_TYPES`;
    the caller has checked both.  Returns ``model`` itself when ``kinds`` is empty.
    """
    if not kinds:
        return model
    rebuilt = pin.Model()
    rebuilt.name = model.name
    new_id = {0: 0}
    fixed = []
    for j in range(1, model.njoints):
        name, kind = model.names[j], kinds.get(model.names[j], "")
        parent, placement = new_id[model.parents[j]], model.jointPlacements[j]
        if kind == "spherical":
            joint_id = rebuilt.addJoint(parent, pin.JointModelSpherical(), placement, name)
        elif is_axis_chain(kind):
            joint_id = _axis_chain(rebuilt, parent, placement, name, kind)
        else:
            joint_id = copy_joint(model, j, rebuilt, parent)
            if kind == "fixed":
                fixed.append(joint_id)
        rebuilt.appendBodyToJoint(joint_id, model.inertias[j], pin.SE3.Identity())
        new_id[j] = joint_id
    for frame in list(model.frames)[1:]:  # frames[0] is the universe, already there
        rebuilt.addFrame(
            pin.Frame(frame.name, new_id[frame.parentJoint], frame.parentFrame, frame.placement, frame.type, frame.inertia),
            False,
        )
    if fixed:
        rebuilt = _reduced(rebuilt, fixed)
    return rebuilt


def _reduced(model: pin.Model, fixed: list[int]) -> pin.Model:
    """``pin.buildReducedModel`` with the joints ``fixed`` locked at their neutral value.

    Pinocchio's reduction looks frames up by name and refuses a name two
    frames share (a link and a joint of the same name, as MJCF files and some
    URDFs have them): such frames are renamed uniquely for the reduction and
    get their names back after it.
    """
    names = [frame.name for frame in model.frames]
    shared = {name for name in names if names.count(name) > 1}
    renamed = {}
    for k, frame in enumerate(model.frames):
        if frame.name in shared and frame.type != pin.JOINT:
            unique = f"{frame.name}#mc_pin_{k}"
            renamed[unique], frame.name = frame.name, unique
            model.frames[k] = frame
    reduced = pin.buildReducedModel(model, fixed, pin.neutral(model))
    for k, frame in enumerate(reduced.frames):
        if frame.name in renamed:
            frame.name = renamed[frame.name]
            reduced.frames[k] = frame
    return reduced


def _axis_chain(rebuilt: pin.Model, parent: int, placement: pin.SE3, name: str, kind: str) -> int:
    """Revolute joints about the frame's axes of ``kind`` under ``parent``: the first at ``placement``, each next on
    the previous one with the identity placement (massless bodies between); the last one's id."""
    joint_id = parent
    for k, (axis, joint_name) in enumerate(zip(kind.split("_")[1], universal_names(name, kind))):
        if k:
            rebuilt.appendBodyToJoint(joint_id, pin.Inertia.Zero(), pin.SE3.Identity())
        joint_id = rebuilt.addJoint(joint_id, _REVOLUTE[axis](), placement if k == 0 else pin.SE3.Identity(), joint_name)
    return joint_id


def inner_joints(rebuilt: dict[str, str]) -> set[str]:
    """The joints of SPHERICAL_XYZ rebuilds after the first: they sit on the first with the identity placement by
    construction (a ball's axes meet at its centre), so their placements are no parameters of their own."""
    return {name for joint, kind in rebuilt.items() if kind == "spherical_xyz" for name in universal_names(joint, kind)[1:]}


def copy_joint(model: pin.Model, j: int, rebuilt: pin.Model, parent: int) -> int:
    """Joint ``j`` of ``model`` added to ``rebuilt`` under ``parent``, with its limits."""
    joint = model.joints[j]
    q, v = slice(joint.idx_q, joint.idx_q + joint.nq), slice(joint.idx_v, joint.idx_v + joint.nv)
    return rebuilt.addJoint(
        parent,
        joint,
        model.jointPlacements[j],
        model.names[j],
        np.array(model.effortLimit[v]),
        np.array(model.velocityLimit[v]),
        np.array(model.lowerPositionLimit[q]),
        np.array(model.upperPositionLimit[q]),
    )


__all__ = ["REBUILD_ALIASES", "REBUILD_TYPES", "copy_joint", "inner_joints", "is_axis_chain", "rebuild_joints", "universal_names"]
