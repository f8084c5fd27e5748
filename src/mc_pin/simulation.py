"""Simulated calibration data: the paper's protocol (section 5.1) for any mechanism.

1. An actual robot: every parameter error drawn from a zero-mean Gaussian,
   lengths SD 0.1 mm, angles SD 0.1 deg, encoder offsets SD 0.1 mm (or 0.1 deg
   for revolute actuators), seeded.
2. Calibration poses: drawn in arm-joint space when the arm joints are
   independent coordinates, otherwise in actuator space: uniform within the
   URDF limits, ``ranges`` where given, and the default window around home
   for joints without limits (:meth:`Mechanism.sampling_range`); ``bands``
   leave out the values near zero of a joint (the paper's "extreme poses" on
   MultiCraft, :func:`mc_pin.paper.multicraft.paper_workspace`).
3. The controller commands the nominal actuators a_v^N = g^-1_N(j_v) (encoder
   readings); the actual robot reaches f_A(g_A(a_v^N + offsets_A)).  Poses the
   actual robot cannot reach are redrawn, and so are poses near a singularity
   of the closures (:func:`closure_motion`): there tolerance-sized errors
   fold the loops far beyond first order, onto another branch or across the
   singularity, where no fit from the nominal follows (the planar delta's
   orientation parallelogram, flat within the default window).
4. Measurement noise by eq. 35's 3 + 3 independent Gaussians, applied where
   the fit's residual is taken (:mod:`mc_pin.problem`: at the tool point, in
   world axes): p_M = p_A + eps_p, R_M = exp3(eps_r) R_A.  Not at the world
   origin as eq. 35's product [exp3(eps_r), eps_p] T_A has it (the paper's
   error vector is referred to the base frame): there the rotation noise also
   moves the measured position by eps_r x p_A (0.2 mm at 1.2 m for 0.01 deg),
   so the positions would be noisier than ``noise_pos`` states, and
   correlated with the orientations; a fit told the SDs would find a variance
   factor of 2 to 4 on a correct model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .closure import RCOND, Solution, solve_many
from .derivatives import Linearization
from .exceptions import KinematicsError, ParameterError, WorkspaceError
from .measurements import Measurements
from .mechanism import DEFAULT_WINDOW, LOOP_WINDOW, Mechanism
from .parameters import MANUFACTURING_SD, ParameterSet
from .solvers import with_joint_values

#: Two closure solutions whose tool poses are this close (homogeneous matrix entries, m or 1) are one.
SAME_CONFIGURATION = 1e-6
#: Poses are drawn only where independent manufacturing-tolerance-sized errors
#: move the closures' non-actuated joints by at most this much at first order
#: (RMS, rad or m: :func:`closure_motion`).  A first-order motion of a radian
#: is no small correction: the loops' linearisation no longer predicts where
#: they close, and near a singularity of the closures (a parallelogram
#: flattening) the perturbed robot folds onto another branch.  The planar
#: delta's drawn poses have 0.1-1 rad away from its parallelogram's flat
#: configuration and 5-25 rad near it, where the calibrated and the actual
#: robots then differ by millimetres though they agree to 0.3 um elsewhere;
#: the Cassie-, Disney- and WL16-like legs stay below 0.35 rad.
SINGULAR_MOTION = 1.0


@dataclass(frozen=True)
class Workspace:
    """Where to draw poses: a box in arm-joint or actuator space.

    Attributes:
        space: ``"arm"`` or ``"actuators"``.
        lower, upper: Bounds per coordinate (m or rad).
        inner: Per coordinate, values with |x| below it are excluded (0: none).
        defaulted: Joints without limits drawn within the default window
            around home (:meth:`mc_pin.mechanism.Mechanism.sampling_range`).
        window: That window, as text (``+-3.142 rad / +-0.1 m``).
        margin: Fraction of each joint-limit range left out at both ends,
            of the drawn joints and (arm draws) of the actuators they move.
    """

    space: str
    lower: np.ndarray
    upper: np.ndarray
    inner: np.ndarray
    defaulted: tuple[str, ...] = ()
    window: str = ""
    margin: float = 0.0

    def note(self) -> str | None:
        """One line saying which joints are drawn within the default window, or None."""
        if not self.defaulted:
            return None
        return f"no limits on {', '.join(self.defaulted)}: drawn within the default window around home ({self.window}; --range overrides)"

    def sample(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` uniform draws (count x n)."""
        values = rng.uniform(self.lower, self.upper, size=(count, self.lower.size))
        banded = self.inner > 0
        if np.any(banded):
            magnitude = rng.uniform(self.inner, np.maximum(np.abs(self.lower), np.abs(self.upper)), size=values.shape)
            sign = np.where(rng.random(values.shape) < 0.5, -1.0, 1.0)
            values = np.where(banded, sign * magnitude, values)
        return values


