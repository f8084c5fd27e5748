"""``<mimic>`` joints: a joint whose value follows another's, value = multiplier * leader + offset.

The mapping lives in the Pinocchio model, in one place: :func:`apply_mimics`
turns every ``<mimic>`` joint of a URDF into a ``JointModelMimic``
(``pinocchio.transformJointIntoMimic``).  Such a joint has no coordinate of
its own (``nq = nv = 0``): the configuration holds its leader's value only, and
Pinocchio's kinematics and Jacobians apply ``multiplier * leader + offset``
and the chain rule ``d mimic / d leader = multiplier`` themselves (the tool
Jacobian's leader column includes the mimic's motion).  Everything built on
the model (g, g^-1, f, the closures, the analytic and finite-difference
Jacobians) follows; the CasADi kinematics read the same multiplier and offset
from the model (:func:`mimic_motion`).  Pinocchio's constraint algorithms
refuse mimic joints: the loop closures are evaluated on the model unfolded
(:func:`unfold`, each mimic an ordinary joint set to multiplier * leader +
offset), their Jacobian folded back by the same chain rule.

So a mimic joint that matters (on the tool's path or in a coupled loop) is in
no joint class of :class:`~mc_pin.mechanism.Mechanism`: it is not a column of
a measurement file (a column named after it is ignored, like the column of a
joint that cannot move the tool), has no encoder offset, and its own
``<limit>`` is never checked (its leader's limits bound it).  Its placement
still has geometric parameters (modified DH where its origin decomposes,
else 6D), identified like any arm joint's.

A chain of mimics (a mimic of a mimic) follows the first leader, multipliers
and offsets composed.  A mimic Pinocchio cannot represent (a continuous joint,
a leader the file does not have,
whose configuration is (cos, sin); a joint that is fixed or rebuilt) stays an
ordinary joint and is listed in :attr:`MimicSet.unsupported` (so does a
mimic whose leader comes after it in Pinocchio's depth-first joint order): harmless when
it cannot move the tool (it is ignored), refused when it can.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from lxml import etree

from .exceptions import MalformedXMLError

#: Pinocchio's name of a mimic joint (``JointModel.shortname()``).
MIMIC_TYPE = "JointModelMimic"


@dataclass(frozen=True)
class Mimic:
    """One ``<mimic joint=leader multiplier offset>`` (offset in m or rad), chains resolved to the first leader."""

    leader: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class MimicSet:
    """The ``<mimic>`` joints of a URDF.

    Attributes:
        mimics: Mimic joint name -> its leader, multiplier and offset (made
            ``JointModelMimic`` by :func:`apply_mimics`).
        unsupported: Mimic joint name -> why Pinocchio cannot make it follow
            its leader (it stays an ordinary joint).
    """

    mimics: dict[str, Mimic] = field(default_factory=dict)
    unsupported: dict[str, str] = field(default_factory=dict)


def read_mimics(root: etree._Element, source: str, joints: dict[str, dict], rebuilt: dict[str, str], model: pin.Model) -> MimicSet:
    """The ``<mimic>`` elements of a URDF's joints (``joints``: name -> type, parent, child; ``model``
    the Pinocchio model, joints rebuilt, that :func:`apply_mimics` will be given).

    Raises:
        MalformedXMLError: a mimic of itself, or a cycle of mimics.
    """
    from .description import floats

    written: dict[str, Mimic] = {}
    for element in root.findall("joint"):
        mimic = element.find("mimic")
        name = element.get("name", "")
        if mimic is None or joints.get(name, {}).get("type") == "fixed":
            continue  # urdfdom ignores a fixed joint's mimic
        where = f"{source}: joint '{name}' <mimic>"
        leader = (mimic.get("joint") or "").strip()
        if not leader:
            raise MalformedXMLError(where, "missing attribute 'joint' on <mimic>")
        if leader == name:
            raise MalformedXMLError(where, "a joint cannot mimic itself")
        number = {a: float(floats(mimic.get(a), 1, f"{where} {a}", (d,))[0]) for a, d in (("multiplier", 1.0), ("offset", 0.0))}
        written[name] = Mimic(leader, number["multiplier"], number["offset"])
    mimics, unsupported = {}, {}
    for name in written:
        resolved = _resolve(name, written, source)
        reason = _unsupported(name, resolved, joints, rebuilt, model)
        if reason:
            unsupported[name] = reason
        else:
            mimics[name] = resolved
    return MimicSet(mimics, unsupported)


def _unsupported(name: str, mimic: Mimic, joints: dict[str, dict], rebuilt: dict[str, str], model: pin.Model) -> str:
    """Why Pinocchio cannot make joint ``name`` follow ``mimic`` (empty when it can)."""
    if mimic.leader not in joints:  # Pinocchio's parser passes over it: refused only if it matters
        return f"its leader '{mimic.leader}' is not a joint of the file"
    kinds = {joints[n]["type"] for n in (name, mimic.leader)}
    if joints[mimic.leader]["type"] == "fixed":
        return f"its leader '{mimic.leader}' is fixed"
    if name in rebuilt or mimic.leader in rebuilt:
        return "it or its leader is rebuilt as another joint type"
    if mimic.multiplier == 0.0:
        return "multiplier 0: it never moves (make it a fixed joint)"
    if "continuous" in kinds:
        return "Pinocchio's mimic joints cannot follow or be a continuous joint"
    if not kinds <= {"revolute", "prismatic"}:
        return f"a mimic of a {joints[mimic.leader]['type']} joint"
    if model.getJointId(mimic.leader) > model.getJointId(name):
        return f"its leader '{mimic.leader}' comes after it in the tree (Pinocchio's mimic joints need the leader first)"
    return ""


def _resolve(name: str, written: dict[str, Mimic], source: str) -> Mimic:
    """``written[name]`` followed through mimics of mimics to the first leader."""
    mimic, seen = written[name], [name]
    while mimic.leader in written:
        if mimic.leader in seen:
            raise MalformedXMLError(f"{source}: joint '{name}' <mimic>", "a cycle of mimics: " + " -> ".join([*seen, mimic.leader]))
        seen.append(mimic.leader)
        upper = written[mimic.leader]
        mimic = Mimic(upper.leader, mimic.multiplier * upper.multiplier, mimic.multiplier * upper.offset + mimic.offset)
    return mimic


def apply_mimics(model: pin.Model, mimics: dict[str, Mimic]) -> pin.Model:
    """A copy of ``model`` in which every joint of ``mimics`` is a ``JointModelMimic`` of its leader (``model`` when none)."""
    for name, mimic in mimics.items():
        model = pin.transformJointIntoMimic(model, model.getJointId(mimic.leader), model.getJointId(name), mimic.multiplier, mimic.offset)
    return model


def is_mimic(model: pin.Model, joint: int) -> bool:
    """True when joint ``joint`` of ``model`` is a ``JointModelMimic``."""
    return model.joints[joint].shortname() == MIMIC_TYPE


def leader_of(model: pin.Model, joint: int) -> int:
    """Joint id of the leader of mimic joint ``joint``."""
    mimicking = list(model.mimicking_joints)
    return int(list(model.mimicked_joints)[mimicking.index(joint)])


@dataclass(frozen=True)
class MimicMotion:
    """How a mimic joint moves: ``kind`` ``revolute`` or ``prismatic`` along the unit ``axis`` of its own frame,
    by ``multiplier * leader + offset`` (rad or m)."""

    leader: int
    kind: str
    axis: np.ndarray
    multiplier: float
    offset: float


@dataclass(frozen=True)
class MimicJoint:
    """A mimic joint that matters (:attr:`mc_pin.mechanism.Mechanism.mimics`).

    Attributes:
        name: Its name.
        id: Its Pinocchio joint id.
        leader: Name of the joint it follows (a joint with a coordinate).
        multiplier: value = multiplier * leader + offset.
        offset: m or rad.
        unit: ``"rad"`` or ``"m"`` (of its own motion).
    """

    name: str
    id: int
    leader: str
    multiplier: float
    offset: float
    unit: str


def mimic_joint(model: pin.Model, joint: int) -> MimicJoint:
    """The record of mimic joint ``joint`` of ``model``."""
    motion = mimic_motion(model, joint)
    unit = "rad" if motion.kind == "revolute" else "m"
    return MimicJoint(model.names[joint], joint, model.names[motion.leader], motion.multiplier, motion.offset, unit)


def mimic_motion(model: pin.Model, joint: int) -> MimicMotion:
    """Leader, motion axis, multiplier and offset of mimic joint ``joint``, as the model holds them."""
    mimic, generic = model.joints[joint].extract(), model.joints[joint]
    data = generic.createData()  # the generic joint's data converts its motion subspace, the mimic's does not
    generic.calc(data, pin.neutral(model))
    subspace = np.array(data.S).reshape(6) / mimic.scaling  # the mimic's own axis times the multiplier (never 0)
    kind = "revolute" if np.linalg.norm(subspace[3:]) > np.linalg.norm(subspace[:3]) else "prismatic"
    axis = subspace[3:] if kind == "revolute" else subspace[:3]
    return MimicMotion(leader_of(model, joint), kind, axis / np.linalg.norm(axis), float(mimic.scaling), float(mimic.offset))


@dataclass(frozen=True)
class Unfolded:
    """A mimic model with every mimic joint made an ordinary joint of its own (for Pinocchio's
    constraint algorithms, which refuse mimic joints), and the maps between the two.

    Attributes:
        model: Same joint ids, placements, frames; each mimic a revolute or prismatic joint about its axis.
        coordinate_q: (index in the unfolded q, index in the mimic q) of every coordinate.
        mimic_q: (index in the unfolded q, leader's index in the mimic q, multiplier, offset) per mimic.
        tangent: d q_unfolded / d q (unfolded nv x nv): the identity on coordinates, the multiplier on mimics.
    """

    model: pin.Model
    coordinate_q: np.ndarray
    mimic_q: list[tuple[int, int, float, float]]
    tangent: np.ndarray

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """The unfolded configuration of mimic configuration q (mimics at multiplier * leader + offset)."""
        full = np.empty(self.model.nq)
        full[self.coordinate_q[:, 0]] = np.asarray(q)[self.coordinate_q[:, 1]]
        for target, leader, multiplier, offset in self.mimic_q:
            full[target] = multiplier * q[leader] + offset
        return full


def unfold(model: pin.Model) -> Unfolded:
    """``model`` with its mimic joints made ordinary joints (see :class:`Unfolded`)."""
    from .rebuild import copy_joint

    unfolded = pin.Model()
    unfolded.name = model.name
    motions = {}
    for j in range(1, model.njoints):
        if is_mimic(model, j):
            motions[j] = motion = mimic_motion(model, j)
            kind = pin.JointModelRevoluteUnaligned if motion.kind == "revolute" else pin.JointModelPrismaticUnaligned
            joint_id = unfolded.addJoint(model.parents[j], kind(motion.axis), model.jointPlacements[j], model.names[j])
        else:
            joint_id = copy_joint(model, j, unfolded, model.parents[j])
        unfolded.appendBodyToJoint(joint_id, model.inertias[j], pin.SE3.Identity())
    for frame in list(model.frames)[1:]:
        unfolded.addFrame(pin.Frame(frame.name, frame.parentJoint, frame.parentFrame, frame.placement, frame.type, frame.inertia), False)
    coordinates, tangent = [], np.zeros((unfolded.nv, model.nv))
    mimics = []
    for j in range(1, model.njoints):
        mine, theirs = unfolded.joints[j], model.joints[j]
        if j in motions:
            leader = model.joints[motions[j].leader]
            mimics.append((mine.idx_q, leader.idx_q, motions[j].multiplier, motions[j].offset))
            tangent[mine.idx_v, leader.idx_v] = motions[j].multiplier
            continue
        coordinates += [(mine.idx_q + k, theirs.idx_q + k) for k in range(theirs.nq)]
        tangent[mine.idx_v : mine.idx_v + theirs.nv, theirs.idx_v : theirs.idx_v + theirs.nv] = np.eye(theirs.nv)
    return Unfolded(unfolded, np.array(coordinates, dtype=int).reshape(-1, 2), mimics, tangent)


__all__ = [
    "Unfolded", "unfold",
    "MIMIC_TYPE", "Mimic", "MimicJoint", "MimicMotion", "MimicSet",
    "apply_mimics", "is_mimic", "leader_of", "mimic_joint", "mimic_motion", "read_mimics",
]
