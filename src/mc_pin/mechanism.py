"""A closed-loop mechanism: its joint classes and the maps g, g^-1 and f.

Notation of the paper (eqs. 1-4):

- j_v: arm joints, every movable joint on the path from the root to the tool
  frame, root first.  Never measured.
- a_v: actuated joints (transmissions), in file order.  An arm joint may be
  actuated too (MultiCraft's theta6).
- passive joints: all others (the legs' universal joints...).
- f(j_v): tool frame in the world, ``tool_to_world`` (eq. 1).
- g^-1(j_v): actuator values for given arm joints (eq. 4): the legs are closed
  with the arm fixed.
- g(a_v): arm joints for given actuator values (eq. 3): every non-actuated
  coordinate is solved by Newton iteration on the loop closures.

Arm and actuated joints are one-degree-of-freedom joints (revolute, prismatic,
continuous); their values are in rad or m.  Passive joints may be of any type.

Every solve checks its own answer before returning: closure residual below
1e-12, every joint within its limits (a revolute angle found one turn away is
brought back), and the condition number of dg^-1/dj_v below
:data:`SINGULARITY_BOUND`.  A solve starts from the guess when given (in a
batch: the previous pose's solution, moved to first order), else from home
moved to first order along the closed mechanism; a start that fails passes to
the next one, down to plain home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin

from .closure import Closure, ClosureSystem, Solution, lapack, solve
from .description import Description, is_finite_range
from .exceptions import (
    ActuatorLimitError,
    ConvergenceError,
    KinematicsError,
    McPinError,
    NotIndependentError,
    RobotFileError,
    SingularityError,
    UnderdeterminedError,
    UnknownFrameError,
    WorkspaceError,
)

#: Largest accepted condition number of dg^-1/dj_v (SI units).  MultiCraft's
#: worst case over the paper's workspace is about 30; beyond this bound a pose is
#: reported as (near) singular rather than solved.
SINGULARITY_BOUND = 1e4

#: Largest arm-joint step of f^-1 per iteration (rad or m).
MAX_IK_STEP = 0.05

#: Joint limits are enforced with this slack (m or rad), for round-off.
LIMIT_SLACK = 1e-9

OnError = Literal["raise", "skip"]

_NO_ROWS = np.zeros(0)

#: Pinocchio revolute joints with one configuration coordinate (the angle):
#: a solution may be shifted by 2 pi on them.
REVOLUTE_JOINTS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")

#: Half-width of the default sampling window of a joint without limits, by
#: unit: poses of a continuous or unlimited revolute joint are drawn within
#: +-pi rad of its value in the assembled home configuration, those of an
#: unlimited prismatic joint within +-0.1 m (see :meth:`Mechanism.sampling_range`).
DEFAULT_WINDOW = {"rad": math.pi, "m": 0.1}

#: The same for a mechanism with loop closures: +-0.5 rad, +-0.1 m.  A loop
#: changes assembly branch within a turn of its joints (a 5-bar has four), and
#: poses drawn across branches cannot be told apart from the actuator readings.
LOOP_WINDOW = {"rad": 0.5, "m": 0.1}


@dataclass(frozen=True)
class Joint:
    """One Pinocchio joint, with its indices and range (rad or m)."""

    name: str
    id: int
    idx_q: int
    idx_v: int
    nq: int
    nv: int
    lower: float
    upper: float
    unit: str = "rad"

    @property
    def has_range(self) -> bool:
        return self.nq == 1 and is_finite_range(self.lower, self.upper)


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


class Mechanism:
    """A robot with (or without) closed kinematic loops.

    Attributes:
        model: The Pinocchio model (tree of the URDF).
        closures: The loop closures.
        tool_frame: Pinocchio frame id of the tool.
        arm: Arm joints j_v, root to tool.
        actuated: Actuated joints a_v.
        passive: All other joints.
        offsets: Encoder offsets per actuated joint (true = reading + offset).
        independent: True when the arm joints are independent coordinates, so
            g^-1 is defined (as many arm joints as actuators and the loops leave
            the arm joints free).
        mobility: Degrees of freedom of the closed mechanism.
    """

    def __init__(self, description: Description, tool: str = "tool", q_guess: np.ndarray | None = None) -> None:
        self.description = description
        self.model = description.model
        self.closures = list(description.closures)
        self.source = description.source
        model = self.model
        if not model.existFrame(tool):
            names = [f.name for f in model.frames if f.type == pin.BODY][-5:]
            raise UnknownFrameError(
                self.source, f"tool frame '{tool}' not found", "choose --tool among links such as " + ", ".join(names)
            )
        self.tool_name = tool
        self.tool_frame = model.getFrameId(tool)
        joints = {
            model.names[j]: Joint(
                model.names[j],
                j,
                model.joints[j].idx_q,
                model.joints[j].idx_v,
                model.joints[j].nq,
                model.joints[j].nv,
                float(model.lowerPositionLimit[model.joints[j].idx_q]) if model.joints[j].nq == 1 else -np.inf,
                float(model.upperPositionLimit[model.joints[j].idx_q]) if model.joints[j].nq == 1 else np.inf,
                "m" if model.joints[j].shortname().startswith("JointModelP") else "rad",
            )
            for j in range(1, model.njoints)
        }
        self.joints = joints
        ranged = [j for j in joints.values() if j.has_range]
        self._ranged_q = np.array([j.idx_q for j in ranged], dtype=int)
        self._ranged_lower = np.array([j.lower - LIMIT_SLACK for j in ranged])
        self._ranged_upper = np.array([j.upper + LIMIT_SLACK for j in ranged])
        self._ranged_revolute = np.array([model.joints[j.id].shortname() in REVOLUTE_JOINTS for j in ranged], dtype=bool)
        path = []
        j = model.frames[self.tool_frame].parentJoint
        while j > 0:
            path.append(model.names[j])
            j = model.parents[j]
        self.arm = [joints[n] for n in reversed(path)]
        if description.actuated or description.closures:
            self.actuated = [joints[n] for n in description.actuated]
        else:  # a serial arm without transmissions: its arm joints are the motors
            self.actuated = list(self.arm)
        arm_names = {j.name for j in self.arm}
        act_names = {j.name for j in self.actuated}
        self.passive = [j for n, j in joints.items() if n not in arm_names and n not in act_names]
        for joint in self.arm + self.actuated:
            if joint.nv != 1:
                kind = "arm" if joint.name in arm_names else "actuated"
                raise RobotFileError(
                    f"{self.source}: joint '{joint.name}'",
                    f"{kind} joints must have one degree of freedom (this one has {joint.nv})",
                )
        self.offsets = np.array([description.offsets.get(j.name, 0.0) for j in self.actuated])
        self._arm_v = np.array([j.idx_v for j in self.arm], dtype=int)
        self._act_v = np.array([j.idx_v for j in self.actuated], dtype=int)
        self._nonact_v = np.setdiff1d(np.arange(model.nv), self._act_v)
        self._nonarm_v = np.setdiff1d(np.arange(model.nv), self._arm_v)
        # Rows of dq_nonarm that are actuators, and actuators that are arm joints.
        self._act_in_nonarm = np.array(
            [int(np.flatnonzero(self._nonarm_v == v)[0]) if v in self._nonarm_v else -1 for v in self._act_v], dtype=int
        )
        self._act_in_arm = np.array(
            [int(np.flatnonzero(self._arm_v == v)[0]) if v in self._arm_v else -1 for v in self._act_v], dtype=int
        )
        # Configuration indices of the arm and of the actuators when all have nq = 1 (else None).
        self._arm_q = np.array([j.idx_q for j in self.arm], dtype=int) if all(j.nq == 1 for j in self.arm) else None
        self._act_q = np.array([j.idx_q for j in self.actuated], dtype=int) if all(j.nq == 1 for j in self.actuated) else None
        self._nonarm_arm_v = np.concatenate([self._nonarm_v, self._arm_v])
        self._act_rows_arm = np.flatnonzero(self._act_in_arm >= 0)
        self._act_rows_nonarm = np.flatnonzero(self._act_in_arm < 0)
        self._arm_lower = np.array([j.lower if j.has_range else -np.inf for j in self.arm]) - LIMIT_SLACK
        self._arm_upper = np.array([j.upper if j.has_range else np.inf for j in self.arm]) + LIMIT_SLACK
        self._act_lower = np.array([j.lower if j.has_range else -np.inf for j in self.actuated]) - LIMIT_SLACK
        self._act_upper = np.array([j.upper if j.has_range else np.inf for j in self.actuated]) + LIMIT_SLACK
        self.system = ClosureSystem(model, self.closures)
        self._data = model.createData()
        self._no_rows_jacobian = np.zeros((0, model.nv))
        #: Scratch data of mc_pin.derivatives.Linearization (one at a time).
        self.linearization_data = model.createData()
        self.q_home = self._assemble_home(q_guess)
        self.mobility, self.independent = self._analyse()
        #: Arm joints may leave their limits by this fraction of their range in
        #: the solutions of g.  Estimation sets 5 % on its intermediate models: a
        #: measured pose was reached by the robot, and an arm limit at the edge
        #: of the drawn poses (a hexapod's virtual arm) must not veto it, while
        #: the limits still keep g on its assembly branch (a flipped wrist is far
        #: beyond them).
        self.arm_limit_margin = 0.0
        # Closure Jacobian at home, for first-order starts of g and g^-1 (_predicted).
        self._home_jacobian = self.system.residual_and_jacobian(self.q_home)[1]
        self._tangents: dict = {}
        self._solution_tangent: tuple = (None, None)

    # ------------------------------------------------------------------ set-up

    def derived(self, model: pin.Model, closures: list[Closure], offsets: np.ndarray | None = None) -> Mechanism:
        """A new mechanism with another model and closures, same file and classes.

        Used by parameter application; the nominal mechanism is not touched.
        """
        offsets_by_name = dict(zip([j.name for j in self.actuated], self.offsets if offsets is None else offsets))
        description = Description(
            self.source, self.description.urdf, model, list(closures), [j.name for j in self.actuated],
            {k: float(v) for k, v in offsets_by_name.items()},
            self.description.named_closures,
            self.description.rebuilt,
            self.description.notes,
        )
        return Mechanism(description, self.tool_name, q_guess=self.q_home)

    def home_guess(self) -> np.ndarray:
        """Neutral configuration with every ranged 1-DoF joint at mid-range."""
        q = pin.neutral(self.model)
        for joint in self.joints.values():
            if joint.has_range:
                q[joint.idx_q] = 0.5 * (joint.lower + joint.upper)
        return q

    def _assemble_home(self, q_guess: np.ndarray | None) -> np.ndarray:
        if not self.closures:
            return pin.neutral(self.model) if q_guess is None else np.array(q_guess, dtype=float)
        guesses = [] if q_guess is None else [np.array(q_guess, dtype=float)]
        guesses.append(self.home_guess())
        # A singular start (a straight planar chain) traps Gauss-Newton: then
        # retry from seeded perturbations of the home guess.
        rng = np.random.default_rng(0)
        for _ in range(8):
            guesses.append(pin.integrate(self.model, guesses[-1 if q_guess is None else 1], rng.normal(0.0, 0.3, self.model.nv)))
        best: ConvergenceError | None = None
        for guess in guesses:
            for free in (self._nonarm_v, np.arange(self.model.nv)):
                try:
                    return solve(self.system, guess, free, where=f"{self.source}: assembly").q
                except ConvergenceError as error:
                    if best is None or error.residual < best.residual:
                        best = error
        assert best is not None and best.q is not None  # every start failed, and the solver records where it stopped
        closure, residual = self.system.worst_closure(best.q)
        raise RobotFileError(
            self.source,
            f"cannot assemble the mechanism: the loops stay open by {best.residual:.3g} (m or rad) after "
            f"{len(guesses)} starts; the farthest from closed is closure '{closure.name}' "
            f"({closure.kind}, {closure.link1} to {closure.link2}), residual {residual:.3g}",
            "check the closure frames, the closure types and the joint limits",
        )

    def _analyse(self) -> tuple[int, bool]:
        """Mobility, and whether the arm joints are independent coordinates.

        Raises UnderdeterminedError when the actuators leave arm joints free.
        """
        nv = self.model.nv
        if not self.closures:
            free = [j.name for j in self.arm if j.idx_v not in self._act_v]
            if free:
                raise UnderdeterminedError(
                    f"{self.source}: joints {', '.join(free)}",
                    "the actuators do not determine these arm joints (no loop closure constrains them)",
                    "add a transmission or a loop closure",
                )
            return len(self.arm), len(self.arm) == len(self.actuated)
        _, jacobian = self.system.residual_and_jacobian(self.q_home)
        rank_all = _rank(jacobian)
        mobility = nv - rank_all
        nonact = jacobian[:, self._nonact_v]
        _, s, vt = np.linalg.svd(nonact)
        tol = max(nonact.shape) * np.finfo(float).eps * (s[0] if s.size else 1.0) * 1e3
        null = vt[int(np.sum(s > tol)):]
        arm_positions = [int(np.flatnonzero(self._nonact_v == v)[0]) for v in self._arm_v if v in self._nonact_v]
        if null.size and arm_positions:
            moved = np.abs(null[:, arm_positions]).max(axis=0) > 1e-6
            if np.any(moved):
                names = [self.arm[i].name for i, v in enumerate(self._arm_v) if v in self._nonact_v]
                free = [n for n, m in zip(names, moved) if m]
                raise UnderdeterminedError(
                    f"{self.source}: joints {', '.join(free)}",
                    "the actuators do not determine these arm joints",
                    "add a transmission or a loop closure",
                )
        # Passive motions that move neither arm nor actuators (the revolute pair
        # at the 5-bar's 6d closure) are internal, not degrees of freedom.
        passive_v = np.array([j.idx_v + k for j in self.passive for k in range(j.nv)], dtype=int)
        internal = passive_v.size - _rank(jacobian[:, passive_v]) if passive_v.size else 0
        mobility -= internal
        independent = len(self.arm) == len(self.actuated) and _rank(jacobian[:, self._nonarm_v]) == rank_all
        return mobility, independent

    # -------------------------------------------------------------- accessors

    @property
    def n_arm(self) -> int:
        return len(self.arm)

    @property
    def n_actuated(self) -> int:
        return len(self.actuated)

    def arm_values(self, q: np.ndarray) -> np.ndarray:
        """Arm joint values j_v in configuration q."""
        if self._arm_q is not None:
            return np.asarray(q, dtype=float)[self._arm_q]
        return _values(self.model, self.arm, q)

    def actuator_values(self, q: np.ndarray) -> np.ndarray:
        """Actuator values a_v in configuration q (true values, not readings)."""
        if self._act_q is not None:
            return np.asarray(q, dtype=float)[self._act_q]
        return _values(self.model, self.actuated, q)

    def with_arm(self, q: np.ndarray, j_v: np.ndarray) -> np.ndarray:
        return _with_values(q, self.arm, j_v)

    def arm_ranges(self) -> np.ndarray:
        """(n, 2) lower and upper limits of the arm joints (inf where none)."""
        return np.array([[j.lower, j.upper] if j.has_range else [-np.inf, np.inf] for j in self.arm])

    def actuator_ranges(self) -> np.ndarray:
        """(m, 2) lower and upper limits of the actuated joints (inf where none)."""
        return np.array([[j.lower, j.upper] if j.has_range else [-np.inf, np.inf] for j in self.actuated])

    def sampling_range(self, joint: Joint) -> tuple[float, float]:
        """Where poses of a one-DoF joint are drawn (rad or m): its limits, or the default window.

        A joint without limits (continuous, or a file without ``<limit>``) is
        drawn within its value in the assembled home configuration
        ``q_home`` +- :data:`DEFAULT_WINDOW` of its unit (:data:`LOOP_WINDOW`
        when the mechanism has loop closures).  Used by simulation,
        validation, pose planning and the structural identifiability check.
        """
        if joint.has_range:
            return joint.lower, joint.upper
        if joint.nv != 1:
            raise KinematicsError(joint.name, f"a joint with {joint.nv} degrees of freedom has no sampling range")
        home = float(_values(self.model, [joint], self.q_home)[0])
        half = (LOOP_WINDOW if self.closures else DEFAULT_WINDOW)[joint.unit]
        return home - half, home + half

    # -------------------------------------------------------------------- f

    def tool_pose(self, j_v: np.ndarray, q: np.ndarray | None = None) -> pin.SE3:
        """f(j_v): ``tool_to_world`` for arm joints j_v (eq. 1)."""
        q = self.with_arm(self.q_home if q is None else q, j_v)
        return self.tool_pose_at(q)

    def tool_pose_at(self, q: np.ndarray) -> pin.SE3:
        """``tool_to_world`` in configuration q."""
        pin.forwardKinematics(self.model, self._data, q)
        return pin.updateFramePlacement(self.model, self._data, self.tool_frame).copy()

    def tool_jacobian_at(self, q: np.ndarray) -> np.ndarray:
        """Tool-point Jacobian in world axes, [linear; angular] (6 x nv)."""
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateFramePlacement(self.model, self._data, self.tool_frame)
        return pin.getFrameJacobian(self.model, self._data, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)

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
        q = self.with_arm(self.q_home, self.arm_values(self.q_home) if guess is None else guess)
        rows = slice(0, 3) if position_only else slice(0, 6)
        weight = rotation_weight if rotation_weight is not None else (1.0 if self.n_arm >= 6 else 1e-3)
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
            stacked = np.vstack([arm_jac, np.eye(self.n_arm)])
            target = np.concatenate([-residual, np.zeros(self.n_arm)])
            improved = False
            while damping < 1e8:
                stacked[len(residual) :] = np.sqrt(damping) * np.eye(self.n_arm)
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
        return self.arm_values(q), error

    def _pose_error(self, q: np.ndarray, target: pin.SE3, rows: slice, weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Error of f(q) w.r.t. target: [p - p*; w log3(R R*^T)] in world axes, and its Jacobian."""
        jac = self.tool_jacobian_at(q)
        pose = self._data.oMf[self.tool_frame]
        position = pose.translation - target.translation
        rotation = pin.log3(pose.rotation @ target.rotation.T)
        jac = jac.copy()
        jac[3:] = weight * pin.Jlog3(pose.rotation @ target.rotation.T) @ jac[3:]
        return np.concatenate([position, weight * rotation])[rows], jac[rows]

    # -------------------------------------------------------------- g and g^-1

    def configuration_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the arm at j_v: the solve behind g^-1."""
        return self._solve_from_joints(j_v, guess, where).q

    def _solve_from_joints(
        self, j_v: np.ndarray, guess: np.ndarray | None, where: str, previous: Solution | None = None
    ) -> Solution:
        if not self.independent:
            raise NotIndependentError(
                where or self.source,
                "the loops constrain the arm joints, so actuator values cannot be computed from arm joints",
                "work from actuator values (joints_from_actuators)",
            )
        j_v = _vector(j_v, self.n_arm, "arm joints")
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
            return self._batch(self._solve_from_joints, j_v, self.actuator_values, on_error, guess)
        return self.actuator_values(self.configuration_from_joints(j_v, guess))

    def configuration_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the actuators at a_v: the solve behind g."""
        return self._solve_from_actuators(a_v, guess, where).q

    def _solve_from_actuators(
        self, a_v: np.ndarray, guess: np.ndarray | None, where: str, previous: Solution | None = None
    ) -> Solution:
        a_v = _vector(a_v, self.n_actuated, "actuator values")
        if not ((a_v >= self._act_lower) & (a_v <= self._act_upper) & np.isfinite(a_v)).all():
            self._check_range(self.actuated, a_v, where, ActuatorLimitError, "actuator")
        if guess is not None:
            guess = np.asarray(guess, dtype=float)
            if guess.shape == (self.n_arm,):
                guess = self.with_arm(self.q_home, guess)
        return self._close(self.actuated, self._act_v, self._nonact_v, a_v, guess, previous, where or "g", where)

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
    ) -> Solution:
        """Solve the closures with the joints ``fixed`` at ``values``, trying starts in turn.

        Starts: the guess (moved to first order along the closed mechanism when
        ``previous``, the solution at the guess, gives its Jacobian); home moved
        to first order from its own Jacobian; plain home.  A start that fails
        (no convergence, limits, singularity) passes to the next: warm starts far
        from the pose can fail where home does not, and a first-order move from a
        near-singular point can overshoot.  The last start's error is raised.
        """
        if not self.closures:  # a serial arm: nothing to solve, only the limits to check
            solution = Solution(self._with(self.q_home if guess is None else guess, fixed, values), _NO_ROWS, self._no_rows_jacobian, 0)
            self._check_solution(solution, where)
            return solution
        starts = []  # (base configuration, closure Jacobian there for a first-order move, or None)
        if guess is not None:
            starts.append((guess, previous.jacobian if previous is not None and self.closures else None))
        if self.closures:
            starts.append((self.q_home, self._home_jacobian))
        starts.append((self.q_home, None))
        last = len(starts) - 1
        for attempt, (base, jacobian) in enumerate(starts):
            if jacobian is None:
                q0 = self._with(base, fixed, values)
            else:
                q0 = self._predicted(base, jacobian, fixed, fixed_v, free_v, values)
            try:
                solution = solve(self.system, q0, free_v, where=label)
                self._check_solution(solution, where)
                return solution
            except KinematicsError:
                if attempt == last:
                    raise
        raise AssertionError("unreachable")  # pragma: no cover

    def _predicted(
        self, base: np.ndarray, jacobian: np.ndarray, fixed: list[Joint], fixed_v: np.ndarray, free_v: np.ndarray, values: np.ndarray
    ) -> np.ndarray:
        """``base`` with ``fixed`` moved to ``values`` and the free coordinates moved to first order.

        The first-order move keeps the closures closed: dq_free = T dq_fixed with
        T = -(dc/dq_free)^+ dc/dq_fixed, the closure Jacobian taken at ``base``
        (assembled).  It spares Newton about one iteration.
        """
        key = id(jacobian), id(free_v)
        cached = self._tangents.get(key)
        if cached is not None and cached[0] is jacobian:
            tangent = cached[1]
        elif free_v is self._nonarm_v and self._solution_tangent[0] is jacobian:
            tangent = self._solution_tangent[1]  # computed by _check_solution
        else:
            tangent = _tangent(jacobian, free_v, fixed_v)
            if jacobian is self._home_jacobian:
                self._tangents[key] = (jacobian, tangent)
        delta = values - (self.arm_values(base) if fixed is self.arm else _values(self.model, fixed, base))
        if fixed is not self.arm or self._arm_q is None:
            for k, joint in enumerate(fixed):
                if joint.nq == 2:  # continuous joint: the shorter way round
                    delta[k] = math.remainder(delta[k], 2.0 * math.pi)
        step = np.zeros(self.model.nv)
        step[free_v] = tangent @ delta
        return self._with(pin.integrate(self.model, base, step), fixed, values)

    def _with(self, q: np.ndarray, fixed: list[Joint], values: np.ndarray) -> np.ndarray:
        """A copy of q with the joints ``fixed`` (the arm, the actuators or another list) at ``values``."""
        index = self._arm_q if fixed is self.arm else self._act_q if fixed is self.actuated else None
        if index is None:
            return _with_values(q, fixed, values)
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
        if a_v.ndim == 2:
            return self._batch(self._solve_from_actuators, a_v, self.arm_values, on_error, guess)
        return self.arm_values(self.configuration_from_actuators(a_v, guess))

    def assemble(self, a_v: np.ndarray | None = None) -> np.ndarray:
        """An assembled configuration (at actuator values a_v when given)."""
        if a_v is None:
            return self.q_home.copy()
        return self.configuration_from_actuators(a_v)

    def _batch(self, solver, inputs: np.ndarray, output, on_error: OnError, guess) -> BatchResult:
        values, index, configurations = [], [], []
        errors: dict[int, McPinError] = {}
        # The inputs at home: arm joints for g^-1 (whose output is actuators), actuators for g.
        home_values = self.arm_values(self.q_home) if output == self.actuator_values else self.actuator_values(self.q_home)
        q, previous, previous_row = guess, None, None
        prior: Solution | None
        for k, row in enumerate(inputs):
            start, prior = q, previous
            if previous_row is not None and 16.0 * _squares(row - previous_row) > _squares(row - home_values):
                start, prior = None, None  # poses in random order: home is the nearer start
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
        width = len(self.actuated) if output == self.actuator_values else len(self.arm)
        return BatchResult(
            np.array(values).reshape(-1, width),
            np.array(index, dtype=int),
            np.array(configurations).reshape(-1, self.model.nq),
            errors,
        )

    # ---------------------------------------------------------------- checks

    def _check_range(self, joints: list[Joint], values: np.ndarray, where: str, error, kind: str) -> None:
        for joint, value in zip(joints, values):
            if joint.has_range and not (joint.lower - LIMIT_SLACK <= value <= joint.upper + LIMIT_SLACK):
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
            turns = np.round((values - 0.5 * (self._ranged_lower + self._ranged_upper)) / (2 * np.pi))
            shifted = values - 2 * np.pi * turns
            fits = self._ranged_revolute & (shifted >= self._ranged_lower) & (shifted <= self._ranged_upper)
            q[self._ranged_q[fits]] = shifted[fits]
            for joint in self.joints.values():
                if joint.has_range:
                    value = q[joint.idx_q]
                    margin = self.arm_limit_margin * (joint.upper - joint.lower) if joint.idx_v in self._arm_v else 0.0
                    if not (joint.lower - margin - LIMIT_SLACK <= value <= joint.upper + margin + LIMIT_SLACK):
                        raise WorkspaceError(
                            where or self.source,
                            f"the solution puts joint '{joint.name}' at {value:.6g}, outside [{joint.lower:.6g}, {joint.upper:.6g}]",
                            "the pose is outside the workspace",
                        )
        if self.independent and self.closures:
            tangent = self._nonarm_tangent(solution.jacobian)
            # Kept for a first-order start of the next g^-1 solve from this solution.
            self._solution_tangent = (solution.jacobian, tangent)
            singular_values = lapack().dgesdd(self._inverse_jacobian_from(tangent), compute_uv=0)[1]
            cond = singular_values[0] / singular_values[-1] if singular_values[-1] > 0 else np.inf
            if not cond < SINGULARITY_BOUND:
                raise SingularityError(
                    where or self.source,
                    f"dg^-1/dj_v has condition number {cond:.3g} (bound {SINGULARITY_BOUND:.0g})",
                    "the pose is at or near a singularity",
                )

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
            return np.zeros((len(self._nonarm_v), self.n_arm))
        # One gather, column-major (what LAPACK takes without a copy), then two views.
        both = closure_jacobian.T[self._nonarm_arm_v].T
        nonarm, arm = both[:, : len(self._nonarm_v)], both[:, len(self._nonarm_v) :]
        if nonarm.shape[0] == nonarm.shape[1]:
            # Square and regular (the usual case): LU, 5 times faster than the SVD;
            # kept unless blown up by a (numerically) singular block.
            _, _, solution, info = lapack().dgesv(nonarm, arm)
            if info == 0 and _squares(solution) * _squares(nonarm) <= 1e20 * _squares(arm):
                return -solution
        return -np.linalg.lstsq(nonarm, arm, rcond=1e-12)[0]

    def _inverse_jacobian_from(self, dq_nonarm: np.ndarray) -> np.ndarray:
        """dg^-1/dj_v from dq_N/dq_A: its actuator rows, and unit rows for actuated arm joints."""
        if not self._act_rows_arm.size:  # no actuated arm joint
            return dq_nonarm[self._act_in_nonarm]
        result = np.zeros((self.n_actuated, self.n_arm))
        result[self._act_rows_arm, self._act_in_arm[self._act_rows_arm]] = 1.0
        result[self._act_rows_nonarm] = dq_nonarm[self._act_in_nonarm[self._act_rows_nonarm]]
        return result

    def __reduce__(self):
        """Pickle by rebuilding from the description (for joblib workers).

        Pinocchio's constraint models do not pickle; the model and the
        closures do.
        """
        return (Mechanism, (self.description, self.tool_name, self.q_home))

    def describe(self) -> dict:
        """A summary for ``mc-pin info``: joints by class, closures, mobility."""

        def joint_row(joint: Joint) -> dict:
            return {
                "name": joint.name,
                "lower": joint.lower if joint.has_range else None,
                "upper": joint.upper if joint.has_range else None,
            }

        return {
            "source": self.source,
            "tool": self.tool_name,
            "arm_joints": [joint_row(j) for j in self.arm],
            "actuated_joints": [joint_row(j) for j in self.actuated],
            "passive_joints": [joint_row(j) for j in self.passive],
            "closures": [{"name": c.name, "type": c.kind, "frame1": c.link1, "frame2": c.link2} for c in self.closures],
            "mobility": self.mobility,
            "independent_arm_joints": self.independent,
            "rebuilt_joints": {name: kind.upper() for name, kind in self.description.rebuilt.items()},
            "notes": list(self.description.notes),
        }


