"""Kinematics and observation Jacobians of many poses at once.

Pinocchio is called once per pose where it must be (one
``computeJointJacobians`` at each assembled configuration, the tool frame's
placement and Jacobian); everything after that is stacked over poses in numpy:
the parameters' world twists, their direct effects on the closure residual and
on the tool pose, the implicit function theorem (one batched inverse for all
poses) and the chain rule.  The result equals
:meth:`mc_pin.derivatives.Linearization.pinocchio` pose by pose (to round-off).

The closure Jacobian at each configuration is not recomputed: it is the one
the closure solve of g ended with (:attr:`mc_pin.closure.Solution.jacobian`).

Conventions are those of :mod:`mc_pin.derivatives`: tool pose errors are
twists at the tool point in world axes, [linear; angular] (m, rad).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .closure import RCOND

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
    """

    q: np.ndarray
    closure_jacobian: np.ndarray
    joint_rotation: np.ndarray
    joint_translation: np.ndarray
    tool_rotation: np.ndarray
    tool_translation: np.ndarray
    tool_jacobian: np.ndarray


def pose_kinematics(
    mech: Mechanism, configurations: Sequence[np.ndarray] | np.ndarray, closure_jacobians: list[np.ndarray] | None = None
) -> PoseKinematics:
    """Pinocchio's placements and Jacobians at K configurations (one pass per pose, this thread's scratch data).

    ``closure_jacobians``: the closure Jacobians at these configurations when
    known (from the solves that assembled them); computed otherwise.
    """
    model, tool_frame = mech.model, mech.tool_frame
    data = mech.linearization_data  # this thread's scratch data (threads share nothing)
    configurations = np.asarray(configurations, dtype=float).reshape(-1, model.nq)
    count, njoints = len(configurations), model.njoints
    tool = np.empty((count, 4, 4))
    tool_jacobian = np.empty((count, 6, model.nv))
    # References into data.oMi (updated by each computeJointJacobians): one
    # list for all poses, their matrices gathered in one concatenate.
    placements, joint_frames = data.oMi.tolist(), []
    compute, update, frame_jacobian, world = pin.computeJointJacobians, pin.updateFramePlacement, pin.getFrameJacobian, pin.LOCAL_WORLD_ALIGNED
    for k, q in enumerate(configurations):
        compute(model, data, q)
        tool[k] = update(model, data, tool_frame).homogeneous
        tool_jacobian[k] = frame_jacobian(model, data, tool_frame, world)
        joint_frames += [placement.homogeneous for placement in placements]
    homogeneous = np.concatenate(joint_frames).reshape(count, njoints, 4, 4) if count else np.empty((0, njoints, 4, 4))
    if closure_jacobians is None:
        closure = np.array([mech.system.residual_and_jacobian(q)[1] for q in configurations]).reshape(count, mech.system.size, model.nv)
    else:
        closure = np.asarray(closure_jacobians, dtype=float).reshape(count, mech.system.size, model.nv)
    return PoseKinematics(
        configurations,
        closure,
        homogeneous[:, :, :3, :3],
        homogeneous[:, :, :3, 3],
        tool[:, :3, :3],
        tool[:, :3, 3],
        tool_jacobian,
    )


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
    """
    twists = world_twists(mech, params, delta, kin)
    closure_effect, tool_effect = direct_effects(mech, params, kin, twists)
    free = mech.nonactuated_v
    if not mech.system.size:
        return tool_effect
    dq_free = -implicit_solve(kin.closure_jacobian[:, :, free], closure_effect)
    return tool_effect + kin.tool_jacobian[:, :, free] @ dq_free


def tool_pose_errors(kin: PoseKinematics, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(K, 6) [p - p*; log3(R R*^T)] of the tool poses against references (K, 3, 3), (K, 3)."""
    out = np.empty((len(kin.q), 6))
    out[:, :3] = kin.tool_translation - translations
    relative = kin.tool_rotation @ rotations.transpose(0, 2, 1)
    for k in range(len(out)):
        out[k, 3:] = pin.log3(relative[k])
    return out
