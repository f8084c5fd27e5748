"""Loop closures: the stacked residual, its exact Jacobian, and the Newton solver.

A closure ties a frame on one joint (``frame1``) to a frame on another
(``frame2``).  A ``3d`` closure makes their origins coincide; a ``6d`` closure
makes the frames coincide.  Residuals are stacked in closure order:

- 3d: R1^T (p2 - p1), the position error in frame 1 (m), from Pinocchio's
  ``PointAnchorConstraintModel``.
- 6d: [p12; log3(R12)] with c1Mc2 = (R12, p12) from
  ``FrameAnchorConstraintModel``: the position of frame 2 in frame 1 (m, the
  3d residual) and the rotation vector of frame 2 in frame 1 (rad).  Pinocchio's
  own residual log6(c1Mc2) vanishes at the same configurations, but its linear
  part V(theta)^-1 p12 couples rotation into position so strongly at large
  rotation errors that Gauss-Newton stalls (the 5-bar from q = 0).  The
  anchor's ``jacobian`` is the velocity Jacobian Ad(c1Mc2) J_c2 - J_c1, not the
  derivative of a residual (the notes' trap); the exact derivative used here is
  V = Ad(c1Mc2)^-1 J, then [R12 V_lin; Jlog3(R12) V_ang].

One damped Gauss-Newton solver serves g (actuated coordinates fixed), g^-1
(arm coordinates fixed) and assembly: it moves only the chosen velocity
coordinates, steps with ``pin.integrate`` (so free-flyer and spherical joints
work), takes minimum-norm least-squares steps (rank-deficient but consistent
Jacobians, such as planar loops closed in 6d, are fine), backtracks along the
step until the residual decreases, follows a step with a chord step (the same
Jacobian) where Newton's quadratic convergence predicts that the chord step
converges (it saves a Jacobian), and declares
convergence when every residual component is below ``tol`` (1e-12 m /
1e-12 rad by default), with the Jacobian at the answer.

Loops that close to the file's precision only.  A robot file writes its
numbers to a few digits (URDF exporters write ``%g``: 6 significant digits,
``rpy="1.5708"`` for pi/2), and a loop whose closure is redundant in the exact
geometry (a planar loop closed in 3d or 6d, a parallelogram) is then
overconstrained by the rounding: it stays open by a fraction of its size the
rounding sets (2e-7 m on a 0.28 m planar 5-bar written with ``1.5708``).  Such
a loop is solved in the least-squares sense: a solve also converges at a
least-squares point, where the Gauss-Newton step can lower the residual by
less than ``tol`` (|J dq| < tol: the loops cannot be closed further by the
free coordinates), provided every residual component is within the system's
:attr:`ClosureSystem.bounds`: :data:`CLOSURE_PRECISION` times the loop's
length (the sum of its links' lengths) for position rows, :data:`CLOSURE_PRECISION`
rad for rotation rows.  Above the bound the loop does not close (a wrong frame,
a joint type written wrong) and the solve fails, the residual and the closure
named.  The solution's Jacobian is the residual's at that point: the
derivatives built on it (dq/da = -J_p^+ J_a) are those of the least-squares
configuration up to the residual times the loop's curvature (second order,
below the bound).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from .exceptions import ConvergenceError

#: Convergence threshold of a closure solve: the largest |residual| of the loop
#: constraints (m for position rows, rad for rotation rows).
RESIDUAL_TOLERANCE = 1e-12
#: The closing precision of a loop written to a file's precision (no unit): a least-squares point
#: of the closures is accepted when every position residual is within this fraction of its loop's
#: length and every rotation residual within this many rad.  A file's 6 significant digits round
#: each number by up to 5e-6 of its leading digit; the loops' residual is a sum of such roundings
#: times the links' lengths.
CLOSURE_PRECISION = 1e-5
#: A Newton step is followed by a chord step (the same Jacobian) when that step is predicted to
#: converge with this safety factor: |r|^2 / |r_before| below CHORD_SAFETY * tol (:func:`_wants_jacobian`).
CHORD_SAFETY = 0.1
#: A batched solve started with approximate inverses of the closure Jacobian (:func:`solve_many`) keeps
#: stepping with them while each step shrinks |r| at least this many times (a chord iteration's rate).
CHORD_RATE = 0.01
#: Newton-Schulz refinements of an approximate inverse X of A (:func:`refine_inverses`): at most this many,
#: each X <- X + X (I - A X), which squares I - A X; the step taken from |I - A X|_F <= INVERSE_TOLERANCE
#: is the last (it leaves 1e-14 and round-off).
INVERSE_STEPS = 6
INVERSE_TOLERANCE = 1e-7
#: Minimum-norm least squares with a closure Jacobian (Gauss-Newton steps,
#: dq/dp, dq/da): singular values below RCOND times the largest are dropped
#: (relative, no unit; ``numpy.linalg.lstsq``'s ``rcond``).
RCOND = 1e-10


@dataclass(frozen=True)
class Closure:
    """One loop closure.

    Attributes:
        name: Closure name, used in parameter names (``<name>.frame2.x``).
        kind: ``"3d"`` (origins coincide) or ``"6d"`` (frames coincide).
        joint1: Pinocchio joint carrying frame 1.
        frame1_to_joint1: Placement of frame 1 in the frame of ``joint1``.
        joint2: Pinocchio joint carrying frame 2.
        frame2_to_joint2: Placement of frame 2 in the frame of ``joint2``.
        link1: Name of the link (or frame) frame 1 is attached to.
        link2: Name of the link (or frame) frame 2 is attached to.
    """

    name: str
    kind: str
    joint1: int
    frame1_to_joint1: pin.SE3
    joint2: int
    frame2_to_joint2: pin.SE3
    link1: str
    link2: str

    @property
    def size(self) -> int:
        """Number of residual rows: 3 or 6."""
        return 3 if self.kind == "3d" else 6

    def with_frame2(self, frame2_to_joint2: pin.SE3) -> Closure:
        """A copy with another frame 2 placement."""
        return replace(self, frame2_to_joint2=frame2_to_joint2.copy())


class ClosureSystem:
    """The stacked residual of a set of closures on one Pinocchio model.

    Holds its own ``pin.Data``: not thread-safe, create one per thread.
    """

    def __init__(self, model: pin.Model, closures: list[Closure], make_data: Callable[[pin.Model], pin.Data] | None = None) -> None:
        """``make_data(kinematics_model)``: the Pinocchio data to compute in (default a new one;
        mechanisms pass their tree's shared workspace, :class:`mc_pin.mechanism.Workspaces`)."""
        from .mimic import is_mimic, unfold

        self.model = model
        # Pinocchio's constraint algorithms refuse mimic joints: with some, the
        # kinematics run on the unfolded model (each mimic a joint of its own, at
        # multiplier * leader + offset) and the Jacobian columns fold back by the chain rule.
        self._unfolded = unfold(model) if closures and any(is_mimic(model, j) for j in range(1, model.njoints)) else None
        self._kinematics_model = model if self._unfolded is None else self._unfolded.model
        model = self._kinematics_model
        self.data = model.createData() if make_data is None else make_data(model)
        self.closures = list(closures)
        self._constraints = []
        for closure in self.closures:
            if closure.kind == "3d":
                cmodel = pin.PointAnchorConstraintModel(
                    model,
                    closure.joint1,
                    closure.frame1_to_joint1,
                    closure.joint2,
                    closure.frame2_to_joint2,
                )
            else:
                cmodel = pin.FrameAnchorConstraintModel(
                    model,
                    closure.joint1,
                    closure.frame1_to_joint1,
                    closure.joint2,
                    closure.frame2_to_joint2,
                )
            self._constraints.append((closure.kind, cmodel, cmodel.createData()))
        self.size = sum(c.size for c in self.closures)
        #: Per residual row, how far a least-squares point of the closures may stay open (m or rad):
        #: :data:`CLOSURE_PRECISION` times the loop's length (:func:`loop_length`), or rad.
        self.bounds = np.concatenate([_row_bounds(model, c) for c in self.closures]) if self.closures else np.zeros(0)
        self._bound2 = float(self.bounds @ self.bounds)  # |r|^2 above it: some row is out of its bound
        # The residual and Jacobian use generic copies of these constraints (the
        # datas in self._constraints are never updated), so that one call,
        # getConstraintsJacobian, gives every Jacobian; each copy's typed data is
        # read through extract(), a reference into the vector (built in full
        # first: appending would move the elements).
        self._generic_models = pin.StdVec_ConstraintModel()
        self._generic_datas = pin.StdVec_ConstraintData()
        for _, cmodel, _ in self._constraints:
            generic = pin.ConstraintModel(cmodel)
            self._generic_models.append(generic)
            self._generic_datas.append(generic.createData())
        typed = [gdata.extract() for gdata in self._generic_datas]
        #: (bound calc, its data) per closure: what _residual calls after the kinematics.
        self._calcs = [(generic.calc, gdata) for generic, gdata in zip(self._generic_models, self._generic_datas)]
        # The typed datas' members are numpy views into Pinocchio's memory, updated
        # in place by each calc: held once, they are read without a Python attribute
        # access per closure and per call.  Per closure: the 3d error R1^T (p2 - p1),
        # or a 6d closure's c1Mc2 translation; and each 6d closure's (rows, c1Mc2, rotation view).
        self._positions = [
            data.constraint_position_error if kind == "3d" else data.c1Mc2.translation
            for (kind, _, _), data in zip(self._constraints, typed)
        ]
        rows = np.cumsum([0] + [closure.size for closure in self.closures])
        self._position_rows = np.concatenate([np.arange(a, a + 3) for a in rows[:-1]]) if self.closures else np.zeros(0, dtype=int)
        self._six = [
            (int(start), data.c1Mc2, data.c1Mc2.rotation)
            for (kind, _, _), data, start in zip(self._constraints, typed, rows[:-1])
            if kind == "6d"
        ]
        self._typed = typed  # the views above point into these datas
        #: All position errors as one (closures, 3) view when the datas lie evenly in memory (else None).
        self._stacked_positions = _evenly_spaced(self._positions)
        # Per 3d closure, its rows and the velocity coordinates that turn frame 1 about its own point (_spin_columns):
        # what _jacobian zeroes.
        self._spins = [
            (slice(int(start), int(start) + 3), columns)
            for c, start in zip(self.closures, rows[:-1])
            if c.kind == "3d" and (columns := _spin_columns(model, c)).size
        ]

    def within_bounds(self, residual: np.ndarray) -> bool:
        """Whether every component of ``residual`` is within its row's :attr:`bounds` (the 2-norm deciding where it can)."""
        return bool(residual @ residual <= self._bound2 and np.all(np.abs(residual) <= self.bounds))

    @property
    def kinematics_model(self) -> pin.Model:
        """The model the kinematics run on: ``model``, or its unfolding when it has mimic joints."""
        return self._kinematics_model

    def worst_closure(self, q: np.ndarray) -> tuple[Closure, float]:
        """The closure farthest from closed at q, and its residual (max |r|, m or rad)."""
        residual = np.abs(self.residual(q))
        sizes = np.cumsum([0] + [c.size for c in self.closures])
        errors = [float(residual[a:b].max()) for a, b in zip(sizes[:-1], sizes[1:])]
        k = int(np.argmax(errors))
        return self.closures[k], errors[k]

    def residual(self, q: np.ndarray) -> np.ndarray:
        """Stacked closure residual at configuration q (m, rad)."""
        if not self.closures:
            return np.zeros(0)
        pin.forwardKinematics(self._kinematics_model, self.data, self._configuration(q))
        return self._residual()

    def _configuration(self, q: np.ndarray) -> np.ndarray:
        """The configuration of the kinematics model (q itself without mimic joints)."""
        return q if self._unfolded is None else self._unfolded.configuration(q)

    def residual_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stacked residual and its exact derivative w.r.t. q (size x nv).

        The derivative is taken along ``pin.integrate``: column k is
        d r(integrate(q, eps e_k)) / d eps at eps = 0.
        """
        nv = self.model.nv
        if not self.closures:
            return np.zeros(0), np.zeros((0, nv))
        pin.computeJointJacobians(self._kinematics_model, self.data, self._configuration(q))
        residual = self._residual()
        return residual, self._jacobian()

    def _residual(self) -> np.ndarray:
        """Residual from the placements in ``self.data`` (after forward kinematics)."""
        model, data = self._kinematics_model, self.data
        for calc, gdata in self._calcs:
            calc(model, data, gdata)
        stacked = self._stacked_positions
        positions = np.concatenate(self._positions) if stacked is None else stacked.reshape(-1)  # reshape: a copy
        if not self._six:  # only 3d closures (MultiCraft)
            return positions
        out = np.empty(self.size)
        out[self._position_rows] = positions
        for start, _, rotation in self._six:
            out[start + 3 : start + 6] = pin.log3(rotation)
        return out

    def _jacobian(self) -> np.ndarray:
        """Residual Jacobian; valid right after ``computeJointJacobians`` and ``_residual`` at one q.

        6d rows: the exact derivative.  3d rows: the exact derivative of
        R1^T (p2 - p1), except in the columns of the joints that turn frame 1
        about its own point (the revolute joint a loop is closed at, whose axis
        passes through the point: :func:`_spin_columns`), which are 0: such a
        joint moves neither point, and the world-axes error p2 - p1 does not
        depend on it.  The exact column, [r]x Omega_1 (frame 1's turn turning
        the error vector), is of the size of the residual; it lets Gauss-Newton
        seem to lower r by turning the vector, so the minimum-norm step spins
        that joint by radians, the solve strays to other turns, and never
        becomes stationary at a least-squares point (a loop the file closes
        only to its precision).  Both are equal at closure (r = 0) and have the
        same least-squares points (the column is orthogonal to r).
        """
        jac = pin.getConstraintsJacobian(self._kinematics_model, self.data, self._generic_models, self._generic_datas)
        for rows, columns in self._spins:
            jac[rows, columns] = 0.0
        for start, c2_to_c1, rotation in self._six:
            stop = start + 6
            body = c2_to_c1.inverse().action @ jac[start:stop]
            jac[start : start + 3] = rotation @ body[:3]
            jac[start + 3 : stop] = pin.Jlog3(rotation) @ body[3:]
        return jac if self._unfolded is None else jac @ self._unfolded.tangent

    def _trial_residual(self, q: np.ndarray) -> np.ndarray:
        """Residual at q, with the joint Jacobians computed too so ``_jacobian`` may follow."""
        pin.computeJointJacobians(self._kinematics_model, self.data, q if self._unfolded is None else self._unfolded.configuration(q))
        return self._residual()


def _spin_columns(model: pin.Model, closure: Closure, tol: float = 1e-12) -> np.ndarray:
    """The velocity coordinates that turn a 3d closure's frame 1 about its own point, whatever the configuration.

    From frame 1's joint up: a joint's velocity coordinate whose motion leaves
    the point where it is (a revolute axis through the point, a spherical
    joint centred on it, or a ball's rotation about the axis through it; to
    ``tol`` m per unit motion) turns frame 1 without moving the point.  When
    all of a joint's coordinates do, the point sits at a fixed place on the
    parent body and the walk goes on from there.  Joints that also carry
    frame 2 are left out (they move the whole loop).
    """
    point, joint, columns = closure.frame1_to_joint1.translation.copy(), closure.joint1, []
    carries_two = set(model.supports[closure.joint2])
    while joint > 0 and joint not in carries_two:
        fixed = _fixing_coordinates(model.joints[joint], point, tol)
        columns += [model.joints[joint].idx_v + k for k in np.flatnonzero(fixed)]
        if not fixed.all():
            break
        point, joint = model.jointPlacements[joint].act(point), model.parents[joint]
    return np.array(columns, dtype=int)


def _fixing_coordinates(joint: pin.JointModel, point: np.ndarray, tol: float) -> np.ndarray:
    """Per velocity coordinate of ``joint``, whether its motion (the motion subspace's column at the neutral
    configuration, [v; w] in the joint's frame) leaves ``point`` (in that frame, m) where it is: v + w x point = 0."""
    try:
        data = joint.createData()
        joint.calc(data, pin.neutral(_one_joint_model(joint)))
    except (RuntimeError, ValueError, TypeError):  # a joint Pinocchio cannot model alone (a mimic): it moves the point
        return np.zeros(joint.nv, dtype=bool)
    motions = np.asarray(data.S, dtype=float)
    return np.abs(motions[:3] + np.cross(motions[3:].T, point).T).max(axis=0) <= tol


def _one_joint_model(joint: pin.JointModel) -> pin.Model:
    """A model of ``joint`` alone (for its neutral configuration)."""
    model = pin.Model()
    model.addJoint(0, joint, pin.SE3.Identity(), "joint")
    return model


def loop_length(model: pin.Model, closure: Closure) -> float:
    """The length of a closure's loop (m), whatever the configuration: the sum of its links' lengths.

    The links are the joint placements on the two paths from the closure's
    joints up to their common ancestor (the two topmost ones as the distance
    between them, both placed on that ancestor: a base far from the world
    origin adds nothing) and the two frames' placements on their joints.
    """
    one, two = list(model.supports[closure.joint1]), list(model.supports[closure.joint2])
    common = sum(1 for a, b in zip(one, two) if a == b)
    sides = [one[common:], two[common:]]
    tops = [model.jointPlacements[side[0]].translation if side else np.zeros(3) for side in sides]
    links = float(np.linalg.norm(tops[0] - tops[1]))
    links += sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for side in sides for j in side[1:])
    return links + float(np.linalg.norm(closure.frame1_to_joint1.translation) + np.linalg.norm(closure.frame2_to_joint2.translation))


def _row_bounds(model: pin.Model, closure: Closure) -> np.ndarray:
    """A closure's rows' bounds: :data:`CLOSURE_PRECISION` times its loop's length (m), then rad for a 6d closure."""
    position = max(CLOSURE_PRECISION * loop_length(model, closure), RESIDUAL_TOLERANCE)
    return np.array([position] * 3 + [CLOSURE_PRECISION] * (closure.size - 3))


def precision_null_space(jacobian: np.ndarray, bounds: np.ndarray) -> tuple[int, np.ndarray]:
    """Rank and right singular vectors of closure-Jacobian columns (rows x columns) to the loops' precision.

    Each row is divided by its bound (:attr:`ClosureSystem.bounds`): a singular
    value below 1 is then a motion of a radian (or a metre) that opens the
    loops by less than they are closed to, the rounding of an exactly
    redundant closure (a planar loop closed in 3d with axes written to 6
    digits), no constraint.  Singular values below 1e3 eps max(shape) times
    the largest are round-off, as before.

    Returns:
        (rank, vt): ``vt[rank:]`` spans the null space (columns x columns).
    """
    if not jacobian.size:
        return 0, np.eye(jacobian.shape[1])
    _, s, vt = np.linalg.svd(jacobian / bounds[:, None])
    floor = max(1.0, max(jacobian.shape) * np.finfo(float).eps * 1e3 * s[0])
    return int(np.sum(s > floor)), vt


def _least_squares_gain(system: ClosureSystem, jacobian: np.ndarray, direction: np.ndarray, residual: np.ndarray, tol: float) -> float | None:
    """What the Gauss-Newton ``direction`` (with ``jacobian``, its free columns) can take off |r|^2 to first
    order, |J dq|^2 (the part of the residual the free coordinates can close; |r|^2 where the loops close
    exactly), or None at a least-squares point the solve stops at: |J dq| < tol (max norm) with every residual
    component within the system's bounds.  The line search asks for a part of this gain (Armijo), not of |r|^2,
    which a loop that closes only in least squares cannot give."""
    removable = jacobian @ direction if direction.size else np.zeros(0)
    if (not removable.size or float(np.abs(removable).max()) < tol) and system.within_bounds(residual):
        return None
    return float(removable @ removable)


def _evenly_spaced(vectors: list[np.ndarray]) -> np.ndarray | None:
    """One read-only (n, 3) view of n 3-vectors that lie at equal distances in memory, or None.

    The constraint datas are the elements of one ``std::vector``, so each one's
    position error sits at the same offset in consecutive elements (of equal
    size when all closures are of one kind).  Reading them through one view
    costs one copy per residual instead of a concatenation of n views (a
    quarter of the time).  The view is checked element by element against
    the vectors it stands for; anything else (one closure, unequal distances,
    other strides) gives None and the concatenation.
    """
    if len(vectors) < 2 or any(v.shape != (3,) or v.strides != (v.itemsize,) or v.dtype != np.float64 for v in vectors):
        return None
    addresses = [v.__array_interface__["data"][0] for v in vectors]
    distance = addresses[1] - addresses[0]
    if distance <= 0 or any(b - a != distance for a, b in zip(addresses[:-1], addresses[1:])):
        return None
    view = np.lib.stride_tricks.as_strided(vectors[0], shape=(len(vectors), 3), strides=(distance, vectors[0].itemsize), writeable=False)
    if [row.__array_interface__["data"][0] for row in view] != addresses:
        return None
    return view


@dataclass(frozen=True)
class Solution:
    """A converged closure solve.

    Attributes:
        q: The configuration (nq).
        residual: The closure residual there (m, rad).
        jacobian: The closure Jacobian there (rows x nv).
        iterations: Newton iterations taken.
        inverse: (free x rows) inverse of the Jacobian's ``free`` columns at q when that block is square
            and regular and the solve was batched (:func:`solve_many`), else None.
        free: The velocity indices the solve moved (those columns), with ``inverse``.
    """

    q: np.ndarray
    residual: np.ndarray
    jacobian: np.ndarray
    iterations: int
    inverse: np.ndarray | None = None
    free: np.ndarray | None = None


def solve(
    system: ClosureSystem,
    q0: np.ndarray,
    free: np.ndarray,
    *,
    tol: float = RESIDUAL_TOLERANCE,
    max_iterations: int = 50,
    where: str = "",
) -> Solution:
    """Close the loops by moving the velocity coordinates ``free`` only.

    Args:
        system: The closures.
        q0: Initial configuration (nq); the coordinates not in ``free`` keep
            their values.
        free: Indices into the velocity vector (0..nv-1) that may move.
        tol: Convergence threshold on max |residual| (m, rad).
        max_iterations: Gauss-Newton iterations before giving up.
        where: Where to say the failure happened (a pose, a file).

    Returns:
        The converged configuration with its residual and Jacobian.

    Raises:
        ConvergenceError: The residual did not fall below ``tol``.
    """
    model = system.model
    integrate, trial = pin.integrate, system._trial_residual
    q = np.array(q0, dtype=float)
    residual, jacobian = system.residual_and_jacobian(q)
    fresh = True  # jacobian is the Jacobian at q (else at q's predecessor: a chord step)
    step = np.zeros(model.nv)
    size, tol2 = residual.size, tol * tol
    for iteration in range(max_iterations + 1):
        norm = residual @ residual if size else 0.0
        if _closed(norm, residual, size, tol, tol2):
            return Solution(q, residual, jacobian, iteration)
        # Free columns gathered column-major: what LAPACK takes without a copy.
        columns = jacobian.T[free].T
        direction = _least_squares_step(columns, residual) if free.size else np.zeros(0)
        gain = norm  # what the step can take off |r|^2: all of it, unless the loops close only in least squares
        if norm <= system._bound2 and fresh:
            gain = _least_squares_gain(system, columns, direction, residual, tol)
            if gain is None:
                return Solution(q, residual, jacobian, iteration)
        if iteration == max_iterations or free.size == 0:
            break
        alpha = 1.0
        while alpha > 1e-6:
            step[free] = direction if alpha == 1.0 else alpha * direction
            q_try = integrate(model, q, step)
            # Residual only; the Jacobian is computed once a trial is accepted.
            residual_try = trial(q_try)
            if residual_try @ residual_try < norm - 1e-4 * alpha * gain:
                break
            if not fresh:  # the chord step failed: Newton's, from the Jacobian at q
                residual, jacobian = system.residual_and_jacobian(q)
                direction, fresh, gain = _least_squares_step(jacobian.T[free].T, residual), True, norm
                continue
            alpha *= 0.5
        else:
            break
        q, residual = q_try, residual_try
        fresh = _wants_jacobian(residual @ residual, residual, norm, alpha, size, tol, tol2)
        if fresh:
            jacobian = system._jacobian()
    raise _failure(q, residual, iteration, where)


def _closed(norm: float, residual: np.ndarray, size: int, tol: float, tol2: float) -> bool:
    """max |r| < tol (``norm`` = |r|^2), without computing the maximum when the 2-norm decides."""
    return norm < tol2 or (norm <= size * tol2 and abs(residual).max() < tol)


def _wants_jacobian(norm: float, residual: np.ndarray, previous: float, alpha: float, size: int, tol: float, tol2: float) -> bool:
    """After a step to a residual of squared norm ``norm`` from ``previous``: compute the Jacobian there (True), or take a
    chord step with the last one (False).

    Where Newton converges quadratically, |r_next| ~ |r|^2 / |r_before|, and a
    chord step (the last Jacobian, which differs from the new one by about
    the step) lands there too.  It is taken only when that prediction is
    below ``CHORD_SAFETY * tol`` (a warm start: 1e-5 m, 1e-10, then 1e-15),
    so it ends the solve and saves a Jacobian; a converged point, a point
    reached by a damped step, or one whose chord step would not converge
    gets its Jacobian (a chord step there costs an iteration more than it saves).
    """
    if alpha < 1.0 or not norm * norm < CHORD_SAFETY**2 * tol2 * previous:
        return True
    return _closed(norm, residual, size, tol, tol2)


def solve_many(
    system: ClosureSystem,
    starts: list[np.ndarray] | np.ndarray,
    free: np.ndarray,
    *,
    tol: float = RESIDUAL_TOLERANCE,
    max_iterations: int = 50,
    wheres: list[str] | None = None,
    inverses: list[np.ndarray | None] | None = None,
    keep_inverses: bool = False,
) -> list[Solution | ConvergenceError]:
    """:func:`solve` at K starts at once: the same iterations, tolerances and failures, pose by pose.

    The poses' configurations, residuals and Jacobians are stacked arrays
    (K, nq), (K, rows), (K, rows, nv).  Pinocchio is called per pose where it
    must be (``integrate``, the trial residual, the Jacobian of an accepted
    step); the convergence tests and the Gauss-Newton steps of all poses
    still iterating are each one stacked computation
    (:func:`_least_squares_steps`).  A pose leaves the active set as soon as it
    converges or fails.

    ``inverses``: per start, an approximate inverse X of the square closure
    block A = dc/dq_free near it, or None (a fit's evaluation passes the
    inverses of its last solutions: the model moved a little since).  Such a
    pose takes chord steps -X r, with no Jacobian and no factorisation, while
    each step shrinks |r| by CHORD_RATE or more; otherwise (and once closed)
    the Jacobian is computed where it stands and X refined to A^-1 there
    (:func:`refine_inverses`); a chord step that does not lower |r| is
    followed by :func:`solve`'s Newton step and line search from that point.
    Without an inverse a pose iterates exactly as :func:`solve`.  With
    ``inverses`` or ``keep_inverses``, square blocks end with their inverse
    at the answer (:attr:`Solution.inverse`: refined from X, else LAPACK's):
    the next evaluation's X, and the batched checks' and observation
    Jacobians' A^-1.

    Returns, per start, its Solution or the ConvergenceError :func:`solve` would raise.
    """
    model = system.model
    count, size, tol2 = len(starts), system.size, tol * tol
    qs = np.array(starts, dtype=float).reshape(count, model.nq)
    residuals, jacobians = np.empty((count, size)), np.empty((count, size, model.nv))
    approximations = _approximations(inverses, count, free.size, size)
    state = _State(qs, residuals, jacobians, np.ones(count, dtype=bool), [None] * count, wheres, tol, *approximations)
    for k in range(count):
        if state.chord[k]:  # the Jacobian only where the start is closed already (else where the chord steps stop)
            residuals[k] = residual = system.residual(qs[k])
            if _closed(residual @ residual, residual, size, tol, tol2):
                jacobians[k] = system.residual_and_jacobian(qs[k])[1]
        else:
            residuals[k], jacobians[k] = system.residual_and_jacobian(qs[k])
    state.fresh[:] = ~state.chord  # jacobians[k] is at qs[k] (else at its predecessor: a chord step next)
    closed_at = np.full(count, -1)
    active = np.arange(count)
    for iteration in range(max_iterations + 1):
        current = residuals[active]
        norms = np.einsum("ki,ki->k", current, current)
        # max |r| < tol, as solve() tests it, the 2-norm deciding where it can.
        closed = (norms < tol2) | ((norms <= size * tol2) & (np.abs(current).max(axis=1, initial=0.0) < tol))
        closed_at[active[closed]] = iteration
        active, norms = active[~closed], norms[~closed]
        if not active.size:
            break
        directions = _directions(state, free, active) if free.size else np.zeros((active.size, 0))
        active, directions, norms, gains = _least_squares_points(system, free, state, active, directions, norms, iteration, closed_at)
        if iteration == max_iterations or free.size == 0:
            for k in active.tolist():
                state.results[k] = _failure(qs[k], residuals[k], iteration, wheres[k] if wheres else "")
            break
        if not active.size:
            break
        active = _line_searches(system, free, state, active, directions, norms, gains, iteration)
    return _solutions(state, free, closed_at, keep_inverses or inverses is not None)


def _least_squares_points(
    system: ClosureSystem,
    free: np.ndarray,
    state: _State,
    active: np.ndarray,
    directions: np.ndarray,
    norms: np.ndarray,
    iteration: int,
    closed_at: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The poses of :func:`solve_many` at a least-squares point within the bounds (:func:`_least_squares_gain`)
    converge at ``iteration`` (``closed_at``); returns the others' (active, directions, norms, gains)."""
    near = np.flatnonzero(norms <= system._bound2)
    if not near.size:
        return active, directions, norms, norms
    keep, gains = np.ones(active.size, dtype=bool), norms.copy()
    for i in near:
        k = active[i]
        if not state.fresh[k]:
            continue
        gain = _least_squares_gain(system, state.jacobians[k][:, free], directions[i], state.residuals[k], state.tol)
        if gain is None:
            closed_at[k] = iteration
            keep[i] = False
        else:
            gains[i] = gain
    return active[keep], directions[keep], norms[keep], gains[keep]


@dataclass
class _State:
    """The stacked state of :func:`solve_many` that its line searches update in place.

    ``chord[k]``: pose k steps with its approximate inverse ``inverses[k]``;
    ``approximate[k]``: ``inverses[k]`` holds one (refined at the answer).
    """

    qs: np.ndarray
    residuals: np.ndarray
    jacobians: np.ndarray
    fresh: np.ndarray
    results: list
    wheres: list[str] | None
    tol: float
    inverses: np.ndarray
    chord: np.ndarray
    approximate: np.ndarray


def _approximations(inverses: list[np.ndarray | None] | None, count: int, cols: int, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, cols, rows) stacked approximate inverses (zeros where none), and twice the mask of the poses that have one."""
    given = np.zeros(count, dtype=bool)
    if inverses is None or rows != cols or not rows:
        return np.zeros((count, cols, rows)), given, given.copy()
    if all(inverse is not None for inverse in inverses):  # the usual case: one copy
        stacked = np.array(inverses, dtype=float)
        if stacked.shape == (count, cols, rows):
            given[:] = True
            return stacked, given, given.copy()
    stacked = np.zeros((count, cols, rows))
    for k, inverse in enumerate(inverses):
        if inverse is not None and np.shape(inverse) == (cols, rows):
            stacked[k], given[k] = inverse, True
    return stacked, given, given.copy()


def _directions(state: _State, free: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The steps of the active poses: -X r (chord poses), Gauss-Newton's from their Jacobians (the others)."""
    chord = state.chord[active]
    if not chord.any():
        return _least_squares_steps(state.jacobians[active][:, :, free], state.residuals[active])
    out = np.empty((len(active), free.size))
    poses = active[chord]
    out[chord] = -np.einsum("kij,kj->ki", state.inverses[poses], state.residuals[poses])
    if not chord.all():
        poses = active[~chord]
        out[~chord] = _least_squares_steps(state.jacobians[poses][:, :, free], state.residuals[poses])
    return out


def _line_searches(
    system: ClosureSystem,
    free: np.ndarray,
    state: _State,
    active: np.ndarray,
    directions: np.ndarray,
    norms: np.ndarray,
    gains: np.ndarray,
    iteration: int,
) -> np.ndarray:
    """One step of :func:`solve` at each active pose (in place): the full step, else backtracking; the poses still going.

    ``gains``: per pose, what its step can take off |r|^2 (:func:`_least_squares_gain`).  A chord pose
    whose step shrank |r| less than CHORD_RATE times gets its Jacobian and, after the loop, its inverse
    refined there (:func:`_refresh`).
    """
    model, size, tol = system.model, system.size, state.tol
    tol2, rate2 = tol * tol, CHORD_RATE * CHORD_RATE
    safe2 = CHORD_SAFETY * CHORD_SAFETY * tol2
    integrate, trial, jacobian = pin.integrate, system._trial_residual, system._jacobian
    qs, residuals, jacobians = state.qs, state.residuals, state.jacobians
    poses = active.tolist()
    # Python bools, floats, ints and views (made in one pass each): the loop below is per pose.
    fresh, chord, previous = state.fresh[active].tolist(), state.chord[active].tolist(), norms.tolist()
    steps = np.zeros((len(active), model.nv))
    steps[:, free] = directions
    configurations, step_rows = list(qs), list(steps)  # views: configurations[k] follows qs[k]
    going = np.ones(len(active), dtype=bool)
    gain = gains.tolist()
    refresh = []
    for i, k in enumerate(poses):
        q_try = integrate(model, configurations[k], step_rows[i])
        residual_try = trial(q_try)
        norm, alpha = residual_try @ residual_try, 1.0
        if not norm < previous[i] - 1e-4 * gain[i]:
            direction, alpha = directions[i], 0.5
            if not fresh[i]:  # the chord step failed: Newton's, from the Jacobian at q
                residuals[k], jacobians[k] = system.residual_and_jacobian(qs[k])
                direction, fresh[i], alpha, chord[i], gain[i] = (
                    _least_squares_step(jacobians[k].T[free].T, residuals[k]), True, 1.0, False, previous[i]
                )
            q_try, residual_try, alpha = _backtrack(system, qs[k], direction, free, previous[i], alpha, gain[i])
            if q_try is None:
                state.results[k] = _failure(qs[k], residuals[k], iteration, state.wheres[k] if state.wheres else "")
                going[i] = False
                continue
            norm = residual_try @ residual_try
        qs[k], residuals[k] = q_try, residual_try
        if chord[i]:  # its Jacobian once closed, or where the chord steps slow down (unless the next one closes)
            closed = norm < tol2 or _closed(norm, residual_try, size, tol, tol2)
            fresh[i] = closed or not (norm <= rate2 * previous[i] or norm * norm < safe2 * previous[i])
            if fresh[i] and not closed:
                refresh.append(k)
        else:
            fresh[i] = _wants_jacobian(norm, residual_try, previous[i], alpha, size, tol, tol2)
        if fresh[i]:
            jacobians[k] = jacobian()
    state.fresh[active], state.chord[active] = fresh, chord
    if refresh:
        _refresh(state, free, np.array(refresh))
    return active[going]


def _refresh(state: _State, free: np.ndarray, poses: np.ndarray) -> None:
    """Chord poses whose steps slowed down: their inverses refined to their fresh Jacobians (Newton steps next);
    a pose whose inverse does not refine steps as :func:`solve` from there on."""
    refined, ok = refine_inverses(state.jacobians[poses][:, :, free], state.inverses[poses])
    state.inverses[poses[ok]] = refined[ok]
    state.chord[poses[~ok]] = False


def _solutions(state: _State, free: np.ndarray, closed_at: np.ndarray, keep: bool) -> list:
    """The results of :func:`solve_many`: each converged pose's Solution, with its inverse for square blocks when ``keep``."""
    done = np.flatnonzero(closed_at >= 0)
    inverses: list = [None] * len(closed_at)
    if keep and done.size and state.jacobians.shape[1] == free.size:
        every = done.size == len(closed_at)
        blocks = (state.jacobians if every else state.jacobians[done])[:, :, free]
        approximate = state.approximate if every else state.approximate[done]
        if approximate.all():
            exact, ok = refine_inverses(blocks, state.inverses if every else state.inverses[done])
        else:
            exact, ok = np.empty_like(blocks), np.zeros(done.size, dtype=bool)
            if approximate.any():
                exact[approximate], ok[approximate] = refine_inverses(blocks[approximate], state.inverses[done[approximate]])
        if not ok.all():
            rest = np.flatnonzero(~ok)
            exact[rest], ok[rest] = _lapack_inverses(blocks[rest])
        for k, inverse, kept in zip(done.tolist(), list(exact), ok.tolist()):
            if kept:
                inverses[k] = inverse
    # Views into the stacked arrays, made in one pass each (Python lists: the loop is per pose).
    qs, residuals, jacobians, results, iterations = list(state.qs), list(state.residuals), list(state.jacobians), state.results, closed_at.tolist()
    for k in done.tolist():
        results[k] = Solution(qs[k], residuals[k], jacobians[k], iterations[k], inverses[k], free)
    return results


def refine_inverses(matrices: np.ndarray, approximations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Newton-Schulz refinement X <- X + X (I - A X) of approximate inverses X of square matrices A (K, n, n).

    Converges quadratically where |I - A X| < 1 (an inverse at a nearby
    configuration or model: 1e-4 -> 1e-8 -> round-off), each step two
    batched products (a tenth of a batched LAPACK inverse of a 15 x 15).
    Returns the refined X and, per matrix, whether |I - A X|_F fell to
    INVERSE_TOLERANCE within INVERSE_STEPS (the step from there leaves
    |I - A X| at its square, 1e-14, and round-off) and X passes the
    conditioning bound |X|_F |A|_F <= 1e8 of the LU steps; where not, the
    caller inverts otherwise.  All matrices step together (no gathers)
    until each has converged or diverged.
    """
    x = np.array(approximations, dtype=float)
    identity = np.eye(matrices.shape[1])
    error, product = np.empty_like(x), np.empty_like(x)
    ok = np.zeros(len(matrices), dtype=bool)
    going = np.ones(len(matrices), dtype=bool)
    with np.errstate(all="ignore"):  # a diverging X may overflow: it is given up
        for _ in range(INVERSE_STEPS):
            np.matmul(matrices, x, out=error)
            np.subtract(identity, error, out=error)
            norm = np.sqrt(np.einsum("kij,kij->k", error, error))
            x += np.matmul(x, error, out=product)
            ok |= going & (norm <= INVERSE_TOLERANCE)
            going &= ~ok & (norm < 0.5)  # diverging or NaN: given up
            if not going.any():
                break
        bound = np.einsum("kij,kij->k", x, x) * np.einsum("kij,kij->k", matrices, matrices)
    return x, ok & (bound <= 1e16)


def _lapack_inverses(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LAPACK inverses of square matrices (K, n, n), and which pass |A^-1|_F |A|_F <= 1e8 (an exactly singular one: False)."""
    out = np.zeros_like(matrices)
    if not len(matrices):
        return out, np.zeros(0, dtype=bool)
    try:
        out[:] = np.linalg.inv(matrices)
    except np.linalg.LinAlgError:
        ok = np.zeros(len(matrices), dtype=bool)
        for k, matrix in enumerate(matrices):
            try:
                out[k], ok[k] = np.linalg.inv(matrix), True
            except np.linalg.LinAlgError:
                continue
    else:
        ok = np.ones(len(matrices), dtype=bool)
    bound = np.einsum("kij,kij->k", out, out) * np.einsum("kij,kij->k", matrices, matrices)
    return out, ok & (bound <= 1e16)


def _backtrack(
    system: ClosureSystem, q: np.ndarray, direction: np.ndarray, free: np.ndarray, norm: float, alpha: float = 0.5, gain: float | None = None
) -> tuple:
    """The line search of :func:`solve` from step ``alpha`` (its full step failed: 1/2, 1/4 ...): (q, residual, alpha),
    or (None, None, 0).  ``gain``: what the full step can take off |r|^2 (default ``norm``, :func:`_least_squares_gain`)."""
    gain = norm if gain is None else gain
    step = np.zeros(system.model.nv)
    while alpha > 1e-6:
        step[free] = direction if alpha == 1.0 else alpha * direction
        q_try = pin.integrate(system.model, q, step)
        residual_try = system._trial_residual(q_try)
        if residual_try @ residual_try < norm - 1e-4 * alpha * gain:
            return q_try, residual_try, alpha
        alpha *= 0.5
    return None, None, 0.0


def _failure(q: np.ndarray, residual: np.ndarray, iteration: int, where: str) -> ConvergenceError:
    """The ConvergenceError of a closure solve that stopped at q (``residual`` there) after ``iteration`` iterations."""
    error = abs(residual).max() if residual.size else 0.0
    failure = ConvergenceError(
        where or "closure", error, iteration, "the loops cannot be closed here: outside the workspace or a bad initial guess"
    )
    failure.q = np.array(q)  # where the solver stopped, to say which closure stays open
    return failure


def _least_squares_steps(jacobians: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """:func:`_least_squares_step` for stacked Jacobians (K, r, c) and residuals (K, r): one batched LU.

    A pose whose LU step is blown up (|step| |J|_F > 1e8 |r|) or whose matrix
    is singular takes the single-pose path (minimum-norm least squares).
    """
    count, rows, cols = jacobians.shape
    if rows != cols:
        return np.array([_least_squares_step(j, r) for j, r in zip(jacobians, residuals)])
    try:
        steps = np.linalg.solve(jacobians, residuals[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return np.array([_least_squares_step(j, r) for j, r in zip(jacobians, residuals)])
    blown = ~(
        np.einsum("ki,ki->k", steps, steps) * np.einsum("kij,kij->k", jacobians, jacobians)
        <= 1e16 * np.einsum("ki,ki->k", residuals, residuals)
    )
    for k in np.flatnonzero(blown):
        steps[k] = -_least_squares_step(jacobians[k], residuals[k])
    return -steps


_LAPACK = None


def polish(system: ClosureSystem, q: np.ndarray, free: np.ndarray, steps: int = 2) -> np.ndarray:
    """Gauss-Newton steps past the convergence threshold, each kept only if it lowers the residual.

    ``solve`` stops as soon as the residual is below 1e-12; central
    differences divide by a small step and want the closure to round-off.
    """
    if not system.size:
        return q
    model = system.model
    residual, jacobian = system.residual_and_jacobian(q)
    step = np.zeros(model.nv)
    for _ in range(steps):
        step[:] = 0.0
        step[free] = _least_squares_step(jacobian[:, free], residual)
        q_try = pin.integrate(model, q, step)
        residual_try, jacobian_try = system.residual_and_jacobian(q_try)
        if not residual_try @ residual_try < residual @ residual:
            break
        q, residual, jacobian = q_try, residual_try, jacobian_try
    return q


def lapack():
    """``scipy.linalg.lapack`` once SciPy's linear algebra is loaded, else :class:`_NumpyLapack`.

    Importing ``scipy.linalg`` costs 0.3-0.5 s; loading a robot (a few Newton
    iterations to assemble home) or printing its summary must not pay that.
    Commands that compute (fits, batches) import SciPy anyway, and from then
    on the direct LAPACK calls (3-5 times faster than numpy's wrappers on
    these small matrices) are used.
    """
    global _LAPACK
    if _LAPACK is None:
        if "scipy.linalg" not in sys.modules:
            return _NUMPY_LAPACK
        from scipy.linalg import lapack as module

        _LAPACK = module
    return _LAPACK


class _NumpyLapack:
    """The two LAPACK calls mc-pin makes, with scipy.linalg.lapack's signatures, on numpy.linalg."""

    @staticmethod
    def dgesv(a: np.ndarray, b: np.ndarray) -> tuple:
        """(lu, piv, x, info): x solves a x = b; info > 0 for a singular a (lu and piv not computed)."""
        try:
            return None, None, np.linalg.solve(a, b), 0
        except np.linalg.LinAlgError:
            return None, None, np.zeros_like(b), 1

    @staticmethod
    def dgesdd(a: np.ndarray, compute_uv: int = 1) -> tuple:
        """(u, s, vt, info) with compute_uv=0: the singular values s only."""
        if compute_uv:
            u, s, vt = np.linalg.svd(a, full_matrices=False)
            return u, s, vt, 0
        return None, np.linalg.svd(a, compute_uv=False), None, 0


_NUMPY_LAPACK = _NumpyLapack()


def _least_squares_step(jacobian: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Minimum-norm Gauss-Newton step -J^+ r (singular values below RCOND s_max dropped).

    A square system is first solved by LU (3-4 times faster); that step is
    kept only when it is not blown up by a (numerically) singular matrix:
    |step| |J|_F <= 1e8 |r|.  Otherwise, as for consistently redundant rows
    (planar loops closed in 6d, whose round-off singular values LU would
    invert), the SVD pseudo-inverse gives the minimum-norm step.
    """
    rows, cols = jacobian.shape
    if rows == cols:
        # LAPACK gesv directly: what np.linalg.solve calls, without its overhead.
        _, _, step, info = (_LAPACK or lapack()).dgesv(jacobian, residual)
        # |step| |J|_F <= 1e8 |r|, squared.
        if info == 0:
            entries = jacobian.ravel(order="K")  # no copy for C- or F-ordered arrays
            if (step @ step) * (entries @ entries) <= 1e16 * (residual @ residual):
                return -step
    return -np.linalg.lstsq(jacobian, residual, rcond=RCOND)[0]
