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

The joints are rebuilt before the loops are closed, the fixed ones last.
Inertias, frames and the limits of the joints kept are carried over.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

#: Joint types a robot file may ask for, in lower case.
REBUILD_TYPES = ("spherical", "fixed", "ujoint_xy", "ujoint_yz", "ujoint_zx", "ujoint_zy")

#: Names earlier releases of Gepetto's loader gave those types (lower case).
REBUILD_ALIASES = {"cardan": "ujoint_xy"}

_REVOLUTE = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}


def universal_names(joint: str, kind: str) -> tuple[str, str]:
    """Names of the two revolute joints of a universal joint rebuilt from ``joint``."""
    axes = kind.split("_")[1]
    return f"{joint}_{axes[0].upper()}", f"{joint}_{axes[1].upper()}"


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
        elif kind.startswith("ujoint_"):
            first, second = universal_names(name, kind)
            axes = kind.split("_")[1]
            middle = rebuilt.addJoint(parent, _REVOLUTE[axes[0]](), placement, first)
            rebuilt.appendBodyToJoint(middle, pin.Inertia.Zero(), pin.SE3.Identity())
            joint_id = rebuilt.addJoint(middle, _REVOLUTE[axes[1]](), pin.SE3.Identity(), second)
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
        rebuilt = pin.buildReducedModel(rebuilt, fixed, pin.neutral(rebuilt))
    return rebuilt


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


__all__ = ["REBUILD_ALIASES", "REBUILD_TYPES", "copy_joint", "rebuild_joints", "universal_names"]
