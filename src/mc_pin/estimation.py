"""Estimating parameter errors from measured tool poses, in named stages.

The residual and its Jacobian are :class:`mc_pin.problem.Problem`'s (tool
point, orientation, other markers; each row divided by its SD).  ``estimate``
runs these stages, each a function with a typed result:

1. :func:`_start` (:class:`Start`): the noise and
   :func:`~mc_pin.registration.register`, the measurement frame, tool point
   and markers of the nominal model in closed form (Kabsch); the ``before``
   :class:`Evaluation` is the nominal model after this best-fit base and tool
   (``before_raw`` the nominal as it is).
2. :func:`_reduction` (an :class:`~mc_pin.identification.Identification`):
   :func:`identify_set`, the identifiable subset at that start, dependent
   parameters chosen in :data:`~mc_pin.identification.PRIORITY` order,
   checked against what the model identifies on rich data.
3. The fit (:class:`Chosen`), by :func:`fit`: ``lm``
   (``scipy.optimize.least_squares``, trust-region reflective, analytic
   Jacobian, optional robust loss whose scale is 3 SDs) or ``linear`` (the
   paper's one-shot pseudo-inverse, section 5.1), a :class:`Fit`
   ("converged" is least_squares' own status, > 0).  Either
   :func:`_select_level`, model selection (:mod:`mc_pin.selection`): nested
   levels (base and tool; + encoder offsets; + the full identifiable
   geometry; + what a re-identification at the estimate adds) scored by
   k-fold held-out error over poses, the best kept, ties to the smaller set;
   or :func:`_fit` of one set (``select="all"``, a given reduction, ``linear``).
4. :func:`_outlier_refit` (:class:`OutlierRefit`, robust losses only): the
   poses still beyond OUTLIER_BOUND SDs left out, and the fit repeated.
5. :func:`_finish` (:class:`Estimate`): the covariance and :func:`fit_test`,
   the residual against the noise (:class:`FitTest`).

Standard deviations come from s^2 (J^T W J)^-1, s^2 the variance factor.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import scipy.optimize

from .derivatives import stacked_jacobians
from .exceptions import EstimationError
from .goodness import FitTest, fit_test
from .identification import RANK_TOLERANCE, Identification, check_coverage, identify, priority_groups, reference_tolerance
from .measurements import Measurements, check_enough
from .mechanism import Mechanism
from .parameters import MANUFACTURING_SD, ParameterSet
from .problem import DEFAULT_SD_POS, DEFAULT_SD_ROT, Noise, Problem, Residuals
from .registration import Registration, register
from .variance import estimable, estimate_noise

#: Robust losses treat residuals beyond this many SDs as outliers.
ROBUST_SCALE = 3.0
#: A fit whose weighted RMS residual is below this (in measurement SDs) has
#: converged: what is left is far below anything the data can tell.
NOISE_FLOOR = 1e-2
#: lm (linear loss) stops at an accepted point where the Gauss-Newton step still
#: open would lower chi^2 (the weighted RSS, in measurement variances) by less than
#: this: the point is then within sqrt(STEP_CHI2) = 1e-3 standard deviations of the
#: optimum (the step's Mahalanobis length; see :func:`remaining_chi2`).  Beyond it
#: least_squares' relative tests at 1e-12 only shrink the trust region on
#: round-off: 7 of a base+tool fit's 9 evaluations on 2,240 MultiCraft poses.
STEP_CHI2 = 1e-6
#: least_squares' status when the step test above stopped it (its callback's StopIteration).
STOPPED = -2
#: After a robust fit, poses with a residual beyond this many SDs are left out
#: and the fit is repeated without them (reported in ``Estimate.outliers``),
#: unless they are half the poses or more: then the bulk is above the noise
#: (the fit test says so), not a few outliers.
OUTLIER_BOUND = 5.0
#: Without a stated noise the robust losses' SD (their scale, the outlier bound)
#: is the residuals' own where it exceeds the default: MAD_SD times the median
#: absolute weighted residual (the SD of Gaussian noise), at the start for the
#: fit, at the robust fit for the outliers.  The default SDs (0.1 mm) under
#: real residuals of millimetres would make every pose an outlier.
MAD_SD = 1.4826
#: lm starts from the registration only when it cuts the nominal's RMS position
#: error below this fraction (a measurement frame away from the model's world).
REGISTRATION_GAIN = 0.1
#: lm starts from the one-shot step only when it achieves this fraction of the
#: decrease its linear model predicts (least_squares' own test for a step the
#: model describes): a step that lowers the cost but leaves the linear model
#: lands a fit far along a curved valley (a planar delta's 25 parameters at
#: the nominal: 37,800 -> 17,400 where 1,440 was predicted, then lm stopped at
#: 0.2 mm instead of 23 um).
ONE_SHOT_RATIO = 0.25
#: With ``select="all"`` the parameters a re-identification at the estimate
#: adds are kept only if the refit's RSS falls below this fraction.
REIDENTIFY_GAIN = 0.8
REIDENTIFY_EVALUATIONS = 15
#: ... and is tried only when the fit's variance factor exceeds this.
REIDENTIFY_VARIANCE = 2.0
#: lm with the linear loss calibrates data sets of more poses than this in two
#: stages (:func:`_two_stage`): every stage on SUBSAMPLE_POSES of them
#: (:func:`spread_subsample`), then the chosen set fitted on every pose from
#: that estimate.  Each of a calibration's 20-odd evaluations grows with the
#: poses; its decisions (the noise ratio, the identifiable set, the level) do
#: not need more than a few hundred, and the last fit makes the answer that
#: of every pose.
LARGE_POSES = 1000
SUBSAMPLE_POSES = 500


@dataclass(frozen=True)
class Evaluation:
    """How a model fits a data set (the poses in use).

    Attributes:
        pose_ids: The poses evaluated.
        position_errors: (K,) per pose, RMS over its markers of |model - measured| (m).
        rotation_errors: (K,) per pose rotation error angle (rad), or None.
        weighted_rss: Sum of squared weighted residuals.
        rows: Scalar measurements.
        unknowns: Unknowns estimated from them (0 for a model not fitted to them).
    """

    pose_ids: list[str]
    position_errors: np.ndarray
    rotation_errors: np.ndarray | None
    weighted_rss: float
    rows: int
    unknowns: int = 0

    @classmethod
    def of(cls, problem: Problem, residuals: Residuals, unknowns: int = 0) -> Evaluation:
        used = problem.used_poses()
        positions = np.sqrt(np.mean(np.sum(residuals.position_errors**2, axis=2), axis=1))
        rotations = None if residuals.rotation_errors is None else np.linalg.norm(residuals.rotation_errors, axis=1)
        return cls(
            pose_ids=[p for p, u in zip(problem.data.pose_ids, used) if u],
            position_errors=positions[used],
            rotation_errors=None if rotations is None else rotations[used],
            weighted_rss=float(residuals.weighted @ residuals.weighted),
            rows=int(np.sum(problem.row_weight > 0)),
            unknowns=unknowns,
        )

    @property
    def rms_position(self) -> float:
        return float(np.sqrt(np.mean(self.position_errors**2)))

    @property
    def max_position(self) -> float:
        return float(np.max(self.position_errors))

    @property
    def rms_rotation(self) -> float | None:
        return None if self.rotation_errors is None else float(np.sqrt(np.mean(self.rotation_errors**2)))

    @property
    def dof(self) -> int:
        return max(self.rows - self.unknowns, 1)

    @property
    def variance_factor(self) -> float:
        """s^2 = RSS / (rows - unknowns), in units of the stated variance."""
        return self.weighted_rss / self.dof

    def summary(self) -> dict:
        return {
            "poses": len(self.pose_ids),
            "rms_position_m": self.rms_position,
            "max_position_m": self.max_position,
            "rms_rotation_rad": self.rms_rotation,
            "variance_factor": self.variance_factor,
            "dof": self.dof,
        }


#: Poses named when a fit fails; a worst pose this many times the median residual is
#: an outlier; a median residual above FRAME_SUSPECT (m) suggests a wrong frame or unit.
WORST_POSES = 3
OUTLIER_RATIO = 10.0
FRAME_SUSPECT = 0.05


@dataclass
class Fit:
    """One fitted parameter set.

    Attributes:
        params: The estimated (identifiable) parameters.
        values: Their estimated errors (m, rad).
        marker_offsets: (M - 1, 3) markers 2..M in the calibrated tool frame (m).
        identification: The identifiability analysis the set came from.
        mechanism: The calibrated mechanism (every limit check on).
        evaluation: The fit on its data.
        converged, status, evaluations, message, last_step: least_squares' report
            (status > 0: its convergence criteria were met).
    """

    params: ParameterSet
    values: np.ndarray
    marker_offsets: np.ndarray
    identification: Identification = field(repr=False)
    mechanism: Mechanism = field(repr=False)
    evaluation: Evaluation = field(repr=False)
    converged: bool = True
    status: int = 1
    evaluations: int = 0
    message: str = ""
    last_step: float = 0.0

    @property
    def vector(self) -> np.ndarray:
        """The unknowns: parameter errors then marker offsets."""
        return np.concatenate([self.values, self.marker_offsets.reshape(-1)])


@dataclass
class Estimate:
    """A calibration result (built by keyword).

    Attributes:
        fit: The chosen fit (its parameters, values, mechanism, solver report).
        covariance: Covariance of [values; marker offsets].
        before_raw: The nominal model as it is, on the data.
        before: The nominal model after the best-fit base and tool (registration).
        after: The calibrated model on the data (poses in use).
        registration: The closed-form start.
        noise: The measurement SDs used.
        test: The fit against the noise.
        levels: The model-selection levels (empty when the set was forced).
        chosen_level: Name of the chosen level, or None.
        method, loss: What was run.
        iterations: Residual evaluations over all stages.
        outliers: Pose ids left out after a robust fit.
        subsample: Poses of the first stage of a large data set (:func:`_two_stage`:
            the noise, the identification and the levels are its), 0 without one.
        nominal_configurations: Per pose, the nominal's configuration solved from
            home (:meth:`Problem.starts`; None where it failed).
        configurations: Per pose, the calibrated model's configuration at the
            estimate, on the branch the fit followed from the nominal's.
    """

    fit: Fit
    covariance: np.ndarray = field(repr=False)
    before_raw: Evaluation = field(repr=False)
    before: Evaluation = field(repr=False)
    after: Evaluation = field(repr=False)
    registration: Registration | None = field(repr=False)
    noise: Noise = Noise()
    test: FitTest | None = None
    levels: list = field(default_factory=list)
    chosen_level: str | None = None
    method: str = "lm"
    loss: str = "linear"
    iterations: int = 0
    outliers: list[str] = field(default_factory=list)
    subsample: int = 0
    nominal_configurations: list | None = field(default=None, repr=False)
    configurations: list | None = field(default=None, repr=False)

    @property
    def worst_poses(self) -> list[tuple[str, float]]:
        """The poses of largest position residual at the estimate: (pose id, m), largest first."""
        errors = self.after.position_errors
        order = np.argsort(-np.nan_to_num(errors, nan=np.inf))[:WORST_POSES]
        return [(self.after.pose_ids[k], float(errors[k])) for k in order]

    @property
    def median_position_error(self) -> float:
        """Median position residual over the poses of the fit (m)."""
        return float(np.median(self.after.position_errors)) if self.after.position_errors.size else 0.0

    def diagnosis(self) -> str:
        """The worst poses and the likely cause of a poor or non-converged fit, in one line."""
        if not self.worst_poses:
            return ""
        shown = ", ".join(f"{pose} ({1e3 * error:.3g} mm)" for pose, error in self.worst_poses)
        worst, median = self.worst_poses[0][1], self.median_position_error
        if not np.isfinite(worst):
            cause = "a pose the model cannot reach (wrong robot file, or readings of another robot)"
        elif worst > OUTLIER_RATIO * max(median, 1e-12):
            cause = "an outlier pose (remove it, or use --loss soft_l1)"
        elif median > FRAME_SUSPECT:
            cause = "every pose far off: data in another frame or unit, or another tool frame (--tool)"
        else:
            cause = "a slow fit (raise --max-evaluations) or too few poses for the parameters"
        return f"worst poses {shown}; likely cause: {cause}"

    @property
    def params(self) -> ParameterSet:
        return self.fit.params

    @property
    def values(self) -> np.ndarray:
        return self.fit.values

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))[: len(self.fit.params)]

    @property
    def identification(self) -> Identification:
        return self.fit.identification

    @property
    def mechanism(self) -> Mechanism:
        return self.fit.mechanism

    @property
    def converged(self) -> bool:
        return self.fit.converged

    @property
    def message(self) -> str:
        return self.fit.message

    @property
    def last_step(self) -> float:
        return self.fit.last_step

    @property
    def rms_position_before(self) -> float:
        """RMS position error of the nominal model after best-fit base and tool (m)."""
        return self.before.rms_position

    @property
    def rms_position_after(self) -> float:
        return self.after.rms_position

    @property
    def rms_rotation_before(self) -> float | None:
        return self.before.rms_rotation

    @property
    def rms_rotation_after(self) -> float | None:
        return self.after.rms_rotation

    def predicted_position_sd(self, readings: np.ndarray) -> np.ndarray:
        """Predicted SD (m, sqrt of the trace over x, y, z) of the calibrated tool position.

        ``readings``: encoder readings (K x m) of the poses to predict at.
        """
        mech, size = self.mechanism, len(self.params)
        solutions, q = [], None
        for reading in np.atleast_2d(readings):
            solutions.append(mech.solver.solution_from_actuators(reading + mech.offsets, q))
            q = solutions[-1].q
        jac = stacked_jacobians(mech, self.params, self.values, solutions)[:, :3]
        variances = np.einsum("kip,pq,kiq->k", jac, self.covariance[:size, :size], jac)
        return np.sqrt(np.clip(variances, 0.0, None))

    def report(self) -> dict:
        """The REPORT.json content (non-finite figures, such as a pose a fold's model cannot reach, as null)."""
        return _finite(self._report())

    def _report(self) -> dict:
        sd = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        names = self.params.names + [f"marker{m}.{a}" for m in range(2, len(self.fit.marker_offsets) + 2) for a in "xyz"]
        return {
            "method": self.method,
            "loss": self.loss,
            "converged": self.converged,
            "iterations": self.iterations,
            "message": self.message,
            **self.identification.summary(),
            "estimates": {n: {"value": float(v), "sd": float(s)} for n, v, s in zip(names, self.fit.vector, sd)},
            "noise": {
                "sd_pos_m": self.noise.sd_pos, "sd_rot_rad": self.noise.sd_rot,
                "stated": self.noise.stated, "sd_rot_estimated": self.noise.estimated,
            },
            "before_raw": self.before_raw.summary(),
            "before": self.before.summary(),
            "after": self.after.summary(),
            "rms_position_nominal_m": self.before_raw.rms_position,
            "rms_position_before_m": self.rms_position_before,
            "rms_position_after_m": self.rms_position_after,
            "rms_rotation_before_rad": self.rms_rotation_before,
            "rms_rotation_after_rad": self.rms_rotation_after,
            "fit_test": None if self.test is None else self.test.summary(),
            "levels": [level.summary() for level in self.levels],
            "chosen_level": self.chosen_level,
            "outliers": self.outliers,
            "subsample_poses": self.subsample or None,
            "per_pose": [
                {"pose": p, "position_error_m": float(e)} for p, e in zip(self.after.pose_ids, self.after.position_errors)
            ],
        }


def _finite(value):
    """``value`` with every non-finite float replaced by None (JSON has no inf)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


# --------------------------------------------------------------------- stages


def identify_set(
    problem: Problem,
    params: ParameterSet,
    start: np.ndarray,
    tolerance: float | None = None,
    keep=None,
    variance: float | None = None,
    effect_tolerance: float | None = None,
) -> Identification:
    """Identifiable subset of ``params`` (plus every marker offset) at the unknowns ``start``.

    Dependent parameters are chosen in :data:`~mc_pin.identification.PRIORITY`
    order; the marker offsets are always kept (each marker needs its own).
    ``variance`` (a fit's variance factor s^2): the parameters added beyond
    ``keep`` are judged with the noise, and those whose SD from these data
    (s^2 (J^T W J)^-1, as the report states it) exceeds their manufacturing
    tolerance (:data:`~mc_pin.parameters.MANUFACTURING_SD`) are dropped
    (:func:`~mc_pin.identification.noise_limited`).
    A column's effect is judged at the manufacturing tolerance of its
    parameter (0.1 mm, 0.1 deg; markers 0.1 mm) against ``effect_tolerance``
    (default: ``tolerance``) of the strongest.
    """
    residuals = problem.evaluate(params, start, trial=True)
    if not np.all(np.isfinite(residuals.weighted)):
        residuals = problem.evaluate(params, np.zeros(len(params) + problem.extra))
    size = len(params)
    markers = list(range(size, size + problem.extra))
    return identify(
        residuals.compressed()[0],  # J, or the streamed factor with its normal equations
        problem.names(params),
        len(problem.data),
        keep=markers + list(keep or []),
        priority=priority_groups(params.groups),
        tolerance=RANK_TOLERANCE if tolerance is None else tolerance,
        prior_sd=None if variance is None else np.concatenate([params.tolerances, np.full(problem.extra, np.inf)]),
        variance=1.0 if variance is None else variance,
        tolerances=np.concatenate([params.tolerances, np.full(problem.extra, MANUFACTURING_SD["m"])]),
        effect_tolerance=effect_tolerance,
    )


def _reference_rank(
    problem: Problem, params: ParameterSet, start: np.ndarray, identification: Identification, structural: Identification
) -> Identification:
    """The data identified again at the reference's rank when the coverage check let a weak direction through.

    See :func:`~mc_pin.identification.reference_tolerance`; the effect test
    stays at RANK_TOLERANCE.  Kept only when it does not exceed the
    reference's rank (a lower threshold can let an earlier priority group keep
    another column, which changes the later pivots).
    """
    tolerance = reference_tolerance(identification, structural)
    if tolerance is None:
        return identification
    wider = identify_set(problem, params, start, tolerance=tolerance, effect_tolerance=RANK_TOLERANCE)
    return wider if int(np.sum(wider.kept < len(params))) <= len(structural.kept) else identification


def fit(
    problem: Problem,
    params: ParameterSet,
    identification: Identification,
    start: np.ndarray,
    method: str = "lm",
    loss: str = "linear",
    max_evaluations: int = 60,
    tolerance: float = 1e-12,
) -> Fit:
    """Estimate the identified subset from the unknowns ``start`` (over all of ``params`` and the markers).

    ``lm`` first tries the paper's one-shot step from ``start`` (a large error
    then takes a few iterations, not twenty trust-region doublings; not with a
    robust loss, whose outliers would drag it).  ``tolerance``: least_squares'
    xtol, ftol and gtol.
    """
    size = len(params)
    kept_all = identification.kept
    geometric = kept_all[kept_all < size]
    kept = params.subset(geometric)
    # Column scales rounded to powers of two: x * scales gives back the unknowns bit for bit,
    # so the points the identification and the solver evaluate are found in Problem's memo.
    scales = np.exp2(np.round(np.log2(identification.scales[kept_all])))
    x_start = start[kept_all] / scales
    if problem.following:  # the fit's path starts on the branch at its start
        _follow(problem, kept, x_start * scales)
    first = problem.evaluate(kept, x_start * scales, trial=True)
    if not problem.following:  # before any branch, a trial is solved as follow solves it: its configurations serve
        _follow(problem, kept, x_start * scales)
    if not np.all(np.isfinite(first.weighted)):
        raise EstimationError(problem.data.source, "the model cannot reach the poses at the start of the fit", "check the data or the model")
    matrix, vector = first.compressed()  # J and r, or the streamed factor with their normal equations
    step = np.linalg.lstsq(matrix * scales, -vector, rcond=None)[0]
    if method == "linear":
        solved = _Solved(x_start + step, True, 1, 1, "one-shot pseudo-inverse", float(np.linalg.norm(step * scales)))
    else:
        x0 = x_start
        if loss == "linear":
            trial = problem.evaluate(kept, (x_start + step) * scales, trial=True)
            cost, predicted = first.weighted @ first.weighted, np.sum((vector + (matrix * scales) @ step) ** 2)
            if cost - trial.weighted @ trial.weighted >= ONE_SHOT_RATIO * (cost - predicted):
                x0 = x_start + step
        solved = _least_squares(problem, kept, scales, x0, loss, max_evaluations, tolerance)
    unknowns = solved.x * scales
    residuals = problem.evaluate(kept, unknowns)
    mechanism = residuals.mechanism
    assert mechanism is not None
    mechanism.arm_limit_margin = 0.0  # the calibrated robot, for users: every check on
    return Fit(
        params=kept,
        values=unknowns[: len(kept)],
        marker_offsets=unknowns[len(kept) :].reshape(-1, 3),
        identification=identification,
        mechanism=mechanism,
        evaluation=Evaluation.of(problem, residuals, len(kept_all)),
        converged=solved.converged,
        status=solved.status,
        evaluations=solved.evaluations,
        message=solved.message,
        last_step=solved.last_step,
    )


def _follow(problem: Problem, params: ParameterSet, vector: np.ndarray) -> None:
    """:meth:`Problem.follow` at ``vector``; a pose it cannot reach is said by the fit's first evaluation."""
    try:
        problem.follow(params, vector)
    except EstimationError:
        pass


