"""Observation Jacobians: how the tool pose error depends on the parameter errors.

One convention everywhere: the tool pose error is a twist at the tool point in
world axes, [linear; angular] (Pinocchio's LOCAL_WORLD_ALIGNED): e =
[p_actual - p_nominal; log3(R_actual R_nominal^T)] to first order, so
position-only data uses the first three rows.

Three of the four methods live here (the fourth, CasADi autodiff, in
:mod:`mc_pin.autodiff`):

- ``paper``: dg/dp from the Jacobians of the known inverse kinematics g^-1
  (eqs. 8-10), dg^-1/dj_v and dg^-1/dp obtained with the arm fixed; then the
  observation matrix of eqs. 31-33, J = [I, C, J_1..J_n, J_tool] with
  C = (df/dj_v)(dg/da) and J_i = (df/dj_v)(dg/dj_f_i) + df/dj_f_i, the direct
  terms built from the paper's H_i (eq. 20) for modified-DH parameters.
  Needs arm joints that are independent coordinates.
- ``pinocchio``: dq/dp by the implicit function theorem on the whole stacked
  closure residual, -(dc/dq_free)^+ dc/dp over every non-actuated coordinate,
  and the tool Jacobian by the chain rule with ``getFrameJacobian``.
- ``finite_diff``: central differences of the tool pose through the Newton
  solver g, on mechanisms rebuilt with ``ParameterSet.apply``.

Parameter effects.  Every geometric parameter moves a placement by a twist: a
joint placement P_j (bodies supported by joint j move by the world twist
Ad(oMi[parent] P_j) Jr(xi) e_k, Jr the right Jacobian of SE(3)'s exponential, ``pin.Jexp6``), a closure's frame 2, the
base (everything) or the tool frame.  A modified-DH parameter is a left twist
in the frame before the link (the columns of H_i, eq. 20).  An encoder offset
shifts its actuated coordinate.

The actuator vector given to these functions is the encoder *reading*; the
true actuator value is reading + offset.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .closure import RCOND, polish
from .exceptions import McPinError, NotIndependentError, ParameterError
from .mechanism import Mechanism
from .parameters import ParameterSet, mdh_placement

METHODS = ("paper", "pinocchio", "autodiff", "finite_diff")

#: Central-difference step (m or rad).  Truncation error O(h^2 f''') matters:
#: some columns (a wrist DH offset, 18 rad/m) curve strongly, and h = 1e-5
#: left 4e-7 relative error; round-off stays near 1e-9 because each perturbed
#: solve is polished to the closure's round-off.
FD_STEP = 1e-6


def observation_jacobian(
    mech: Mechanism,
    params: ParameterSet,
    a_v: np.ndarray,
    method: str = "pinocchio",
    delta: np.ndarray | None = None,
    guess: np.ndarray | None = None,
) -> np.ndarray:
    """d(tool pose error)/d(parameter errors) at actuator readings a_v.

    Args:
        mech: The mechanism at which to linearise: ``params.apply(delta)``, or
            the nominal one when ``delta`` is None.
        params: The parameters (defined on the nominal mechanism).
        a_v: Encoder readings, (m,) for one pose or (K, m) for K poses.
        method: ``paper``, ``pinocchio``, ``autodiff`` or ``finite_diff``.
        delta: Current parameter errors (None: zero).
        guess: Initial configuration for the first solve of g.

    Returns:
        6 x P for one pose, 6K x P for K poses (rows [dp; dtheta] per pose).
    """
    if method not in METHODS:
        raise ParameterError(method, "unknown Jacobian method", "one of " + ", ".join(METHODS))
    delta = np.zeros(len(params)) if delta is None else np.asarray(delta, dtype=float)
    readings = np.atleast_2d(np.asarray(a_v, dtype=float))
    if not np.all(np.isfinite(readings)):
        from .exceptions import NonFiniteInputError

        raise NonFiniteInputError(mech.source, "a_v has NaN or infinite values")
    if method == "autodiff":
        from .autodiff import observation_jacobian as autodiff_jacobian

        blocks = autodiff_jacobian(mech, params, readings, delta)
    elif method == "finite_diff":
        blocks = _finite_diff(mech, params, readings, delta, guess)
    else:
        if method == "paper" and not mech.independent:
            raise NotIndependentError(
                mech.source, "the paper's method needs arm joints that are independent coordinates", "use method pinocchio"
            )
        solutions = _solutions(mech, readings, guess)
        if method == "paper":
            blocks = [Linearization(mech, params, delta, s.q).paper() for s in solutions]
        else:  # stacked over poses, the closure Jacobians of the solves reused
            blocks = list(stacked_jacobians(mech, params, delta, solutions))
    return np.vstack(blocks) if np.asarray(a_v).ndim == 2 else blocks[0]


def _solutions(mech: Mechanism, readings: np.ndarray, guess: np.ndarray | None) -> list:
    """The closure solutions of g at K poses of readings (K, m): the first from ``guess``, every other from home.

    Never from the previous pose (poses in random order are no path: a warm
    start a few tenths of a radian away can change the assembly branch).

    Raises:
        KinematicsError: the first pose that cannot be assembled.
    """
    wheres = [f"pose {k}" for k in range(len(readings))]
    guesses = [guess] + [None] * (len(readings) - 1)
    solutions, errors = mech.solver.solutions_from_actuators(readings + mech.offsets, guesses, wheres, first_error=True, keep_inverses=True)
    if errors:
        raise errors[min(errors)]
    return solutions


def stacked_jacobians(mech: Mechanism, params: ParameterSet, delta: np.ndarray, solutions: list) -> np.ndarray:
    """(K, 6, P) ``pinocchio``-method Jacobians at K closure solutions, in chunks of poses (:mod:`mc_pin.batched`)."""
    from . import batched

    out = np.empty((len(solutions), 6, len(params)))
    for start in range(0, len(solutions), batched.CHUNK):
        chunk = solutions[start : start + batched.CHUNK]
        kin = batched.pose_kinematics(mech, [s.q for s in chunk], [s.jacobian for s in chunk], batched.solution_inverses(mech, chunk))
        out[start : start + len(chunk)] = batched.observation_jacobians(mech, params, delta, kin)
    return out


class Linearization:
    """Everything the analytic methods need at one assembled configuration q."""

    def __init__(self, mech: Mechanism, params: ParameterSet, delta: np.ndarray, q: np.ndarray) -> None:
        self.mech, self.params, self.q = mech, params, q
        model = mech.model
        data = mech.linearization_data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self.data = data
        _, self.closure_jacobian = mech.system.residual_and_jacobian(q)
        self.tool_jacobian = pin.getFrameJacobian(model, data, mech.tool_frame, pin.LOCAL_WORLD_ALIGNED)
        self.tool_to_world = data.oMf[mech.tool_frame].copy()
        self.world_twists = self._world_twists(delta)
        self.closure_effect, self.tool_effect = self._effects()

    # ----------------------------------------------------------------- methods

    def pinocchio(self) -> np.ndarray:
        """Implicit function theorem on the full closure residual (6 x P)."""
        mech = self.mech
        free = mech.nonactuated_v
        if self.closure_jacobian.shape[0]:
            dq_free = -np.linalg.lstsq(self.closure_jacobian[:, free], self.closure_effect, rcond=RCOND)[0]
        else:
            dq_free = np.zeros((free.size, len(self.params)))
        return self.tool_effect + self.tool_jacobian[:, free] @ dq_free

    def paper(self) -> np.ndarray:
        """Eqs. 8-10 and 31-33: J = [I, C, J_1..J_n, J_tool] (6 x P)."""
        derivatives = self.inverse_kinematics_derivatives()
        dginv_djv = derivatives["dginv_djv"]
        dg_da_v = np.linalg.inv(dginv_djv)  # eq. 8
        dg_dp = -dg_da_v @ derivatives["dginv_dp"]  # eqs. 9 and 10
        for k, p in enumerate(self.params.parameters):
            if p.kind == "offset":
                dg_dp[:, k] = dg_da_v[:, p.index]  # a_v columns: eq. 8
        df_djv = self.tool_jacobian[:, self.mech.arm_v]
        columns = np.zeros((6, len(self.params)))
        for k, p in enumerate(self.params.parameters):
            if p.group in ("a_v", "a_f"):  # C = (df/dj_v)(dg/da)
                columns[:, k] = df_djv @ dg_dp[:, k]
            elif p.group == "j_f":  # J_i = (df/dj_v)(dg/dj_f_i) + df/dj_f_i
                columns[:, k] = df_djv @ dg_dp[:, k] + self.tool_effect[:, k]
            else:  # base (I at the world origin) and tool (^{-1}_n J)
                columns[:, k] = self.tool_effect[:, k]
        return columns

    def inverse_kinematics_derivatives(self) -> dict[str, np.ndarray]:
        """dg^-1/dj_v (m x n) and dg^-1/dp (m x P, the a_f and j_f columns; 0 for offsets).

        With the arm coordinates fixed, the leg coordinates follow from the
        closures: dq_legs = -(dc/dq_legs)^+ (dc/dq_arm dj_v + dc/dp dp); the
        actuator rows of that are g^-1's derivatives.
        """
        mech = self.mech
        nonarm = mech.nonarm_v
        dq = -np.linalg.lstsq(self.closure_jacobian[:, nonarm], self.closure_effect, rcond=RCOND)[0]
        dginv_dp = np.zeros((mech.n_actuated, len(self.params)))
        for row in range(mech.n_actuated):
            if mech.actuated_in_nonarm[row] >= 0:
                dginv_dp[row] = dq[mech.actuated_in_nonarm[row]]
        for k, p in enumerate(self.params.parameters):
            if p.kind == "offset":
                dginv_dp[:, k] = 0.0
        return {"dginv_djv": mech.inverse_jacobian(self.closure_jacobian), "dginv_dp": dginv_dp}

    # ------------------------------------------------------ parameter effects

    def _world_twists(self, delta: np.ndarray) -> np.ndarray:
        """World twist (at the world origin, [v; w]) moved by a unit change of each parameter.

        Per owner (a joint, a closure frame, the base, the tool): the world
        placement of the perturbed frame at this pose, times its local twists
        (``_local_twists``, the same at every pose).
        """
        data, tool_frame = self.data, self.mech.tool_frame
        anchors, column_anchor, local = _local_twists(self.mech, self.params, delta)
        actions = np.empty((len(anchors), 6, 6))
        for k, anchor in enumerate(anchors):
            if anchor is None:  # the base: already in the world
                actions[k] = np.eye(6)
            else:
                actions[k] = (data.oMf[tool_frame] if anchor == TOOL else data.oMi[anchor]).action
        # column c: Ad(anchor of c) @ local[:, c]; offsets have zero columns
        return np.einsum("cij,jc->ic", actions[column_anchor], local)

    def _effects(self) -> tuple[np.ndarray, np.ndarray]:
        """Direct (legs and arm held) change of the closure residual and of the tool pose."""
        mech, data, params = self.mech, self.data, self.params
        twists = self.world_twists
        offsets = [(k, mech.actuated_v[index]) for k, index in params.offset_columns()]
        closure_effect = np.zeros((mech.system.size, len(params)))
        row = 0
        for index, closure in enumerate(mech.closures):
            frame1_to_world = data.oMi[closure.joint1] * closure.frame1_to_joint1
            frame2_to_world = data.oMi[closure.joint2] * closure.frame2_to_joint2
            if closure.kind == "3d":
                rotation_t = frame1_to_world.rotation.T
                map1 = rotation_t @ _point_map(frame1_to_world.translation)
                map2 = rotation_t @ _point_map(frame2_to_world.translation)
            else:
                c1_to_c2 = frame1_to_world.inverse() * frame2_to_world
                body = np.zeros((6, 6))
                body[:3, :3] = c1_to_c2.rotation
                body[3:, 3:] = pin.Jlog3(c1_to_c2.rotation)
                map1 = map2 = body @ frame2_to_world.inverse().action
            moves1 = params.moves_body(closure.joint1)
            moves2 = params.moves_body(closure.joint2) | params.kind_mask("frame2", index)
            rows = slice(row, row + closure.size)
            closure_effect[rows] = map2 @ (twists * moves2) - map1 @ (twists * moves1)
            for k, v in offsets:
                closure_effect[rows, k] = self.closure_jacobian[rows, v]
            row += closure.size
        tool_joint = mech.model.frames[mech.tool_frame].parentJoint
        moves_tool = params.moves_body(tool_joint) | params.kind_mask("tool")
        tool_effect = tool_point_map(self.tool_to_world.translation) @ (twists * moves_tool)
        for k, v in offsets:
            tool_effect[:, k] = self.tool_jacobian[:, v]
        return closure_effect, tool_effect


#: Anchor of the tool frame's own errors in ``_local_twists``.
TOOL = -1


def _local_twists(mech: Mechanism, params: ParameterSet, delta: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
    """The parameters' twists in their anchors' frames, the same at every pose; cached per delta.

    Returns the anchors, each column's anchor index, and the 6 x P local
    twists: the world twist of column c at a pose is Ad(anchor_to_world) times
    column c.  An anchor is a joint id (its ``oMi``), ``TOOL`` (the tool frame)
    or None (the world); offset columns are zero (they move a coordinate).

    - joint: Ad(P_j) Jexp6(xi), P_j the perturbed placement in the parent joint
      (the right Jacobian of P_N exp6(xi)), anchored at the parent joint;
    - dh: Ad(P_j MDH(values)^-1) H_i, the paper's H_i (eq. 20) in the frame
      before the link, anchored at the parent joint;
    - frame2: Ad(frame 2 in its joint) Jexp6(xi), anchored at that joint;
    - base: Ad(exp6(xi)) Jexp6(xi), in the world;
    - tool: Jexp6(xi), anchored at the tool frame.
    """
    cache = params.__dict__.setdefault("_local_twists", {})
    key = (id(mech), np.asarray(delta, dtype=float).tobytes())
    if key in cache:
        return cache[key]
    model = mech.model
    owners = params.errors_by_owner(delta)
    anchors: list = []
    column_anchor = np.zeros(len(params), dtype=int)
    local = np.zeros((6, len(params)))
    for (kind, index), columns in params.owner_columns().items():
        if kind == "offset":
            continue
        axes = [params.parameters[k].axis for k in columns]
        if kind == "dh":
            values = params.dh_frames[index].values + owners[(kind, index)]
            # The frame before the link, from the actual placement (a base
            # error left-multiplies the placements of the root's joints).
            before_link = model.jointPlacements[index] * mdh_placement(*values).inverse()
            anchor, twists = int(model.parents[index]), before_link.action @ dh_error_twists(*values)[:, axes]
        else:
            xi = owners[(kind, index)]
            jexp = pin.Jexp6(pin.Motion(xi))[:, axes]
            if kind == "joint":
                anchor, twists = int(model.parents[index]), model.jointPlacements[index].action @ jexp
            elif kind == "frame2":
                closure = mech.closures[index]
                anchor, twists = closure.joint2, closure.frame2_to_joint2.action @ jexp
            elif kind == "base":
                anchor, twists = None, pin.exp6(xi).action @ jexp
            else:
                anchor, twists = TOOL, jexp
        if anchor not in anchors:
            anchors.append(anchor)
        column_anchor[columns] = anchors.index(anchor)
        local[:, columns] = twists
    entry = (anchors or [None], column_anchor, local)
    if len(cache) > 8:
        cache.clear()
    cache[key] = entry
    return entry  # not cache[key]: another thread may clear the cache meanwhile


def dh_error_twists(alpha: float, a: float, theta: float, d: float, beta: float = 0.0) -> np.ndarray:
    """The paper's H_i (eq. 20), columns reordered to (alpha, a, theta, d), and Hayati's beta.

    Left twists [dx dy dz; deltax deltay deltaz] in the frame before the link
    (frame i-1) produced by unit errors of alpha_{i-1}, a_{i-1}, theta_i, d_i
    and beta_i, for the link Rx(alpha) Tx(a) Ry(beta) Rz(theta) Tz(d).
    """
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    point = np.array([a, 0.0, 0.0])  # where the axes after Tx(a) pass
    y_axis = np.array([0.0, ca, sa])  # beta: rotation about Rx(alpha) y
    z_axis = np.array([sb, -sa * cb, ca * cb])  # z_i: Rx(alpha) Ry(beta) z
    h = np.zeros((6, 5))
    h[3, 0] = 1.0  # alpha: rotation about x_{i-1}
    h[0, 1] = 1.0  # a: translation along x_{i-1}
    h[:3, 2], h[3:, 2] = np.cross(point, z_axis), z_axis  # theta: rotation about z_i through (a, 0, 0)
    h[:3, 3] = z_axis  # d: translation along z_i
    h[:3, 4], h[3:, 4] = np.cross(point, y_axis), y_axis  # beta
    return h


def tool_point_map(point: np.ndarray) -> np.ndarray:
    """[I, -skew(p); 0, I]: a world twist at the origin seen at point p (6 x 6)."""
    out = np.eye(6)
    out[:3, 3:] = -pin.skew(point)
    return out


def _point_map(point: np.ndarray) -> np.ndarray:
    """Velocity of a point p under a world twist [v; w]: [I, -skew(p)] (3 x 6)."""
    return tool_point_map(point)[:3]


def pose_error(actual: pin.SE3, reference: pin.SE3) -> np.ndarray:
    """[p_a - p_r; log3(R_a R_r^T)]: the tool pose error at the tool point, world axes (m, rad)."""
    return np.concatenate([actual.translation - reference.translation, pin.log3(actual.rotation @ reference.rotation.T)])


def _finite_diff(
    mech: Mechanism, params: ParameterSet, readings: np.ndarray, delta: np.ndarray, guess: np.ndarray | None
) -> list[np.ndarray]:
    """Central differences of the tool pose through g (6 x P per pose)."""
    base_q = [solution.q for solution in _solutions(mech, readings, guess)]
    blocks = [np.zeros((6, len(params))) for _ in readings]
    for k in range(len(params)):
        step = np.zeros(len(params))
        step[k] = FD_STEP
        poses = []
        for sign in (1.0, -1.0):
            perturbed = params.apply(delta + sign * step)
            poses.append(
                [
                    perturbed.tool_pose_at(
                        polish(
                            perturbed.system,
                            perturbed.configuration_from_actuators(r + perturbed.offsets, q0, where=f"pose {i}"),
                            perturbed.nonactuated_v,
                        )
                    )
                    for i, (r, q0) in enumerate(zip(readings, base_q))
                ]
            )
        for i in range(len(readings)):
            blocks[i][:, k] = pose_error(poses[0][i], poses[1][i]) / (2 * FD_STEP)
    return blocks


#: The parameter error (m or rad, ten times the manufacturing errors simulate draws) that may open the loops
#: by no more than their bound (mc_pin.closure.ClosureSystem.bounds) for the parameter to be calibrated (closable).
CLOSABLE_PROBE = 1e-2


def closable(params: ParameterSet, q: np.ndarray | None = None, tol: float = 1e-9) -> tuple[ParameterSet, list[str]]:
    """The parameters whose errors the loops can absorb, and the names of the others.

    A loop whose closure rows are consistently redundant (a planar loop closed
    in 6d, or in 3d with its axes written parallel to 6 digits only) cannot be
    assembled once an error moves it out of its plane: the error's effect on
    the closure residual has a component outside the range of the closure
    Jacobian (to the loops' precision, :func:`mc_pin.closure.precision_null_space`).  Such parameters are left out of calibration (a
    real linkage absorbs them in joint play); they would make g undefined.
    """
    mech = params.mech
    lin = Linearization(mech, params, np.zeros(len(params)), mech.q_home if q is None else q)
    if not lin.closure_jacobian.shape[0]:
        return params, []
    # Rows in units of their bounds: a direction the loops close only to the file's precision (an axis written
    # to 6 digits) is no direction of the range (mc_pin.closure.precision_null_space).
    bounds = mech.system.bounds[:, None]
    jacobian, effect = lin.closure_jacobian / bounds, lin.closure_effect / bounds
    u, s, _ = np.linalg.svd(jacobian, full_matrices=False)
    basis = u[:, s > max(s[0] * 1e-10, 1.0)]
    outside = np.linalg.norm(effect - basis @ (basis.T @ effect), axis=0)
    # Left out: the part the loops cannot take up is not round-off, and an error of CLOSABLE_PROBE opens the
    # loops by more than they are closed to (rows in units of their bounds: 1).
    bad = (outside > tol * (1.0 + np.linalg.norm(effect, axis=0))) & (outside * CLOSABLE_PROBE > 1.0)
    if basis.shape[1] < jacobian.shape[0] or jacobian.shape[1] - basis.shape[1] > mech.mobility:
        # Redundant rows or idle passive motions: an error can also change
        # their structure (a closure frame moved off its revolute axis turns
        # the idle pair into a swinging link).  Check each parameter by
        # rebuilding the mechanism with a small error.
        for k in np.flatnonzero(~bad):
            step = np.zeros(len(params))
            step[k] = 1e-4  # the size of a real manufacturing error
            try:
                params.apply(step)
            except McPinError:
                bad[k] = True
    keep = [k for k in range(len(params)) if not bad[k]]
    return params.subset(keep), [params.names[k] for k in range(len(params)) if bad[k]]
