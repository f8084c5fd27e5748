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

The mechanism classifies the joints and holds the state (home configuration,
limits, margins); the solvers behind g, g^-1 and f^-1, their checks and
batches are in :mod:`mc_pin.solvers`, which the methods here call.

Threads: a mechanism may be used from several threads at once.  Everything a
call writes into (Pinocchio ``Data``, the closure system's constraint data,
the solver's warm-start caches) is per thread, behind one accessor,
:meth:`Mechanism.scratch`, built on a thread's first call.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import pinocchio as pin

from .closure import RCOND, Closure, ClosureSystem, precision_null_space, solve
from .description import Description, balls_as_revolutes, is_finite_range
from .exceptions import (
    ActuatorLimitError,
    ConvergenceError,
    DegenerateRobotError,
    KinematicsError,
    NonFiniteInputError,
    OveractuatedError,
    RobotFileError,
    UnderdeterminedError,
    UnknownFrameError,
    WorkspaceError,
)
from .mimic import MimicJoint, mimic_joint
from .relevance import joints_that_matter
from .solvers import (  # noqa: F401  (re-exported: the mechanism's public constants and results)
    LIMIT_SLACK,
    MAX_IK_STEP,
    SINGULARITY_BOUND,
    BatchResult,
    OnError,
    Solver,
    joint_values,
    nearest_turn,
    periodic,
    with_joint_values,
)

#: Half-width of the default sampling window of a joint without limits, by
#: unit: poses of a continuous or unlimited revolute joint are drawn within
#: +-pi rad of its value in the assembled home configuration, those of an
#: unlimited prismatic joint within +-0.1 m (see :meth:`Mechanism.sampling_range`).
DEFAULT_WINDOW = {"rad": math.pi, "m": 0.1}

#: The same for a mechanism with loop closures: +-0.5 rad, +-0.1 m.  A loop
#: changes assembly branch within a turn of its joints (a 5-bar has four), and
#: poses drawn across branches cannot be told apart from the actuator readings.
LOOP_WINDOW = {"rad": 0.5, "m": 0.1}


#: A motion the actuators leave free is internal (a sphere-prism-sphere leg's
#: spin about its own axis) when it moves the tool by at most this fraction of
#: the tool Jacobian's largest entry.  Exactly 0 on the nominal; the placement
#: errors of a calibrated or simulated robot (1e-3 m or rad) bend the spin
#: axis off the sphere centres and give it a second-order tool motion (1.3e-6
#: on Gepetto's wl16-like foot), which is not a degree of freedom.
INTERNAL_MOTION = 1e-5

#: An encoder reading may pass its joint's limit by this fraction of the range
#: (no unit), and at least by READING_FLOOR (m or rad): a reading a little beyond a limit
#: is a measurement (a real torso read 0.18 mm above its upper limit), not a
#: user error.  See :attr:`Joint.reading_tolerance` and :meth:`Mechanism.check_readings`.
READING_TOLERANCE = 0.01

#: The actuator move (rad or m) whose loop opening names how far the loops
#: constrain actuators they should leave free (Mechanism._check_actuators_free).
ACTUATOR_PROBE = 0.1
READING_FLOOR = 1e-3


#: Frame types a tool name is looked up in, in order: a link (its body frame)
#: first, then an operational frame, a fixed joint, a joint, a sensor.
TOOL_FRAME_TYPES = (pin.BODY, pin.OP_FRAME, pin.FIXED_JOINT, pin.JOINT, pin.SENSOR)


def tool_frame_id(model: pin.Model, name: str, source: str = "") -> int:
    """The Pinocchio frame id of a tool frame named ``name``, of the first type of TOOL_FRAME_TYPES that has it.

    A URDF may give a link and a joint the same name (Pinocchio then refuses
    to choose); the link's frame is taken.

    Raises:
        UnknownFrameError: no frame has that name.
    """
    for kind in TOOL_FRAME_TYPES:
        if model.existFrame(name, kind):
            return model.getFrameId(name, kind)
    names = [f.name for f in model.frames if f.type == pin.BODY][-5:]
    raise UnknownFrameError(source, f"tool frame '{name}' not found", "choose --tool among links such as " + ", ".join(names))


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

    @property
    def reading_tolerance(self) -> float:
        """How far a reading of this joint may pass its limits (m or rad; 0 without limits)."""
        return max(READING_TOLERANCE * (self.upper - self.lower), READING_FLOOR) if self.has_range else 0.0


def _finite(where: str, **arrays) -> None:
    """Refuse NaN or infinite inputs of a kinematics function (None entries skipped).

    Raises:
        NonFiniteInputError: naming the argument.
    """
    for name, value in arrays.items():
        if value is None:
            continue
        try:
            finite = bool(np.all(np.isfinite(np.asarray(value, dtype=float))))
        except (TypeError, ValueError):
            raise NonFiniteInputError(where, f"{name} is not an array of numbers") from None
        if not finite:
            raise NonFiniteInputError(where, f"{name} has NaN or infinite values")


def _check_mimics(
    source: str, description: Description, mimics: list[MimicJoint], joints: dict[str, Joint], path: set[int], arm: set[str]
) -> None:
    """Refuse a mimic joint that moves the tool but cannot follow its leader (``path``: joint ids on the
    tool's path, ``arm``: the arm joints' names).

    Raises:
        RobotFileError: a mimic Pinocchio cannot represent, whose leader cannot move the tool, or on
            the path with a leader off it.
    """
    for name, reason in description.mimics.unsupported.items():
        if name in joints:
            raise RobotFileError(f"{source}: joint '{name}' <mimic>", f"moves the tool but cannot follow its leader: {reason}")
    for mimic in mimics:
        if mimic.leader not in joints:
            raise RobotFileError(
                f"{source}: joint '{mimic.name}' <mimic>",
                f"moves the tool but its leader '{mimic.leader}' does not (it is neither on the tool's path nor in a loop coupled to it)",
            )
        if mimic.id in path and mimic.leader not in arm:
            # f(j_v) would depend on a joint off the path (eq. 1 needs the arm joints alone).
            raise RobotFileError(
                f"{source}: joint '{mimic.name}' <mimic>",
                f"is on the tool's path but its leader '{mimic.leader}' is not: f(j_v) would depend on a joint off the path",
                "a mimic on the path must follow an arm joint",
            )


def _joint(model: pin.Model, j: int) -> Joint:
    """Joint ``j`` of the model: its indices, one-coordinate limits (else +-inf) and unit (m for prismatic, else rad)."""
    joint = model.joints[j]
    one = joint.nq == 1
    return Joint(
        model.names[j],
        j,
        joint.idx_q,
        joint.idx_v,
        joint.nq,
        joint.nv,
        float(model.lowerPositionLimit[joint.idx_q]) if one else -np.inf,
        float(model.upperPositionLimit[joint.idx_q]) if one else np.inf,
        "m" if joint.shortname().startswith("JointModelP") else "rad",
    )


def _check_one_dof(source: str, arm: list[Joint], actuated: list[Joint]) -> None:
    """RobotFileError for an arm or actuated joint of more than one degree of freedom."""
    arm_names = {j.name for j in arm}
    for joint in arm + actuated:
        if joint.nv != 1:
            kind = "arm" if joint.name in arm_names else "actuated"
            raise RobotFileError(f"{source}: joint '{joint.name}'", f"{kind} joints must have one degree of freedom (this one has {joint.nv})")


def _check_movable(source: str, model: pin.Model, tool: str, arm: list) -> None:
    """Refuse, at load, a robot nothing can be computed on: no movable joint, or a tool
    frame no joint moves (fixed to the base).

    Raises:
        DegenerateRobotError: naming the file and the tool frame.
    """
    if model.nv == 0:
        raise DegenerateRobotError(source, "the robot has no movable joint (only fixed joints)", "nothing to calibrate")
    if not arm:
        raise DegenerateRobotError(
            f"{source}: tool frame '{tool}'",
            "no joint moves the tool frame (it is fixed to the base)",
            "choose a tool frame on a moving link with --tool",
        )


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
        """``q_guess``: the configuration the loops are assembled from (default the file's assembly
        configuration, :mod:`mc_pin.assembly`, else the mid-range :meth:`home_guess`)."""
        self.source = description.source
        self.tool_name = tool
        relevance = joints_that_matter(description.model, list(description.closures), tool_frame_id(description.model, tool, self.source))
        balls = [description.model.names[j] for j in relevance.path if description.model.joints[j].shortname().startswith("JointModelSpherical")]
        if balls:  # arm joints are 1-DoF coordinates (eqs. 1-4): a ball on the tool's path becomes three revolute joints
            description = balls_as_revolutes(description, balls)
            q_guess = None  # a configuration of the model before
            relevance = joints_that_matter(description.model, list(description.closures), tool_frame_id(description.model, tool, self.source))
        self.description = description
        self.model = model = description.model
        self.tool_frame = tool_frame_id(model, tool, self.source)
        self.closures = list(relevance.closures)
        #: Movable joints that cannot move the tool -> why (see mc_pin.relevance):
        #: not in any joint class, never checked, kept at their neutral value.
        self.ignored = dict(relevance.ignored)
        self.ignored.update({name: "transmission on a fixed joint" for name in description.fixed_transmissions})
        #: Closures of loops that cannot move the tool (left out).
        self.ignored_closures = relevance.ignored_closures
        joints = {model.names[j]: _joint(model, j) for j in range(1, model.njoints) if j in relevance.joints}
        #: The joints that matter, by name (arm, actuated and passive joints).
        self.joints = joints
        self.arm = [joints[model.names[j]] for j in relevance.path]
        #: Mimic joints that matter: they follow their leaders (mc_pin.mimic),
        #: in no joint class, no column or offset of their own.
        self.mimics: list[MimicJoint] = [mimic_joint(model, j) for j in relevance.mimics]
        #: Every joint from the root to the tool, arm and mimic joints, root first (the geometric parameters' order).
        self.chain: list[Joint | MimicJoint] = [
            joints[model.names[j]] if j in relevance.joints else next(m for m in self.mimics if m.id == j) for j in relevance.chain
        ]
        _check_mimics(self.source, description, self.mimics, joints, set(relevance.chain), {j.name for j in self.arm})
        _check_movable(self.source, model, tool, self.arm)
        if self.closures:
            self.actuated = [joints[n] for n in description.actuated if n in joints]
        else:  # a tree: its arm joints are the motors (transmissions elsewhere move no tool)
            self.actuated = list(self.arm)
        arm_names = {j.name for j in self.arm}
        act_names = {j.name for j in self.actuated}
        self.passive = [j for n, j in joints.items() if n not in arm_names and n not in act_names]
        _check_one_dof(self.source, self.arm, self.actuated)
        self.offsets = np.array([description.offsets.get(j.name, 0.0) for j in self.actuated])
        self._index_joints()
        self._workspaces = Workspaces()
        self._assemble(q_guess if q_guess is not None else description.assembly)

    def _assemble(self, q_guess: np.ndarray | None) -> None:
        """What depends on the placements, not on the tree: home assembled (from ``q_guess``), mobility, independence."""
        self._local = threading.local()
        self.q_home = self._assemble_home(q_guess)
        self.mobility, self.independent = self._analyse()
        #: Arm joints and actuators may leave their limits by this fraction of
        #: their range in the solutions of g.  Estimation sets 5 % on its intermediate models: a
        #: measured pose was reached by the robot, and an arm limit at the edge
        #: of the drawn poses (a hexapod's virtual arm) must not veto it, while
        #: the limits still keep g on its assembly branch (a flipped wrist is far
        #: beyond them).
        self.arm_limit_margin = 0.0
        #: The base correction applied to this model (world to root link, see
        #: ParameterSet.apply): the export writes it once, at the root.
        self.world_to_root = pin.SE3.Identity()

    def _index_joints(self) -> None:
        """The read-only index arrays of the joint classes into the model's velocity (and configuration) vectors."""
        self._arm_v = np.array([j.idx_v for j in self.arm], dtype=int)
        self._act_v = np.array([j.idx_v for j in self.actuated], dtype=int)
        #: Velocity indices of the joints that matter (the others never move).
        self._matter_v = np.array(sorted(j.idx_v + k for j in self.joints.values() for k in range(j.nv)), dtype=int)
        self._nonact_v = np.setdiff1d(self._matter_v, self._act_v)
        self._nonarm_v = np.setdiff1d(self._matter_v, self._arm_v)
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
        for index in (self._arm_v, self._act_v, self._nonact_v, self._nonarm_v, self._act_in_nonarm, self._act_in_arm):
            index.flags.writeable = False  # shared through the read-only properties below
        for optional_index in (self._arm_q, self._act_q):
            if optional_index is not None:
                optional_index.flags.writeable = False

    # ------------------------------------------------------------------ set-up

    def derived(self, model: pin.Model, closures: list[Closure], offsets: np.ndarray | None = None) -> Mechanism:
        """A new mechanism with another model and closures, same file and classes.

        Used by parameter application (once per evaluation of a fit); the
        nominal mechanism is not touched.  ``model`` is a copy of this
        mechanism's model with other joint and frame placements, ``closures``
        this mechanism's closures with other frame placements: the tree, hence
        the joint classes and the loops that matter, is this mechanism's, and
        only what depends on the placements is computed again (home assembled
        from this home, mobility, independence).  The result equals
        ``Mechanism(description, tool, q_guess=self.q_home)``, a rebuild from
        the new description, for a fraction of its cost.
        """
        if model.njoints != self.model.njoints or list(model.parents) != list(self.model.parents) or model.nframes != self.model.nframes:
            raise ValueError("derived: the model must be a copy of this mechanism's model (same joints and frames)")
        offsets_by_name = dict(zip([j.name for j in self.actuated], self.offsets if offsets is None else offsets))
        description = replace(
            self.description, model=model, closures=self._all_closures(closures), actuated=[j.name for j in self.actuated],
            offsets={k: float(v) for k, v in offsets_by_name.items()},
        )
        mech = Mechanism.__new__(Mechanism)
        for name in _TREE_ATTRIBUTES:
            setattr(mech, name, getattr(self, name))
        mech.description, mech.model = description, model
        coupled = {closure.name for closure in self.closures}
        mech.closures = [closure for closure in description.closures if closure.name in coupled]
        mech.offsets = np.array([description.offsets.get(j.name, 0.0) for j in self.actuated])
        mech._assemble(self.q_home)
        return mech

    def _all_closures(self, closures: list[Closure]) -> list[Closure]:
        """``closures`` (replacing the coupled ones) and the file's uncoupled closures, in file order."""
        by_name = {c.name: c for c in closures}
        return [by_name.get(c.name, c) for c in self.description.closures]

    def home_guess(self) -> np.ndarray:
        """Neutral configuration with every ranged 1-DoF joint at mid-range."""
        q = pin.neutral(self.model)
        for joint in self.joints.values():
            if joint.has_range:
                q[joint.idx_q] = 0.5 * (joint.lower + joint.upper)
        return q

    def _assemble_home(self, q_guess: np.ndarray | None) -> np.ndarray:
        """Home assembled from ``q_guess`` (else the home guess and its perturbations); its closure Jacobian kept."""
        if not self.closures:
            self._home_closure_jacobian = np.zeros((0, self.model.nv))
            return pin.neutral(self.model) if q_guess is None else np.array(q_guess, dtype=float)
        best: ConvergenceError | None = None
        starts = 0
        for guess in self._home_guesses(q_guess):
            starts += 1
            for free in (self._nonarm_v, self._matter_v):
                try:
                    solution = solve(self.system, guess, free, where=f"{self.source}: assembly")
                    self._home_closure_jacobian = solution.jacobian
                    return solution.q
                except ConvergenceError as error:
                    if best is None or error.residual < best.residual:
                        best = error
        assert best is not None and best.q is not None  # every start failed, and the solver records where it stopped
        closure, residual = self.system.worst_closure(best.q)
        raise RobotFileError(
            self.source,
            f"cannot assemble the mechanism: the loops stay open by {best.residual:.3g} (m or rad) after "
            f"{starts} starts; the farthest from closed is closure '{closure.name}' "
            f"({closure.kind}, {closure.link1} to {closure.link2}), residual {residual:.3g}",
            "check the closure frames, the closure types and the joint limits",
        )

    def _home_guesses(self, q_guess: np.ndarray | None):
        """The starts of the assembly, made one at a time: ``q_guess``, the home guess, then seeded perturbations.

        A singular start (a straight planar chain) traps Gauss-Newton: then the
        perturbations of the home guess are tried.
        """
        if q_guess is not None:
            yield np.array(q_guess, dtype=float)
        home = self.home_guess()
        yield home
        rng, guess = np.random.default_rng(0), home
        for _ in range(8):
            guess = pin.integrate(self.model, guess if q_guess is None else home, rng.normal(0.0, 0.3, self.model.nv))
            yield guess

    @property
    def home_closure_jacobian(self) -> np.ndarray:
        """The closure Jacobian at :attr:`q_home` (rows x nv; no rows for a tree), computed by the assembly."""
        return self._home_closure_jacobian

    def _analyse(self) -> tuple[int, bool]:
        """Mobility, and whether the arm joints are independent coordinates.

        Raises UnderdeterminedError when the actuators leave arm joints free.
        """
        #: Arm joints moved only by internal motions (they move neither the tool nor an actuator).
        self.internal_arm_joints: list[str] = []
        if not self.closures:
            free = [j.name for j in self.arm if j.idx_v not in self._act_v]
            if free:
                raise UnderdeterminedError(
                    f"{self.source}: joints {', '.join(free)}",
                    "the actuators do not determine these arm joints (no loop closure constrains them)",
                    "add a transmission or a loop closure",
                )
            return len(self.arm), len(self.arm) == len(self.actuated)
        jacobian = self._home_closure_jacobian
        rank_all = self._rank(jacobian)
        mobility = len(self._matter_v) - rank_all  # joints that cannot move the tool are no degree of freedom
        self._check_actuators_free(jacobian, rank_all)
        rank, vt = precision_null_space(jacobian[:, self._nonact_v], self.system.bounds)
        null = vt[rank:]
        arm_positions = [int(np.flatnonzero(self._nonact_v == v)[0]) for v in self._arm_v if v in self._nonact_v]
        if null.size and arm_positions:
            moved = np.abs(null[:, arm_positions]).max(axis=0) > 1e-6
            # Determinacy is judged on what calibration needs, the tool pose: a
            # motion the actuators leave free that moves neither the tool nor an
            # actuator (a sphere-prism-sphere leg spinning about its own axis) is
            # internal.  The solvers' minimum-norm steps never move along it, so
            # such a joint keeps its value of the assembled home configuration.
            tool = self._home_tool_jacobian()[:, self._nonact_v]
            scale = max(float(np.abs(tool).max()), 1.0)
            if np.any(moved) and np.abs(tool @ null.T).max() <= INTERNAL_MOTION * scale:
                names = [self.arm[i].name for i, v in enumerate(self._arm_v) if v in self._nonact_v]
                self.internal_arm_joints = [n for n, m in zip(names, moved) if m]
                moved[:] = False
            if np.any(moved):
                names = [self.arm[i].name for i, v in enumerate(self._arm_v) if v in self._nonact_v]
                free = [n for n, m in zip(names, moved) if m]
                raise UnderdeterminedError(
                    f"{self.source}: joints {', '.join(free)}",
                    "the actuators do not determine these arm joints",
                    "add a transmission or a loop closure",
                )
        mobility -= self._internal_motions(jacobian)
        independent = (
            len(self.arm) == len(self.actuated)
            and self._rank(jacobian[:, self._nonarm_v]) == rank_all
            and not self.internal_arm_joints
        )
        return mobility, independent

    def _rank(self, columns: np.ndarray) -> int:
        """Rank of closure-Jacobian columns to the loops' precision (:func:`mc_pin.closure.precision_null_space`)."""
        return precision_null_space(columns, self.system.bounds)[0]

    def _check_actuators_free(self, jacobian: np.ndarray, rank_all: int) -> None:
        """OveractuatedError when the loops constrain the actuators themselves.

        Any small change of the actuators can be met by the other joints
        closing the loops exactly when the closure Jacobian restricted to the
        non-actuated coordinates has the rank of the whole one (ranks relative
        to the largest singular value, at the assembled home).  Otherwise the
        loops leave fewer degrees of freedom than there are actuators: the
        commands cannot be drawn or set independently (a joint meant to be
        spherical written as revolute, a motor listed on a passive joint).
        """
        lost = rank_all - self._rank(jacobian[:, self._nonact_v])
        if lost <= 0:
            return
        # First order: the part of an actuator move the other joints cannot take up opens the loops.
        others = jacobian[:, self._nonact_v]
        opening = jacobian[:, self._act_v] - others @ np.linalg.lstsq(others, jacobian[:, self._act_v], rcond=None)[0]
        _, s, vt = np.linalg.svd(opening)
        rows = np.abs(opening @ vt[0]) * ACTUATOR_PROBE
        sizes = np.cumsum([0] + [c.size for c in self.system.closures])
        worst = int(np.argmax([rows[a:b].max() for a, b in zip(sizes[:-1], sizes[1:])]))
        move = ", ".join(f"{j.name} {x:+.2f}" for j, x in zip(self.actuated, vt[0]) if abs(x) > 0.01)
        raise OveractuatedError(
            f"{self.source}: actuated joints {', '.join(j.name for j in self.actuated)}",
            f"the loops let only {self.n_actuated - lost} of these {self.n_actuated} actuators move independently: "
            f"moving them {ACTUATOR_PROBE:g} (rad or m) along ({move}) opens closure '{self.system.closures[worst].name}' "
            f"by {s[0] * ACTUATOR_PROBE:.3g} (m or rad, to first order)",
            "actuate only joints the loops leave free, or check the joint types (a joint meant to be spherical or universal "
            "written as revolute) and the axes (parallel ones written to a few digits)",
        )

    def _home_tool_jacobian(self) -> np.ndarray:
        """The tool Jacobian at home, [linear; angular] in world axes (6 x nv), for the analysis.

        Computed on the closure system's Pinocchio data when the system runs
        this very model (no mimic joint unfolded): a mechanism derived once per
        fit evaluation makes no data of its own for it.
        """
        system = self.system
        data = system.data if system.kinematics_model is self.model else self.scratch().data
        pin.computeJointJacobians(self.model, data, self.q_home)
        pin.updateFramePlacement(self.model, data, self.tool_frame)
        return pin.getFrameJacobian(self.model, data, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)

    def _internal_motions(self, jacobian: np.ndarray) -> int:
        """How many independent motions of the closed mechanism at home move neither the tool nor an actuator.

        The closed mechanism's motions are the null space of the closure
        Jacobian (over the joints that matter, rank relative to its largest
        singular value).  Along a motion v of it the tool moves by J_tool v and
        the actuators by their components of v: a motion is internal (the
        revolute pair at a 6d closure, a sphere-prism-sphere leg's spin) when
        that stacked motion is at most :data:`INTERNAL_MOTION` times the tool
        Jacobian's scale, the same test as determinacy's.  A perturbed leg's
        spin moves the tool at second order (1e-6 of its scale) and stays
        internal: an absolute rank test counted each as a degree of freedom.
        """
        return self._internal_directions(jacobian).shape[0]

    def _internal_directions(self, jacobian: np.ndarray) -> np.ndarray:
        """(k, len(matter_v)) orthonormal internal motions at home (see :meth:`_internal_motions`), from its closure Jacobian."""
        rank, vt = precision_null_space(jacobian[:, self._matter_v], self.system.bounds)
        null = vt[rank:]
        if not null.shape[0]:
            return null
        tool = self._home_tool_jacobian()[:, self._matter_v]
        actuators = np.zeros((self.n_actuated, self._matter_v.size))
        actuators[np.arange(self.n_actuated), np.searchsorted(self._matter_v, self._act_v)] = 1.0
        _, moved, combinations = np.linalg.svd(np.vstack([tool, actuators]) @ null.T)
        scale = max(float(np.abs(tool).max()), 1.0)
        moving = int(np.sum(moved > INTERNAL_MOTION * scale))
        return combinations[moving:] @ null

    @cached_property
    def internal_v(self) -> np.ndarray:
        """Velocity indices of the coordinates an internal motion at home moves (a leg's spin, a 6d closure's
        revolute pair): their values depend on the solver's path, not on the pose (see :mod:`mc_pin.branch`)."""
        if not self.closures:
            return np.zeros(0, dtype=int)
        directions = self._internal_directions(self._home_closure_jacobian)
        moved = np.abs(directions).max(axis=0, initial=0.0) > 1e-6 if directions.size else np.zeros(self._matter_v.size, dtype=bool)
        return self._matter_v[moved]

    # -------------------------------------------------------------- accessors

    @property
    def arm_v(self) -> np.ndarray:
        """Velocity indices of the arm joints j_v, root to tool (read-only)."""
        return self._arm_v

    @property
    def actuated_v(self) -> np.ndarray:
        """Velocity indices of the actuated joints a_v (read-only)."""
        return self._act_v

    @property
    def nonactuated_v(self) -> np.ndarray:
        """Velocity indices of every non-actuated coordinate: what g solves for (read-only)."""
        return self._nonact_v

    @property
    def nonarm_v(self) -> np.ndarray:
        """Velocity indices of every coordinate but the arm's: what g^-1 solves for (read-only)."""
        return self._nonarm_v

    @property
    def actuated_in_nonarm(self) -> np.ndarray:
        """Per actuator, its position in :attr:`nonarm_v` (-1 for an actuated arm joint; read-only)."""
        return self._act_in_nonarm

    @property
    def actuated_in_arm(self) -> np.ndarray:
        """Per actuator, its position in :attr:`arm_v` (-1 when not an arm joint; read-only)."""
        return self._act_in_arm

    @property
    def arm_q(self) -> np.ndarray | None:
        """Configuration indices of the arm joints when all have nq = 1, else None (read-only)."""
        return self._arm_q

    @property
    def actuated_q(self) -> np.ndarray | None:
        """Configuration indices of the actuated joints when all have nq = 1, else None (read-only)."""
        return self._act_q

    @property
    def solver(self) -> Solver:
        """The solvers of g, g^-1 and f^-1 on this mechanism (:mod:`mc_pin.solvers`)."""
        return self.scratch().solver

    @property
    def unread_columns(self) -> list[str]:
        """Joints whose measurement-file column is allowed and never read: the ignored joints, and the
        mimic joints (their value follows their leader's; a column of theirs is not checked against it)."""
        return [*self.ignored, *(m.name for m in self.mimics)]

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
        return joint_values(self.model, self.arm, q)

    def actuator_values(self, q: np.ndarray) -> np.ndarray:
        """Actuator values a_v in configuration q (true values, not readings)."""
        if self._act_q is not None:
            return np.asarray(q, dtype=float)[self._act_q]
        return joint_values(self.model, self.actuated, q)

    def encoder_readings(self, a_v: np.ndarray) -> np.ndarray:
        """The encoder readings (m,) an encoder reports at true actuator values a_v (m,): a_v - offsets (m or rad).

        A revolute actuator's angle and the angle a whole turn away are the
        same placement (Pinocchio's revolute joints are 2 pi periodic): its
        whole turns are taken off, so that the true value lies within the
        joint's limits where a turn of it fits there, and the reading lies in
        (-pi, pi] for an actuator without limits.  Values a turn cannot bring
        inside the limits are left as they are.
        """
        values = np.asarray(a_v, dtype=float).reshape(self.n_actuated)
        readings = values - self.offsets
        for k in np.flatnonzero(periodic(self.model, self.actuated)):
            joint = self.actuated[k]
            if not joint.has_range:
                readings[k] = math.pi - (math.pi - readings[k]) % (2.0 * math.pi)
                continue
            lower, upper = joint.lower - LIMIT_SLACK, joint.upper + LIMIT_SLACK
            shifted = float(nearest_turn(values[k], joint.lower, joint.upper))
            if not lower <= values[k] <= upper and lower <= shifted <= upper:
                readings[k] = shifted - self.offsets[k]
        return readings

    def with_arm(self, q: np.ndarray, j_v: np.ndarray) -> np.ndarray:
        return with_joint_values(q, self.arm, j_v)

    def arm_ranges(self) -> np.ndarray:
        """(n, 2) lower and upper limits of the arm joints (inf where none)."""
        return np.array([[j.lower, j.upper] if j.has_range else [-np.inf, np.inf] for j in self.arm])

    def actuator_ranges(self) -> np.ndarray:
        """(m, 2) lower and upper limits of the actuated joints (inf where none)."""
        return np.array([[j.lower, j.upper] if j.has_range else [-np.inf, np.inf] for j in self.actuated])

    def check_readings(self, readings: np.ndarray, pose_ids: list[str], source: str) -> list[str]:
        """Encoder readings (K x m, true value = reading + offset) against the actuators' limits.

        Returns the poses with a reading beyond a limit but within the joint's
        :attr:`Joint.reading_tolerance` (accepted: g takes them).

        Raises:
            ActuatorLimitError: a reading beyond the tolerance, naming pose, joint and column.
        """
        values = np.asarray(readings, dtype=float).reshape(-1, self.n_actuated) + self.offsets
        beyond = []
        for k, row in enumerate(values):
            for joint, value in zip(self.actuated, row):
                if not joint.has_range:
                    continue
                excess = max(joint.lower - value, value - joint.upper)
                if excess > joint.reading_tolerance + LIMIT_SLACK:
                    raise ActuatorLimitError(
                        f"{source}: pose {pose_ids[k]}, column '{joint.name}'",
                        f"reading {value:.6g} is {excess:.3g} beyond joint '{joint.name}''s limits "
                        f"[{joint.lower:.6g}, {joint.upper:.6g}] (tolerance {joint.reading_tolerance:.3g})",
                        "check the column's unit and the joint's limits",
                    )
                if excess > LIMIT_SLACK and pose_ids[k] not in beyond:
                    beyond.append(pose_ids[k])
        return beyond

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
        home = float(joint_values(self.model, [joint], self.q_home)[0])
        half = (LOOP_WINDOW if self.closures else DEFAULT_WINDOW)[joint.unit]
        return home - half, home + half

    # -------------------------------------------------------------------- f

    def tool_pose(self, j_v: np.ndarray, q: np.ndarray | None = None, within_limits: bool = False) -> pin.SE3:
        """f(j_v): ``tool_to_world`` for arm joints j_v (eq. 1).

        With ``within_limits``, arm joints beyond their limits raise WorkspaceError
        (by default f is evaluated anywhere, as the paper's f is).

        Raises:
            NonFiniteInputError: NaN or infinite j_v or q.
        """
        _finite(self.source, j_v=j_v, q=q)
        if within_limits:
            self.check_arm_limits(j_v)
        q = self.with_arm(self.q_home if q is None else q, j_v)
        return self.tool_pose_at(q)

    def tool_pose_from_readings(self, readings: np.ndarray, where: str = "") -> pin.SE3 | list[pin.SE3]:
        """``tool_to_world`` for encoder readings as a measurement file gives them (offsets applied: a = reading + offset).

        ``readings``: (m,) for one pose, (K, m) for K (then a list; each pose
        solved on the assembly-branch rule's branch, see :meth:`configurations_from_readings`).
        """
        values = np.asarray(readings, dtype=float)
        wheres = [where or f"pose {k}" for k in range(len(np.atleast_2d(values)))]
        poses = [self.tool_pose_at(q) for q in self.configurations_from_readings(np.atleast_2d(values), wheres)]
        return poses[0] if values.ndim == 1 else poses

    def configurations_from_readings(self, readings: np.ndarray, wheres: list[str] | None = None) -> list[np.ndarray]:
        """g's configurations at K poses of encoder readings (K, m; offsets applied), each on the assembly-branch rule's branch.

        Every pose is solved by the rule of :mod:`mc_pin.branch` (continuation
        from home along the straight actuator path, the direct solve from home
        its fast path), never from the previous pose: poses in random order
        are no path, and a warm start from a pose a few tenths of a radian
        away, or Newton from home alone, can put a four-bar or a leg on its
        other assembly branch (the tool 0.3 m off on a Cassie-like leg).
        All poses go through batched Newton solves.

        Raises:
            KinematicsError: the first pose, in row order, that cannot be assembled.
        """
        values = np.atleast_2d(np.asarray(readings, dtype=float))
        _finite(self.source, readings=values)
        solutions, errors = self.solver.solutions_from_actuators(values + self.offsets, None, wheres, first_error=True)
        if errors:
            raise errors[min(errors)]
        return [s.q for s in solutions if s is not None]

    def check_arm_limits(self, j_v: np.ndarray, where: str = "") -> None:
        """Raise WorkspaceError naming the arm joints of j_v beyond their limits (m or rad)."""
        values = np.asarray(j_v, dtype=float).reshape(-1)
        beyond = [
            f"{joint.name} = {value:.6g} not in [{joint.lower:.6g}, {joint.upper:.6g}]"
            for joint, value in zip(self.arm, values)
            if joint.has_range and not joint.lower - LIMIT_SLACK <= value <= joint.upper + LIMIT_SLACK
        ]
        if beyond:
            raise WorkspaceError(where or self.source, "arm joints beyond their limits: " + "; ".join(beyond))

    def tool_pose_at(self, q: np.ndarray) -> pin.SE3:
        """``tool_to_world`` in configuration q."""
        _finite(self.source, q=q)
        pin.forwardKinematics(self.model, self.scratch().data, q)
        return pin.updateFramePlacement(self.model, self.scratch().data, self.tool_frame).copy()

    def tool_jacobian_at(self, q: np.ndarray) -> np.ndarray:
        """Tool-point Jacobian in world axes, [linear; angular] (6 x nv)."""
        _finite(self.source, q=q)
        pin.computeJointJacobians(self.model, self.scratch().data, q)
        pin.updateFramePlacement(self.model, self.scratch().data, self.tool_frame)
        return pin.getFrameJacobian(self.model, self.scratch().data, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)

    # ------------------------------------------------- solvers (mc_pin.solvers)

    def joints_from_tool_pose(self, tool_to_world: pin.SE3, guess: np.ndarray | None = None, position_only: bool = False,
                              max_iterations: int = 100, rotation_weight: float | None = None,
                              within_limits: bool = False) -> tuple[np.ndarray, float]:
        """f^-1 (eq. 2): arm joints reaching a tool pose; see :meth:`Solver.joints_from_tool_pose`.

        With ``within_limits``, an answer beyond the arm's joint limits raises
        WorkspaceError naming the joints (by default it is returned as found).

        Raises:
            NonFiniteInputError: NaN or infinite pose or guess.
        """
        pose = np.concatenate([np.ravel(tool_to_world.translation), np.ravel(tool_to_world.rotation)])
        _finite(self.source, tool_to_world=pose, guess=guess)
        j_v, residual = self.solver.joints_from_tool_pose(tool_to_world, guess, position_only, max_iterations, rotation_weight)
        if within_limits:
            self.check_arm_limits(j_v, f"{self.source}: f^-1 answer")
        return j_v, residual

    def configuration_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the arm at j_v: the solve behind g^-1."""
        _finite(self.source, j_v=j_v, guess=guess)
        return self.solver.configuration_from_joints(j_v, guess, where)

    def actuators_from_joints(self, j_v: np.ndarray, guess: np.ndarray | None = None, on_error: OnError = "raise"):
        """g^-1 (eq. 4): actuator values for arm joints j_v (n,) or (K, n); see :meth:`Solver.actuators_from_joints`."""
        _finite(self.source, j_v=j_v, guess=guess)
        return self.solver.actuators_from_joints(j_v, guess, on_error)

    def configuration_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, where: str = "") -> np.ndarray:
        """Assembled configuration with the actuators at a_v: the solve behind g."""
        _finite(self.source, a_v=a_v, guess=guess)
        return self.solver.configuration_from_actuators(a_v, guess, where)

    def joints_from_actuators(self, a_v: np.ndarray, guess: np.ndarray | None = None, on_error: OnError = "raise"):
        """g (eq. 3): arm joints for actuator values a_v (m,) or (K, m); see :meth:`Solver.joints_from_actuators`."""
        _finite(self.source, a_v=a_v, guess=guess)
        return self.solver.joints_from_actuators(a_v, guess, on_error)

    def assemble(self, a_v: np.ndarray | None = None) -> np.ndarray:
        """An assembled configuration (at actuator values a_v when given)."""
        _finite(self.source, a_v=a_v)
        return self.solver.assemble(a_v)

    def inverse_jacobian(self, closure_jacobian: np.ndarray) -> np.ndarray:
        """dg^-1/dj_v (m x n) from the closure Jacobian at an assembled configuration."""
        return self.solver.inverse_jacobian(closure_jacobian)

    def configuration_from_actuator_tangent(self, q: np.ndarray) -> np.ndarray:
        """dq/da (nv x m) at an assembled configuration q: the implicit function theorem on the closures.

        The actuated velocity columns are the identity; the other joints that
        matter follow -[dphi/dq_rest]^+ dphi/dq_act (least squares, so a
        redundant closure set is fine); joints that do not matter stay 0.
        """
        dq_da = np.zeros((self.model.nv, self.n_actuated))
        dq_da[self._act_v, np.arange(self.n_actuated)] = 1.0
        _, closure = self.system.residual_and_jacobian(q)
        if closure.shape[0]:
            dq_da[self._nonact_v] = -np.linalg.lstsq(closure[:, self._nonact_v], closure[:, self._act_v], rcond=RCOND)[0]
        return dq_da

    def scratch(self) -> Scratch:
        """This thread's scratch objects (made on the thread's first call)."""
        try:
            return self._local.scratch
        except AttributeError:
            self._local.scratch = Scratch(self)
            return self._local.scratch

    @property
    def system(self) -> ClosureSystem:
        """The loop closures' residual and Jacobian (this thread's: it holds Pinocchio data)."""
        return self.scratch().system

    @property
    def linearization_data(self) -> pin.Data:
        """Scratch data of mc_pin.derivatives.Linearization (this thread's, one at a time)."""
        return self.scratch().linearization

    def __reduce__(self):
        """Pickle by rebuilding from the description (for joblib workers).

        Pinocchio's constraint models do not pickle; the model and the
        closures do.
        """
        return (Mechanism, (self.description, self.tool_name, self.q_home), {"world_to_root": self.world_to_root})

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
            "closures": self._closure_rows(),
            "ignored_joints": [{"name": name, "reason": reason} for name, reason in self.ignored.items()],
            "mimic_joints": [
                {"name": m.name, "leader": m.leader, "multiplier": m.multiplier, "offset": m.offset} for m in self.mimics
            ],
            "ignored_closures": list(self.ignored_closures),
            "tree": not self.closures,
            "mobility": self.mobility,
            "independent_arm_joints": self.independent,
            "internal_arm_joints": list(self.internal_arm_joints),
            "rebuilt_joints": {name: kind.upper() for name, kind in self.description.rebuilt.items()},
            "notes": list(self.description.notes),
        }

    def _closure_rows(self) -> list[dict]:
        """Per closure, its name, type, frames, how far it stays open at home (``open_at_home``, max |residual|,
        m or rad: 1e-12 or less when it closes exactly, up to ``bound`` for a loop the file closes only to its
        precision, :mod:`mc_pin.closure`) and that bound (its position rows', m)."""
        residual = np.abs(self.system.residual(self.q_home))
        rows, start = [], 0
        for closure in self.closures:
            stop = start + closure.size
            rows.append(
                {
                    "name": closure.name, "type": closure.kind, "frame1": closure.link1, "frame2": closure.link2,
                    "open_at_home": float(residual[start:stop].max()), "bound": float(self.system.bounds[start]),
                }
            )
            start = stop
        return rows


