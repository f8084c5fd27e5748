"""The fit against the noise: a variance-factor (chi-square) test, or absolute bounds without a stated noise.

A calibration that fits its data far worse than the measurement noise is not
a calibration: the robot file, the frame, the units or the data are wrong.
:func:`fit_test` compares the fit's residual with the noise, checks that the
calibrated model reproduces every training pose within its joint limits, and
that no robot parameter is estimated beyond any manufacturing error
(:data:`PLAUSIBLE_ERROR`); a :class:`FitTest` that is ``poor`` writes no
calibrated file without ``--force`` and names causes tested on the data
(:mod:`mc_pin.causes`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.special

from .measurements import Measurements
from .mechanism import READING_TOLERANCE, Mechanism
from .problem import SOLVE_BLOCK, Problem

if TYPE_CHECKING:
    from .estimation import Fit

#: A fit is poor when its variance factor s^2 = RSS / dof (in units of the
#: stated variance) exceeds both POOR_FIT_FACTOR^2 (the residual RMS is 3
#: times the stated noise) and the chi-square quantile of probability
#: 1 - POOR_FIT_PROBABILITY with dof degrees of freedom, divided by dof.
POOR_FIT_FACTOR = 3.0
POOR_FIT_PROBABILITY = 1e-3




@dataclass(frozen=True)
class RowsTest:
    """The variance-factor test of one kind of row (the positions, or the orientations) alone.

    The stated SDs are two claims, one per kind: a fit whose orientation rows
    are 3 times their SD while its positions sit at theirs passes a pooled test
    (the 5-bar measured in 6D: pooled variance factor 6.3, bound 9; its
    orientation rows alone 10.6).  Each kind gets its share of the degrees of
    freedom, rows_kind / rows x dof, and the same bound as the whole.

    Attributes:
        kind: ``position`` or ``orientation``.
        variance_factor: Its RSS over its share of the degrees of freedom (stated variance units).
        dof: That share.
        bound: Its bound (:func:`variance_bound`).
    """

    kind: str
    variance_factor: float
    dof: float
    bound: float

    @property
    def above(self) -> bool:
        return self.variance_factor > self.bound

    def criterion(self) -> str:
        return f"{self.kind} rows alone: variance factor {self.variance_factor:.3g}, bound {self.bound:.3g}"


#: Without a stated noise, a fit is poor when its RMS position error (m) or RMS
#: rotation error (rad) exceeds these.  No relative test exists then (the
#: variance factor would be in units of an assumed SD), so the bounds are
#: absolute: beyond the noise of any laser tracker (0.01-0.1 mm), motion
#: capture (0.1-1 mm) or camera system (a few mm, a degree) at robot scale;
#: a residual above them is a wrong frame, unit, tool or robot file, not
#: noise.  A fit below them may still be poor: state the noise (--sd-pos,
#: --sd-rot or the file's sd columns) for the chi-square test.
UNSTATED_BOUND_POS = 0.01
UNSTATED_BOUND_ROT = 0.05


#: A robot parameter (joint placement, offset; not base or tool) whose error
#: estimate exceeds this is implausible (manufacturing errors are 100 times
#: smaller): the fit is poor.
PLAUSIBLE_ERROR = {"m": 0.05, "rad": 0.2}
#: ... and, within this many of its SDs of nominal, not identified by the data (a weak direction
#: the fit wandered along), rather than a robot file that does not match (tens or hundreds of SDs).
IMPLAUSIBLE_Z = 5.0


@dataclass(frozen=True)
class FitTest:
    """The fit against the noise.

    Attributes:
        variance_factor: s^2 = RSS / dof in units of the stated variance.
        dof: Degrees of freedom (rows - unknowns).
        bound: s^2 beyond which the fit is poor (stated noise), or None.
        noise_stated: Whether the noise was stated (else absolute bounds apply).
        poor: True for a poor fit: no calibrated file without --force.
        unreached: Training poses the calibrated model cannot reach (limits).
        causes: Likely causes, each testable, when poor.
        rms_position, rms_rotation: The fit's RMS position (m) and rotation
            (rad, or None) errors, what the absolute bounds are compared with.
        implausible: Robot estimates beyond PLAUSIBLE_ERROR, with values.
        kinds: With the noise stated and orientations measured, the position and
            orientation rows tested alone (:class:`RowsTest`).
    """

    variance_factor: float
    dof: int
    bound: float | None
    noise_stated: bool
    poor: bool
    unreached: list[str] = field(default_factory=list)
    causes: list[str] = field(default_factory=list)
    rms_position: float = 0.0
    rms_rotation: float | None = None
    implausible: list[str] = field(default_factory=list)
    kinds: list[RowsTest] = field(default_factory=list)

    def criterion(self) -> str:
        """The test applied and where the fit stands, in words (with the bound used)."""
        if self.noise_stated:
            return f"variance factor {self.variance_factor:.3g}, bound {self.bound:.3g} (chi-square, {self.dof} degrees of freedom)"
        rotation = "" if self.rms_rotation is None else f", {self.rms_rotation:.3g} rad"
        rotation_bound = "" if self.rms_rotation is None else f" / {UNSTATED_BOUND_ROT:g} rad"
        return (
            f"RMS {1e3 * self.rms_position:.4g} mm{rotation}, noise not stated: absolute bound "
            f"{1e3 * UNSTATED_BOUND_POS:g} mm{rotation_bound} RMS (state --sd-pos/--sd-rot for the chi-square test)"
        )

    def verdict(self) -> str:
        """One line: why the fit is poor (the bound used, unreached poses, implausible estimates), or that it is not."""
        if not self.poor:
            return f"fit test passed: {self.criterion()}"
        reasons = []
        pooled = self.variance_factor > self.bound if self.noise_stated and self.bound is not None else (
            self.rms_position > UNSTATED_BOUND_POS or (self.rms_rotation is not None and self.rms_rotation > UNSTATED_BOUND_ROT)
        )
        kinds = [kind for kind in self.kinds if kind.above]
        above = pooled or bool(kinds)
        if pooled:
            reasons.append(f"above the bound: {self.criterion()}")
        elif kinds:
            reasons.append("above the bound: " + "; ".join(kind.criterion() for kind in kinds) + f" (pooled: {self.criterion()})")
        if self.unreached:
            reasons.append(f"{len(self.unreached)} training poses not reproduced within the joint limits")
        if self.implausible:
            reasons.append("implausible estimates: " + ", ".join(self.implausible))
        if not above:  # poor for another reason: say where the residual stands
            reasons.append(f"within the bound: {self.criterion()}")
        return "poor fit: " + "; ".join(reasons)

    def summary(self) -> dict:
        return {
            "variance_factor": self.variance_factor,
            "dof": self.dof,
            "bound": self.bound,
            "noise_stated": self.noise_stated,
            "poor": self.poor,
            "unreached_training_poses": self.unreached,
            "causes": self.causes,
            "criterion": self.criterion(),
            "bound_position_m": None if self.noise_stated else UNSTATED_BOUND_POS,
            "bound_rotation_rad": None if self.noise_stated else UNSTATED_BOUND_ROT,
            "kinds": [{"kind": k.kind, "variance_factor": k.variance_factor, "dof": k.dof, "bound": k.bound} for k in self.kinds],
            "implausible": self.implausible,
        }


def fit_test(problem: Problem, result: Fit, configurations: list | None = None) -> FitTest:
    """Compare the fit's residual with the noise, and check every training pose is reproduced.

    Each training pose is solved for the calibrated model (every check on) from
    ``configurations`` (the estimate's, on the branch the fit followed: Newton
    starts at its answer) when given, else from the nominal's configurations.

    Stated noise: poor when s^2 exceeds max(POOR_FIT_FACTOR^2, chi2 quantile /
    dof).  Unstated: poor when the RMS position or rotation error exceeds
    UNSTATED_BOUND_POS / UNSTATED_BOUND_ROT.  Either way poor when the
    calibrated model cannot reach a training pose within its limits, or when
    a robot parameter's estimate is implausible (PLAUSIBLE_ERROR), stated
    noise or not.
    """
    evaluation = result.evaluation
    dof = evaluation.dof
    used = problem.used_poses()
    starts = [start for start, kept in zip(problem.starts() if configurations is None else configurations, used) if kept]
    unreached = unreached_poses(result.mechanism, problem.data.subset(used), starts)
    kinds: list[RowsTest] = []
    if problem.noise.stated:
        bound = variance_bound(dof)
        kinds = rows_tests(problem, result)
        poor = evaluation.variance_factor > bound or any(kind.above for kind in kinds)
    else:
        bound = None
        rotation = evaluation.rms_rotation
        poor = evaluation.rms_position > UNSTATED_BOUND_POS or (rotation is not None and rotation > UNSTATED_BOUND_ROT)
    # Implausible robot estimates make a poor fit whether or not the noise is
    # stated: a robot file bent by decimetres to fit is not a calibration.
    implausible = implausible_estimates(result)
    noise_poor = bool(poor)
    poor = poor or bool(implausible)
    causes = implausible_causes(problem, result) if implausible else []
    if poor or unreached:
        from .causes import likely_causes

        causes += likely_causes(problem, result, unreached, noise_poor)
    return FitTest(
        variance_factor=evaluation.variance_factor,
        dof=dof,
        bound=bound,
        noise_stated=problem.noise.stated,
        poor=bool(poor or unreached),
        unreached=unreached,
        causes=causes,
        rms_position=evaluation.rms_position,
        rms_rotation=evaluation.rms_rotation,
        implausible=implausible,
        kinds=kinds,
    )


def variance_bound(dof: float) -> float:
    """The variance factor beyond which a fit with ``dof`` degrees of freedom is poor:
    max(POOR_FIT_FACTOR^2, the chi-square quantile of 1 - POOR_FIT_PROBABILITY over dof)."""
    return max(POOR_FIT_FACTOR**2, _chi2_upper_quantile(POOR_FIT_PROBABILITY, dof) / dof)


def rows_tests(problem: Problem, result: Fit) -> list[RowsTest]:
    """The position and the orientation rows of the fit tested alone (:class:`RowsTest`); none without orientations."""
    rotation = problem.rotation_rows()
    used = problem.row_weight > 0
    if not np.any(rotation & used):
        return []
    weighted = problem.evaluate(result.params, result.vector, jacobian=False).weighted
    out = []
    for kind, mask in (("position", used & ~rotation), ("orientation", used & rotation)):
        share = result.evaluation.dof * np.count_nonzero(mask) / np.count_nonzero(used)
        out.append(RowsTest(kind, float(weighted[mask] @ weighted[mask]) / share, share, variance_bound(share)))
    return out


def _chi2_upper_quantile(probability: float, dof: float) -> float:
    """x with P(chi2_dof > x) = probability: scipy.stats.chi2.ppf(1 - probability, dof), by
    scipy.special (importing scipy.stats costs 0.3-1 s of every calibration's start)."""
    return float(scipy.special.chdtri(dof, probability))


def _implausible(result: Fit) -> list[int]:
    """Indices (into the fit's parameters) of the robot parameters (not base, tool or markers) estimated beyond PLAUSIBLE_ERROR."""
    return [
        k for k, (p, value) in enumerate(zip(result.params.parameters, result.values))
        if p.group not in ("base", "tool") and abs(value) > PLAUSIBLE_ERROR[p.unit]
    ]


def implausible_estimates(result: Fit) -> list[str]:
    """Robot parameters (not base, tool or markers) estimated beyond PLAUSIBLE_ERROR (m or rad), with their values."""
    return [f"{result.params.parameters[k].name} ({result.values[k]:+.3g} {result.params.parameters[k].unit})" for k in _implausible(result)]


def implausible_causes(problem: Problem, result: Fit) -> list[str]:
    """What the implausible estimates say, by their SDs at the fit (s^2 (J^T W J)^-1, as the report gives them).

    An estimate within IMPLAUSIBLE_Z of its SDs of nominal is not told from
    nominal by these data: the fit wandered along a weak direction (a noisy
    fit's parameter, estimated where its nominal would do better), not a
    wrong robot file.  One the data put many SDs away, decimetres or tenths
    of a radian off, is the robot file or the data of another robot.
    """
    indices = _implausible(result)
    matrix = problem.evaluate(result.params, result.vector).compressed()[0]
    sd = np.sqrt(np.clip(result.evaluation.variance_factor * np.diag(np.linalg.pinv(matrix.T @ matrix)), 0.0, None))
    named = [f"{result.params.parameters[k].name} ({result.values[k]:+.3g} +- {sd[k]:.2g} {result.params.parameters[k].unit})" for k in indices]
    weak = [text for k, text in zip(indices, named) if abs(result.values[k]) <= IMPLAUSIBLE_Z * sd[k]]
    firm = [text for k, text in zip(indices, named) if not abs(result.values[k]) <= IMPLAUSIBLE_Z * sd[k]]
    causes = []
    if weak:
        causes.append(
            f"estimates far beyond manufacturing errors that these data do not tell from nominal (within {IMPLAUSIBLE_Z:g} SD): "
            + ", ".join(weak) + ": leave them at nominal (--params without them), or measure poses that move them"
        )
    if firm:
        causes.append(
            "estimates far beyond manufacturing errors: " + ", ".join(firm)
            + ": a robot file that does not match the robot, or data of another robot"
        )
    return causes


def unreached_poses(mech: Mechanism, data: Measurements, starts: list[np.ndarray | None] | None = None) -> list[str]:
    """Poses whose readings the (calibrated) model cannot assemble within its limits (READING_TOLERANCE of each range).

    Every pose is solved from its start (``starts``: the nominal's
    configurations the fit started from; None: home), SOLVE_BLOCK poses at
    once (one batched Newton each; a pose that fails there is solved again
    alone, through every start).  From the fit's own starts, a pose far from
    home is judged on the branch the fit reproduced it on (the Disney leg:
    Newton from home misses a pose the nominal reached from home and the fit
    from there).
    """
    mech.arm_limit_margin = READING_TOLERANCE
    errors = {}
    try:
        wheres = [f"pose {pose}" for pose in data.pose_ids]
        for begin in range(0, len(data), SOLVE_BLOCK):  # one batched Newton's arrays grow with its poses
            block = slice(begin, begin + SOLVE_BLOCK)
            guesses = None if starts is None else starts[block]
            _, found = mech.solver.solutions_from_actuators(data.readings[block] + mech.offsets, guesses, wheres[block])
            errors.update({begin + k: error for k, error in found.items()})
    finally:
        mech.arm_limit_margin = 0.0
    return [f"{data.pose_ids[k]} ({errors[k].what})" for k in sorted(errors)]


__all__ = [
    "fit_test",
    "FitTest",
    "RowsTest",
    "implausible_estimates",
    "unreached_poses",
    "POOR_FIT_FACTOR",
    "POOR_FIT_PROBABILITY",
    "UNSTATED_BOUND_POS",
    "UNSTATED_BOUND_ROT",
    "PLAUSIBLE_ERROR",
]
