"""One simulated calibration round: simulate -> calibrate -> validate (the paper's sections 5.1 and 5.2).

The stages, each a function the command line runs one per command and
:func:`round_trip` runs in one call (the paper study, the scripts):

1. :func:`draw_truth`: an actual robot, every parameter error drawn from a
   zero-mean Gaussian (``mc-pin simulate``, with the data of step 2);
2. :func:`simulate_measurements`: the controller commands the nominal
   actuators at poses of a :class:`~mc_pin.simulation.Workspace`, the actual
   robot reaches its own tool poses, measured with noise (eq. 35);
3. :func:`~mc_pin.estimation.estimate` on every parameter the loops can
   absorb (:func:`parameters`; ``mc-pin calibrate``);
4. :func:`draw_test_program` and :func:`~mc_pin.validation.validate`: the
   uncalibrated and calibrated controllers at fresh poses of the nominal robot
   (``mc-pin validate --truth``).

Lengths in m, angles in rad.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .measurements import Measurements
from .mechanism import Mechanism
from .parameters import MANUFACTURING_SD, ParameterSet
from .simulation import TEST_CONDITION, SimulatedData, Workspace, parameter_errors, reachable_poses, simulate, truth_document, workspace
from .validation import Validation, validate

if TYPE_CHECKING:  # the optimiser (scipy.optimize, 0.5 s to import) only where a fit runs
    from .estimation import Estimate

#: Fraction of each joint-limit range (no unit) left out at both ends where calibration
#: and test poses are drawn from the limits: the actual and the calibrated robots,
#: a fraction of a millimetre or milliradian away from the nominal one, must reach
#: the poses within their own limits (on MultiCraft this is the paper's +-45 deg).
LIMIT_MARGIN = 0.05
#: Section 5.2's test: fresh poses per round.
TEST_POSES = 20


def parameters(mech: Mechanism, patterns: Sequence[str] | None = None) -> ParameterSet:
    """Every parameter the loops can absorb (:func:`~mc_pin.derivatives.closable`), filtered by globs when given."""
    from .derivatives import closable

    params, _ = closable(ParameterSet(mech))
    return params.select(*patterns) if patterns else params


@dataclass(frozen=True)
class Truth:
    """The simulation's ground truth: the actual robot, ``params`` of the nominal one moved by ``delta``.

    Attributes:
        params: The perturbed parameters (of the nominal mechanism).
        delta: Their true errors (m or rad, in ``params`` order).
        actual: The actual robot.
    """

    params: ParameterSet
    delta: np.ndarray
    actual: Mechanism

    def document(self, **settings: Any) -> dict:
        """The ``TRUTH.json`` content (:func:`~mc_pin.simulation.truth_document`)."""
        return truth_document(self.params.mech, self.params, self.delta, self.actual, **settings)


def draw_truth(
    params: ParameterSet,
    rng: np.random.Generator,
    sd_length: float = MANUFACTURING_SD["m"],
    sd_angle: float = MANUFACTURING_SD["rad"],
    sd_offset: float | None = None,
    exact: Sequence[str] = (),
) -> Truth:
    """An actual robot: Gaussian errors on ``params`` (:func:`~mc_pin.simulation.parameter_errors`), groups in ``exact`` kept 0."""
    delta = parameter_errors(params, rng, sd_length, sd_angle, sd_offset, tuple(exact))
    return Truth(params, delta, params.apply(delta))


def simulate_measurements(
    nominal: Mechanism,
    truth: Truth,
    space: Workspace,
    count: int,
    rng: np.random.Generator,
    noise_pos: float = 0.0,
    noise_rot: float = 0.0,
    position_only: bool = False,
    draws: np.ndarray | None = None,
    progress: Callable[[int], Any] | None = None,
    source: str = "simulated",
) -> tuple[SimulatedData, Measurements]:
    """``count`` simulated poses (:func:`~mc_pin.simulation.simulate`) and their measurement set.

    ``noise_pos`` (m) and ``noise_rot`` (rad) are the SDs of eq. 35;
    ``position_only`` keeps the positions (a laser tracker).
    """
    simulated = simulate(nominal, truth.actual, space, count, rng, noise_pos, noise_rot, progress, draws)
    return simulated, simulated.measurements([j.name for j in nominal.actuated], position_only, source)


def draw_test_program(
    nominal: Mechanism, rng: np.random.Generator, count: int = TEST_POSES, ranges: dict[str, tuple[float, float]] | None = None
) -> np.ndarray:
    """Section 5.2's fresh test poses: inside the limits (LIMIT_MARGIN) and the tool Jacobian conditioned below TEST_CONDITION.

    Arm joints (K x n) when they are independent coordinates, else actuator
    readings (K x m): what :func:`~mc_pin.validation.validate` takes.
    """
    program, _ = reachable_poses(nominal, workspace(nominal, ranges, margin=LIMIT_MARGIN), rng, count, TEST_CONDITION)
    return program


@dataclass(frozen=True)
class RoundResult:
    """One round: the truth, the simulated data, the estimate and the section 5.2 test.

    Attributes:
        truth: The actual robot and its true parameter errors.
        simulated: The simulated poses (commands, readings, actual and measured tool poses).
        data: The measurement set calibrated on.
        estimate: The calibration.
        program: The test poses (arm joints, or actuator readings of a constrained arm).
        validation: Position errors (m) of the uncalibrated and calibrated controllers at them.
        seconds: Wall time of each stage (``simulate``, ``calibrate``, ``validate``; s).
    """

    truth: Truth
    simulated: SimulatedData
    data: Measurements
    estimate: Estimate
    program: np.ndarray
    validation: Validation
    seconds: dict[str, float]

    def summary(self) -> dict:
        """The test's figures (:meth:`Validation.summary`) with the number of identified parameters."""
        return {"identified": len(self.estimate.params), **self.validation.summary()}


