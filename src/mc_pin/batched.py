"""Kinematics and observation Jacobians of many poses at once.

Pinocchio is called once per pose where it must be (one
``computeJointJacobians`` at each assembled configuration, the tool frame's
placement and Jacobian); everything after that is stacked over poses in numpy.
J = df/dp - J_tool,free A^-1 dc/dp (A = dc/dq_free, the implicit function
theorem) is taken from the left: G = J_tool,free A^-1 (one batched inverse for
all poses) is folded into the 6 x 6 maps of the tool point and of each
closure, which are summed per parameter owner and meet Ad(anchor_to_world)
and the owner's local twists last, so no (rows x P) matrix is formed.  Poses
whose A is singular or rectangular take the direct route: the parameters'
world twists, their direct effects on the closure residual and the tool pose,
then minimum-norm least squares.  The result equals
:meth:`mc_pin.derivatives.Linearization.pinocchio` pose by pose (to round-off).

The closure Jacobian at each configuration is not recomputed: it is the one
the closure solve of g ended with (:attr:`mc_pin.closure.Solution.jacobian`).

Conventions are those of :mod:`mc_pin.derivatives`: tool pose errors are
twists at the tool point in world axes, [linear; angular] (m, rad).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .closure import RCOND, Closure

if TYPE_CHECKING:
    from .mechanism import Mechanism
    from .parameters import ParameterSet

#: An LU solution of the implicit-function system is kept when
#: |x| |A|_F <= LU_BOUND |b| (Frobenius norms); otherwise that pose is solved
#: by minimum-norm least squares (rank-deficient or rectangular closure rows).
LU_BOUND = 1e8

#: Poses per stacked computation: arrays of a few 100 kB stay in cache (larger
#: chunks are slower per pose), and memory does not grow with K.
CHUNK = 32


@dataclass(frozen=True)
class PoseKinematics:
    """What Pinocchio gives at K assembled configurations, stacked.

    Attributes:
        q: (K, nq) configurations.
        closure_jacobian: (K, rows, nv) closure residual Jacobians (rows = 0 for a serial arm).
        joint_rotation: (K, njoints, 3, 3) rotations of ``oMi`` (joint frames in the world).
        joint_translation: (K, njoints, 3) origins of ``oMi`` (m).
        tool_rotation: (K, 3, 3) rotation of ``tool_to_world``.
        tool_translation: (K, 3) tool point in the world (m).
        tool_jacobian: (K, 6, nv) tool Jacobian, tool point, world axes, [linear; angular].
        closure_inverse: (K, free, rows) inverses of the closure Jacobians' non-actuated columns
            (:attr:`mc_pin.closure.Solution.inverse`), when every pose's solve gave one; else None.
    """

    q: np.ndarray
    closure_jacobian: np.ndarray
    joint_rotation: np.ndarray
    joint_translation: np.ndarray
    tool_rotation: np.ndarray
    tool_translation: np.ndarray
    tool_jacobian: np.ndarray
    closure_inverse: np.ndarray | None = None


def pose_kinematics(
    mech: Mechanism,
    configurations: Sequence[np.ndarray] | np.ndarray,
    closure_jacobians: list[np.ndarray] | None = None,
    closure_inverses: list[np.ndarray | None] | None = None,
) -> PoseKinematics:
    """Pinocchio's placements and Jacobians at K configurations (one pass per pose, this thread's scratch data).

    ``closure_jacobians``: the closure Jacobians at these configurations when
    known (from the solves that assembled them); computed otherwise.
    ``closure_inverses``: the inverses of their non-actuated columns
    (:attr:`mc_pin.closure.Solution.inverse`), used when every pose has one.
    """
    model, tool_frame = mech.model, mech.tool_frame
    data = mech.linearization_data  # this thread's scratch data (threads share nothing)
    configurations = np.asarray(configurations, dtype=float).reshape(-1, model.nq)
    count, njoints = len(configurations), model.njoints
    tool = np.empty((count, 4, 4))
    tool_jacobian = np.empty((count, 6, model.nv))
    # References into data.oMi (updated by each computeJointJacobians): read
    # through one view of the vector's memory when it allows, else one
    # matrix per joint, gathered in one concatenate.
    placements = data.oMi.tolist()
    view, joint_frames = placements_view(placements), []
    frames = np.empty((count, njoints, 12))
    compute, update, frame_jacobian, world = pin.computeJointJacobians, pin.updateFramePlacement, pin.getFrameJacobian, pin.LOCAL_WORLD_ALIGNED
    for k, q in enumerate(configurations):
        compute(model, data, q)
        tool[k] = update(model, data, tool_frame).homogeneous
        tool_jacobian[k] = frame_jacobian(model, data, tool_frame, world)
        if view is not None:
            frames[k] = view
        else:
            joint_frames += [placement.homogeneous for placement in placements]
    if view is not None:  # [R column by column; p] per joint
        joint_rotation, joint_translation = frames[:, :, :9].reshape(count, njoints, 3, 3).transpose(0, 1, 3, 2), frames[:, :, 9:]
    else:
        homogeneous = np.concatenate(joint_frames).reshape(count, njoints, 4, 4) if count else np.empty((0, njoints, 4, 4))
        joint_rotation, joint_translation = homogeneous[:, :, :3, :3], homogeneous[:, :, :3, 3]
    if closure_jacobians is None:
        closure = np.array([mech.system.residual_and_jacobian(q)[1] for q in configurations]).reshape(count, mech.system.size, model.nv)
    else:
        closure = np.asarray(closure_jacobians, dtype=float).reshape(count, mech.system.size, model.nv)
    inverses = None
    free = mech.nonactuated_v.size
    if closure_inverses is not None and count and all(inverse is not None for inverse in closure_inverses):
        inverses = np.array(closure_inverses, dtype=float).reshape(count, free, mech.system.size)
    return PoseKinematics(
        configurations,
        closure,
        joint_rotation,
        joint_translation,
        tool[:, :3, :3],
        tool[:, :3, 3],
        tool_jacobian,
        inverses,
    )


def placements_view(placements: list[pin.SE3]) -> np.ndarray | None:
    """One read-only (n, 12) view [R column by column; p] of n placements that lie evenly in memory, or None.

    ``data.oMi.tolist()`` gives references into one ``std::vector`` of SE3
    (updated in place by each kinematics pass), each a column-major 3 x 3
    rotation followed by its translation.  One copy of this view reads every
    joint's placement at once (a twentieth of the time of one ``homogeneous``
    per joint).  Checked against each placement's own rotation and
    translation; any other layout gives None.
    """
    if len(placements) < 2:
        return None
    rotations = [placement.rotation for placement in placements]
    translations = [placement.translation for placement in placements]
    item = rotations[0].itemsize
    if any(r.strides != (item, 3 * item) or r.dtype != np.float64 or t.strides != (item,) for r, t in zip(rotations, translations)):
        return None
    starts = [r.__array_interface__["data"][0] for r in rotations]
    distance = starts[1] - starts[0]
    if distance <= 0 or any(b - a != distance for a, b in zip(starts[:-1], starts[1:])):
        return None
    view = np.lib.stride_tricks.as_strided(rotations[0], shape=(len(placements), 12), strides=(distance, item), writeable=False)
    ends = [t.__array_interface__["data"][0] for t in translations]
    if [row[0:1].__array_interface__["data"][0] for row in view] != starts or [row[9:10].__array_interface__["data"][0] for row in view] != ends:
        return None
    return view


def world_twists(mech: Mechanism, params: ParameterSet, delta: np.ndarray, kin: PoseKinematics) -> np.ndarray:
    """(K, 6, P) world twists (at the world origin, [v; w]) of a unit change of each parameter.

    Column c at pose k: Ad(anchor_to_world) local_c with the anchors and local
    twists of :func:`mc_pin.derivatives._local_twists` (the same at every pose).
    """
    from .derivatives import TOOL, _local_twists

    anchors, column_anchor, local = _local_twists(mech, params, delta)
    count = len(kin.q)
    rotations = np.empty((count, len(anchors), 3, 3))
    origins = np.empty((count, len(anchors), 3))
    for a, anchor in enumerate(anchors):
        if anchor is None:  # the base: already in the world
            rotations[:, a], origins[:, a] = np.eye(3), 0.0
        elif anchor == TOOL:
            rotations[:, a], origins[:, a] = kin.tool_rotation, kin.tool_translation
        else:
            rotations[:, a], origins[:, a] = kin.joint_rotation[:, anchor], kin.joint_translation[:, anchor]
    # Ad(R, p) [v; w] = [R v + p x (R w); R w], per column with its anchor.
    rotation, origin = rotations[:, column_anchor], origins[:, column_anchor]  # (K, P, 3, 3), (K, P, 3)
    angular = np.einsum("kcij,jc->kci", rotation, local[3:])
    linear = np.einsum("kcij,jc->kci", rotation, local[:3]) + np.cross(origin, angular)
    return np.concatenate([linear, angular], axis=2).transpose(0, 2, 1)


def _point_velocity(twists: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, 3, P) velocity of points (K, 3) under world twists (K, 6, P): v - p x w = v + w x p."""
    w, p = twists[:, 3:], points[:, :, None]
    out = twists[:, :3].copy()
    out[:, 0] += w[:, 1] * p[:, 2] - w[:, 2] * p[:, 1]
    out[:, 1] += w[:, 2] * p[:, 0] - w[:, 0] * p[:, 2]
    out[:, 2] += w[:, 0] * p[:, 1] - w[:, 1] * p[:, 0]
    return out