def full_vector(params: ParameterSet, result: Fit, extra: int) -> np.ndarray:
    """``result``'s unknowns placed over all of ``params`` (0 for parameters it does not estimate)."""
    vector = np.zeros(len(params) + extra)
    index = {name: k for k, name in enumerate(params.names)}
    for name, value in zip(result.params.names, result.values):
        vector[index[name]] = value
    vector[len(params) :] = result.marker_offsets.reshape(-1)
    return vector


# ------------------------------------------------------------------- estimate


@dataclass(frozen=True)
class Start:
    """Stage 1 of :func:`estimate`: the problem and the unknowns the fit starts from.

    Attributes:
        problem: The residuals (tool point, orientation, markers; rows divided by their SD).
        noise: The measurement SDs used (stated, from variance components, or the defaults).
        registration: The closed-form base, tool and markers (Kabsch), or None
            (not every base error estimated, or ``linear``).
        vector: (len(params) + extra,) start unknowns: parameter errors (m, rad),
            then marker offsets 2..M in the tool frame (m).
        before_raw: The nominal model as it is, on the data.
        before: The nominal model after the registration's base and tool.
    """

    problem: Problem
    noise: Noise
    registration: Registration | None
    vector: np.ndarray = field(repr=False)
    before_raw: Evaluation = field(repr=False)
    before: Evaluation = field(repr=False)