def workspace(
    mech: Mechanism,
    ranges: dict[str, tuple[float, float]] | None = None,
    margin: float = 0.0,
    bands: dict[str, float] | None = None,
) -> Workspace:
    """The pose distribution of a mechanism: its joint limits, completed or overridden by ``ranges``.

    Args:
        mech: The nominal mechanism.
        ranges: Per joint name, (lower, upper) (m or rad) overriding or
            completing the limits; joints with neither take the default
            window around home (:meth:`Mechanism.sampling_range`).
        margin: Fraction of each joint-limit range left out at both ends (not
            of ``ranges``): test poses of a calibrated controller must stay
            inside the limits of the calibrated arm.
        bands: Per joint name, values with |x| below this (m or rad) are not
            drawn (the paper's "extreme poses").

    Raises:
        ParameterError: a name of ``ranges`` or ``bands`` that is not a drawn
            joint, or an empty range.
    """
    ranges, bands = dict(ranges or {}), dict(bands or {})
    joints = mech.arm if mech.independent else mech.actuated
    known = {j.name for j in joints}
    for name in [*ranges, *bands]:
        if name not in known:
            raise ParameterError(
                f"--range {name}", f"not an {'arm' if mech.independent else 'actuated'} joint", "one of " + ", ".join(sorted(known))
            )
    lower, upper, defaulted = [], [], []
    for joint in joints:
        if joint.name in ranges:
            bounds = ranges[joint.name]
        elif joint.has_range:
            shrink = margin * (joint.upper - joint.lower)
            bounds = (joint.lower + shrink, joint.upper - shrink)
        else:
            bounds = mech.sampling_range(joint)
            defaulted.append(joint.name)
        if not bounds[0] < bounds[1]:
            raise ParameterError(f"--range {joint.name}", f"empty range {bounds[0]}:{bounds[1]}")
        lower.append(bounds[0])
        upper.append(bounds[1])
    inner = [bands.get(joint.name, 0.0) for joint in joints]
    half = LOOP_WINDOW if mech.closures else DEFAULT_WINDOW
    return Workspace(
        "arm" if mech.independent else "actuators",
        np.array(lower),
        np.array(upper),
        np.array(inner),
        tuple(defaulted),
        f"+-{half['rad']:.4g} rad / +-{half['m']:.4g} m",
        margin,
    )


def parameter_errors(
    params: ParameterSet,
    rng: np.random.Generator,
    sd_length: float = MANUFACTURING_SD["m"],
    sd_angle: float = MANUFACTURING_SD["rad"],
    sd_offset: float | None = None,
    exact: tuple[str, ...] = (),
) -> np.ndarray:
    """Random parameter errors: Gaussian, zero mean, SD by unit; groups in ``exact`` stay 0.

    Offsets of prismatic actuators use ``sd_offset`` (default ``sd_length``),
    of revolute ones ``sd_angle``.
    """
    sd_offset = sd_length if sd_offset is None else sd_offset
    sd = np.array(
        [
            0.0
            if p.group in exact
            else (sd_offset if (p.kind == "offset" and p.unit == "m") else sd_length if p.unit == "m" else sd_angle)
            for p in params.parameters
        ]
    )
    return rng.normal(0.0, 1.0, len(params)) * sd