# --------------------------------------------------------------------- helpers


def _rank(matrix: np.ndarray) -> int:
    if matrix.size == 0:
        return 0
    s = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(s > max(matrix.shape) * np.finfo(float).eps * s[0] * 1e3)) if s[0] > 0 else 0


def _squares(matrix: np.ndarray) -> float:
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
    return -np.linalg.lstsq(free, fixed, rcond=1e-10)[0]


def _vector(values: np.ndarray, size: int, what: str) -> np.ndarray:
    values = np.asarray(values, dtype=float).reshape(-1)
    if values.size != size:
        raise KinematicsError(what, f"expected {size} values, got {values.size}")
    return values


def _values(model: pin.Model, joints: list[Joint], q: np.ndarray) -> np.ndarray:
    out = np.empty(len(joints))
    for k, joint in enumerate(joints):
        if joint.nq == 1:
            out[k] = q[joint.idx_q]
        else:  # continuous joint: (cos, sin)
            out[k] = np.arctan2(q[joint.idx_q + 1], q[joint.idx_q])
    return out


def _with_values(q: np.ndarray, joints: list[Joint], values: np.ndarray) -> np.ndarray:
    q = np.array(q, dtype=float)
    for joint, value in zip(joints, np.asarray(values, dtype=float).reshape(-1)):
        if joint.nq == 1:
            q[joint.idx_q] = value
        else:
            q[joint.idx_q : joint.idx_q + 2] = np.cos(value), np.sin(value)
    return q