@dataclass(frozen=True)
class Chosen:
    """The fit stage's result (a fit of a given set, or the level model selection chose).

    Attributes:
        fit: The fit kept.
        evaluations: Residual evaluations the stage spent (every fold and level included).
        levels: The model-selection levels (empty without selection).
        chosen_level: Name of the chosen level, or None.
    """

    fit: Fit
    evaluations: int
    levels: list = field(default_factory=list)
    chosen_level: str | None = None


@dataclass(frozen=True)
class OutlierRefit:
    """The outlier stage's result: the fit without the poses a robust fit left beyond OUTLIER_BOUND SDs.

    Attributes:
        fit: The refit, or the fit it was given when no pose is beyond the bound.
        outliers: Pose ids left out.
        evaluations: Residual evaluations of the refit (0 without one).
    """

    fit: Fit
    outliers: list[str] = field(default_factory=list)
    evaluations: int = 0


def estimate(
    nominal: Mechanism,
    params: ParameterSet,
    data: Measurements,
    method: str = "lm",
    loss: str = "linear",
    sd_pos: float | None = None,
    sd_rot: float | None = None,
    max_evaluations: int = 100,
    identification: Identification | None = None,
    structural: Identification | str | None = "auto",
    select: str = "crossval",
    folds: int | None = None,
    progress=None,
    large: int | None = LARGE_POSES,
    stands_for: int | None = None,
) -> Estimate:
    """Calibrate: register, identify, fit, select the level by cross-validation, test the fit.

    The stages: :func:`_start` (registration and noise), :func:`_reduction`
    (the identifiable set, checked against the structural one), the fit
    (:func:`_select_level` by cross-validation, or :func:`_fit` of one set),
    :func:`_outlier_refit` (robust losses) and :func:`_finish` (covariance,
    fit test).

    Args:
        sd_pos, sd_rot: Measurement SDs (m, rad) where the file has none;
            None: the defaults, 0.1 mm and 0.01 deg, flagged as not stated;
            with orientations measured and neither SD stated, sd_rot is
            sd_pos times the ratio the data's variance components give
            (:mod:`mc_pin.variance`).
        identification: Use this reduction instead of the automatic one (no
            level selection).
        structural: What the model can identify on rich data (see
            :func:`~mc_pin.identification.check_coverage`); data that identify
            less are refused.  ``"auto"``: :func:`structural_identification`
            on the model's workspace; None: no check.
        select: ``crossval`` (nested levels scored by ``folds``-fold held-out
            error) or ``all`` (every identifiable parameter of ``params``).
        progress: Called with a short text per stage (levels, folds).
        large: lm with the linear loss on more poses than this runs in two
            stages (:func:`_two_stage`); None: never.
        stands_for: The poses ``data`` stand for (a large data set's
            subsample): the levels' SDs under the stated noise are judged as
            that many poses give them (:func:`~mc_pin.selection.noise_judged`).

    Raises:
        IdentifiabilityError: the data cannot identify even the reduced set.
        MeasurementError: fewer measurement rows than parameters.
        EstimationError: a pose the model cannot reach, or an unknown option.
    """
    _check_options(method, loss, select, folds)
    if large is not None and len(data) > large and method == "lm" and loss == "linear":
        return _two_stage(nominal, params, data, sd_pos, sd_rot, max_evaluations, identification, structural, select, folds, progress)
    start = _start(nominal, params, data, method, sd_pos, sd_rot, loss)
    automatic = identification is None
    reduction = _reduction(start, nominal, params, data, identification, structural)
    if automatic and method == "lm" and select == "crossval":
        share = len(data) / stands_for if stands_for else 1.0
        chosen = _select_level(start, params, reduction, loss, max_evaluations, folds, progress, share)
    else:
        chosen = _fit(start, params, reduction, method, loss, max_evaluations, widen=automatic and method == "lm")
    robust = loss != "linear" and method == "lm"
    refit = _outlier_refit(start.problem, params, chosen.fit, max_evaluations) if robust else OutlierRefit(chosen.fit)
    return _finish(start, chosen, refit, method, loss)