@dataclass
class SimulatedData:
    """One simulated data set.

    Attributes:
        commanded: Commanded arm joints (K x n) or None in actuator space.
        readings: Encoder readings sent by the controller (K x m).
        actual: Actual tool poses, noise-free.
        measured: Measured tool poses (with noise).
        configurations: Actual robot configurations (K x nq).
        redrawn: Poses redrawn because the actual robot could not reach them.
    """

    commanded: np.ndarray | None
    readings: np.ndarray
    actual: list[pin.SE3]
    measured: list[pin.SE3]
    configurations: np.ndarray
    redrawn: int

    def measurements(self, actuated: list[str], position_only: bool, source: str = "simulated") -> Measurements:
        """The measured poses as a data set (what ``mc-pin simulate`` writes)."""
        quaternions = None
        if not position_only:
            quaternions = np.array([np.roll(pin.Quaternion(p.rotation).normalized().coeffs(), 1) for p in self.measured])
        return Measurements(
            source,
            [f"p{k:03d}" for k in range(len(self.measured))],
            self.readings.copy(),
            np.array([p.translation for p in self.measured]),
            quaternions,
            actuated=list(actuated),
        )


#: Poses :func:`simulate` draws ahead and checks at once (its batched closure solves), at most.
SIMULATE_BLOCK = 1024


@dataclass
class _Attempt:
    """One drawn pose of :func:`simulate`: its draw, the generator's state just after it, its noise, the nominal's answer."""

    draw: np.ndarray
    state: dict
    noise: tuple[np.ndarray, np.ndarray]
    reading: np.ndarray | None = None
    q_nominal: np.ndarray | None = None
    near_singular: bool = False


