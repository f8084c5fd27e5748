"""Observation Jacobians by automatic differentiation (CasADi): the fourth method.

The kinematics are re-implemented symbolically by walking the Pinocchio model
(``pinocchio.casadi`` is not in the pip wheel): for every joint its placement
``model.jointPlacements[j]``, its parent and its motion (revolute or prismatic
about the axis of its motion subspace, continuous, spherical, free-flyer), the
tool frame ``model.frames[mech.tool_frame]`` and the closures (``3d``:
R1^T (p2 - p1); ``6d``: [p12; log3(R12)] with c1Mc2 = (R12, p12), the residual
of :mod:`mc_pin.closure`).

The parameter errors are CasADi symbols that enter the placements of the
*nominal* mechanism ``params.mech`` exactly as :meth:`ParameterSet.apply` does:
first the modified-DH joints, P_j = prefix * MDH(values + errors); then the
right-multiplied 6D errors (joint placements P_j exp6(xi), closure frames 2,
the tool frame); the base error exp6(xi) left-multiplies every joint attached
to the root and every closure frame on the root; encoder offsets add to the
readings (true actuator = reading + nominal offset + offset error).  Everything
is evaluated at the current errors ``delta``.

g (actuators -> every other coordinate) is ``casadi.rootfinder`` on the closure
residual: unknowns the non-actuated coordinates, inputs the parameter errors,
the readings and the reference configuration.  Its derivative w.r.t. the
parameters is CasADi's own differentiation of the implicit function;
``casadi.jacobian`` of the tool pose composed with the root-finder output gives
the observation Jacobian.  The Newton iterations start from Pinocchio's
solution (``mech.configuration_from_actuators``), so they stop at once.

Conventions, as :mod:`mc_pin.derivatives`: rows [dp; dtheta] at the tool point
in world axes.  The rotation rows are the derivative of log3(R(p) R0^T) at
p = delta, R0 = R(delta): the world rotation vector, vee(dR R0^T).

Coordinates (charts).  Each joint gets as many unknowns as it has velocity
coordinates, in Pinocchio's velocity order, so that the columns of the closure
Jacobian are Pinocchio's: a one-degree-of-freedom joint its value (the angle of
a continuous joint, whose configuration is (cos, sin)); a spherical ZYX joint
its three angles; a spherical joint R = R0 exp3(v) and a free-flyer
M = M0 exp6(v), with v = 0 at the reference configuration (Pinocchio's
``integrate``), the reference being an input.  Other joint types (planar,
translation, helical, universal, composite) raise KinematicsError when they
lie on the path to the tool or to a closure frame.  A mimic joint has no
unknown: it turns by multiplier * (its leader's unknown) + offset
(:mod:`mc_pin.mimic`), so CasADi's chain rule carries the multiplier.

Square subsystem.  ``rootfinder`` needs as many equations as unknowns.  At each
pose the numeric closure Jacobian over the non-actuated coordinates is reduced
by column-pivoted QR: its independent rows (QR of its transpose) and, among
those rows, its independent columns.  The other rows are dropped (they are
identically zero on the solution set: the z, rx, ry rows of a planar loop
closed in 6d) and the other non-actuated coordinates are held at their
Pinocchio values (idle passive motions, such as the spin of a spherical joint
about its leg or the revolute pair at the 5-bar's 6d closure, and joints on no
loop).  The tool derivative is the one of the minimum-norm solution of the
``pinocchio`` method: the held coordinates move neither the arm nor the tool.
Parameters whose errors break a planar loop out of its plane (the 5-bar's
z, rx, ry) cannot be closed to first order; there the dropped rows of the
closure Jacobian are zero, so the ``pinocchio`` method's least squares also
solves only the in-plane rows and the two methods still agree (both ignore the
out-of-plane residual).  Had the dropped rows been nonzero combinations of the
kept ones, least squares would compromise where this method ignores them.

The CasADi functions are built once per ParameterSet (cached on it, weakly:
the linearisation mechanism ``params.apply(delta)`` changes at every
iteration of an estimation, the symbolic model does not) and once more per
distinct row/column selection; poses sharing a selection are evaluated in one
mapped call.  A pose takes a selection already built when it serves there
(same rank, a block about as well conditioned as the pose's own): the
pivoted QR picks other but equivalent rows and columns from pose to pose
(on two legs closed by 6d loops, a new one at every pose), and each new root-finder costs 0.1-0.3 s
of CasADi graph work against well under a millisecond per evaluation.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import cast

import numpy as np
import pinocchio as pin

from .closure import RCOND, RESIDUAL_TOLERANCE
from .exceptions import ConvergenceError, KinematicsError, ParameterError
from .mechanism import Mechanism
from .mimic import MimicMotion, is_mimic, mimic_motion
from .parameters import AXES_DH, ParameterSet

#: The pivoted QR that picks the square subsystem keeps pivots above
#: closure.RCOND times the largest (the ``pinocchio`` method's least squares');
#: the root-finder's Newton stops at closure.RESIDUAL_TOLERANCE.

#: A root-finder built for one pose's row/column selection serves another pose when its square
#: block of that pose's closure Jacobian is conditioned at most this many times worse than the
#: block of the pose's own selection (:meth:`SymbolicMechanism.reused_selection`).
REUSE_CONDITION = 10.0

#: Largest closure residual accepted after the root-finder (its Newton may stop
#: on a step-size test just above RESIDUAL_TOLERANCE; m and rad).
CONVERGED = 1e-10

_CASADI = None


def casadi():
    """The ``casadi`` module, imported on first use (0.1 s)."""
    global _CASADI
    if _CASADI is None:
        import casadi as module

        _CASADI = module
    return _CASADI


# ---------------------------------------------------------------- public API


def observation_jacobian(mech: Mechanism, params: ParameterSet, readings: np.ndarray, delta: np.ndarray) -> list[np.ndarray]:
    """d(tool pose error)/d(parameter errors) by CasADi, one 6 x P block per row of ``readings``.

    Args:
        mech: The mechanism at which to linearise, ``params.apply(delta)``;
            only used for Pinocchio's solution of g (the root-finder's guess).
        params: The parameters (defined on the nominal mechanism ``params.mech``).
        readings: (K, m) encoder readings; true actuators = reading + offsets.
        delta: Current parameter errors (P,).

    Raises:
        KinematicsError: a joint type the symbolic kinematics do not support,
            or ``mech`` is not a version of ``params.mech``.
        ConvergenceError: the closures cannot be solved at a pose.
    """
    symbolic = symbolic_mechanism(params)
    delta = np.asarray(delta, dtype=float).reshape(-1)
    if delta.size != len(params):
        raise ParameterError("delta", f"expected {len(params)} values, got {delta.size}")
    readings = np.atleast_2d(np.asarray(readings, dtype=float))
    symbolic.check_compatible(mech)
    configurations = mech.configurations_from_readings(readings, [f"pose {k}" for k in range(len(readings))])
    return symbolic.jacobians(delta, readings, configurations)


def symbolic_mechanism(params: ParameterSet) -> SymbolicMechanism:
    """The cached symbolic model of a parameter set (built on first use, ~tens of ms)."""
    symbolic = _CACHE.get(params)
    if symbolic is None or symbolic.names != params.names or symbolic.nominal is not params.mech:
        symbolic = SymbolicMechanism(params)
        _CACHE[params] = symbolic
    return symbolic


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


# ----------------------------------------------------------- SE3 in CasADi


def _constant(placement: pin.SE3):
    cs = casadi()
    return cs.SX(placement.rotation), cs.SX(placement.translation)


def _compose(a, b):
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _skew(w):
    cs = casadi()
    return cs.vertcat(
        cs.horzcat(0, -w[2], w[1]),
        cs.horzcat(w[2], 0, -w[0]),
        cs.horzcat(-w[1], w[0], 0),
    )


def _series(t, coefficients):
    """sum_k c_k t^k by Horner."""
    out = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        out = c + t * out
    return out


#: Below this theta^2 the exp coefficients use their Taylor series (to theta^10:
#: truncation < 1e-22), above it the closed forms (no cancellation left).
_EXP_SERIES = 1e-2
_A = [(-1) ** k / math.factorial(2 * k + 1) for k in range(6)]  # sin(t)/t
_B = [(-1) ** k / math.factorial(2 * k + 2) for k in range(6)]  # (1 - cos t)/t^2
_C = [(-1) ** k / math.factorial(2 * k + 3) for k in range(6)]  # (t - sin t)/t^3


def _exp_coefficients(w):
    """a = sin/th, b = (1-cos)/th^2, c = (th-sin)/th^3 of th = |w|, smooth through 0."""
    cs = casadi()
    t = cs.dot(w, w)
    small = t < _EXP_SERIES
    safe = cs.if_else(small, 1.0, t)  # keeps the closed forms (and their derivatives) finite at 0
    theta = cs.sqrt(safe)
    sin = cs.sin(theta)
    half = cs.sin(0.5 * theta)
    a = cs.if_else(small, _series(t, _A), sin / theta)
    b = cs.if_else(small, _series(t, _B), 2.0 * half * half / safe)
    c = cs.if_else(small, _series(t, _C), (theta - sin) / (theta * safe))
    return a, b, c


def _exp3_expression(w):
    cs = casadi()
    a, b, _ = _exp_coefficients(w)
    k = _skew(w)
    return cs.SX.eye(3) + a * k + b * (k @ k)


def _exp6_expression(xi):
    """Pinocchio's exp6 of [v; w]: (exp3(w), V(w) v)."""
    cs = casadi()
    v, w = xi[:3], xi[3:]
    a, b, c = _exp_coefficients(w)
    k = _skew(w)
    k2 = k @ k
    rotation = cs.SX.eye(3) + a * k + b * k2
    translation = v + b * (k @ v) + c * (k2 @ v)
    return rotation, translation


