"""The solvers of a mechanism: g, g^-1 and f^-1, their starts, checks and batches.

:class:`~mc_pin.mechanism.Mechanism` classifies the joints and holds the
state (home configuration, limits, margins); a :class:`Solver` solves on it:

- g (eq. 3): actuator values to arm joints, the non-actuated coordinates by
  Newton iteration on the loop closures (:func:`mc_pin.closure.solve`);
- g^-1 (eq. 4): arm joints to actuator values, the legs closed with the arm
  fixed;
- f^-1 (eq. 2): arm joints reaching a tool pose, by Levenberg-Marquardt;
- batches of g and g^-1 over poses, warm-started, with failures listed.

Every solve checks its own answer before returning: closure residual below
1e-12, every joint within its limits (a revolute angle found one turn away is
brought back), and the condition number of dg^-1/dj_v below
:data:`SINGULARITY_BOUND`.  A solve starts from the guess when given (in a
batch: the previous pose's solution, moved to first order); without one, or
where it fails, the pose takes the assembly-branch rule's solution
(:mod:`mc_pin.branch`: continuation from home, the direct solve its fast path).

A solver keeps caches (first-order tangents, scratch ``pin.Data``): one per
mechanism, not shared between threads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Literal

import numpy as np
import pinocchio as pin

from . import branch
from .closure import RCOND, Solution, lapack, solve, solve_many
from .exceptions import (
    ActuatorLimitError,
    KinematicsError,
    McPinError,
    NotIndependentError,
    SingularityError,
    WorkspaceError,
)

if TYPE_CHECKING:
    from .mechanism import Joint, Mechanism

#: Largest accepted condition number of dg^-1/dj_v (SI units).  MultiCraft's
#: worst case over the paper's workspace is about 30; beyond this bound a pose is
#: reported as (near) singular rather than solved.
SINGULARITY_BOUND = 1e4

#: Largest arm-joint step of f^-1 per iteration (rad or m).
MAX_IK_STEP = 0.05

#: Joint limits are enforced with this slack (m or rad), for round-off.
LIMIT_SLACK = 1e-9

#: Poses per batched Newton when the first failed pose ends the work (Solver.solutions_from_actuators).
FIRST_ERROR_CHUNK = 64

#: Newton iterations of a batch solved without retry (Solver.solutions_from_actuators): its starts
#: are near their solutions (Newton converges quadratically there), a start that needs more is not.
NO_RETRY_ITERATIONS = 8

OnError = Literal["raise", "skip"]

_NO_ROWS = np.zeros(0)

#: Pinocchio revolute joints with one configuration coordinate (the angle):
#: a solution may be shifted by 2 pi on them.
REVOLUTE_JOINTS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")

#: Pinocchio continuous (unbounded revolute) joints: the angle stored as (cos, sin).
CONTINUOUS_JOINTS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")


@dataclass
class BatchResult:
    """Results of a batch of solves.

    Attributes:
        values: One row per solved pose, in input order.
        index: Input row of each solved pose.
        configurations: Full configuration q of each solved pose.
        errors: The exception of each failed pose, by input row.
    """

    values: np.ndarray
    index: np.ndarray
    configurations: np.ndarray
    errors: dict[int, McPinError] = field(default_factory=dict)


class Solver:
    """g, g^-1 and f^-1 on one mechanism (built by it: ``Mechanism`` delegates here)."""

    def __init__(self, mech: Mechanism) -> None:
        self.mech = mech
        model = self.model = mech.model
        self.arm, self.actuated, self.closures, self.joints = mech.arm, mech.actuated, mech.closures, mech.joints
        self.system, self.tool_frame = mech.system, mech.tool_frame
        self._arm_v, self._act_v = mech.arm_v, mech.actuated_v
        self._nonact_v, self._nonarm_v = mech.nonactuated_v, mech.nonarm_v
        self._act_in_nonarm, self._act_in_arm = mech.actuated_in_nonarm, mech.actuated_in_arm
        self._arm_q, self._act_q = mech.arm_q, mech.actuated_q
        ranged = [j for j in self.joints.values() if j.has_range]
        self._ranged_q = np.array([j.idx_q for j in ranged], dtype=int)
        self._ranged_lower = np.array([j.lower - LIMIT_SLACK for j in ranged])
        self._ranged_upper = np.array([j.upper + LIMIT_SLACK for j in ranged])
        self._ranged_revolute = np.array([model.joints[j.id].shortname() in REVOLUTE_JOINTS for j in ranged], dtype=bool)
        self._nonarm_arm_v = np.concatenate([self._nonarm_v, self._arm_v])
        # Position of each arm joint among the non-actuated coordinates (-1: an actuated arm joint).
        position = {int(v): i for i, v in enumerate(self._nonact_v)}
        self._arm_in_nonact = np.array([position.get(int(v), -1) for v in self._arm_v], dtype=int)
        # Revolute arm joints and actuators: their values are compared modulo 2 pi (the same placement).
        self._arm_periodic = periodic(model, self.arm)
        self._act_periodic = periodic(model, self.actuated)
        self._act_rows_arm = np.flatnonzero(self._act_in_arm >= 0)
        self._act_rows_nonarm = np.flatnonzero(self._act_in_arm < 0)
        self._arm_lower = np.array([j.lower if j.has_range else -np.inf for j in self.arm]) - LIMIT_SLACK
        self._arm_upper = np.array([j.upper if j.has_range else np.inf for j in self.arm]) + LIMIT_SLACK
        # Readings may pass their limits by their tolerance (Joint.reading_tolerance).
        tolerance = np.array([j.reading_tolerance for j in self.actuated])
        self._act_lower = np.array([j.lower if j.has_range else -np.inf for j in self.actuated]) - LIMIT_SLACK - tolerance
        self._act_upper = np.array([j.upper if j.has_range else np.inf for j in self.actuated]) + LIMIT_SLACK + tolerance
        self._no_rows_jacobian = np.zeros((0, model.nv))
        # Closure Jacobian at home, for first-order starts of g and g^-1 (_predicted).
        self._home_jacobian = mech.home_closure_jacobian
        self._tangents: dict = {}
        self._solution_tangent: tuple = (None, None)

    # -------------------------------------------------------------------- f^-1

    def joints_from_tool_pose(
        self,
        tool_to_world: pin.SE3,
        guess: np.ndarray | None = None,
        position_only: bool = False,
        max_iterations: int = 100,
        rotation_weight: float | None = None,
    ) -> tuple[np.ndarray, float]:
        """f^-1: arm joints reaching a tool pose (eq. 2), by Levenberg-Marquardt on the arm.

        Least squares when the arm cannot reach every pose (fewer than 6 arm
        joints, such as MultiCraft with n = 5): the position comes first, the
        rotation rows weighing ``rotation_weight`` m/rad (default 1 for 6 or
        more arm joints, 1e-3 for fewer, so the tool point is reached and the
        orientation is as close as the arm allows).  The damping keeps the
        steps finite near singular arm poses (a UR wrist at joint 5 = 0).
        Returns the arm joints and the weighted residual norm,
        [p - p*; w log3(R R*^T)] at the tool point in world axes (position
        only when ``position_only``).
        """
        q = self.mech.with_arm(self.mech.q_home, self.mech.arm_values(self.mech.q_home) if guess is None else guess)
        rows = slice(0, 3) if position_only else slice(0, 6)
        weight = rotation_weight if rotation_weight is not None else (1.0 if self.mech.n_arm >= 6 else 1e-3)
        step = np.zeros(self.model.nv)
        residual, jac = self._pose_error(q, tool_to_world, rows, weight)
        error = float(np.linalg.norm(residual))
        damping = 1e-9
        for _ in range(max_iterations):
            if error < 1e-14:
                break
            arm_jac = jac[:, self._arm_v]
            # Damped least squares min |J d + r|^2 + damping |d|^2, solved on the
            # stacked system (not the normal equations): no drift along the null
            # space of a redundant arm (tool positions on a 5-joint arm).
            stacked = np.vstack([arm_jac, np.eye(self.mech.n_arm)])
            target = np.concatenate([-residual, np.zeros(self.mech.n_arm)])
            improved = False
            while damping < 1e8:
                stacked[len(residual) :] = np.sqrt(damping) * np.eye(self.mech.n_arm)
                direction = np.linalg.lstsq(stacked, target, rcond=None)[0]
                length = np.linalg.norm(direction)
                if length > MAX_IK_STEP:  # a trust region: no leap across a singular pose
                    direction *= MAX_IK_STEP / length
                step[:] = 0.0
                step[self._arm_v] = direction
                q_try = pin.integrate(self.model, q, step)
                residual_try, jac_try = self._pose_error(q_try, tool_to_world, rows, weight)
                error_try = float(np.linalg.norm(residual_try))
                if error_try < error:
                    improved = True
                    break
                damping *= 10.0
            if not improved:
                break
            converged = error - error_try <= 1e-15 * max(error, 1.0) and np.linalg.norm(direction) < 1e-13
            q, residual, jac, error = q_try, residual_try, jac_try, error_try
            damping = max(damping / 10.0, 1e-12)
            if converged:
                break
        return self.mech.arm_values(q), error

    @cached_property
    def _data(self) -> pin.Data:
        """Scratch data of f^-1 (made on first use)."""
        return self.model.createData()

    def _pose_error(self, q: np.ndarray, target: pin.SE3, rows: slice, weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Error of f(q) w.r.t. target: [p - p*; w log3(R R*^T)] in world axes, and its Jacobian."""
        model, data = self.model, self._data
        pin.computeJointJacobians(model, data, q)
        pose = pin.updateFramePlacement(model, data, self.tool_frame)
        jac = pin.getFrameJacobian(model, data, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)
        position = pose.translation - target.translation
        error = pose.rotation @ target.rotation.T
        rotation = pin.log3(error)
        jac = jac.copy()
        jac[3:] = weight * pin.Jlog3(error) @ error.T @ jac[3:]  # d log3(exp(w) M) = Jlog3(M) M^T w
        return np.concatenate([position, weight * rotation])[rows], jac[rows]

    # -------------------------------------------------------------- g and g^-1

    def configuration_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the arm at j_v: the solve behind g^-1."""
        return self._solve_from_joints(j_v, guess, where).q

    def _solve_from_joints(
        self, j_v: np.ndarray, guess: np.ndarray | None, where: str, previous: Solution | None = None
    ) -> Solution:
        if not self.mech.independent:
            raise NotIndependentError(
                where or self.mech.source,
                "the loops constrain the arm joints, so actuator values cannot be computed from arm joints",
                "work from actuator values (joints_from_actuators)",
            )
        j_v = _vector(j_v, self.mech.n_arm, "arm joints")
        if not ((j_v >= self._arm_lower) & (j_v <= self._arm_upper) & np.isfinite(j_v)).all():
            self._check_range(self.arm, j_v, where, WorkspaceError, "arm joint")
        return self._close(self.arm, self._arm_v, self._nonarm_v, j_v, guess, previous, where or "g^-1", where)

    def actuators_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, on_error: OnError = "raise"):
        """g^-1 (eq. 4): actuator values for arm joints j_v (n,) or (K, n).

        A batch returns a :class:`BatchResult`; each solve is warm-started from
        the previous one (from home when home is nearer the pose).
        """
        j_v = np.asarray(j_v, dtype=float)
        if j_v.ndim == 2:
            return self._batch(self._solve_from_joints, j_v, self.mech.actuator_values, on_error, guess)
        return self.mech.actuator_values(self.configuration_from_joints(j_v, guess))

    def configuration_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the actuators at a_v: the solve behind g."""
        return self._solve_from_actuators(a_v, guess, where).q

    def solution_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> Solution:
        """The solve behind g, with the closure residual and Jacobian at its answer (checked)."""
        return self._solve_from_actuators(a_v, guess, where)

    def solutions_from_actuators(
        self,
        a_v: np.ndarray,
        guesses: list[np.ndarray | None] | None = None,
        wheres: list[str] | None = None,
        first_error: bool = False,
        retry: bool = True,
        stay: bool = False,
        inverses: list[np.ndarray | None] | None = None,
        keep_inverses: bool = False,
    ) -> tuple[list[Solution | None], dict[int, KinematicsError]]:
        """The solves behind g at K poses (K, m), each from its own guess (None: from home), at once.

        The first start of every pose (its guess, or home moved to first order)
        goes through one batched Newton (:func:`mc_pin.closure.solve_many`);
        a pose that fails there or fails its checks is solved again alone,
        through every start of :meth:`_close`.  The answers are those of
        :meth:`solution_from_actuators` pose by pose.

        Returns the checked solutions in pose order (None where a pose failed)
        and the error of each failed pose, by row.  With ``first_error``, the
        first failed pose (in row order) ends the work: the poses after it are
        left None, not solved again (a trial point of a fit that leaves many
        poses unreachable costs one failure, not one per pose).  Without
        ``retry``, only the batched Newton from each pose's first start runs:
        a pose it does not solve within :data:`NO_RETRY_ITERATIONS` (or whose
        solution fails the checks) is left None without an error (the caller
        has a better start to try).  With ``stay``, a pose is solved from its
        guess only (see :meth:`_close`).  ``inverses``: per pose, an
        approximate inverse of the closure block over the non-actuated
        coordinates near its guess (the :attr:`Solution.inverse` of its last
        solve), or None: its batched Newton takes chord steps with it
        (:func:`mc_pin.closure.solve_many`).  With ``inverses`` or
        ``keep_inverses``, the batched solutions carry the inverse at their
        answer (for the next call, and for the checks and the stacked
        observation Jacobians).
        """
        a_v = np.atleast_2d(np.asarray(a_v, dtype=float))
        guesses = [None] * len(a_v) if guesses is None else list(guesses)
        wheres = [f"pose {k}" for k in range(len(a_v))] if wheres is None else wheres
        solutions: list[Solution | None] = [None] * len(a_v)
        errors: dict[int, KinematicsError] = {}
        # With first_error, poses in row-ordered chunks: a failed pose stops the
        # work within one chunk (an unreachable pose iterates to the limit).
        size = FIRST_ERROR_CHUNK if first_error else max(len(a_v), 1)
        for begin in range(0, len(a_v), size):
            rows = range(begin, min(begin + size, len(a_v)))
            keep = inverses if inverses is not None else [None] * len(a_v) if keep_inverses else None
            self._solve_rows(a_v, guesses, wheres, rows, solutions, errors, first_error, retry, stay, keep)
            if errors and first_error:
                break
        return solutions, errors

    def _solve_rows(
        self,
        a_v: np.ndarray,
        guesses: list,
        wheres: list[str],
        rows: range,
        solutions: list[Solution | None],
        errors: dict[int, KinematicsError],
        first_error: bool,
        retry: bool = True,
        stay: bool = False,
        inverses: list | None = None,
    ) -> None:
        """:meth:`solutions_from_actuators` on ``rows``: one batched Newton, then each failed pose alone (in place)."""
        if a_v.shape[1] == self.mech.n_actuated:
            inside = ((a_v[rows.start : rows.stop] >= self._act_lower) & (a_v[rows.start : rows.stop] <= self._act_upper)).all(axis=1)
            batched = [k for k, ok in zip(rows, inside) if ok]  # the others are solved alone below (a bad input: its error)
        else:
            batched = []
        if self.closures:
            # Poses with a guess from it; the others on the branch rule's solution (mc_pin.branch).
            warm = [k for k in batched if guesses[k] is not None]
            cold = [k for k in batched if guesses[k] is None]
            iterations = 50 if retry else NO_RETRY_ITERATIONS
            approximations = None if inverses is None else [inverses[k] for k in warm]
            starts = self._first_starts(a_v[warm], [guesses[k] for k in warm])
            where = [wheres[k] or "g" for k in warm]
            results: list = solve_many(self.system, starts, self._nonact_v, max_iterations=iterations, wheres=where, inverses=approximations)
            on_rule = branch.on_branch(self.mech, self._actuator_path, a_v[cold], [wheres[k] or "g" for k in cold], inverses is not None)
            results += on_rule
            batched = warm + cold
            ruled = dict(zip(cold, on_rule))  # a pose the rule does not solve is not solved again
        else:  # a serial arm: nothing to iterate, the limits checked for all poses at once below
            starts = self._first_starts(a_v[batched], [guesses[k] for k in batched])
            results = [Solution(q, _NO_ROWS, self._no_rows_jacobian, 0) for q in starts]
            ruled = {}
        self._keep_checked(batched, results, wheres, solutions)
        if not retry:
            return
        for k in rows:
            if solutions[k] is None:
                try:
                    if k in ruled:
                        self._raise_unsolved(ruled[k], wheres[k])
                    solutions[k] = self._solve_from_actuators(a_v[k], guesses[k], wheres[k], stay=stay)
                except KinematicsError as error:
                    errors[k] = error
                    if first_error:
                        return

    def _raise_unsolved(self, result, where: str) -> None:
        """Raise the error of a pose the branch rule left unsolved: its solve's, or its solution's failed check."""
        if not isinstance(result, Solution):
            raise result
        self._check_solution(result, where)
        raise KinematicsError(where, "the solution fails its checks")  # not reached: the check that failed raises again

    def _first_starts(self, a_v: np.ndarray, guesses: list) -> np.ndarray:
        """(K, nq) first starts of g at actuator values a_v (K, m): each guess, or home moved to first order (None).

        A guess is arm joints (n,) or a configuration (nq,); its actuated
        coordinates are set to a_v.  The moves from home are one product
        with the tangent at home (what :meth:`_predicted` does pose by pose).
        """
        starts = np.empty((len(a_v), self.model.nq))
        cold = [i for i, guess in enumerate(guesses) if guess is None]
        if cold:
            starts[cold] = self._home_starts(a_v[cold]) if self.closures else self.mech.q_home
        for i, guess in enumerate(guesses):
            if guess is not None:
                guess = np.asarray(guess, dtype=float)
                starts[i] = self.mech.with_arm(self.mech.q_home, guess) if guess.shape == (self.mech.n_arm,) else guess
        if self._act_q is not None:
            starts[:, self._act_q] = a_v
        else:
            for i, values in enumerate(a_v):
                starts[i] = with_joint_values(starts[i], self.actuated, values)
        return starts

    def _home_starts(self, a_v: np.ndarray) -> np.ndarray:
        """(K, nq) home with the non-actuated coordinates moved to first order towards actuator values a_v (K, m)."""
        tangent = self._tangent_at(self._home_jacobian, self._act_v, self._nonact_v)
        deltas = shorter_way(a_v - joint_values(self.model, self.actuated, self.mech.q_home), self._act_periodic)
        steps = np.zeros((len(a_v), self.model.nv))
        for step, delta in zip(steps, deltas):  # one product per pose: the same round-off as _predicted
            step[self._nonact_v] = tangent @ delta
        integrate, model, home = pin.integrate, self.model, self.mech.q_home
        return np.array([integrate(model, home, step) for step in steps]).reshape(len(a_v), model.nq)

    def _keep_checked(self, rows: list[int], results: list, wheres: list[str], solutions: list[Solution | None]) -> None:
        """Store the converged ``results`` (of poses ``rows``) that pass the checks, judged at once then one by one."""
        converged = [(k, result) for k, result in zip(rows, results) if isinstance(result, Solution)]
        passed = self._passes_checks([result for _, result in converged])
        for (k, result), ok in zip(converged, passed):
            if not ok:  # the single-pose check: a revolute angle a turn away, a margin, or the error
                try:
                    self._check_solution(result, wheres[k])
                except KinematicsError:
                    continue  # solved again alone, from every start
            solutions[k] = result

    def _solve_from_actuators(
        self, a_v: np.ndarray, guess: np.ndarray | None, where: str, previous: Solution | None = None, stay: bool = False
    ) -> Solution:
        a_v = _vector(a_v, self.mech.n_actuated, "actuator values")
        fraction = self.mech.arm_limit_margin  # estimation's intermediate models: readings were reached
        margin = fraction * (self._act_upper - self._act_lower) if fraction else 0.0
        if not ((a_v >= self._act_lower - margin) & (a_v <= self._act_upper + margin) & np.isfinite(a_v)).all():
            self._check_range(self.actuated, a_v, where, ActuatorLimitError, "actuator", fraction)
        if guess is not None:
            guess = np.asarray(guess, dtype=float)
            if guess.shape == (self.mech.n_arm,):
                guess = self.mech.with_arm(self.mech.q_home, guess)
        return self._close(self.actuated, self._act_v, self._nonact_v, a_v, guess, previous, where or "g", where, stay)

    def _close(
        self,
        fixed: list[Joint],
        fixed_v: np.ndarray,
        free_v: np.ndarray,
        values: np.ndarray,
        guess: np.ndarray | None,
        previous: Solution | None,
        label: str,
        where: str,
        stay: bool = False,
    ) -> Solution:
        """Solve the closures with the joints ``fixed`` at ``values``: from the guess, else by the branch rule.

        The guess is moved to first order along the closed mechanism when
        ``previous``, the solution at the guess, gives its Jacobian.  Without a
        guess, or where it fails (no convergence, limits, singularity), the
        pose takes the solution of the assembly-branch rule
        (:mod:`mc_pin.branch`: continuation from home along the straight path
        of ``fixed``), and its error is raised when that fails too.
        With ``stay`` and a guess, the guess is the only start: a fit that
        follows each pose's assembly branch along its path must not be put
        on another branch by a start from home; where the guess fails (near
        a singular configuration), the fit's step was too long, and the fit
        shortens it.
        """
        if not self.closures:  # a serial arm: nothing to solve, only the limits to check
            solution = Solution(self._with(self.mech.q_home if guess is None else guess, fixed, values), _NO_ROWS, self._no_rows_jacobian, 0)
            self._check_solution(solution, where)
            return solution
        if guess is not None:
            jacobian = previous.jacobian if previous is not None else None
            q0 = self._with(guess, fixed, values) if jacobian is None else self._predicted(guess, jacobian, fixed, fixed_v, free_v, values)
            try:
                solution = solve(self.system, q0, free_v, where=label)
                self._check_solution(solution, where)
                return solution
            except KinematicsError:
                if stay:
                    raise
        # Without a guess, or where it fails: the branch rule's solution (mc_pin.branch).
        path = self._actuator_path if fixed is self.actuated else branch.Path(fixed, fixed_v, free_v)
        (result,) = branch.on_branch(self.mech, path, values[None, :], [label])
        if not isinstance(result, Solution):
            raise result
        self._check_solution(result, where)
        return result

    @cached_property
    def _actuator_path(self) -> branch.Path:
        """What the branch rule moves and solves for g: the actuators, the non-actuated coordinates."""
        return branch.Path(self.actuated, self._act_v, self._nonact_v)

    def _predicted(
        self, base: np.ndarray, jacobian: np.ndarray, fixed: list[Joint], fixed_v: np.ndarray, free_v: np.ndarray, values: np.ndarray
    ) -> np.ndarray:
        """``base`` with ``fixed`` moved to ``values`` and the free coordinates moved to first order.

        The first-order move keeps the closures closed: dq_free = T dq_fixed with
        T = -(dc/dq_free)^+ dc/dq_fixed, the closure Jacobian taken at ``base``
        (assembled).  It spares Newton about one iteration.
        """
        tangent = self._tangent_at(jacobian, fixed_v, free_v)
        current = self.mech.arm_values(base) if fixed is self.arm else joint_values(self.model, fixed, base)
        delta = shorter_way(values - current, self._periodic_of(fixed))
        step = np.zeros(self.model.nv)
        step[free_v] = tangent @ delta
        return self._with(pin.integrate(self.model, base, step), fixed, values)

    def _periodic_of(self, fixed: list[Joint]) -> np.ndarray:
        """Per joint of ``fixed`` (the arm, the actuators or another list), whether it is revolute (see :func:`periodic`)."""
        if fixed is self.arm:
            return self._arm_periodic
        return self._act_periodic if fixed is self.actuated else periodic(self.model, fixed)

    def _tangent_at(self, jacobian: np.ndarray, fixed_v: np.ndarray, free_v: np.ndarray) -> np.ndarray:
        """dq_free/dq_fixed at a configuration of closure Jacobian ``jacobian`` (home's and the last checked solution's cached)."""
        key = id(jacobian), id(free_v)
        cached = self._tangents.get(key)
        if cached is not None and cached[0] is jacobian:
            return cached[1]
        if free_v is self._nonarm_v and self._solution_tangent[0] is jacobian:
            return self._solution_tangent[1]  # computed by _check_solution
        tangent = _tangent(jacobian, free_v, fixed_v)
        if jacobian is self._home_jacobian:
            self._tangents[key] = (jacobian, tangent)
        return tangent

    def _with(self, q: np.ndarray, fixed: list[Joint], values: np.ndarray) -> np.ndarray:
        """A copy of q with the joints ``fixed`` (the arm, the actuators or another list) at ``values``."""
        index = self._arm_q if fixed is self.arm else self._act_q if fixed is self.actuated else None
        if index is None:
            return with_joint_values(q, fixed, values)
        q = np.array(q, dtype=float)
        q[index] = values
        return q

    def joints_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, on_error: OnError = "raise"):
        """g (eq. 3): arm joints for actuator values a_v (m,) or (K, m).

        ``guess`` is arm joints (n,) or a full configuration (nq,).  A batch
        returns a :class:`BatchResult`, warm-starting each solve from the last
        (from home when home is nearer the pose).
        """
        a_v = np.asarray(a_v, dtype=float)
        if a_v.ndim == 2 and guess is None:
            return self._rule_batch(a_v, on_error)
        if a_v.ndim == 2:
            return self._batch(self._solve_from_actuators, a_v, self.mech.arm_values, on_error, guess)
        return self.mech.arm_values(self.configuration_from_actuators(a_v, guess))

    def assemble(self, a_v: np.ndarray | None = None) -> np.ndarray:
        """An assembled configuration (at actuator values a_v when given)."""
        if a_v is None:
            return self.mech.q_home.copy()
        return self.configuration_from_actuators(a_v)

    def _rule_batch(self, a_v: np.ndarray, on_error: OnError) -> BatchResult:
        """g at K poses without a guess, every one by the assembly-branch rule, batched (:meth:`solutions_from_actuators`)."""
        solutions, errors = self.solutions_from_actuators(a_v, None, [f"pose {k}" for k in range(len(a_v))], first_error=on_error == "raise")
        if errors and on_error == "raise":
            raise errors[min(errors)]
        index = np.array([k for k, s in enumerate(solutions) if s is not None], dtype=int)
        configurations = np.array([solutions[k].q for k in index]).reshape(-1, self.model.nq)
        values = np.array([self.mech.arm_values(q) for q in configurations]).reshape(-1, len(self.arm))
        return BatchResult(values, index, configurations, dict(errors))

    def _batch(self, solver, inputs: np.ndarray, output, on_error: OnError, guess) -> BatchResult:
        values, index, configurations = [], [], []
        errors: dict[int, McPinError] = {}
        # The inputs at home: arm joints for g^-1 (whose output is actuators), actuators for g.
        home_values = self.mech.arm_values(self.mech.q_home) if output == self.mech.actuator_values else self.mech.actuator_values(self.mech.q_home)
        periodic_inputs = self._arm_periodic if output == self.mech.actuator_values else self._act_periodic
        q, previous, previous_row = guess, None, None
        prior: Solution | None
        for k, row in enumerate(inputs):
            start, prior = q, previous
            if guess is None or (
                previous_row is not None
                and 16.0 * squares(shorter_way(row - previous_row, periodic_inputs)) > squares(shorter_way(row - home_values, periodic_inputs))
            ):
                # Without a first guess, every pose by the assembly-branch rule (mc_pin.branch), never from the
                # previous one (poses in random order are no path: a chain of warm starts drifts from branch to
                # branch); along a path from a guess, home is the start where it is the nearer one.
                start, prior = None, None
            try:
                solution = solver(row, start, f"pose {k}", prior)
            except KinematicsError as error:
                if on_error == "raise":
                    raise
                errors[k] = error
                continue
            q, previous, previous_row = solution.q, solution, row
            values.append(output(solution.q))
            index.append(k)
            configurations.append(solution.q)
        width = len(self.actuated) if output == self.mech.actuator_values else len(self.arm)
        return BatchResult(
            np.array(values).reshape(-1, width),
            np.array(index, dtype=int),
            np.array(configurations).reshape(-1, self.model.nq),
            errors,
        )

    # ---------------------------------------------------------------- checks

    def _check_range(self, joints: list[Joint], values: np.ndarray, where: str, error, kind: str, fraction: float = 0.0) -> None:
        for joint, value in zip(joints, values):
            margin = fraction * (joint.upper - joint.lower) if joint.has_range else 0.0
            slack = LIMIT_SLACK + max(margin, joint.reading_tolerance if kind == "actuator" else 0.0)
            if joint.has_range and not (joint.lower - slack <= value <= joint.upper + slack):
                raise error(
                    f"{where}: {joint.name}" if where else joint.name,
                    f"{kind} value {value:.6g} is outside [{joint.lower:.6g}, {joint.upper:.6g}]",
                )
            if not np.isfinite(value):
                raise error(f"{where}: {joint.name}" if where else joint.name, f"{kind} value is not finite")

    def _check_solution(self, solution: Solution, where: str) -> None:
        """Limits of every joint and the conditioning of dg^-1/dj_v."""
        q = solution.q
        if not self._within_limits(q):
            # Newton may land on a revolute angle 2 pi away from its range: that
            # is the same placement, so shift it back (in place) where that fits.
            values = q[self._ranged_q]
            shifted = nearest_turn(values, self._ranged_lower, self._ranged_upper)
            fits = self._ranged_revolute & (shifted >= self._ranged_lower) & (shifted <= self._ranged_upper)
            q[self._ranged_q[fits]] = shifted[fits]
            for joint in self.joints.values():
                if joint.has_range:
                    value = q[joint.idx_q]
                    moving = joint.idx_v in self._arm_v or joint.idx_v in self._act_v
                    margin = self.mech.arm_limit_margin * (joint.upper - joint.lower) if moving else 0.0
                    if joint.idx_v in self._act_v:  # a reading may pass the limit by its tolerance
                        margin = max(margin, joint.reading_tolerance)
                    if not (joint.lower - margin - LIMIT_SLACK <= value <= joint.upper + margin + LIMIT_SLACK):
                        raise WorkspaceError(
                            where or self.mech.source,
                            f"the solution puts joint '{joint.name}' at {value:.6g}, outside [{joint.lower:.6g}, {joint.upper:.6g}]",
                            "the pose is outside the workspace",
                        )
        if self.mech.independent and self.closures:
            tangent = self._nonarm_tangent(solution.jacobian)
            # Kept for a first-order start of the next g^-1 solve from this solution.
            self._solution_tangent = (solution.jacobian, tangent)
            singular_values = lapack().dgesdd(self._inverse_jacobian_from(tangent), compute_uv=0)[1]
            cond = singular_values[0] / singular_values[-1] if singular_values[-1] > 0 else np.inf
            if not cond < SINGULARITY_BOUND:
                raise SingularityError(
                    where or self.mech.source,
                    f"dg^-1/dj_v has condition number {cond:.3g} (bound {SINGULARITY_BOUND:.0g})",
                    "the pose is at or near a singularity",
                )

    def _passes_checks(self, solutions: list[Solution]) -> np.ndarray:
        """Per solution, whether it passes :meth:`_check_solution` as it stands, judged over all at once.

        True: every ranged joint within its limits and dg^-1/dj_v conditioned
        below :data:`SINGULARITY_BOUND` (from the closure inverses the batched
        solves end with, else a batched LU; then a bound or the singular values).
        False: not decided here (outside a limit, a singular or blown-up
        block): :meth:`_check_solution` is to judge that one alone.
        """
        if not solutions:
            return np.zeros(0, dtype=bool)
        q = np.array([solution.q for solution in solutions])
        values = q[:, self._ranged_q]
        ok = np.asarray(((values >= self._ranged_lower) & (values <= self._ranged_upper)).all(axis=1))
        if not (self.mech.independent and self.closures) or not ok.any():
            return ok
        cleared = self._cleared_by_inverses(solutions, np.flatnonzero(ok))
        undecided = np.flatnonzero(ok)[~cleared]
        if undecided.size:
            ok[undecided] = self._conditioned_directly([solutions[k] for k in undecided])
        return ok

    def _cleared_by_inverses(self, solutions: list[Solution], poses: np.ndarray) -> np.ndarray:
        """Per pose of ``poses``, whether its closure inverse proves cond(dg^-1/dj_v) < SINGULARITY_BOUND.

        With as many actuators as arm joints, dg/da (the arm rows of
        dq_free/da = -A_free^-1 dc/da, unit rows for actuated arm joints) is
        the inverse of dg^-1/dj_v, so both have one condition number; a pose
        whose :attr:`Solution.inverse` A_free^-1 gives
        |dg/da|_F |(dg/da)^-1|_F < SINGULARITY_BOUND passes (the bound is
        above the 2-norm condition number), and then dc/dq_N of the direct
        route is regular too.  The others (no inverse, other sizes, a larger
        bound) are False: judged directly.
        """
        out = np.zeros(len(poses), dtype=bool)
        # Inverses of this solver's g block (solve_many keeps the very index array it was given).
        free = self._nonact_v
        have = [i for i, k in enumerate(poses.tolist()) if solutions[k].free is free and solutions[k].inverse is not None]
        if self.mech.n_actuated != self.mech.n_arm or not have:
            return out
        chosen = [solutions[k] for k in poses[have].tolist()]
        inverses = np.array([solution.inverse for solution in chosen])
        actuated = np.array([solution.jacobian for solution in chosen])[:, :, self._act_v]
        moves = -(inverses @ actuated)  # dq_free/da
        arm_free = self._arm_in_nonact
        dg = np.zeros((len(have), self.mech.n_arm, self.mech.n_actuated))
        free_rows = np.flatnonzero(arm_free >= 0)
        dg[:, free_rows] = moves[:, arm_free[free_rows]]
        dg[:, self._act_in_arm[self._act_rows_arm], self._act_rows_arm] = 1.0  # actuated arm joints: unit rows
        out[have] = _conditioned(dg, exact=False)
        return out

    def _conditioned_directly(self, solutions: list[Solution]) -> np.ndarray:
        """Per solution, cond(dg^-1/dj_v) < SINGULARITY_BOUND from its closure Jacobian (batched LU; False: not decided)."""
        ok = np.ones(len(solutions), dtype=bool)
        both = np.array([solution.jacobian for solution in solutions])[:, :, self._nonarm_arm_v]
        nonarm, arm = both[:, :, : len(self._nonarm_v)], both[:, :, len(self._nonarm_v) :]
        if nonarm.shape[1] != nonarm.shape[2]:
            ok[:] = False  # rectangular blocks: least squares, pose by pose
            return ok
        try:
            solution = np.linalg.solve(nonarm, arm)
        except np.linalg.LinAlgError:
            ok[:] = False
            return ok
        regular = np.einsum("kij,kij->k", solution, solution) * np.einsum("kij,kij->k", nonarm, nonarm) <= 1e20 * np.einsum(
            "kij,kij->k", arm, arm
        )
        tangent = -solution
        if not self._act_rows_arm.size:
            inverse = tangent[:, self._act_in_nonarm]
        else:
            inverse = np.zeros((len(tangent), self.mech.n_actuated, self.mech.n_arm))
            inverse[:, self._act_rows_arm, self._act_in_arm[self._act_rows_arm]] = 1.0
            inverse[:, self._act_rows_nonarm] = tangent[:, self._act_in_nonarm[self._act_rows_nonarm]]
        return regular & _conditioned(inverse)

    def _within_limits(self, q: np.ndarray) -> bool:
        """Every ranged joint within its limits (with LIMIT_SLACK); False for NaN."""
        values = q[self._ranged_q]
        return bool(((values >= self._ranged_lower) & (values <= self._ranged_upper)).all())

    # ---------------------------------------------------- implicit derivatives

    def inverse_jacobian(self, closure_jacobian: np.ndarray) -> np.ndarray:
        """dg^-1/dj_v (m x n) from the closure Jacobian at an assembled configuration.

        With the arm coordinates A fixed and the others N solved,
        dq_N/dq_A = -(dc/dq_N)^+ dc/dq_A; the actuator rows of that, plus unit
        rows for actuated arm joints, are dg^-1/dj_v.
        """
        return self._inverse_jacobian_from(self._nonarm_tangent(closure_jacobian))

    def _nonarm_tangent(self, closure_jacobian: np.ndarray) -> np.ndarray:
        """dq_N/dq_A = -(dc/dq_N)^+ dc/dq_A (arm coordinates A, the others N)."""
        if not closure_jacobian.shape[0]:
            return np.zeros((len(self._nonarm_v), self.mech.n_arm))
        # One gather, column-major (what LAPACK takes without a copy), then two views.
        both = closure_jacobian.T[self._nonarm_arm_v].T
        nonarm, arm = both[:, : len(self._nonarm_v)], both[:, len(self._nonarm_v) :]
        if nonarm.shape[0] == nonarm.shape[1]:
            # Square and regular (the usual case): LU, 5 times faster than the SVD;
            # kept unless blown up by a (numerically) singular block.
            _, _, solution, info = lapack().dgesv(nonarm, arm)
            if info == 0 and squares(solution) * squares(nonarm) <= 1e20 * squares(arm):
                return -solution
        return -np.linalg.lstsq(nonarm, arm, rcond=1e-12)[0]

    def _inverse_jacobian_from(self, dq_nonarm: np.ndarray) -> np.ndarray:
        """dg^-1/dj_v from dq_N/dq_A: its actuator rows, and unit rows for actuated arm joints."""
        if not self._act_rows_arm.size:  # no actuated arm joint
            return dq_nonarm[self._act_in_nonarm]
        result = np.zeros((self.mech.n_actuated, self.mech.n_arm))
        result[self._act_rows_arm, self._act_in_arm[self._act_rows_arm]] = 1.0
        result[self._act_rows_nonarm] = dq_nonarm[self._act_in_nonarm[self._act_rows_nonarm]]
        return result