#: What a mechanism takes from its tree, its tool and its joint classes, not from
#: the placements: shared by :meth:`Mechanism.derived` (never mutated after __init__).
_TREE_ATTRIBUTES = (
    "source", "tool_name", "tool_frame", "ignored", "ignored_closures", "joints", "arm", "mimics", "chain", "actuated",
    "passive", "_arm_v", "_act_v", "_matter_v", "_nonact_v", "_nonarm_v", "_act_in_nonarm", "_act_in_arm", "_arm_q", "_act_q",
    "_workspaces",
)  # fmt: skip

# --------------------------------------------------------------------- helpers


class Workspaces:
    """Pinocchio datas of one tree, per thread and per use, shared by a mechanism and every mechanism derived from it.

    A ``pin.Data`` is a workspace: its size depends on the tree alone (joints,
    frames, nv), what an algorithm writes into it on the configuration and
    the model's placements, and every caller here reads what it needs before
    its call returns.  So the mechanisms that :meth:`Mechanism.derived` makes
    (once per fit evaluation, twice per parameter for central differences)
    need no datas of their own: making one costs about 5 ms and 5 MB on a
    two-legged robot, 57 ms and 35 MB on a 100-joint mobile manipulator
    (Pinocchio 4), most of a derived mechanism's cost.
    """

    def __init__(self) -> None:
        self._local = threading.local()

    def data(self, use: str, model: pin.Model) -> pin.Data:
        """This thread's data for ``use`` (made from ``model`` on first use; ``model`` has this tree)."""
        datas = self._local.__dict__.setdefault("datas", {})
        data = datas.get(use)
        if data is None:
            data = datas[use] = model.createData()
        return data


class Scratch:
    """What the calls of one thread write into: Pinocchio data for f and the
    linearizations (the tree's, :class:`Workspaces`), the closure system,
    and the solver (built on first use)."""

    def __init__(self, mech: Mechanism) -> None:
        self.mech = mech
        workspaces = mech._workspaces
        self.system = ClosureSystem(mech.model, mech.closures, make_data=lambda model: workspaces.data("closures", model))
        self._solver: Solver | None = None

    @cached_property
    def data(self) -> pin.Data:
        """Pinocchio data for f (the tool pose and Jacobian at a configuration)."""
        return self.mech._workspaces.data("f", self.mech.model)

    @cached_property
    def linearization(self) -> pin.Data:
        """Pinocchio data for mc_pin.derivatives.Linearization."""
        return self.mech._workspaces.data("linearization", self.mech.model)

    @property
    def solver(self) -> Solver:
        if self._solver is None:
            self._solver = Solver(self.mech)
        return self._solver