#: Below this sin^2(theta), log3 uses the series of asin(s)/s (to s^10).
_LOG_SERIES = 1e-4
_ASIN = [math.factorial(2 * k) / (4**k * math.factorial(k) ** 2 * (2 * k + 1)) for k in range(6)]


def _log3_expression(r):
    """Rotation vector of R, smooth through the identity (valid below 180 deg)."""
    cs = casadi()
    w = 0.5 * cs.vertcat(r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1])  # sin(th) u
    s2 = cs.dot(w, w)
    cos = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)
    small = cs.logic_and(s2 < _LOG_SERIES, cos > 0)
    safe = cs.if_else(small, 1.0, cs.fmax(s2, 1e-300))
    sin = cs.sqrt(safe)
    factor = cs.if_else(small, _series(s2, _ASIN), cs.atan2(sin, cos) / sin)
    return factor * w


def _axis_rotation(axis: np.ndarray, angle):
    """Rotation by ``angle`` about a unit axis (exact cos/sin; the elementary axes stay sparse)."""
    cs = casadi()
    c, s = cs.cos(angle), cs.sin(angle)
    k = cs.SX(_skew_np(axis))
    return cs.SX.eye(3) + s * k + (1.0 - c) * (k @ k)


def _skew_np(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _quaternion_rotation(q):
    """Rotation of a unit quaternion in Pinocchio's order (x, y, z, w)."""
    cs = casadi()
    x, y, z, w = q[0], q[1], q[2], q[3]
    return cs.vertcat(
        cs.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        cs.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        cs.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def _mdh(alpha, a, theta, d, beta=0.0):
    """Craig's modified DH with Hayati's beta, Rx(alpha) Tx(a) Ry(beta) Rz(theta) Tz(d), as :func:`parameters.mdh_placement`."""
    cs = casadi()
    ca, sa, ct, st = cs.cos(alpha), cs.sin(alpha), cs.cos(theta), cs.sin(theta)
    cb, sb = cs.cos(beta), cs.sin(beta)
    rx = cs.vertcat(cs.horzcat(1.0, 0.0, 0.0), cs.horzcat(0.0, ca, -sa), cs.horzcat(0.0, sa, ca))
    ry = cs.vertcat(cs.horzcat(cb, 0.0, sb), cs.horzcat(0.0, 1.0, 0.0), cs.horzcat(-sb, 0.0, cb))
    rz = cs.vertcat(cs.horzcat(ct, -st, 0.0), cs.horzcat(st, ct, 0.0), cs.horzcat(0.0, 0.0, 1.0))
    rotation = cs.mtimes(cs.mtimes(rx, ry), rz)
    return rotation, cs.vertcat(a, 0.0, 0.0) + rotation[:, 2] * d


_FUNCTIONS: dict = {}


def _function(name: str, shapes: list[tuple[int, int]], expression):
    """``expression`` as a CasADi SX function, built once.

    Calling it on SX arguments inlines it (one call instead of hundreds of
    Python-level operations); on MX arguments it is a call node.
    """
    function = _FUNCTIONS.get(name)
    if function is None:
        cs = casadi()
        arguments = [cs.SX.sym(f"x{k}", *shape) for k, shape in enumerate(shapes)]
        outputs = expression(*arguments)
        function = cs.Function(name, arguments, list(outputs) if isinstance(outputs, tuple) else [outputs])
        _FUNCTIONS[name] = function
    return function


def _exp3(w):
    """exp3 of a rotation vector (3x1 SX)."""
    return _function("exp3", [(3, 1)], _exp3_expression)(w)


def _exp6(xi):
    """Pinocchio's exp6 of [v; w] (6x1 SX): (R, p)."""
    return tuple(_function("exp6", [(6, 1)], _exp6_expression)(xi))


def _log3(r):
    """Rotation vector of R (3x3 SX or MX), smooth through the identity."""
    return _function("log3", [(3, 3)], _log3_expression)(r)


def _tool_error(pose):
    """[p; log3(R R0^T)] with R0 = R held constant (``stop_diff``): its derivative is the world twist at the tool point."""
    cs = casadi()
    rotation = cs.reshape(pose[3:], 3, 3)
    reference = cs.stop_diff(rotation, 1)
    return cs.vertcat(pose[:3], _log3(rotation @ reference.T))


# ---------------------------------------------------------- the symbolic model


@dataclass(frozen=True)
class _Chart:
    """How one joint's unknowns map to its motion."""

    kind: str  # "revolute", "prismatic", "spherical", "spherical_zyx", "freeflyer"
    axis: np.ndarray | None
    continuous: bool
    #: A mimic joint (mc_pin.mimic): its value is multiplier * z[its leader's velocity index] + offset.
    mimic: MimicMotion | None = None


_ONE_DOF = {
    "JointModelRX": "revolute",
    "JointModelRY": "revolute",
    "JointModelRZ": "revolute",
    "JointModelRevoluteUnaligned": "revolute",
    "JointModelRUBX": "revolute",
    "JointModelRUBY": "revolute",
    "JointModelRUBZ": "revolute",
    "JointModelRevoluteUnboundedUnaligned": "revolute",
    "JointModelPX": "prismatic",
    "JointModelPY": "prismatic",
    "JointModelPZ": "prismatic",
    "JointModelPrismaticUnaligned": "prismatic",
}


def _chart(model: pin.Model, j: int, source: str) -> _Chart:
    joint = model.joints[j]
    name = joint.shortname()
    if is_mimic(model, j):
        motion = mimic_motion(model, j)
        return _Chart(motion.kind, motion.axis, False, motion)
    if name in _ONE_DOF:
        # The axis from the motion subspace: works for every aligned/unaligned/unbounded variant.
        jdata = joint.createData()
        joint.calc(jdata, pin.neutral(model))
        s = np.array(jdata.S).reshape(6)
        kind = _ONE_DOF[name]
        axis = s[3:] if kind == "revolute" else s[:3]
        return _Chart(kind, axis / np.linalg.norm(axis), joint.nq == 2)
    if name == "JointModelSpherical":
        return _Chart("spherical", None, False)
    if name == "JointModelSphericalZYX":
        return _Chart("spherical_zyx", None, False)
    if name == "JointModelFreeFlyer":
        return _Chart("freeflyer", None, False)
    raise KinematicsError(
        f"{source}: joint '{model.names[j]}'",
        f"autodiff does not support joint type {name}",
        "use method pinocchio (autodiff supports revolute, prismatic, continuous, spherical, spherical ZYX and free-flyer joints)",
    )


class SymbolicMechanism:
    """CasADi model of ``params.mech`` with symbolic parameter errors.

    Base functions (built once): the closure residual c(z, qref, p), its
    Jacobian dc/dz and the tool pose T(z, qref, p) = [p_tool; vec(R_tool)],
    z the chart coordinates (nv), qref the reference configuration (nq), p the
    parameter errors.  Per row/column selection: the root-finder and the
    Jacobian function J(p, r, z0, qref) -> 6 x P, r the readings.
    """

    def __init__(self, params: ParameterSet) -> None:
        cs = casadi()
        self.names = list(params.names)
        self.nominal = params.mech
        mech = params.mech
        model = mech.model
        self.source = mech.source
        self.nq, self.nv, self.n_params, self.n_act = model.nq, model.nv, len(params), mech.n_actuated
        self.act_v = np.array(mech.actuated_v, dtype=int)
        self.nonact_v = np.setdiff1d(np.arange(model.nv), self.act_v)
        self.actuated_names = [j.name for j in mech.actuated]
        self.offsets = np.array(mech.offsets, dtype=float)

        z = cs.SX.sym("z", model.nv)
        qref = cs.SX.sym("qref", model.nq)
        p = cs.SX.sym("p", len(params))
        xi, self.offset_params = _symbolic_errors(params, p)
        needed = _needed_joints(mech)
        base = _exp6(xi[("base", 0)]) if ("base", 0) in xi else None
        placements = _placements(params, xi, base, needed)
        self.charts = {j: _chart(model, j, mech.source) for j in sorted(needed)}
        frames = _forward(model, self.charts, placements, z, qref)
        residual = _closure_residual(mech, frames, xi, base)
        self.n_residual = residual.numel()
        pose = _tool_pose(mech, frames, xi)

        self.residual_fun = cs.Function("closure", [z, qref, p], [residual])
        self.residual_jacobian_fun = cs.Function("closure_jacobian", [z, qref, p], [cs.jacobian(residual, z)])
        self.pose_fun = cs.Function("tool_pose", [z, qref, p], [pose])
        self._selections: dict[tuple, object] = {}
        self._maps: dict[tuple, object] = {}

    # ----------------------------------------------------------------- checks

    def check_compatible(self, mech: Mechanism) -> None:
        """``mech`` must have the nominal mechanism's coordinates (it is ``params.apply(delta)``)."""
        if (mech.model.nq, mech.model.nv) != (self.nq, self.nv) or [j.name for j in mech.actuated] != self.actuated_names:
            raise KinematicsError(
                mech.source,
                "the mechanism is not a version of the parameter set's nominal mechanism",
                "pass params.apply(delta)",
            )

    # ------------------------------------------------------------ evaluation

    def charts_of(self, q: np.ndarray) -> np.ndarray:
        """Chart coordinates z0 of configuration q (multi-DoF joints: 0, q is their reference)."""
        z = np.zeros(self.nv)
        model = self.nominal.model
        for j, chart in self.charts.items():
            joint = model.joints[j]
            iq = joint.idx_q
            if chart.mimic is not None:
                continue  # no coordinate of its own: its leader's chart sets it
            if chart.kind in ("revolute", "prismatic"):
                z[joint.idx_v] = math.atan2(q[iq + 1], q[iq]) if chart.continuous else q[iq]
            elif chart.kind == "spherical_zyx":
                z[joint.idx_v : joint.idx_v + 3] = q[iq : iq + 3]
        return z

    def assemble(self, z0: np.ndarray, reading: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Chart coordinates with the actuators at reading + nominal offset + offset error."""
        z = np.array(z0, dtype=float)
        true = reading + self.offsets + np.where(self.offset_params >= 0, delta[np.maximum(self.offset_params, 0)], 0.0)
        z[self.act_v] = true
        return z

    def selection(self, jacobian: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """Independent closure rows and non-actuated columns (velocity indices) of a closure Jacobian.

        Column-pivoted QR (LAPACK dgeqp3) of the transpose picks the rows, of
        those rows the columns; rank at RCOND relative to the largest pivot.
        """
        if self.n_residual == 0 or self.nonact_v.size == 0:
            return (), ()
        jac = jacobian[:, self.nonact_v]
        if not np.abs(jac).max() > 0.0:
            return (), ()
        rows = _independent_columns(jac.T)
        cols = _independent_columns(jac[rows])
        return tuple(int(i) for i in rows), tuple(int(self.nonact_v[i]) for i in cols)

    def reused_selection(self, jacobian: np.ndarray, known: list[tuple]) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The first of the ``known`` selections that serves at this pose, else this pose's own (:meth:`selection`).

        A selection serves when it has this pose's rank and its square block
        of the closure Jacobian is at most :data:`REUSE_CONDITION` times worse
        conditioned than the block of this pose's own selection: its rows then
        span the same constraints and its held coordinates are as idle (the
        tool derivative is the same), and the poses share one root-finder and
        one Jacobian function (building one costs 0.1-0.3 s of CasADi graph
        work, evaluating it well under a millisecond).
        """
        rows, cols = own = self.selection(jacobian)
        if not rows:
            return own
        limit = REUSE_CONDITION * np.linalg.cond(jacobian[np.ix_(rows, cols)])
        for key in known:
            if len(key[0]) == len(rows) and len(key[1]) == len(cols) and np.linalg.cond(jacobian[np.ix_(*key)]) <= limit:
                return key
        return own

    def closure_jacobians(self, z0: np.ndarray, q: np.ndarray, delta: np.ndarray) -> list[np.ndarray]:
        """dc/dz at K poses (columns of z0 and q), in one mapped call."""
        count = z0.shape[1]
        function = self._mapped_function("closure_jacobian", count, lambda: self.residual_jacobian_fun)
        out = np.array(function(z0, q, delta))
        return [out[:, k * self.nv : (k + 1) * self.nv] for k in range(count)]

    def jacobians(self, delta: np.ndarray, readings: np.ndarray, configurations: list[np.ndarray]) -> list[np.ndarray]:
        """6 x P blocks at the given readings, linearised at ``delta``; configurations are the guesses."""
        count = len(readings)
        if count == 0:
            return []
        z0 = np.column_stack([self.assemble(self.charts_of(q), reading, delta) for reading, q in zip(readings, configurations)])
        q = np.column_stack(configurations)
        r = readings.T.reshape(self.n_act, count)
        groups: dict[tuple, list[int]] = {}
        if self.n_residual and self.nonact_v.size:
            for k, jacobian in enumerate(self.closure_jacobians(z0, q, delta)):
                groups.setdefault(self.reused_selection(jacobian, list(self._selections) + list(groups)), []).append(k)
        else:
            groups[((), ())] = list(range(count))
        blocks: list[np.ndarray | None] = [None] * count
        P = self.n_params
        for key, members in groups.items():
            function = self._mapped_function(key, len(members), lambda key=key: self.jacobian_function(key))
            index = np.array(members)
            jac, remaining = function(delta, r[:, index], z0[:, index], q[:, index])
            remaining = np.array(remaining).reshape(-1)
            bad = np.flatnonzero(~(remaining <= CONVERGED))
            if bad.size:
                raise ConvergenceError(
                    f"pose {members[bad[0]]}", float(remaining[bad[0]]), 20,
                    "the CasADi root-finder could not close the loops from Pinocchio's solution",
                )
            out = np.array(jac)
            for i, k in enumerate(members):  # map() concatenates the 6 x P blocks horizontally
                blocks[k] = out[:, i * P : (i + 1) * P]
        return cast(list[np.ndarray], blocks)  # every pose is in one group

    # ---------------------------------------------------------- construction

    def _mapped_function(self, key, count: int, make):
        """``make()`` mapped over ``count`` poses (serially; shared inputs broadcast), cached."""
        mapped = self._maps.get((key, count))
        if mapped is None:
            function = make()
            mapped = function if count == 1 else function.map(count, "serial")
            if len(self._maps) > 64:
                self._maps.clear()
            self._maps[(key, count)] = mapped
        return mapped

    def jacobian_function(self, key: tuple):
        """J(p, r, z0, qref) -> 6 x P for one row/column selection (cached).

        The tool pose error [p; log3(R R0^T)] of the configuration solved by
        the root-finder, differentiated by ``casadi.jacobian`` w.r.t. p.
        """
        function = self._selections.get(key)
        if function is not None:
            return function
        cs = casadi()
        rows, cols = (list(k) for k in key)
        nv, nq, n_par, n_act = self.nv, self.nq, self.n_params, self.n_act
        p = cs.SX.sym("p", n_par)
        r = cs.SX.sym("r", n_act)
        z0 = cs.SX.sym("z0", nv)
        qref = cs.SX.sym("qref", nq)
        x = cs.SX.sym("x", len(cols))
        z = self._coordinates(p, r, z0, x, cols)
        parameters = cs.vertcat(p, r, z0, qref)
        pose = cs.Function("tool_pose_x", [x, parameters], [self.pose_fun(z, qref, p)])

        pm = cs.MX.sym("p", n_par)
        rm = cs.MX.sym("r", n_act)
        zm = cs.MX.sym("z0", nv)
        qm = cs.MX.sym("qref", nq)
        pars = cs.vertcat(pm, rm, zm, qm)
        if cols:
            closure = cs.Function("closure_x", [x, parameters], [self.residual_fun(z, qref, p)[rows]])
            solver = cs.rootfinder(
                "g",
                "newton",
                closure,
                # Failure is detected from the residual output below: error_on_fail
                # would also dump every input on stderr.
                {"abstol": RESIDUAL_TOLERANCE, "abstolStep": 1e-15, "max_iter": 20, "error_on_fail": False},
            )
            solution = solver(cs.vertcat(*[zm[v] for v in cols]), pars)
            remaining = cs.mmax(cs.fabs(closure(solution, pars)))
        else:
            solution = cs.MX.zeros(0)
            remaining = cs.MX(0.0)
        error = _tool_error(pose(solution, pars))
        function = cs.Function(
            "autodiff_jacobian", [pm, rm, zm, qm], [cs.jacobian(error, pm), remaining], ["p", "r", "z0", "qref"], ["J", "residual"]
        )
        self._selections[key] = function
        return function

    def _coordinates(self, p, r, z0, x, cols: list[int]):
        """The symbolic velocity-space coordinates z: actuators from the readings ``r``, their offsets and offset
        parameters in ``p``; the unknowns ``x`` at ``cols``; every other coordinate from ``z0``."""
        cs = casadi()
        entries = [None] * self.nv
        for k, v in enumerate(self.act_v):
            value = r[k] + float(self.offsets[k])
            if self.offset_params[k] >= 0:
                value = value + p[int(self.offset_params[k])]
            entries[v] = value
        for k, v in enumerate(cols):
            entries[v] = x[k]
        actuated = set(self.act_v.tolist())
        for v in range(self.nv):
            if v not in cols and v not in actuated:
                entries[v] = z0[v]
        return cs.vertcat(*entries) if self.nv else cs.SX.zeros(0)

    def tool_pose(self, delta: np.ndarray, reading: np.ndarray, q: np.ndarray) -> np.ndarray:
        """[p; vec(R)] of the tool at configuration q with the actuators from ``reading`` (for checks)."""
        z = self.assemble(self.charts_of(q), reading, np.asarray(delta, dtype=float))
        return np.array(self.pose_fun(z, q, delta)).reshape(-1)


def _independent_columns(matrix: np.ndarray) -> np.ndarray:
    """Sorted indices of a maximal set of independent columns (column-pivoted QR)."""
    from scipy.linalg import lapack

    qr, pivots, _, _, info = lapack.dgeqp3(np.asfortranarray(matrix))
    if info != 0:  # pragma: no cover - LAPACK argument error
        raise KinematicsError("autodiff", f"dgeqp3 failed (info {info})")
    diagonal = np.abs(np.diag(qr))
    rank = int(np.sum(diagonal > RCOND * diagonal[0])) if diagonal.size and diagonal[0] > 0 else 0
    return np.sort(pivots[:rank] - 1)


# ------------------------------------------------------- symbolic model parts


def _symbolic_errors(params: ParameterSet, p) -> tuple[dict, np.ndarray]:
    """The parameter errors by owner, as in ParameterSet.errors_by_owner (symbols or exact zeros),
    and per actuator the index of its offset parameter in ``p`` (-1: none)."""
    cs = casadi()
    owners: dict[tuple[str, int], list] = {}
    offset_of: dict[int, int] = {}
    for k, par in enumerate(params.parameters):
        key = (par.kind, par.index if par.kind not in ("base", "tool") else 0)
        if par.kind == "offset":
            offset_of[par.index] = k
            continue
        entries = owners.setdefault(key, [0.0] * (len(AXES_DH) if par.kind == "dh" else 6))
        entries[par.axis] = p[k]
    xi = {key: cs.vertcat(*entries) for key, entries in owners.items()}
    return xi, np.array([offset_of.get(i, -1) for i in range(params.mech.n_actuated)], dtype=int)


def _needed_joints(mech: Mechanism) -> set[int]:
    """The joints that matter: ancestors of the tool and of every closure frame."""
    model = mech.model
    needed = set(model.supports[model.frames[mech.tool_frame].parentJoint].tolist())
    for closure in mech.closures:
        needed |= set(model.supports[closure.joint1].tolist()) | set(model.supports[closure.joint2].tolist())
    needed.discard(0)
    return needed


def _placements(params: ParameterSet, xi: dict, base, needed: set[int]) -> dict:
    """Joint placements with symbolic errors, in apply()'s order: DH, right 6D errors, left base error."""
    model = params.mech.model
    placements = {}
    for j in sorted(needed):
        if ("dh", j) in xi:
            frame = params.dh_frames[j]
            values = [float(frame.values[i]) + xi[("dh", j)][i] for i in range(len(AXES_DH))]
            placement = _compose(_constant(frame.prefix), _mdh(*values))
        else:
            placement = _constant(model.jointPlacements[j])
        if ("joint", j) in xi:
            placement = _compose(placement, _exp6(xi[("joint", j)]))
        if base is not None and model.parents[j] == 0:
            placement = _compose(base, placement)
        placements[j] = placement
    return placements


def _motion(model: pin.Model, chart: _Chart, joint, z, qref) -> tuple:
    """The joint's motion (rotation, translation) in its chart coordinates z (qref: multi-DoF
    references); a mimic joint moves by its multiplier times its leader's coordinate plus its offset."""
    cs = casadi()
    iv, iq = joint.idx_v, joint.idx_q
    value = z[iv] if chart.mimic is None else chart.mimic.multiplier * z[model.joints[chart.mimic.leader].idx_v] + chart.mimic.offset
    if chart.kind == "revolute":
        return _axis_rotation(cast(np.ndarray, chart.axis), value), cs.SX.zeros(3)
    if chart.kind == "prismatic":
        return cs.SX.eye(3), cs.SX(chart.axis) * value
    if chart.kind == "spherical":
        return _quaternion_rotation(qref[iq : iq + 4]) @ _exp3(z[iv : iv + 3]), cs.SX.zeros(3)
    if chart.kind == "spherical_zyx":  # Rz(q0) Ry(q1) Rx(q2); a vector space: z = q
        rotation = _axis_rotation(np.array([0.0, 0.0, 1.0]), z[iv])
        rotation = rotation @ _axis_rotation(np.array([0.0, 1.0, 0.0]), z[iv + 1])
        return rotation @ _axis_rotation(np.array([1.0, 0.0, 0.0]), z[iv + 2]), cs.SX.zeros(3)
    # free-flyer: M0 exp6(v)
    reference = (_quaternion_rotation(qref[iq + 3 : iq + 7]), qref[iq : iq + 3])
    return _compose(reference, _exp6(z[iv : iv + 6]))


def _forward(model: pin.Model, charts: dict, placements: dict, z, qref) -> dict:
    """Forward kinematics over the charts: joint id -> its frame in the world (0: the world)."""
    cs = casadi()
    frames = {0: (cs.SX.eye(3), cs.SX.zeros(3))}
    for j in sorted(charts):
        motion = _motion(model, charts[j], model.joints[j], z, qref)
        frames[j] = _compose(_compose(frames[model.parents[j]], placements[j]), motion)
    return frames


def _closure_residual(mech: Mechanism, frames: dict, xi: dict, base):
    """The loop constraints: per closure the position of frame2 in frame1 (and the log3 of their rotation for 6D)."""
    cs = casadi()
    residuals = []
    for index, closure in enumerate(mech.closures):
        frame1 = _constant(closure.frame1_to_joint1)
        frame2 = _constant(closure.frame2_to_joint2)
        if ("frame2", index) in xi:
            frame2 = _compose(frame2, _exp6(xi[("frame2", index)]))
        if base is not None and closure.joint1 == 0:
            frame1 = _compose(base, frame1)
        if base is not None and closure.joint2 == 0:
            frame2 = _compose(base, frame2)
        r1, p1 = _compose(frames[closure.joint1], frame1)
        r2, p2 = _compose(frames[closure.joint2], frame2)
        position = r1.T @ (p2 - p1)
        if closure.kind == "3d":
            residuals.append(position)
        else:
            residuals += [position, _log3(r1.T @ r2)]
    return cs.vertcat(*residuals) if residuals else cs.SX.zeros(0)


def _tool_pose(mech: Mechanism, frames: dict, xi: dict):
    """The tool pose [position; vec(R)] (12) with its symbolic error."""
    cs = casadi()
    tool = mech.model.frames[mech.tool_frame]
    tool_placement = _constant(tool.placement)
    if ("tool", 0) in xi:
        tool_placement = _compose(tool_placement, _exp6(xi[("tool", 0)]))
    rotation, position = _compose(frames[tool.parentJoint], tool_placement)
    return cs.vertcat(position, cs.reshape(rotation, 9, 1))