# --------------------------------------------------------------------- helpers


def squares(matrix: np.ndarray) -> float:
    """Sum of squared entries (squared Frobenius norm), without a copy for C- or F-ordered arrays."""
    flat = matrix.ravel(order="K")
    return flat @ flat


def _tangent(jacobian: np.ndarray, free_v: np.ndarray, fixed_v: np.ndarray) -> np.ndarray:
    """dq_free/dq_fixed that keeps the closures closed to first order (minimum norm)."""
    free, fixed = jacobian[:, free_v], jacobian[:, fixed_v]
    if free.shape[0] == free.shape[1]:
        _, _, solution, info = lapack().dgesv(free, fixed)
        if info == 0 and abs(solution).max() < 1e6:  # False for NaN too
            return -solution
    return -np.linalg.lstsq(free, fixed, rcond=RCOND)[0]


def _conditioned(matrices: np.ndarray, exact: bool = True) -> np.ndarray:
    """Per stacked matrix (K, m, n), whether its 2-norm condition number s_max / s_min is below SINGULARITY_BOUND.

    Square matrices are first judged by the bound cond_2(M) <= |M|_F |M^-1|_F
    (one batched inverse, a third of the time of the singular values): a
    matrix whose bound is below SINGULARITY_BOUND passes; the others (and
    every matrix of a rectangular or singular stack) get their singular
    values, the exact test of :meth:`Solver._check_solution` (without
    ``exact``: False, the bound alone).
    """
    count, rows, cols = matrices.shape
    undecided = np.arange(count)
    out = np.zeros(count, dtype=bool)
    if rows == cols and count:
        try:
            inverses = np.linalg.inv(matrices)
        except np.linalg.LinAlgError:
            pass
        else:
            bound = np.einsum("kij,kij->k", matrices, matrices) * np.einsum("kij,kij->k", inverses, inverses)
            out = bound < SINGULARITY_BOUND**2  # False for NaN
            undecided = np.flatnonzero(~out)
    if undecided.size and exact:
        singular_values = np.linalg.svd(matrices[undecided], compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = np.where(singular_values[:, -1] > 0, singular_values[:, 0] / singular_values[:, -1], np.inf)
        out[undecided] = cond < SINGULARITY_BOUND
    return out


def periodic(model: pin.Model, joints: list[Joint]) -> np.ndarray:
    """Per 1-DoF joint, whether it is revolute: its angle and the angle 2 pi away are the same placement."""
    return np.array([model.joints[j.id].shortname() in REVOLUTE_JOINTS + CONTINUOUS_JOINTS for j in joints], dtype=bool)


def shorter_way(delta: np.ndarray, revolute: np.ndarray) -> np.ndarray:
    """Differences of joint values (..., n) with the ``revolute`` columns taken the shorter way round, in [-pi, pi] (rad)."""
    if not revolute.any():
        return delta
    delta = np.array(delta, dtype=float)
    delta[..., revolute] -= 2.0 * np.pi * np.round(delta[..., revolute] / (2.0 * np.pi))
    return delta


def nearest_turn(values, lower, upper):
    """Revolute values (rad) shifted by the whole turns that bring them nearest the middle of [lower, upper]."""
    return values - 2.0 * np.pi * np.round((values - 0.5 * (lower + upper)) / (2.0 * np.pi))


def _vector(values: np.ndarray, size: int, what: str) -> np.ndarray:
    values = np.asarray(values, dtype=float).reshape(-1)
    if values.size != size:
        raise KinematicsError(what, f"expected {size} values, got {values.size}")
    return values


def joint_values(model: pin.Model, joints: list[Joint], q: np.ndarray) -> np.ndarray:
    """Values of 1-DoF joints in configuration q (continuous joints: the angle of (cos, sin))."""
    out = np.empty(len(joints))
    for k, joint in enumerate(joints):
        if joint.nq == 1:
            out[k] = q[joint.idx_q]
        else:  # continuous joint: (cos, sin)
            out[k] = np.arctan2(q[joint.idx_q + 1], q[joint.idx_q])
    return out


def with_joint_values(q: np.ndarray, joints: list[Joint], values: np.ndarray) -> np.ndarray:
    """A copy of q with the 1-DoF ``joints`` at ``values``."""
    q = np.array(q, dtype=float)
    for joint, value in zip(joints, np.asarray(values, dtype=float).reshape(-1)):
        if joint.nq == 1:
            q[joint.idx_q] = value
        else:
            q[joint.idx_q : joint.idx_q + 2] = np.cos(value), np.sin(value)
    return q