def simulate(
    nominal: Mechanism,
    actual: Mechanism,
    space: Workspace,
    count: int,
    rng: np.random.Generator,
    noise_pos: float = 0.0,
    noise_rot: float = 0.0,
    progress=None,
    draws: np.ndarray | None = None,
) -> SimulatedData:
    """Commanded poses, readings and measured tool poses (section 5.1).

    ``draws`` (count x n, in ``space.space`` coordinates) replaces the random
    poses, e.g. a planned pose set; an unreachable one is then left out.
    ``progress``, when given, is called with the number of poses done.

    Pose by pose, as drawn: the draw, then (kept poses) its noise, from
    ``rng``; the nominal's configuration (arm draws: g^-1 from the previous
    pose's); the checks of :func:`_checked` for a block of poses drawn ahead
    at once (batched closure solves).  A block is drawn as if every pose were
    kept; at the first one refused the generator is set back to just after
    its draw and the block ends there, so the poses, their noise and the
    redraws are those of one pose at a time.
    """
    noise = (float(noise_rot) + 0.0, float(noise_pos) + 0.0)  # -0.0 is 0.0: NumPy refuses a negative zero scale
    kept: list[tuple[_Attempt, np.ndarray, pin.SE3]] = []
    redrawn, attempts, near_singular, size = 0, 0, 0, min(16, SIMULATE_BLOCK)
    q_nominal = None
    params = ParameterSet(nominal)  # the closures' sensitivity to tolerance-sized errors (near_singularity)
    while len(kept) < count:
        if draws is not None and attempts >= len(draws):
            break
        block, q_nominal, refused = _draw_block(nominal, params, space, rng, noise, draws, attempts, min(size, count - len(kept)), q_nominal)
        passed = _checked(nominal, actual, block)
        first = next((i for i, q in enumerate(passed) if q is None), None)
        if first is not None:  # the first refused pose ends the block
            refused, q_nominal, block = block[first], block[first].q_nominal, block[:first]
        attempts += len(block) + (refused is not None)
        for attempt, q_actual in zip(block, passed):
            assert q_actual is not None  # the block ends before the first refused pose
            kept.append((attempt, q_actual, actual.tool_pose_at(q_actual)))
            if progress is not None:
                progress(len(kept))
        if refused is not None:
            redrawn, near_singular = redrawn + 1, near_singular + refused.near_singular
            rng.bit_generator.state = refused.state  # as if its noise had never been drawn
        if attempts > 50 * count + 100:
            why = f" ({near_singular} redrawn near a singularity of the closures)" if near_singular else ""
            raise KinematicsError(nominal.source, f"only {len(kept)} of {count} poses could be reached{why}", "check --range")
        size = max(1, size // 2) if refused is not None else min(2 * size, SIMULATE_BLOCK)
    return _simulated(kept, space, redrawn)


def _draw_block(nominal: Mechanism, params: ParameterSet, space: Workspace, rng, noise, draws, attempts: int, size: int, q_nominal):
    """Up to ``size`` poses drawn ahead with their noise and nominal configurations; the last configuration;
    the first pose refused on the way (its nominal answer: an actuator beyond its limits, g^-1 failing, near a
    singularity of the closures), or None."""
    block: list[_Attempt] = []
    for _ in range(size):
        if draws is not None and attempts + len(block) >= len(draws):
            break
        draw = space.sample(rng, 1)[0] if draws is None else draws[attempts + len(block)]
        attempt = _Attempt(draw, rng.bit_generator.state, (rng.normal(0.0, noise[0], 3), rng.normal(0.0, noise[1], 3)))
        try:
            if space.space == "arm":
                attempt.q_nominal = nominal.configuration_from_joints(draw, q_nominal, where="simulated pose")
                attempt.reading = commanded_reading(nominal, attempt.q_nominal)
            else:
                attempt.reading = encoder_readings(nominal, draw + nominal.offsets)
                # Each pose on the nominal robot's branch from home, as a fit starts it: warm
                # starts from the previous random pose can flip a four-bar to its other branch.
                attempt.q_nominal = nominal.configuration_from_actuators(attempt.reading + nominal.offsets, where="simulated pose")
            attempt.near_singular = near_singularity(params, attempt.q_nominal)
        except KinematicsError:
            return block, (attempt.q_nominal if attempt.q_nominal is not None else q_nominal), attempt
        q_nominal = attempt.q_nominal
        if attempt.near_singular:
            return block, q_nominal, attempt
        block.append(attempt)
    return block, q_nominal, None


def _checked(nominal: Mechanism, actual: Mechanism, block: list[_Attempt]) -> list[np.ndarray | None]:
    """Per pose of ``block``, the actual robot's configuration at the nominal's readings, or None where the pose is redrawn.

    A pose is kept when (each a batched solve over the block):

    - arm draws: g of the nominal from home finds the drawn configuration (an
      arm pose reached from the previous random pose may sit on another
      assembly branch, and the fit starts from home);
    - g of the actual robot from the nominal configuration converges, and
      Newton on the actual closures from the nominal configuration follows
      the nominal's branch there (:func:`_same_branch`);
    - g of the actual robot from home puts the tool at the same place (near
      the edge of the workspace a small parameter change moves the legs far,
      and the fit cannot follow).
    """
    if not block:
        return []
    readings = np.array([a.reading for a in block])
    q_nominal = [a.q_nominal for a in block]
    ok = np.ones(len(block), dtype=bool)
    if nominal.independent:  # arm draws
        ok &= _same_places(nominal, _solved(nominal, readings, None), q_nominal)
    q_actual = actual_configurations(actual, readings, q_nominal)
    ok &= np.array([q is not None for q in q_actual])
    return [q if good else None for q, good in zip(q_actual, ok)]


def actual_configurations(actual: Mechanism, readings: np.ndarray, q_nominal: list) -> list[np.ndarray | None]:
    """Per pose, the actual robot's configuration at the nominal's ``readings`` (K, m), or None where it cannot be there.

    None unless g of the actual robot from the nominal configuration
    converges, Newton on the actual closures from the nominal configuration
    follows the nominal's branch there (:func:`_same_branch`), and g of the
    actual robot from home puts the tool at the same place (batched solves).
    """
    q_actual = _solved(actual, readings, q_nominal)
    ok = np.array([q is not None for q in q_actual])
    ok &= _same_branch(actual, readings, q_nominal, q_actual)
    ok &= _same_places(actual, _solved(actual, readings, None), q_actual)
    return [q if good else None for q, good in zip(q_actual, ok)]


def _solved(mech: Mechanism, readings: np.ndarray, guesses) -> list[np.ndarray | None]:
    """g of ``mech`` at ``readings`` (offsets added) from ``guesses`` (None: home), batched; None where it fails."""
    solutions, _ = mech.solver.solutions_from_actuators(readings + mech.offsets, guesses, ["simulated pose"] * len(readings))
    return [None if s is None else s.q for s in solutions]


def _same_places(mech: Mechanism, found: list, reference: list) -> np.ndarray:
    """Per pose, whether configurations ``found`` and ``reference`` put the tool within SAME_CONFIGURATION (m, rad)."""
    same = np.zeros(len(found), dtype=bool)
    for k, (q, q_ref) in enumerate(zip(found, reference)):
        if q is not None and q_ref is not None:
            moved = (mech.tool_pose_at(q).inverse() * mech.tool_pose_at(q_ref)).homogeneous - np.eye(4)
            same[k] = np.abs(moved).max() < SAME_CONFIGURATION
    return same


def _same_branch(actual: Mechanism, readings: np.ndarray, q_nominal: list, q_actual: list) -> np.ndarray:
    """Per pose, whether the actual robot is on the nominal's assembly branch there.

    The parameter errors are small, so Newton on the actual closures started
    from the nominal configuration (at the same readings) follows its branch
    to the actual robot.  The actual solve may have fallen back to other
    starts (home) because that branch's answer passes a joint limit: it then
    lands on another assembly mode, a configuration no fitted model reaches
    continuously from the nominal, and the pose is not one the actual robot
    can reach without being taken apart.  False where that Newton does not
    converge, or puts the tool SAME_CONFIGURATION or more (m, rad) away from
    ``q_actual``'s.
    """
    rows = [k for k, q in enumerate(q_actual) if q is not None]
    if not rows:
        return np.zeros(len(q_actual), dtype=bool)
    starts = [with_joint_values(q_nominal[k], actual.actuated, readings[k] + actual.offsets) for k in rows]
    results = solve_many(actual.system, starts, actual.nonactuated_v)
    followed: list[np.ndarray | None] = [None] * len(q_actual)
    for k, result in zip(rows, results):
        followed[k] = result.q if isinstance(result, Solution) else None
    return _same_places(actual, followed, q_actual)


def _simulated(kept: list, space: Workspace, redrawn: int) -> SimulatedData:
    """The data set of the kept poses: eq. 35's noise at the tool point."""
    measured = [
        pin.SE3(pin.exp3(attempt.noise[0]) @ pose.rotation, pose.translation + attempt.noise[1]) for attempt, _, pose in kept
    ]  # eq. 35, at the tool point
    return SimulatedData(
        np.array([a.draw for a, _, _ in kept]) if space.space == "arm" else None,
        np.array([a.reading for a, _, _ in kept]),
        [pose for _, _, pose in kept],
        measured,
        np.array([q for _, q, _ in kept]),
        redrawn,
    )


def closure_motion(params: ParameterSet, q: np.ndarray) -> float:
    """RMS first-order motion of the non-actuated coordinates (rad or m) that errors of ``params`` cause at ``q``.

    The implicit function theorem on the closures c(q, p) = 0 with the
    actuators held (the ``pinocchio`` observation method's dq/dp): dq_free =
    -(dc/dq_free)^+ (dc/dp) dp.  With independent errors dp of SD the
    manufacturing tolerances (:attr:`ParameterSet.tolerances`, 0.1 mm and
    0.1 deg), E|dq_free|^2 = ||(dc/dq_free)^+ (dc/dp) diag(SD)||_F^2.  The
    pseudo-inverse leaves out what the loops cannot absorb at all (an
    out-of-plane error of a planar loop closed in 6d: outside the range of
    dc/dq_free, :func:`~mc_pin.derivatives.closable`).  Near a singularity of
    the closures (dc/dq_free losing rank: a parallelogram flattening) it
    grows as 1 / the smallest singular value.  0 for a tree.

    With dc/dq_free = U S V^T, |(dc/dq_free)^+ E|_F = |S^-1 U^T E|_F over the
    singular values above RCOND times the largest (``lstsq``'s truncation).
    """
    mech = params.mech
    if not mech.closures:
        return 0.0
    linearization = Linearization(mech, params, np.zeros(len(params)), q)
    u, singular, _ = np.linalg.svd(linearization.closure_jacobian[:, mech.nonactuated_v], full_matrices=False)
    kept = singular > RCOND * singular[0] if singular.size and singular[0] > 0 else np.zeros(singular.size, dtype=bool)
    motion = (u[:, kept].T @ (linearization.closure_effect * params.tolerances)) / singular[kept, None]
    return float(np.linalg.norm(motion))


def near_singularity(params: ParameterSet, q: np.ndarray) -> bool:
    """Whether tolerance-sized errors of ``params`` move the closures at ``q`` by more than SINGULAR_MOTION at first order
    (:func:`closure_motion`): a pose neither simulated nor tested."""
    return not closure_motion(params, q) <= SINGULAR_MOTION


def commanded_reading(nominal: Mechanism, q: np.ndarray) -> np.ndarray:
    """The encoder readings at an arm pose's configuration ``q``, a pose the robot can be commanded to.

    Readings as an encoder reports them (:meth:`Mechanism.encoder_readings`):
    an actuator without limits whose angle g^-1 found some turns away is read
    in (-pi, pi] (Newton on a knee transmission can land 2 pi k off: 17.1 rad
    for 4.56); an actuator outside its limits makes the pose one the robot
    cannot be commanded to (the reading tolerance of measured data is no
    licence for the simulated commands: a fitted offset then pushes the
    reading past it).

    Raises:
        WorkspaceError: an actuator outside its limits (the pose is redrawn).
    """
    return encoder_readings(nominal, nominal.actuator_values(q))


def encoder_readings(nominal: Mechanism, a_v: np.ndarray) -> np.ndarray:
    """The readings an encoder reports at true actuator values a_v (:meth:`Mechanism.encoder_readings`), checked.

    Raises:
        WorkspaceError: an actuator outside its limits, even a whole turn away (the pose is redrawn).
    """
    reading = nominal.encoder_readings(a_v)
    for k, joint in enumerate(nominal.actuated):
        if joint.has_range and not joint.lower <= reading[k] + nominal.offsets[k] <= joint.upper:
            raise WorkspaceError("simulated pose", f"actuator '{joint.name}' outside its limits")
    return reading


def truth_document(nominal: Mechanism, params: ParameterSet, delta: np.ndarray, actual: Mechanism, **settings) -> dict:
    """The ``TRUTH.json`` content: the true errors and the actual robot as URDF text."""
    from .export import to_urdf

    return {
        "model": nominal.source,
        "tool": nominal.tool_name,
        "parameters": {name: float(value) for name, value in zip(params.names, delta)},
        "settings": settings,
        "actual_urdf": to_urdf(actual),
    }



def read_truth(path, tool: str | None = None, q_guess: np.ndarray | None = None):
    """The actual robot and true parameter errors of a ``TRUTH.json``.

    ``q_guess`` (the nominal robot's home configuration) picks the assembly
    branch, so that the actual robot is assembled like the nominal one.

    Returns:
        (actual mechanism, {parameter name: true error}).
    """
    import json
    from pathlib import Path

    from .description import parse
    from .exceptions import MeasurementError, MissingFileError
    from .export import calibrated_tool_name
    from .inputs import read_bytes

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(str(path), "no such truth file")
    try:
        truth = json.loads(read_bytes(path, MeasurementError).decode("utf-8"))
        text, errors = truth["actual_urdf"], truth["parameters"]
    except (ValueError, KeyError, TypeError) as error:
        raise MeasurementError(str(path), f"not a TRUTH.json written by mc-pin simulate: {error}") from error
    description = parse(text, f"{path}: actual_urdf")
    # A tool on a moving link is written as <tool>_calibrated (export.TOOL_SUFFIX).
    tool_name = calibrated_tool_name(description.model, tool or truth.get("tool", "tool"))
    actual = Mechanism(description, tool_name, q_guess=q_guess)
    return actual, {str(k): float(v) for k, v in errors.items()}


#: Test poses of a calibrated controller: the arm's tool Jacobian must be at
#: most this ill-conditioned (SI units).  Near a singular arm pose a small
#: geometric error moves the reachable set away from the target, and no
#: controller can compensate there (UR arms and the Panda have many such poses).
TEST_CONDITION = 100.0


@dataclass(frozen=True)
class PoseDraws:
    """Poses drawn by :func:`draw_poses`: the kept draws, their readings, and how many draws each filter refused.

    Attributes:
        draws: (K, n) kept draws, in the workspace's coordinates (arm joints or actuators).
        readings: (K, m) their nominal encoder readings.
        configurations: (K, nq) the nominal's configuration at each kept draw (the
            one its readings were taken at: a draw of arm joints is assembled by
            g^-1 from them, which g from the readings alone need not find again).
        drawn: How many draws were looked at: the kept ones and the refused ones.
        refused: Filter -> how many draws it refused: ``unreached`` (the nominal cannot
            assemble them), ``beyond`` (an actuator outside its limits),
            ``ill_conditioned``, ``near_singular``, ``beyond_actual`` (the actual
            robot cannot assemble the nominal's command on its branch).
    """

    draws: np.ndarray
    readings: np.ndarray
    configurations: np.ndarray
    drawn: int
    refused: dict[str, int]

    def left_out(self) -> list[str]:
        """One phrase per filter that refused draws: ``3 beyond the actual robot's reach (...)``."""
        return [f"{count} {REFUSAL_REASONS[why]}" for why, count in self.refused.items() if count]


#: What each filter of :func:`draw_poses` means, for messages.
REFUSAL_REASONS = {
    "unreached": "outside the nominal's workspace (its loops do not close, or a joint limit or singularity check refused them)",
    "beyond": "with an actuator outside its limits",
    "ill_conditioned": "refused by the conditioning filter (tool Jacobian condition number above the bound)",
    "near_singular": f"near a singularity of the closures (tolerance-sized errors move them by over {SINGULAR_MOTION:g} rad or m)",
    "beyond_actual": "out of the actual robot's reach (it cannot assemble the nominal's command on the nominal's branch)",
}


def reachable_poses(
    mech: Mechanism, space: Workspace, rng: np.random.Generator, count: int, max_condition: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` draws of ``space`` the mechanism can assemble, and their encoder readings (:func:`draw_poses`)."""
    drawn = draw_poses(mech, space, rng, count, max_condition)
    return drawn.draws, drawn.readings


def draw_poses(
    mech: Mechanism,
    space: Workspace,
    rng: np.random.Generator,
    count: int,
    max_condition: float | None = None,
    actual: Mechanism | None = None,
) -> PoseDraws:
    """``count`` draws of ``space`` the mechanism can assemble, their encoder readings, and what was refused.

    Draws it cannot reach (outside the workspace, singular) are redrawn, and
    so are, when ``max_condition`` is given (test poses), those whose arm
    tool Jacobian has a condition number above it and those near a
    singularity of the closures (:data:`SINGULAR_MOTION`, as the calibration
    poses of :func:`simulate`): a test pose there measures which side of the
    singularity two robots a micrometre apart fold to, not the calibration.
    With ``actual`` (the section 5.2 test), a draw is kept only where the
    actual robot assembles at the nominal's readings on the nominal's branch,
    the rule :func:`simulate` draws calibration poses by: past a singularity
    of the nominal's closures the perturbed robots' loops may not close at
    all (the planar delta's parallelogram: no actual or calibrated robot
    assembles beyond its flat configuration), and the uncalibrated command
    there reaches nothing.

    Raises:
        KinematicsError: fewer than ``count`` draws kept after 50 batches, naming the filters.
    """
    draws: list[np.ndarray] = []
    readings: list[np.ndarray] = []
    configurations: list[np.ndarray] = []
    refused = dict.fromkeys(("unreached", "beyond", "ill_conditioned", "near_singular", "beyond_actual"), 0)
    low, high = _actuator_bounds(mech, space.margin)
    params = ParameterSet(mech) if max_condition is not None and mech.closures else None
    drawn = 0
    for _ in range(50):
        batch_draws = space.sample(rng, 2 * (count - len(draws)) + 1)
        if space.space == "arm":
            batch = mech.actuators_from_joints(batch_draws, on_error="skip")
        else:
            batch = mech.joints_from_actuators(batch_draws + mech.offsets, on_error="skip")
        assembled = dict(zip(batch.index, batch.configurations))
        for k in range(len(batch_draws)):  # in draw order, up to the last one kept
            if len(draws) == count:
                break
            drawn += 1
            bounds = (low, high) if space.space == "arm" else None
            why = "unreached" if k not in assembled else _refusal(mech, assembled[k], bounds, max_condition, params, actual)
            if why is not None:
                refused[why] += 1
            else:
                draws.append(batch_draws[k])
                readings.append(mech.actuator_values(assembled[k]) - mech.offsets)
                configurations.append(assembled[k])
        if len(draws) == count:
            return PoseDraws(np.array(draws), np.array(readings), np.array(configurations), drawn, refused)
    filters = "; ".join(PoseDraws(np.array(draws), np.array(readings), np.array(configurations), drawn, refused).left_out())
    raise KinematicsError(mech.source, f"only {len(draws)} of {count} random poses could be reached: {filters}", "check --range")


def _refusal(
    mech: Mechanism,
    q: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray] | None,
    max_condition: float | None,
    params: ParameterSet | None,
    actual: Mechanism | None = None,
) -> str | None:
    """Which filter of :func:`reachable_poses` refuses configuration ``q``, or None.

    ``beyond``: an actuator outside ``bounds`` (arm draws: the pose cannot be
    commanded); ``ill_conditioned``: the tool Jacobian's condition number
    above ``max_condition``; ``near_singular``: near a singularity of the
    closures (with ``params``, :data:`SINGULAR_MOTION`); ``beyond_actual``:
    the ``actual`` robot (when given) cannot assemble the nominal's readings
    on its branch (:func:`actual_configurations`).
    """
    if bounds is not None and not np.all((mech.actuator_values(q) >= bounds[0]) & (mech.actuator_values(q) <= bounds[1])):
        return "beyond"
    if max_condition is not None and not _well_conditioned(mech, q, max_condition):
        return "ill_conditioned"
    if params is not None and near_singularity(params, q):
        return "near_singular"
    if actual is not None and actual_configurations(actual, (mech.actuator_values(q) - mech.offsets)[None, :], [q])[0] is None:
        return "beyond_actual"
    return None


def _actuator_bounds(mech: Mechanism, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Per actuator, its limits less ``margin`` of the range at both ends (+-inf without limits)."""
    ranges = mech.actuator_ranges()
    span = np.where(np.isfinite(ranges[:, 1] - ranges[:, 0]), ranges[:, 1] - ranges[:, 0], 0.0)
    return ranges[:, 0] + margin * span, ranges[:, 1] - margin * span


def _well_conditioned(mech: Mechanism, q: np.ndarray, max_condition: float) -> bool:
    """The tool Jacobian with respect to the coordinates that drive the tool is conditioned below the bound.

    The arm joints when they are independent coordinates, else the actuators
    (the arm joints of a constrained arm move together: their own Jacobian is
    rank-deficient everywhere).  The whole Jacobian and its position rows: a
    planar arm's rotation rows keep full rank where its position is singular.
    """
    tool = mech.tool_jacobian_at(q)
    if mech.independent:
        jacobian = tool[:, [j.idx_v for j in mech.arm]]
    else:
        jacobian = tool @ mech.configuration_from_actuator_tangent(q)
    for part in (jacobian, jacobian[:3]):
        s = np.linalg.svd(part, compute_uv=False)
        s = s[: min(part.shape)]
        if not s[0] <= max_condition * s[-1]:
            return False
    return True


def actuator_ranges(mech: Mechanism, samples: int = 400, seed: int = 0) -> dict[str, list[float]]:
    """Per actuator, [min, max] of g^-1 (m or rad) over ``samples`` uniform random arm poses within the arm limits.

    Empty for a mechanism whose arm joints are not independent coordinates, a
    tree (no closures), arm joints without finite limits, or when no sample
    assembles.
    """
    if not mech.independent or not mech.closures:
        return {}
    ranges = mech.arm_ranges()
    if not np.all(np.isfinite(ranges)):
        return {}
    rng = np.random.default_rng(seed)
    poses = rng.uniform(ranges[:, 0], ranges[:, 1], size=(samples, mech.n_arm))
    result = mech.actuators_from_joints(poses, on_error="skip")
    if not len(result.values):
        return {}
    return {joint.name: [float(result.values[:, k].min()), float(result.values[:, k].max())] for k, joint in enumerate(mech.actuated)}