def _start(
    nominal: Mechanism,
    params: ParameterSet,
    data: Measurements,
    method: str,
    sd_pos: float | None,
    sd_rot: float | None,
    loss: str = "linear",
    noise: Noise | None = None,
) -> Start:
    """Stage 1: the noise, the registration (closed-form base and tool) and the start unknowns.

    With orientations measured and no SD stated, the noise comes from the
    variance components at the registration (:func:`~mc_pin.variance.estimate_noise`);
    with a robust loss and no SD stated, both SDs are scaled to the start's
    residuals (:func:`robust_unit`).  ``noise``: these SDs, as they are (a
    large data set's first stage found them).
    With one marker, lm starts at the nominal unless the registration cuts
    its RMS position error below REGISTRATION_GAIN times the nominal's.
    """
    given = noise is not None
    noise = noise if noise is not None else _noise(data, sd_pos, sd_rot)
    problem = Problem(nominal, params, data, noise)
    zero = np.zeros(len(params) + problem.extra)
    registration = _registration(problem) if _registrable(params, method) else None
    vector = zero.copy()
    if registration is not None:
        vector[: len(params)] = registration.start(params)
        vector[len(params) :] = registration.marker_offsets.reshape(-1)
        if not given and estimable(problem, sd_pos, sd_rot):
            noise = estimate_noise(problem, params, vector)
            problem = problem.with_noise(noise)
    if not given and loss != "linear" and method == "lm" and not noise.stated:
        unit = robust_unit(problem, problem.evaluate(params, vector, jacobian=False).weighted)
        if unit > 1.0:
            noise = Noise(noise.sd_pos * unit, noise.sd_rot * unit, stated=False, estimated=True)
            problem = problem.with_noise(noise)
    before_raw = Evaluation.of(problem, problem.evaluate(params, zero, jacobian=False))
    before = Evaluation.of(problem, problem.evaluate(params, vector, jacobian=False))
    if data.marker_count == 1 and not before.rms_position < REGISTRATION_GAIN * before_raw.rms_position:
        # The model's world already is the measurement frame: start at the
        # nominal (a best-fit tool point of one marker can trade against the
        # frame on poses of little rotation, and start lm far off).
        vector = zero.copy()
    return Start(problem=problem, noise=noise, registration=registration, vector=vector, before_raw=before_raw, before=before)