def direct_effects(mech: Mechanism, params: ParameterSet, kin: PoseKinematics, twists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, rows, P) change of the closure residual and (K, 6, P) of the tool pose, legs and arm held.

    The stacked form of :meth:`mc_pin.derivatives.Linearization._effects`.
    """
    count, size = len(kin.q), len(params)
    offsets = [(k, mech.actuated_v[index]) for k, index in params.offset_columns()]
    closure_effect = np.zeros((count, mech.system.size, size))
    row = 0
    for index, closure in enumerate(mech.closures):
        rot1 = kin.joint_rotation[:, closure.joint1] @ closure.frame1_to_joint1.rotation  # frame 1 in the world
        p1 = kin.joint_translation[:, closure.joint1] + kin.joint_rotation[:, closure.joint1] @ closure.frame1_to_joint1.translation
        rot2 = kin.joint_rotation[:, closure.joint2] @ closure.frame2_to_joint2.rotation
        p2 = kin.joint_translation[:, closure.joint2] + kin.joint_rotation[:, closure.joint2] @ closure.frame2_to_joint2.translation
        moves1 = params.moves_body(closure.joint1)
        moves2 = params.moves_body(closure.joint2) | params.kind_mask("frame2", index)
        rows = slice(row, row + closure.size)
        if closure.kind == "3d":
            # R1^T ([I, -skew(p2)] twist (moves 2) - [I, -skew(p1)] twist (moves 1))
            moved = _point_velocity(twists[:, :, moves2], p2)
            closure_effect[:, rows, moves2] = rot1.transpose(0, 2, 1) @ moved
            closure_effect[:, rows, moves1] -= rot1.transpose(0, 2, 1) @ _point_velocity(twists[:, :, moves1], p1)
        else:
            closure_effect[:, rows] = _six_effect(rot1, p1, rot2, p2, twists * moves2 - twists * moves1)
        for k, v in offsets:
            closure_effect[:, rows, k] = kin.closure_jacobian[:, rows, v]
        row += closure.size
    tool_joint = mech.model.frames[mech.tool_frame].parentJoint
    moves_tool = params.moves_body(tool_joint) | params.kind_mask("tool")
    tool_effect = np.zeros((count, 6, size))
    moved = twists[:, :, moves_tool]
    tool_effect[:, :3, moves_tool] = _point_velocity(moved, kin.tool_translation)
    tool_effect[:, 3:, moves_tool] = moved[:, 3:]
    for k, v in offsets:
        tool_effect[:, :, k] = kin.tool_jacobian[:, :, v]
    return closure_effect, tool_effect


def _six_effect(rot1: np.ndarray, p1: np.ndarray, rot2: np.ndarray, p2: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """(K, 6, P) effect on a 6d closure residual [p12; log3(R12)] of world twists of frame 2 relative to frame 1.

    [R12 0; 0 Jlog3(R12)] Ad(frame2_to_world)^-1 twist, per pose (Jlog3 by Pinocchio).
    """
    out = np.empty((len(rot1), 6, twists.shape[2]))
    for k in range(len(rot1)):
        c1_to_c2 = pin.SE3(rot1[k], p1[k]).inverse() * pin.SE3(rot2[k], p2[k])
        body = pin.SE3(rot2[k], p2[k]).inverse().action @ twists[k]
        out[k, :3] = c1_to_c2.rotation @ body[:3]
        out[k, 3:] = pin.Jlog3(c1_to_c2.rotation) @ body[3:]
    return out


def implicit_solve(matrices: np.ndarray, rhs: np.ndarray, rcond: float = RCOND) -> np.ndarray:
    """Minimum-norm solutions X_k of A_k X_k = B_k for stacked A (K, r, c) and B (K, r, P).

    Square systems by one batched inverse (the closure blocks are small, the
    right-hand sides many: A^-1 then one batched product is 4 times faster
    than a batched LU solve); a pose whose solution is blown up by a
    (numerically) singular matrix (|X| |A| > LU_BOUND |B|), and every pose of
    a rectangular system, by ``numpy.linalg.lstsq`` with ``rcond``, as the
    single-pose code does.
    """
    count, rows, cols = matrices.shape
    out = np.empty((count, cols, rhs.shape[2]))
    redo = np.arange(count)
    if rows == cols and count:
        try:
            out[:] = np.linalg.inv(matrices) @ rhs
        except np.linalg.LinAlgError:
            pass  # an exactly singular pose: every pose by least squares below
        else:
            norm_x = np.einsum("kij,kij->k", out, out)
            norm_a = np.einsum("kij,kij->k", matrices, matrices)
            norm_b = np.einsum("kij,kij->k", rhs, rhs)
            redo = np.flatnonzero(~(norm_x * norm_a <= LU_BOUND**2 * norm_b))
    for k in redo:
        out[k] = np.linalg.lstsq(matrices[k], rhs[k], rcond=rcond)[0]
    return out


def observation_jacobians(mech: Mechanism, params: ParameterSet, delta: np.ndarray, kin: PoseKinematics) -> np.ndarray:
    """(K, 6, P) observation Jacobians of the ``pinocchio`` method at K assembled configurations.

    dq_free = -(dc/dq_free)^+ dc/dp (implicit function theorem on the stacked
    closure residual, every non-actuated coordinate free), then
    J = df/dp (direct) + J_tool[:, free] dq_free.

    With square, well-conditioned closure blocks A = dc/dq_free the product is
    taken the other way round: G = J_tool[:, free] A^-1 (6 x rows per pose)
    first, folded into each closure's effect map (6 x 6), which then meets
    only the parameter columns that move that closure's bodies
    (:func:`_folded_jacobians`).  A pose whose A is (numerically) singular,
    |A^-1|_F |A|_F > LU_BOUND, and every pose of a rectangular system, takes
    the direct route with minimum-norm least squares (:func:`implicit_solve`).
    """
    free = mech.nonactuated_v
    count, rows = len(kin.q), mech.system.size
    if not rows:
        return direct_effects(mech, params, kin, world_twists(mech, params, delta, kin))[1]
    matrices = kin.closure_jacobian[:, :, free]
    direct = np.arange(count)
    out = np.empty((count, 6, len(params)))
    if rows == free.size and count:
        gains, regular = _tool_gains(matrices, kin.tool_jacobian[:, :, free], kin.closure_inverse)
        if regular.all():
            return _folded_jacobians(mech, params, delta, kin, gains)
        if regular.any():
            out[regular] = _folded_jacobians(mech, params, delta, _poses(kin, regular), gains[regular])
        direct = np.flatnonzero(~regular)
    if direct.size:
        part = _poses(kin, direct)
        closure_effect, tool_effect = direct_effects(mech, params, part, world_twists(mech, params, delta, part))
        dq_free = -implicit_solve(matrices[direct], closure_effect)
        out[direct] = tool_effect + part.tool_jacobian[:, :, free] @ dq_free
    return out


def _tool_gains(matrices: np.ndarray, tool_free: np.ndarray, inverses: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """G = J_tool,free A^-1 (K, 6, rows) for square closure blocks A (K, rows, rows), and which poses may use it.

    A pose may when |A^-1|_F |A|_F <= LU_BOUND: a bound on A's condition
    number, so that no round-off of a (numerically) singular block is
    amplified; the others (and all poses when one block is exactly
    singular) are marked False.  ``inverses``: A^-1 when known (the closure
    solves', refined to round-off); else by one batched LAPACK inverse.
    """
    count = len(matrices)
    if inverses is None:
        try:
            inverses = np.linalg.inv(matrices)
        except np.linalg.LinAlgError:
            return np.zeros((count, 6, matrices.shape[1])), np.zeros(count, dtype=bool)
    norm_inverse = np.einsum("kij,kij->k", inverses, inverses)
    norm_matrix = np.einsum("kij,kij->k", matrices, matrices)
    return tool_free @ inverses, norm_inverse * norm_matrix <= LU_BOUND**2


def _folded_jacobians(mech: Mechanism, params: ParameterSet, delta: np.ndarray, kin: PoseKinematics, gains: np.ndarray) -> np.ndarray:
    """(K, 6, P) J = df/dp - G dc/dp with the maps folded first (see :func:`observation_jacobians`).

    The tool's direct effect and each closure's dc/dp are maps (6 x 6 after
    G) applied to the world twists of the parameter columns that move their
    bodies: the tool point's [I, -skew(p); 0, I], and per closure
    +G_c map1 (columns moving frame 1's body) and -G_c map2 (frame 2's).  All
    columns of one owner (a joint, a DH frame, a closure frame, the base, the
    tool) share their anchor and these memberships (:class:`_Owners`), so per
    owner the maps add up to one 6 x 6 matrix, times Ad(anchor_to_world),
    times its local twists (:func:`mc_pin.derivatives._local_twists`): three
    stacked products.
    """
    from .derivatives import TOOL, _local_twists

    count = len(kin.q)
    anchors, column_anchor, local = _local_twists(mech, params, delta)
    layout = _owners(mech, params)
    maps = np.stack([_tool_map(kin)] + [gain for pair in _closure_gains(mech.closures, kin, gains) for gain in pair], axis=1)
    per_owner = (layout.incidence @ maps.reshape(count, maps.shape[1], 36)).reshape(count, -1, 6, 6)
    # Anchor frames: the joints', then the tool's, then the world's (the base's anchor).
    njoints = kin.joint_rotation.shape[1]
    rows = [njoints + 1 if anchor is None else njoints if anchor == TOOL else anchor for anchor in anchors]
    rotations = np.concatenate([kin.joint_rotation, kin.tool_rotation[:, None], np.broadcast_to(np.eye(3), (count, 1, 3, 3))], axis=1)[:, rows]
    origins = np.concatenate([kin.joint_translation, kin.tool_translation[:, None], np.zeros((count, 1, 3))], axis=1)[:, rows]
    owner_anchor = column_anchor[layout.first]
    to_world = per_owner @ _actions(rotations, origins)[:, owner_anchor]
    # The tool frame's own errors seen at the tool point: [R 0; 0 R] exactly (no
    # lever arm), so that a rotation of the tool frame leaves the position rows
    # exactly 0 (unidentifiable from positions, as the identification must see).
    at_tool = np.flatnonzero([anchors[a] == TOOL for a in owner_anchor] & layout.tool_only)
    if at_tool.size:
        to_world[:, at_tool] = 0.0
        to_world[:, at_tool, :3, :3] = to_world[:, at_tool, 3:, 3:] = kin.tool_rotation[:, None]
    local_pad = np.concatenate([local, np.zeros((6, 1))], axis=1)[:, layout.padded].reshape(6, len(layout.first), -1).transpose(1, 0, 2)
    padded = to_world @ local_pad  # (K, owners, 6, width)
    out = padded.reshape(count, -1)[:, layout.gather]
    out[:, :, layout.untargeted] = 0.0
    for k, v in ((k, mech.actuated_v[index]) for k, index in params.offset_columns()):
        out[:, :, k] = kin.tool_jacobian[:, :, v] - np.einsum("kir,kr->ki", gains, kin.closure_jacobian[:, :, v])
    return out


@dataclass(frozen=True)
class _Owners:
    """The parameter columns grouped by owner, and which maps of :func:`_folded_jacobians` act on each group.

    Attributes:
        first: (owners,) first column of each owner (its anchor's column).
        padded: (owners * width,) each owner's columns padded with P (a zero column) to the widest owner.
        gather: (6, P) where entry (row, column) of the Jacobian is in the (owners, 6, width) products,
            flattened (``untargeted`` columns point at entry 0).
        untargeted: the columns of no owner (encoder offsets).
        incidence: (owners, 1 + 2 closures) +1/-1 where a map acts on the owner's columns, else 0:
            the tool point's map, then each closure's frame-1 (+) and frame-2 (-) map.
        tool_only: (owners,) whether only the tool point's map acts on the owner's columns.
    """

    first: np.ndarray
    padded: np.ndarray
    gather: np.ndarray
    untargeted: np.ndarray
    incidence: np.ndarray
    tool_only: np.ndarray


def _owners(mech: Mechanism, params: ParameterSet) -> _Owners:
    """The :class:`_Owners` of ``params`` on the topology of ``mech`` (cached: the same for every evaluation of a fit)."""
    tool_joint = mech.model.frames[mech.tool_frame].parentJoint
    key = tool_joint, tuple((closure.joint1, closure.joint2) for closure in mech.closures)
    cache = params.__dict__.setdefault("_batched_owners", {})
    if key in cache:
        return cache[key]
    owners = [columns for (kind, _), columns in params.owner_columns().items() if kind != "offset"]
    width = max((len(columns) for columns in owners), default=0)
    padded = np.array([columns[n] if n < len(columns) else len(params) for columns in owners for n in range(width)], dtype=int)
    masks = [(1.0, params.moves_body(tool_joint) | params.kind_mask("tool"))]
    for index, closure in enumerate(mech.closures):
        masks += [(1.0, params.moves_body(closure.joint1)), (-1.0, params.moves_body(closure.joint2) | params.kind_mask("frame2", index))]
    incidence = np.array([[sign * bool(mask[columns[0]]) for sign, mask in masks] for columns in owners]).reshape(len(owners), len(masks))
    gather = np.zeros((6, len(params)), dtype=int)
    for owner, columns in enumerate(owners):
        for slot, column in enumerate(columns):
            gather[:, column] = (owner * 6 + np.arange(6)) * width + slot
    layout = _Owners(
        first=np.array([columns[0] for columns in owners], dtype=int),
        padded=padded,
        gather=gather,
        untargeted=np.setdiff1d(np.arange(len(params)), [column for columns in owners for column in columns]),
        incidence=incidence,
        tool_only=(incidence[:, 0] == 1.0) & ~incidence[:, 1:].any(axis=1),
    )
    cache[key] = layout
    return layout


def _tool_map(kin: PoseKinematics) -> np.ndarray:
    """(K, 6, 6) [I, -skew(p); 0, I]: world twists (at the origin) seen at the tool point p."""
    out = np.zeros((len(kin.q), 6, 6))
    out[:, :3, :3] = out[:, 3:, 3:] = np.eye(3)
    out[:, :3, 3:] = _skews(-kin.tool_translation)
    return out


def _actions(rotations: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """(..., 6, 6) Ad(R, p) = [R, skew(p) R; 0, R] of stacked rotations (..., 3, 3) and origins (..., 3)."""
    out = np.zeros(rotations.shape[:-2] + (6, 6))
    out[..., :3, :3] = out[..., 3:, 3:] = rotations
    out[..., :3, 3:] = _skews(origins) @ rotations
    return out


def _closure_gains(closures: list[Closure], kin: PoseKinematics, gains: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per closure, G_c map1 and G_c map2 (K, 6, 6): G's block of its rows times its residual's change per
    world twist of frame 1's body and of frame 2's body.

    3d: map_i = R1^T [I, -skew(p_i)] (the residual R1^T (p2 - p1) at an
    assembled configuration), so G_c map_i = [B, -B skew(p_i)] with
    B = G_c R1^T: all 3d closures at once.  6d: map1 = map2 = [R12 0; 0 Jlog3(R12)] Ad(frame2_to_world)^-1
    (Jlog3 by Pinocchio, per pose).
    """
    starts = np.cumsum([0] + [closure.size for closure in closures])
    out: list = [None] * len(closures)
    point = [c for c, closure in enumerate(closures) if closure.kind == "3d"]
    if point:
        rot1, p1 = _frames_in_world(kin, [closures[c].joint1 for c in point], [closures[c].frame1_to_joint1 for c in point])
        _, p2 = _frames_in_world(kin, [closures[c].joint2 for c in point], [closures[c].frame2_to_joint2 for c in point])
        blocks = np.stack([gains[:, :, starts[c] : starts[c] + 3] for c in point], axis=1)  # (K, closures, 6, 3)
        b = blocks @ rot1.transpose(0, 1, 3, 2)
        gain1 = np.concatenate([b, b @ _skews(-p1)], axis=3)
        gain2 = np.concatenate([b, b @ _skews(-p2)], axis=3)
        for i, c in enumerate(point):
            out[c] = gain1[:, i], gain2[:, i]
    for c, closure in enumerate(closures):
        if closure.kind != "3d":
            rot1, p1 = _frames_in_world(kin, [closure.joint1], [closure.frame1_to_joint1])
            rot2, p2 = _frames_in_world(kin, [closure.joint2], [closure.frame2_to_joint2])
            maps = np.empty((len(kin.q), 6, 6))
            for k in range(len(kin.q)):
                frame2_to_world = pin.SE3(rot2[k, 0], p2[k, 0])
                c1_to_c2 = pin.SE3(rot1[k, 0], p1[k, 0]).inverse() * frame2_to_world
                world_to_frame2 = frame2_to_world.inverse().action
                maps[k, :3] = c1_to_c2.rotation @ world_to_frame2[:3]
                maps[k, 3:] = pin.Jlog3(c1_to_c2.rotation) @ world_to_frame2[3:]
            gain = gains[:, :, starts[c] : starts[c + 1]] @ maps
            out[c] = gain, gain
    return out


def _frames_in_world(kin: PoseKinematics, joints: list[int], frames_to_joints: list[pin.SE3]) -> tuple[np.ndarray, np.ndarray]:
    """(K, F, 3, 3) rotations and (K, F, 3) origins of F frames, each fixed on its joint, at every pose."""
    rotation, origin = kin.joint_rotation[:, joints], kin.joint_translation[:, joints]
    local_rotation = np.array([frame.rotation for frame in frames_to_joints])
    local_origin = np.array([frame.translation for frame in frames_to_joints])
    return rotation @ local_rotation, origin + np.einsum("kfij,fj->kfi", rotation, local_origin)


def _skews(points: np.ndarray) -> np.ndarray:
    """(..., 3, 3) skew(p) (p x . as a matrix) of stacked points (..., 3)."""
    out = np.zeros(points.shape + (3,))
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -z, y, -x
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = z, -y, x
    return out


def _poses(kin: PoseKinematics, index: np.ndarray) -> PoseKinematics:
    """The kinematics of some of the poses (a boolean mask or row numbers)."""
    parts: dict[str, Any] = {}
    for name in PoseKinematics.__dataclass_fields__:
        value = getattr(kin, name)
        parts[name] = None if value is None else np.asarray(value)[index]
    return PoseKinematics(**parts)


def solution_inverses(mech: Mechanism, solutions: Sequence) -> list[np.ndarray | None] | None:
    """The closure inverses of g's solutions (:attr:`mc_pin.closure.Solution.inverse`) for :func:`pose_kinematics`,
    or None unless every one has an inverse over ``mech``'s non-actuated coordinates."""
    free = mech.nonactuated_v
    if not all(s.inverse is not None and s.free is not None and (s.free is free or np.array_equal(s.free, free)) for s in solutions):
        return None
    return [s.inverse for s in solutions]


def tool_pose_errors(kin: PoseKinematics, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(K, 6) [p - p*; log3(R R*^T)] of the tool poses against references (K, 3, 3), (K, 3)."""
    out = np.empty((len(kin.q), 6))
    out[:, :3] = kin.tool_translation - translations
    relative = kin.tool_rotation @ rotations.transpose(0, 2, 1)
    for k in range(len(out)):
        out[k, 3:] = pin.log3(relative[k])
    return out
