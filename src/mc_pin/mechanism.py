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
1e-12, every joint within its limits, and the condition number of
dg^-1/dj_v below :data:`SINGULARITY_BOUND`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin

from .closure import Closure, ClosureSystem, Solution, solve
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

#: Joint limits are enforced with this slack (m or rad), for round-off.
LIMIT_SLACK = 1e-9

OnError = Literal["raise", "skip"]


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
            )
            for j in range(1, model.njoints)
        }
        self.joints = joints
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
        self.system = ClosureSystem(model, self.closures)
        self._data = model.createData()
        self.q_home = self._assemble_home(q_guess)
        self.mobility, self.independent = self._analyse()

    # ------------------------------------------------------------------ set-up

    def derived(self, model: pin.Model, closures: list[Closure], offsets: np.ndarray | None = None) -> Mechanism:
        """A new mechanism with another model and closures, same file and classes.

        Used by parameter application; the nominal mechanism is not touched.
        """
        offsets_by_name = dict(zip([j.name for j in self.actuated], self.offsets if offsets is None else offsets))
        description = Description(
            self.source, self.description.urdf, model, list(closures), [j.name for j in self.actuated],
            {k: float(v) for k, v in offsets_by_name.items()},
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
        last_error: McPinError | None = None
        for guess in guesses:
            for free in (self._nonarm_v, np.arange(self.model.nv)):
                try:
                    return solve(self.system, guess, free, where=f"{self.source}: assembly").q
                except ConvergenceError as error:
                    last_error = error
        raise RobotFileError(
            self.source,
            f"cannot assemble the mechanism: {last_error.what if last_error else ''}",
            "check the closure frames and the joint limits",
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
        return _values(self.model, self.arm, q)

    def actuator_values(self, q: np.ndarray) -> np.ndarray:
        """Actuator values a_v in configuration q (true values, not readings)."""
        return _values(self.model, self.actuated, q)

    def with_arm(self, q: np.ndarray, j_v: np.ndarray) -> np.ndarray:
        return _with_values(q, self.arm, j_v)

    def with_actuators(self, q: np.ndarray, a_v: np.ndarray) -> np.ndarray:
        return _with_values(q, self.actuated, a_v)

    def arm_ranges(self) -> np.ndarray:
        """(n, 2) lower and upper limits of the arm joints (inf where none)."""
        return np.array([[j.lower, j.upper] if j.has_range else [-np.inf, np.inf] for j in self.arm])

    def actuator_ranges(self) -> np.ndarray:
        """(m, 2) lower and upper limits of the actuated joints (inf where none)."""
        return np.array([[j.lower, j.upper] if j.has_range else [-np.inf, np.inf] for j in self.actuated])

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
    ) -> tuple[np.ndarray, float]:
        """f^-1: arm joints reaching a tool pose (eq. 2), by Gauss-Newton on the arm.

        Least squares when the arm cannot reach every pose (fewer than 6 arm
        joints): the residual is returned, log6 of the pose error in world axes
        at the tool point (m and rad mixed; position error only when
        ``position_only``).
        """
        q = self.with_arm(self.q_home, self.arm_values(self.q_home) if guess is None else guess)
        rows = slice(0, 3) if position_only else slice(0, 6)
        error = np.inf
        step = np.zeros(self.model.nv)
        for _ in range(max_iterations):
            residual, jac = self._pose_error(q, tool_to_world, rows)
            new_error = float(np.linalg.norm(residual))
            direction = -np.linalg.lstsq(jac[:, self._arm_v], residual, rcond=1e-12)[0]
            if new_error < 1e-13 or np.linalg.norm(direction) < 1e-14 or abs(error - new_error) < 1e-16:
                error = new_error
                break
            error = new_error
            alpha = 1.0
            while alpha > 1e-6:
                step[:] = 0.0
                step[self._arm_v] = alpha * direction
                q_try = pin.integrate(self.model, q, step)
                if np.linalg.norm(self._pose_error(q_try, tool_to_world, rows)[0]) < error:
                    break
                alpha *= 0.5
            else:
                break
            q = q_try
        return self.arm_values(q), error

    def _pose_error(self, q: np.ndarray, target: pin.SE3, rows: slice) -> tuple[np.ndarray, np.ndarray]:
        """Error of f(q) w.r.t. target: [p - p*; log3(R R*^T)] in world axes, and its Jacobian."""
        jac = self.tool_jacobian_at(q)
        pose = self._data.oMf[self.tool_frame]
        position = pose.translation - target.translation
        rotation = pin.log3(pose.rotation @ target.rotation.T)
        jac = jac.copy()
        jac[3:] = pin.Jlog3(pose.rotation @ target.rotation.T) @ jac[3:]
        return np.concatenate([position, rotation])[rows], jac[rows]

    # -------------------------------------------------------------- g and g^-1

    def configuration_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the arm at j_v: the solve behind g^-1."""
        if not self.independent:
            raise NotIndependentError(
                where or self.source,
                "the loops constrain the arm joints, so actuator values cannot be computed from arm joints",
                "work from actuator values (joints_from_actuators)",
            )
        j_v = _vector(j_v, self.n_arm, "arm joints")
        self._check_range(self.arm, j_v, where, WorkspaceError, "arm joint")
        q0 = self.with_arm(self.q_home if guess is None else guess, j_v)
        solution = solve(self.system, q0, self._nonarm_v, where=where or "g^-1")
        self._check_solution(solution, where)
        return solution.q

    def actuators_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, on_error: OnError = "raise"):
        """g^-1 (eq. 4): actuator values for arm joints j_v (n,) or (K, n).

        A batch returns a :class:`BatchResult`; each solve is warm-started from
        the previous one.
        """
        j_v = np.asarray(j_v, dtype=float)
        if j_v.ndim == 2:
            return self._batch(self.configuration_from_joints, j_v, self.actuator_values, on_error, guess)
        return self.actuator_values(self.configuration_from_joints(j_v, guess))

    def configuration_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the actuators at a_v: the solve behind g."""
        a_v = _vector(a_v, self.n_actuated, "actuator values")
        self._check_range(self.actuated, a_v, where, ActuatorLimitError, "actuator")
        if guess is None:
            q0 = self.q_home
        else:
            guess = np.asarray(guess, dtype=float)
            q0 = self.with_arm(self.q_home, guess) if guess.shape == (self.n_arm,) else guess
        q0 = self.with_actuators(q0, a_v)
        solution = solve(self.system, q0, self._nonact_v, where=where or "g")
        self._check_solution(solution, where)
        return solution.q

    def joints_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, on_error: OnError = "raise"):
        """g (eq. 3): arm joints for actuator values a_v (m,) or (K, m).

        ``guess`` is arm joints (n,) or a full configuration (nq,).  A batch
        returns a :class:`BatchResult`, warm-starting each solve from the last.
        """
        a_v = np.asarray(a_v, dtype=float)
        if a_v.ndim == 2:
            return self._batch(self.configuration_from_actuators, a_v, self.arm_values, on_error, guess)
        return self.arm_values(self.configuration_from_actuators(a_v, guess))

    def assemble(self, a_v: np.ndarray | None = None) -> np.ndarray:
        """An assembled configuration (at actuator values a_v when given)."""
        if a_v is None:
            return self.q_home.copy()
        return self.configuration_from_actuators(a_v)

    def _batch(self, solver, inputs: np.ndarray, output, on_error: OnError, guess) -> BatchResult:
        values, index, configurations, errors = [], [], [], {}
        q = guess
        for k, row in enumerate(inputs):
            try:
                q_k = solver(row, q, where=f"pose {k}")
            except KinematicsError as error:
                if on_error == "raise":
                    raise
                errors[k] = error
                continue
            q = q_k
            values.append(output(q_k))
            index.append(k)
            configurations.append(q_k)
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
        for joint in self.joints.values():
            if joint.has_range:
                value = q[joint.idx_q]
                if not (joint.lower - LIMIT_SLACK <= value <= joint.upper + LIMIT_SLACK):
                    raise WorkspaceError(
                        where or self.source,
                        f"the solution puts joint '{joint.name}' at {value:.6g}, outside [{joint.lower:.6g}, {joint.upper:.6g}]",
                        "the pose is outside the workspace",
                    )
        if self.independent and self.closures:
            cond = np.linalg.cond(self.inverse_jacobian(solution.jacobian))
            if not cond < SINGULARITY_BOUND:
                raise SingularityError(
                    where or self.source,
                    f"dg^-1/dj_v has condition number {cond:.3g} (bound {SINGULARITY_BOUND:.0g})",
                    "the pose is at or near a singularity",
                )

    # ---------------------------------------------------- implicit derivatives

    def inverse_jacobian(self, closure_jacobian: np.ndarray) -> np.ndarray:
        """dg^-1/dj_v (m x n) from the closure Jacobian at an assembled configuration.

        With the arm coordinates A fixed and the others N solved,
        dq_N/dq_A = -(dc/dq_N)^+ dc/dq_A; the actuator rows of that, plus unit
        rows for actuated arm joints, are dg^-1/dj_v.
        """
        n, m = self.n_arm, self.n_actuated
        result = np.zeros((m, n))
        if closure_jacobian.shape[0]:
            dq_nonarm = -np.linalg.lstsq(
                closure_jacobian[:, self._nonarm_v], closure_jacobian[:, self._arm_v], rcond=1e-12
            )[0]
        else:
            dq_nonarm = np.zeros((len(self._nonarm_v), n))
        for row in range(m):
            if self._act_in_arm[row] >= 0:
                result[row, self._act_in_arm[row]] = 1.0
            else:
                result[row] = dq_nonarm[self._act_in_nonarm[row]]
        return result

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
        }


# --------------------------------------------------------------------- helpers


def _rank(matrix: np.ndarray) -> int:
    if matrix.size == 0:
        return 0
    s = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(s > max(matrix.shape) * np.finfo(float).eps * s[0] * 1e3)) if s[0] > 0 else 0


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