def _registration(problem: Problem) -> Registration:
    """The closed-form base and tool of the problem's nominal, at its configurations from home (:meth:`Problem.starts`,
    which every evaluation starts from: g solved from home once); where a pose fails there, :func:`register` names it."""
    starts = problem.starts()
    solved = [q for q in starts if q is not None]
    return register(problem.nominal, problem.data, solved if len(solved) == len(starts) else None)


def _two_stage(
    nominal: Mechanism,
    params: ParameterSet,
    data: Measurements,
    sd_pos: float | None,
    sd_rot: float | None,
    max_evaluations: int,
    identification: Identification | None,
    structural: Identification | str | None,
    select: str,
    folds: int | None,
    progress,
) -> Estimate:
    """A large data set (lm, linear loss): every stage on a subsample, then the chosen set fitted on every pose.

    1. :func:`estimate` on SUBSAMPLE_POSES poses (:func:`spread_subsample`):
       the noise, the identifiable set, the level, their estimate;
    2. on every pose, with that noise (the same weights), the registration
       and the ``before`` figures, then :func:`fit` of the chosen set from
       the subsample's estimate: lm with its own test (stopped once the
       Gauss-Newton step left lowers chi-square by less than STEP_CHI2,
       within 1e-3 SD of the optimum of every pose).  The subsample's
       estimate is some sqrt(K / SUBSAMPLE_POSES) SDs of the full data away,
       where the model is linear to far below its SD: one or two
       Gauss-Newton steps;
    3. the covariance and the fit test of every pose (:func:`_finish`); the
       levels and their held-out figures are the subsample's
       (:attr:`Estimate.subsample`).
    """
    report = progress or (lambda text: None)
    poses = spread_subsample(len(data), SUBSAMPLE_POSES)
    if isinstance(structural, str):
        structural = structural_identification(nominal, params, data.position_only)
    first = estimate(
        nominal, params, data.subset(poses), "lm", "linear", sd_pos, sd_rot, max_evaluations, identification, structural, select, folds,
        progress=lambda text: report(f"{len(poses)} of {len(data)} poses: {text}"), large=None, stands_for=len(data),
    )  # fmt: skip
    report(f"all {len(data)} poses")
    start = _start(nominal, params, data, "lm", sd_pos, sd_rot, noise=first.noise)
    stage = _evaluation_progress(start.problem, progress)
    if stage is not None:
        stage(f"all {len(data)} poses, from the estimate of {len(poses)}")
    index = {name: k for k, name in enumerate(params.names)}
    level = params.subset([index[name] for name in first.identification.names])  # the chosen level's parameters
    result = fit(start.problem, level, first.identification, full_vector(level, first.fit, start.problem.extra), "lm", "linear", max_evaluations)
    if not first.converged:  # a comparison with an unfinished fit is not a selection, on every pose either
        result = replace(result, converged=False, message=f"on {len(poses)} of the poses: {first.message}")
    chosen = Chosen(fit=result, evaluations=first.iterations + result.evaluations, levels=first.levels, chosen_level=first.chosen_level)
    return replace(_finish(start, chosen, OutlierRefit(result), "lm", "linear"), subsample=len(poses))