def round_trip(
    nominal: Mechanism,
    rng: np.random.Generator,
    *,
    params: ParameterSet | None = None,
    truth: Truth | None = None,
    space: Workspace | None = None,
    poses: int = 35,
    noise_pos: float = 0.0,
    noise_rot: float = 0.0,
    position_only: bool = False,
    draws: np.ndarray | None = None,
    program: np.ndarray | None = None,
    exact: Sequence[str] = (),
    ranges: dict[str, tuple[float, float]] | None = None,
    method: str = "lm",
    **options: Any,
) -> RoundResult:
    """Simulate, calibrate and validate once; every random draw from ``rng``, in that order.

    Args:
        nominal: The nominal mechanism.
        rng: The one source of randomness (truth, poses, noise, test poses).
        params: Parameters perturbed and estimated; default :func:`parameters`.
        truth: An actual robot already drawn (several data sets of one robot);
            default :func:`draw_truth` with the default SDs and ``exact``.
        space: Where calibration poses are drawn; default
            ``workspace(nominal, ranges, LIMIT_MARGIN)``.
        poses, noise_pos, noise_rot, position_only, draws: The data set
            (:func:`simulate_measurements`).
        program: Test poses; default :func:`draw_test_program` (``ranges``).
        exact: Parameter groups the default truth keeps exact.
        ranges: Per joint (m or rad), where the limits are missing.
        method, options: :func:`~mc_pin.estimation.estimate`'s.

    Raises:
        McPinError: a subclass from the stage that fails (unreachable poses,
            unidentifiable parameters, a test pose the model cannot reach).
    """
    clock = [time.perf_counter()]

    def lap() -> float:
        clock.append(time.perf_counter())
        return clock[-1] - clock[-2]

    params = parameters(nominal) if params is None else params
    truth = draw_truth(params, rng, exact=exact) if truth is None else truth
    space = workspace(nominal, ranges, LIMIT_MARGIN) if space is None else space
    simulated, data = simulate_measurements(nominal, truth, space, poses, rng, noise_pos, noise_rot, position_only, draws)
    seconds = {"simulate": lap()}
    from .estimation import estimate

    result = estimate(nominal, params, data, method, **options)
    seconds["calibrate"] = lap()
    program = draw_test_program(nominal, rng, ranges=ranges) if program is None else program
    validation = validate(nominal, result.mechanism, truth.actual, program)
    seconds["validate"] = lap()
    return RoundResult(truth, simulated, data, result, program, validation, seconds)


__all__ = [
    "RoundResult",
    "Truth",
    "draw_truth",
    "parameters",
    "round_trip",
    "simulate_measurements",
    "draw_test_program",
    "LIMIT_MARGIN",
    "TEST_POSES",
]
