"""The joints that matter: those that can move the tool.

A joint matters when it is on the path from the root to the tool frame, or in
a loop coupled to that path.  The joints of a loop closure are those on the
paths from its two frames' joints up to their common ancestor (the common
ancestor moves the loop rigidly, it is not part of it); a loop is coupled when
it shares a joint with the path or with another coupled loop.

Everything else (a mobile base's wheels, a head, the other arm, the fingers,
a loop inside a gripper) cannot move the tool: :class:`~mc_pin.mechanism.Mechanism`
leaves it out of its actuated and passive sets, never checks its limits and
keeps it at its neutral value; its transmission is ignored and its column of a
measurement file is optional.  Nothing here depends on names: only on the tree
of the model and the closures.

A ``<mimic>`` joint (a ``JointModelMimic``, :mod:`mc_pin.mimic`) matters by
the same rule, but it is no coordinate: it is left out of ``path`` and
``joints`` and listed in ``mimics``; ``chain`` is the path with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import pinocchio as pin

from .closure import Closure
from .mimic import is_mimic, leader_of

#: Joints of a floating or mobile base: on the path to the tool, but no encoder
#: reads them during a calibration.  They are held at their neutral value;
#: their pose is the base's (the ``base.*`` parameters).
BASE_JOINT_TYPES = ("JointModelFreeFlyer", "JointModelPlanar")


@dataclass(frozen=True)
class Relevance:
    """Which joints and closures can move the tool.

    Attributes:
        path: Ids of the joints from the root to the tool frame with a
            coordinate of their own (the arm joints), root first.
        joints: Ids of the joints with a coordinate that matter (the path and
            the coupled loops).
        closures: The closures of the coupled loops, in their original order.
        ignored: Name of every other movable joint -> why it is left out.
        ignored_closures: Names of the closures of uncoupled loops.
        mimics: Ids of the mimic joints that matter, in id order.
        chain: Every joint from the root to the tool frame, mimics included,
            bases left out, root first.
    """

    path: tuple[int, ...]
    joints: frozenset[int]
    closures: tuple[Closure, ...]
    ignored: dict[str, str]
    ignored_closures: tuple[str, ...]
    mimics: tuple[int, ...] = ()
    chain: tuple[int, ...] = ()


def ancestors(model: pin.Model, joint: int) -> list[int]:
    """Joint ids from ``joint`` up to the root (``joint`` first, the universe 0 left out)."""
    chain = []
    while joint > 0:
        chain.append(joint)
        joint = model.parents[joint]
    return chain


def loop_joints(model: pin.Model, closure: Closure) -> frozenset[int]:
    """The joints of a closure's loop: the two branches below the frames' common ancestor."""
    return frozenset(ancestors(model, closure.joint1)).symmetric_difference(ancestors(model, closure.joint2))


def joints_that_matter(model: pin.Model, closures: list[Closure], tool_frame: int) -> Relevance:
    """The joints and closures that can move the tool frame ``tool_frame`` (a Pinocchio frame id)."""
    full_path = tuple(reversed(ancestors(model, model.frames[tool_frame].parentJoint)))
    bases = {j for j in full_path if model.joints[j].shortname() in BASE_JOINT_TYPES}
    chain = tuple(j for j in full_path if j not in bases)
    matter = set(chain)
    loops = [loop_joints(model, closure) for closure in closures]
    coupled = [False] * len(closures)
    changed = True
    while changed:  # loops coupled to the path, or to a loop coupled to it
        changed = False
        for k, joints in enumerate(loops):
            if not coupled[k] and joints & matter:
                coupled[k], changed = True, True
                matter |= joints
    in_loops = set().union(*loops) if loops else set()
    tool = model.frames[tool_frame].name
    ignored = {
        model.names[j]: (
            "a floating or planar base: held at neutral, its pose is the base (base.* parameters)"
            if j in bases
            else "in a loop not coupled to the tool's path"
            if j in in_loops
            else f"not on the path to the tool '{tool}'"
        )
        + (f" (a mimic of '{model.names[leader_of(model, j)]}')" if is_mimic(model, j) else "")
        for j in range(1, model.njoints)
        if j not in matter and (model.joints[j].nv > 0 or is_mimic(model, j))
    }
    mimics = tuple(sorted(j for j in matter if is_mimic(model, j)))
    return Relevance(
        tuple(j for j in chain if j not in mimics),
        frozenset(matter - set(mimics)),
        tuple(c for c, keep in zip(closures, coupled) if keep),
        ignored,
        tuple(c.name for c, keep in zip(closures, coupled) if not keep),
        mimics,
        chain,
    )


__all__ = ["Relevance", "joints_that_matter", "loop_joints", "ancestors"]