def spread_subsample(count: int, size: int, seed: int = 0) -> np.ndarray:
    """``size`` of ``count`` pose indices, increasing: one drawn at random from each of ``size`` consecutive equal blocks of the file.

    Spread over the whole recording whatever its order (a trajectory, or
    poses grouped by region), and no aliasing with a periodic plan (as every
    (count / size)-th pose could have); seeded, so a command repeated on the
    same file gives the same result.  All ``count`` poses when ``size`` >= ``count``.
    """
    if size >= count:
        return np.arange(count)
    edges = (np.arange(size + 1) * count) // size
    draws = np.random.default_rng(seed).random(size)
    return edges[:-1] + (draws * (edges[1:] - edges[:-1])).astype(int)


def _reduction(
    start: Start,
    nominal: Mechanism,
    params: ParameterSet,
    data: Measurements,
    identification: Identification | None,
    structural: Identification | str | None,
) -> Identification:
    """Stage 2: the identifiable set at the start (or the one given), refused when the data identify less than the model can;
    cut at the reference's rank when the coverage check lets a weak direction through (:func:`_reference_rank`)."""
    automatic = identification is None
    if identification is None:
        identification = identify_set(start.problem, params, start.vector)
    check_enough(data, len(identification.kept))
    if isinstance(structural, str):
        structural = structural_identification(nominal, params, data.position_only)
    if structural is not None:
        check_enough(data, len(structural.kept))
        check_coverage(identification, structural, len(data))
        if automatic:
            identification = _reference_rank(start.problem, params, start.vector, identification, structural)
    return identification


def _select_level(
    start: Start, params: ParameterSet, reduction: Identification, loss: str, max_evaluations: int, folds: int | None, progress,
    share: float = 1.0,
) -> Chosen:
    """Stage 3 (automatic set, lm): the nested level of smallest held-out error (:func:`mc_pin.selection.select_level`;
    ``share``: the fraction of the poses the data are, a large data set's subsample)."""
    from .selection import select_level

    progress = _evaluation_progress(start.problem, progress)
    selection = select_level(start.problem, params, start.vector, reduction, loss, max_evaluations, folds, progress, share)
    return Chosen(fit=selection.fit, evaluations=selection.evaluations, levels=selection.levels, chosen_level=selection.chosen)


def _evaluation_progress(problem: Problem, progress):
    """``progress`` (a stage's text) that also gets the evaluation count of ``problem``'s streamed
    evaluations (large data sets: each takes seconds) after the current stage's text."""
    if progress is None:
        return None
    stage = ["fit"]

    def report(text: str) -> None:
        stage[0] = text
        progress(text)

    problem.on_evaluation = lambda count: progress(f"{stage[0]}: evaluation {count} ({len(problem.data)} poses, streamed)")
    return report


def _fit(start: Start, params: ParameterSet, reduction: Identification, method: str, loss: str, max_evaluations: int, widen: bool) -> Chosen:
    """Stage 3 (a given set, ``select="all"`` or ``linear``): fit the set; with ``widen``, add what a re-identification at the estimate adds."""
    result = fit(start.problem, params, reduction, start.vector, method, loss, max_evaluations)
    if not widen:
        return Chosen(fit=result, evaluations=result.evaluations)
    wider = _widened(start.problem, params, result, loss, max_evaluations)
    return Chosen(fit=wider.fit, evaluations=result.evaluations + wider.evaluations)


def _widened(problem: Problem, params: ParameterSet, result: Fit, loss: str, max_evaluations: int) -> Chosen:
    """``select="all"``: add what a re-identification at the estimate adds, if it explains much more than noise.

    Kept only when the refit's RSS falls below REIDENTIFY_GAIN times the fit's
    (a few parameters fitting noise lower it by a few per cent; a missing
    parameter's effect by far more).  ``evaluations``: those of the refit only.
    """
    from .selection import reidentified

    if result.evaluation.variance_factor <= REIDENTIFY_VARIANCE:
        return Chosen(fit=result, evaluations=0)  # the fit is at the noise: nothing is missing
    # A real gain shows within a few iterations (5 on a UR10 with an unseen
    # tool offset); noise- or outlier-fitting additions are cut short.
    wider = reidentified(problem, params, result, loss, min(max_evaluations, REIDENTIFY_EVALUATIONS))
    if wider is None:
        return Chosen(fit=result, evaluations=0)
    kept = wider.fit if wider.fit.evaluation.weighted_rss < REIDENTIFY_GAIN * result.evaluation.weighted_rss else result
    return Chosen(fit=kept, evaluations=wider.evaluations)


def _outlier_refit(problem: Problem, params: ParameterSet, result: Fit, max_evaluations: int) -> OutlierRefit:
    """Stage 4 (robust losses): the loss bounds an outlier's pull but does not remove it: leave out the poses
    still beyond OUTLIER_BOUND SDs (``problem`` then rejects them) and refit with the linear loss."""
    residual = problem.evaluate(result.params, result.vector, jacobian=False).weighted
    bound = OUTLIER_BOUND * (1.0 if problem.noise.stated else robust_unit(problem, residual))
    beyond = np.flatnonzero(np.abs(residual.reshape(len(problem.data), problem.rows)).max(axis=1) > bound)
    if not beyond.size or 2 * beyond.size >= int(np.sum(problem.used_poses())):
        return OutlierRefit(fit=result)
    problem.reject(beyond)
    # The identification's indices are into its own parameters (a selection level's), not into all of ``params``.
    index = {name: k for k, name in enumerate(params.names)}
    level = params.subset([index[name] for name in result.identification.names])
    refit = fit(problem, level, result.identification, full_vector(level, result, problem.extra), "lm", "linear", max_evaluations)
    return OutlierRefit(fit=refit, outliers=[problem.data.pose_ids[k] for k in beyond], evaluations=refit.evaluations)


def robust_unit(problem: Problem, weighted: np.ndarray) -> float:
    """The residuals' robust SD in units of the problem's SDs, at least 1: MAD_SD x median |weighted row| over the rows in use."""
    used = problem.row_weight > 0
    if not used.any():
        return 1.0
    return max(1.0, MAD_SD * float(np.median(np.abs(weighted[used]))))


def _finish(start: Start, chosen: Chosen, refit: OutlierRefit, method: str, loss: str) -> Estimate:
    """Stage 5: the covariance s^2 (J^T W J)^-1 at the estimate over the poses in use, the fit test, the :class:`Estimate`."""
    problem, result = start.problem, refit.fit
    final = problem.evaluate(result.params, result.vector)
    rows = int(np.sum(problem.row_weight > 0))
    return Estimate(
        fit=result,
        covariance=_covariance(final.compressed()[0], float(final.weighted @ final.weighted), rows),
        before_raw=start.before_raw,
        before=start.before,
        after=result.evaluation,
        registration=start.registration,
        noise=start.noise,
        test=fit_test(problem, result, final.configurations),
        levels=chosen.levels,
        chosen_level=chosen.chosen_level,
        method=method,
        loss=loss,
        iterations=chosen.evaluations + refit.evaluations,
        outliers=refit.outliers,
        nominal_configurations=problem.starts(),
        configurations=final.configurations,
    )


def _check_options(method: str, loss: str, select: str, folds: int | None) -> None:
    if method not in ("lm", "linear"):
        raise EstimationError(method, "unknown estimation method", "lm or linear")
    if loss not in ("linear", "soft_l1", "huber"):
        raise EstimationError(loss, "unknown loss", "linear, soft_l1 or huber")
    if select not in ("crossval", "all"):
        raise EstimationError(select, "unknown model selection", "crossval or all")
    if folds is not None and folds < 2:
        raise EstimationError(f"folds {folds}", "cross-validation needs at least 2 folds")


def _noise(data: Measurements, sd_pos: float | None, sd_rot: float | None) -> Noise:
    """The SDs used, and whether they were stated (by the user, or by the file's columns).

    Raises:
        EstimationError: one SD stated and the other needed (orientations
            measured, or an orientation SD without a position SD): the
            chi-square test needs both, and the stated one would be ignored.
    """
    stated_pos = sd_pos is not None or data.sd_pos is not None
    stated_rot = data.position_only or sd_rot is not None or data.sd_rot is not None
    explicit_rot = sd_rot is not None or data.sd_rot is not None
    if (stated_pos and not stated_rot) or (explicit_rot and not stated_pos):
        given, missing = ("sd_pos", "sd_rot") if stated_pos else ("sd_rot", "sd_pos")
        raise EstimationError(
            f"{given} stated without {missing}",
            "the chi-square fit test needs the noise of positions and orientations both",
            f"state {missing} too (command line --{missing.replace('_', '-')}), or neither for the absolute bounds",
        )
    return Noise(
        DEFAULT_SD_POS if sd_pos is None else float(sd_pos),
        DEFAULT_SD_ROT if sd_rot is None else float(sd_rot),
        bool(stated_pos and stated_rot),
    )


def _registrable(params: ParameterSet, method: str) -> bool:
    """Registration sets base and tool: only when every base error is estimated (and lm iterates)."""
    return method == "lm" and sum(p.kind == "base" for p in params.parameters) == 6


def structural_identification(
    mech: Mechanism,
    params: ParameterSet,
    position_only: bool,
    ranges: dict[str, tuple[float, float]] | None = None,
    poses: int = 60,
    seed: int = 0,
) -> Identification | None:
    """What the model identifies from ``poses`` random workspace poses: the reference for data.

    A direction only one or two of the draws carry (:func:`_carried_alone`)
    is left out.  None when the mechanism has joints without limits and no
    ``ranges`` (nothing to draw poses from).
    """
    from .exceptions import ParameterError
    from .simulation import draw_poses, workspace

    try:
        space = workspace(mech, ranges)
    except ParameterError:
        return None
    drawn = draw_poses(mech, space, np.random.default_rng(seed), poses)
    # Linearised at the configurations drawn (each is where its readings were taken): a draw of arm joints is
    # assembled by g^-1, whose branch rule (a straight path of the arm joints) g's (of the actuators) need not meet.
    wheres = [f"structural reference pose {k}" for k in range(poses)]
    solutions, errors = mech.solver.solutions_from_actuators(drawn.readings + mech.offsets, list(drawn.configurations), wheres, first_error=True)
    if errors:
        raise errors[min(errors)]
    rows = 3 if position_only else 6
    blocks = stacked_jacobians(mech, params, np.zeros(len(params)), solutions)[:, :rows]
    reference = identify(blocks.reshape(-1, len(params)), params.names, poses, pairs=0, reasons=False, tolerances=params.tolerances)
    alone = _carried_alone(blocks, reference.kept)
    if 0 < alone.size <= poses // 20:
        blocks = np.delete(blocks, alone, axis=0)
        reference = identify(blocks.reshape(-1, len(params)), params.names, len(blocks), pairs=0, reasons=False, tolerances=params.tolerances)
    return reference


def _carried_alone(blocks: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """The poses of ``blocks`` (K x rows x P) that alone carry a direction of the ``kept`` columns.

    A pose whose hat-matrix block (of the kept columns, unit-norm scaled:
    :func:`~mc_pin.streaming.leverage_basis`) has an eigenvalue of 1 is the only pose that
    sees some direction: without it the rank drops.  One such draw of sixty is
    a special configuration (the planar delta at one pose: three directions no
    other pose and no simulated data set of 105 poses shows, and the
    data-coverage check refused simulated data for it), not what the workspace
    identifies, and :func:`structural_identification` leaves it out.
    """
    columns = blocks.reshape(-1, blocks.shape[2])[:, np.asarray(kept, dtype=int)]
    if columns.shape[1] == 0:
        return np.zeros(0, dtype=int)
    from .streaming import leverage_basis

    norms = np.linalg.norm(columns, axis=0)
    columns = columns / np.where(norms > 0, norms, 1.0)
    rows = (columns @ leverage_basis(columns, 1e-12)[0]).reshape(blocks.shape[0], blocks.shape[1], -1)  # rows of U
    leverage = np.linalg.norm(rows, ord=2, axis=(1, 2)) ** 2
    return np.flatnonzero(leverage > 1.0 - 1e-6)


@dataclass(frozen=True)
class _Solved:
    """What a solve of :func:`fit` returns: the scaled unknowns x = unknowns / scales and the solver's report
    (``status``: least_squares' own; ``last_step``: norm of the last step in unknowns, m and rad)."""

    x: np.ndarray
    converged: bool
    status: int
    evaluations: int
    message: str
    last_step: float


def _least_squares(
    problem: Problem, kept: ParameterSet, scales: np.ndarray, x0: np.ndarray, loss: str, max_evaluations: int, tolerance: float = 1e-12
) -> _Solved:
    """scipy's trust-region least squares in scaled coordinates x = unknowns / scales.

    With the linear loss it stops (status STOPPED) at the first accepted point,
    ``x0`` included, whose remaining Gauss-Newton step is below STEP_CHI2.
    """
    steps = [x0.copy()]
    dense = loss != "linear"  # a robust loss reweights rows: no streamed factor

    # Large problems give least_squares the streamed factor's (b, A) in place of
    # (r, J): the same normal equations and cost, so the same steps and answer.
    def residual(x: np.ndarray) -> np.ndarray:
        steps.append(x.copy())
        return problem.evaluate(kept, x * scales, trial=True, dense=dense).compressed()[1]

    def jacobian(x: np.ndarray) -> np.ndarray:  # at a point just evaluated and accepted: Problem's memo
        problem.follow(kept, x * scales)  # later solves start from here, on the branch the fit follows
        return problem.evaluate(kept, x * scales, trial=True, dense=dense).compressed()[0] * scales

    def settled(x: np.ndarray) -> bool:
        """Whether the step still open at ``x`` (just evaluated, its Jacobian in the memo) is below STEP_CHI2."""
        matrix, vector = problem.evaluate(kept, x * scales, trial=True).compressed()
        return bool(np.all(np.isfinite(vector))) and remaining_chi2(matrix, vector) < STEP_CHI2

    def stop(intermediate_result) -> None:
        if settled(intermediate_result.x):
            raise StopIteration

    statistical = loss == "linear"
    if statistical and settled(x0):
        return _Solved(x0, True, STOPPED, 0, _SETTLED, 0.0)
    solution = scipy.optimize.least_squares(
        residual,
        x0,
        jac=jacobian,
        method="trf",
        loss=loss,
        f_scale=ROBUST_SCALE if loss != "linear" else 1.0,
        xtol=tolerance,
        ftol=tolerance,
        gtol=tolerance,
        max_nfev=max_evaluations,
        x_scale="jac",  # More's scaling from the Jacobian's columns as the fit moves: the nominal's unit columns are not the estimate's
        callback=stop if statistical else None,
    )
    last_step = float(np.linalg.norm((steps[-1] - steps[-2]) * scales)) if len(steps) > 1 else 0.0
    status = int(solution.status)
    converged, message = status > 0, str(solution.message)
    rows = max(int(np.sum(problem.row_weight > 0)), 1)
    if status == STOPPED:
        converged, message = True, _SETTLED
    elif not converged and float(solution.fun @ solution.fun) < NOISE_FLOOR**2 * rows:
        # Noise-free data: at a residual this far below the measurement SD the
        # relative tests (ftol, xtol) wait on round-off, not on the estimate
        # (the status stays least_squares' own, in Fit.status).
        converged, message = True, f"weighted RMS residual below {NOISE_FLOOR:g} measurement SD"
    return _Solved(solution.x, converged, status, int(solution.nfev), message, last_step)


_SETTLED = f"the Gauss-Newton step left lowers chi-square by less than {STEP_CHI2:g} (within {np.sqrt(STEP_CHI2):g} SD of the optimum)"


def remaining_chi2(matrix: np.ndarray, vector: np.ndarray) -> float:
    """How much the Gauss-Newton step at (J, r) would lower |r|^2: |J s|^2, s = -J^+ r (|P r|^2, P the
    projector onto J's columns; the same for a streamed (A, b)).

    It is also s^T (J^T J) s, the squared length of the step in the metric of
    the estimate's covariance (J^T J)^-1 at unit variance: how many standard
    deviations the point is from the optimum of the linearised problem.
    """
    step = np.linalg.lstsq(matrix, vector, rcond=None)[0]
    return float(np.sum((matrix @ step) ** 2))


def _covariance(matrix: np.ndarray, rss: float, rows: int) -> np.ndarray:
    """s^2 (J^T W J)^-1 with s^2 = RSS / (rows - unknowns); ``matrix`` is W J or any A with A^T A = J^T W J
    (:meth:`~mc_pin.problem.Residuals.compressed`), ``rows`` the measurement rows in use."""
    variance = rss / max(rows - matrix.shape[1], 1)
    return variance * np.linalg.pinv(matrix.T @ matrix)


__all__ = ["estimate", "fit", "identify_set", "fit_test", "Estimate", "Fit", "Evaluation", "FitTest", "Problem", "Noise"]
