"""Estimating parameter errors from measured tool poses.

Residual of pose k: e_k = pose_error(f(g(a_k + offsets)), T_k^M) at the tool
point in world axes (rows 1-3 position, 4-6 rotation; position-only data keeps
rows 1-3), each row divided by its measurement SD.

- ``linear``: the paper's one-shot estimate (section 5.1), the pseudo-inverse
  of the observation matrix at the nominal model: dx = -J^+ e(0).
- ``lm`` (default): iterated nonlinear least squares
  (``scipy.optimize.least_squares``, trust-region reflective) with the
  analytic Jacobian of :mod:`mc_pin.derivatives`; g is re-solved at every
  pose on every evaluation, warm-started from the last solution; optional
  robust loss (``soft_l1``, ``huber``) whose scale is 3 measurement SDs.

Only the identifiable subset (:mod:`mc_pin.identification`) is estimated; the
other requested parameters stay at their nominal values.  Standard deviations
come from the covariance s^2 (J^T W J)^-1 with s^2 the weighted residual
variance (RSS / (rows - parameters)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import scipy.optimize

from . import batched
from .derivatives import observation_jacobian, stacked_jacobians
from .exceptions import EstimationError, RobotFileError
from .identification import Identification, check_coverage, identify
from .measurements import Measurements, check_enough
from .mechanism import Mechanism
from .parameters import ParameterSet

#: Default measurement standard deviations when the data file has none:
#: 0.1 mm and 0.01 deg (DESIGN.md, row 2 of the paper's study).
DEFAULT_SD_POS = 1e-4
DEFAULT_SD_ROT = np.deg2rad(0.01)
#: Robust losses treat residuals beyond this many SDs as outliers.
ROBUST_SCALE = 3.0
#: Intermediate models of the fit let arm joints pass their limits by this
#: fraction of the range (see Mechanism.arm_limit_margin).
ESTIMATION_ARM_MARGIN = 0.05
#: The fit is judged incomplete when RSS / (rows - parameters), in units of
#: the measurement variance, exceeds this; the parameters are then identified
#: again at the estimate.
REIDENTIFY_VARIANCE = 2.0
#: Re-identification adds a parameter only if its pivot is above this fraction
#: of the largest (the first identification uses identification.RANK_TOLERANCE) ...
REIDENTIFY_TOLERANCE = 1e-3
#: ... and keeps the additions only if the refit's RSS falls below this fraction.
REIDENTIFY_GAIN = 0.8
#: A fit whose weighted RMS residual is below this (in measurement SDs) has
#: converged: what is left is far below anything the data can tell.
NOISE_FLOOR = 1e-2
#: After a robust fit, poses with a residual beyond this many SDs are left out
#: and the fit is repeated without them (reported in ``Estimate.outliers``).
OUTLIER_BOUND = 5.0


class Problem:
    """The calibration problem: a mechanism, parameters and one data set."""

    def __init__(
        self,
        nominal: Mechanism,
        params: ParameterSet,
        data: Measurements,
        sd_pos: float = DEFAULT_SD_POS,
        sd_rot: float = DEFAULT_SD_ROT,
    ) -> None:
        self.nominal, self.params, self.data = nominal, params, data
        if data.marker_count > 1:
            raise EstimationError(data.source, "several markers per pose are read but not estimated yet", "use one marker")
        self.rows = data.rows_per_pose
        self.measured = data.tool_poses()
        self._measured_rotation = np.array([pose.rotation for pose in self.measured]).reshape(-1, 3, 3)
        self._measured_translation = np.array([pose.translation for pose in self.measured]).reshape(-1, 3)
        pos = data.sd_pos if data.sd_pos is not None else np.full(len(data), sd_pos)
        rot = data.sd_rot if data.sd_rot is not None else np.full(len(data), sd_rot)
        per_pose = np.column_stack([pos, pos, pos, rot, rot, rot])[:, : self.rows]
        self.row_sd = per_pose.reshape(-1)
        #: 1 for rows in use, 0 for rows of poses rejected as outliers.
        self.row_weight = np.ones(self.row_sd.size)
        self._guesses: list[np.ndarray | None] = [None] * len(data)
        self._memo: dict[tuple, tuple] = {}

    def evaluate(self, params: ParameterSet, delta: np.ndarray, jacobian: bool = True, trial: bool = False):
        """Mechanism, weighted residual, weighted Jacobian (or None) and position errors (K x 3).

        A ``trial`` point of the solver that the model cannot assemble (an
        offset step beyond an actuator limit) gives an infinite residual,
        which makes the trust region shrink, instead of an error.
        """
        key = self._key(params, delta)
        known = self._memo.get(key)
        if known is not None and (known[2] is not None or not jacobian):
            return known  # the solver's last points, the final covariance: each evaluated once
        try:
            result = self._evaluate(params, delta, jacobian)
        except EstimationError:
            if not trial:
                raise
            size = len(self.data) * self.rows
            return None, np.full(size, np.inf), np.zeros((size, len(params))), np.full((len(self.data), 3), np.inf)
        self.remember(params, delta, result)
        return result

    def _key(self, params: ParameterSet, delta: np.ndarray) -> tuple:
        return (tuple(params.names), np.asarray(delta, dtype=float).tobytes(), self.row_weight.tobytes())

    def remember(self, params: ParameterSet, delta: np.ndarray, result: tuple) -> None:
        """Keep an evaluation (or one sliced from a larger parameter set at the same model)."""
        if len(self._memo) >= 4:
            self._memo.pop(next(iter(self._memo)))
        self._memo[self._key(params, delta)] = result

    def _evaluate(self, params: ParameterSet, delta: np.ndarray, jacobian: bool):
        try:
            # Zero errors: the nominal itself, not a rebuilt copy (round-off in the copy can
            # move a far pose across the edge of Newton's basin, where the nominal was solved).
            mech = params.apply(delta) if len(params) and np.any(delta) else self.nominal
        except RobotFileError as error:  # the values tried, not the robot file, are at fault
            raise EstimationError(
                f"{self.data.source}: parameter values tried by the fit",
                f"the model cannot be assembled with them: {error.what}",
                "the estimate left the range the loops can absorb; check the data or the model",
            ) from error
        mech.arm_limit_margin = ESTIMATION_ARM_MARGIN  # measured poses were reached: arm limits must not veto them
        count = len(self.data)
        solutions = self._solve(mech)
        residual = np.empty(count * self.rows)
        matrix = np.empty((residual.size, len(params))) if jacobian else None
        positions = np.empty((count, 3))
        # Poses in chunks: each chunk's kinematics (Pinocchio once per pose, the
        # closure Jacobians of the solves) serve its residual and Jacobian rows.
        for start in range(0, count, batched.CHUNK):
            chunk = slice(start, min(start + batched.CHUNK, count))
            kin = batched.pose_kinematics(mech, [s.q for s in solutions[chunk]], [s.jacobian for s in solutions[chunk]])
            errors = batched.tool_pose_errors(kin, self._measured_rotation[chunk], self._measured_translation[chunk])
            rows = slice(chunk.start * self.rows, chunk.stop * self.rows)
            residual[rows] = errors[:, : self.rows].reshape(-1)
            positions[chunk] = errors[:, :3]
            if matrix is not None:
                blocks = batched.observation_jacobians(mech, params, delta, kin)
                if self.rows == 6:
                    # The rotation residual is log3(M), M = R R_meas^T: a world rotation
                    # omega changes it by Jlog3(M) M^T omega (the identity only at M = I;
                    # without it the fit converges linearly where the residual is large).
                    rotation_error = kin.tool_rotation @ self._measured_rotation[chunk].transpose(0, 2, 1)
                    maps = np.array([pin.Jlog3(m) for m in rotation_error]) @ rotation_error.transpose(0, 2, 1)
                    blocks[:, 3:] = maps @ blocks[:, 3:]
                matrix[rows] = blocks[:, : self.rows].reshape(-1, len(params))
        residual *= self.row_weight / self.row_sd
        if matrix is not None:
            matrix *= (self.row_weight / self.row_sd)[:, None]
        return mech, residual, matrix, positions

    def _solve(self, mech: Mechanism) -> list:
        """g at every pose, warm-started from the last evaluation's solutions (closure Solutions, in pose order).

        Raises EstimationError naming the first pose the model cannot reach.
        """
        wheres = [f"{self.data.source}: pose {pose}" for pose in self.data.pose_ids]
        solutions, errors = mech.solver.solutions_from_actuators(self.data.readings + mech.offsets, self._guesses, wheres, first_error=True)
        if errors:
            k = min(errors)
            raise EstimationError(wheres[k], f"the model cannot reach this pose: {errors[k].what}", "check the data or the model") from errors[k]
        self._guesses = [s.q for s in solutions if s is not None]  # none is None: no errors
        return solutions

    def outliers(self, residual: np.ndarray, bound: float) -> np.ndarray:
        """Poses with a weighted residual row beyond ``bound`` SDs."""
        return np.flatnonzero(np.abs(residual.reshape(len(self.data), self.rows)).max(axis=1) > bound)

    def reject(self, poses: np.ndarray) -> None:
        """Leave these poses out of the fit (weight 0)."""
        for k in poses:
            self.row_weight[k * self.rows : (k + 1) * self.rows] = 0.0


#: Poses named when a fit fails; a worst pose this many times the median residual is
#: an outlier; a median residual above FRAME_SUSPECT (m) suggests a wrong frame or unit.
WORST_POSES = 3
OUTLIER_RATIO = 10.0
FRAME_SUSPECT = 0.05


@dataclass
class Estimate:
    """A calibration result.

    Attributes:
        params: The estimated (identifiable) parameters.
        values: Their estimated errors (m, rad).
        sd: Their standard deviations.
        covariance: Covariance of ``values``.
        identification: The identifiability analysis of the requested set.
        mechanism: The calibrated mechanism.
        rms_position_before, rms_position_after: RMS of the position residual (m).
        rms_rotation_before, rms_rotation_after: RMS of the rotation residual (rad), or None.
        method, loss: What was run.
        converged, iterations, message, last_step: Solver report.
        outliers: Pose ids left out after a robust fit (beyond OUTLIER_BOUND
            SDs); the after-residuals are over the other poses.
    """

    params: ParameterSet
    values: np.ndarray
    sd: np.ndarray
    covariance: np.ndarray = field(repr=False)
    identification: Identification = field(repr=False)
    mechanism: Mechanism = field(repr=False)
    rms_position_before: float = 0.0
    rms_position_after: float = 0.0
    rms_rotation_before: float | None = None
    rms_rotation_after: float | None = None
    method: str = "lm"
    loss: str = "linear"
    converged: bool = True
    iterations: int = 0
    message: str = ""
    last_step: float = 0.0
    outliers: list[str] = field(default_factory=list)
    #: The poses of largest position residual at the estimate: (pose id, m), largest first.
    worst_poses: list[tuple[str, float]] = field(default_factory=list)
    #: Median position residual over the poses of the fit (m).
    median_position_error: float = 0.0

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

    def predicted_position_sd(self, readings: np.ndarray) -> np.ndarray:
        """Predicted SD (m, RMS over x, y, z summed: sqrt(trace)) of the calibrated tool position.

        ``readings``: encoder readings (K x m) of the poses to predict at.
        """
        mech = self.mechanism
        solutions = []
        q = None
        for reading in np.atleast_2d(readings):
            solutions.append(mech.solver.solution_from_actuators(reading + mech.offsets, q))
            q = solutions[-1].q
        jac = stacked_jacobians(mech, self.params, self.values, solutions)[:, :3]
        variances = np.einsum("kip,pq,kiq->k", jac, self.covariance, jac)
        return np.sqrt(np.clip(variances, 0.0, None))

    def report(self) -> dict:
        """The REPORT.json content."""
        return {
            "method": self.method,
            "loss": self.loss,
            "converged": self.converged,
            "iterations": self.iterations,
            "message": self.message,
            **self.identification.summary(),
            "estimates": {n: {"value": float(v), "sd": float(s)} for n, v, s in zip(self.params.names, self.values, self.sd)},
            "rms_position_before_m": self.rms_position_before,
            "rms_position_after_m": self.rms_position_after,
            "rms_rotation_before_rad": self.rms_rotation_before,
            "rms_rotation_after_rad": self.rms_rotation_after,
            "outliers": self.outliers,
        }


def estimate(  # noqa: C901 (#10 splits it into stages)
    nominal: Mechanism,
    params: ParameterSet,
    data: Measurements,
    method: str = "lm",
    loss: str = "linear",
    sd_pos: float = DEFAULT_SD_POS,
    sd_rot: float = DEFAULT_SD_ROT,
    max_evaluations: int = 60,
    identification: Identification | None = None,
    structural: Identification | str | None = "auto",
) -> Estimate:
    """Calibrate: identify the identifiable subset of ``params``, then estimate it.

    Args:
        identification: Use this reduction instead of the automatic one.
        structural: What the model can identify on rich data (see
            :func:`~mc_pin.identification.check_coverage`); data that identify
            less are refused.  ``"auto"``: :func:`structural_identification`
            on the model's workspace; None: no check.

    Raises:
        IdentifiabilityError: the data cannot identify even the reduced set.
        MeasurementError: fewer measurement rows than parameters.
        EstimationError: a pose the model cannot reach, or an unknown method.
    """
    if method not in ("lm", "linear"):
        raise EstimationError(method, "unknown estimation method", "lm or linear")
    if loss not in ("linear", "soft_l1", "huber"):
        raise EstimationError(loss, "unknown loss", "linear, soft_l1 or huber")
    problem = Problem(nominal, params, data, sd_pos, sd_rot)
    requested_loss = loss
    zero = np.zeros(len(params))
    _, residual0, matrix0, positions0 = problem.evaluate(params, zero)
    automatic = identification is None
    identification = identify(matrix0, params.names, len(data)) if identification is None else identification
    check_enough(data, len(identification.kept))
    if isinstance(structural, str):
        structural = structural_identification(nominal, params, data.position_only)
    if structural is not None:
        check_enough(data, len(structural.kept))
        check_coverage(identification, structural, len(data))
    kept = params.subset(identification.kept)
    scales = identification.scales[identification.kept]
    base = matrix0[:, identification.kept] * scales
    converged, iterations, message, last_step = True, 1, "one-shot pseudo-inverse", 0.0
    if method == "linear":
        x = np.linalg.lstsq(base, -residual0, rcond=None)[0]
    else:
        # Start from the paper's one-shot step when it lowers the cost: a large
        # error (an unknown base 0.8 m away) then takes a few iterations, not
        # twenty trust-region doublings.  Not with a robust loss: that step is
        # the least-squares one, which outliers drag away.
        x0 = np.zeros(len(kept))
        if loss == "linear":
            step = np.linalg.lstsq(base, -residual0, rcond=None)[0]
            _, trial, _, _ = problem.evaluate(kept, step * scales, trial=True)  # with J: the solver starts there
            if trial @ trial < residual0 @ residual0:
                x0 = step
        x, converged, iterations, message, last_step = _least_squares(problem, kept, scales, x0, loss, max_evaluations)
        if loss != "linear":
            # The robust loss bounds an outlier's pull but does not remove it:
            # leave out the poses still beyond OUTLIER_BOUND SDs and refit.
            _, residual, _, _ = problem.evaluate(kept, x * scales, jacobian=False)
            outliers = problem.outliers(residual, OUTLIER_BOUND)
            if outliers.size:
                problem.reject(outliers)
                loss = "linear"
                x, converged, more, message, last_step = _least_squares(problem, kept, scales, x, loss, max_evaluations)
                iterations += more
        for _ in range(2 if automatic else 0):
            # Identifiability depends on the model it is judged at: at the
            # nominal a parameter can have no effect (a tool point on the last
            # joint axis) that the estimate gives it.  When the fit leaves
            # more than the measurement noise (variance factor above
            # REIDENTIFY_VARIANCE), judge again at the estimate and refit while
            # the identifiable set grows.
            full = np.zeros(len(params))
            full[identification.kept] = x * scales
            _, residual, matrix, _ = problem.evaluate(params, full, trial=True)
            dof = max(int(np.sum(problem.row_weight > 0)) - len(kept), 1)
            if not np.all(np.isfinite(residual)) or residual @ residual <= REIDENTIFY_VARIANCE * dof:
                break
            # Only clearly identifiable additions: the model's near-symmetries
            # make other parameters independent by a hair once errors are in.
            again = identify(matrix, params.names, len(data), tolerance=REIDENTIFY_TOLERANCE, keep=list(identification.kept))
            if len(again.kept) <= len(identification.kept):
                break
            wider = params.subset(again.kept)
            wider_scales = again.scales[again.kept]
            start = full[again.kept] / wider_scales
            mech_full, _, _, positions_full = problem.evaluate(params, full, trial=True)
            # The same model as the evaluation above: its columns serve the refit's first step.
            problem.remember(wider, start * wider_scales, (mech_full, residual, matrix[:, again.kept], positions_full))
            # A real gain shows within a few iterations (5 on a UR10 with an
            # unseen tool offset); noise-fitting additions are cut short.
            fit = _least_squares(problem, wider, wider_scales, start, loss, min(max_evaluations, 15))
            iterations += fit[2]
            _, refit, _, _ = problem.evaluate(wider, fit[0] * wider_scales, jacobian=False)
            # Keep the wider set only if it explains much more than noise
            # would (a few more parameters fitting noise lower the RSS by a
            # few per cent; a missing parameter's effect by far more).
            if not refit @ refit < REIDENTIFY_GAIN * (residual @ residual):
                break
            identification, kept, scales = again, wider, wider_scales
            x, converged, _, message, last_step = fit
    values = x * scales
    mech, residual, matrix, positions = problem.evaluate(kept, values)
    mech.arm_limit_margin = 0.0  # the calibrated robot, for users: every check on
    inliers = problem.row_weight.reshape(len(data), problem.rows)[:, 0] > 0
    covariance = _covariance(matrix[problem.row_weight > 0], residual[problem.row_weight > 0])
    rot0 = _rms_rotation(residual0 * problem.row_sd, problem.rows)
    rot1 = _rms_rotation((residual * problem.row_sd).reshape(len(data), -1)[inliers].reshape(-1), problem.rows)
    positions = positions[inliers]
    errors = np.linalg.norm(positions, axis=1)
    ids = [data.pose_ids[k] for k in np.flatnonzero(inliers)]
    worst = [(ids[k], float(errors[k])) for k in np.argsort(-np.nan_to_num(errors, nan=np.inf))[:WORST_POSES]]
    return Estimate(
        kept,
        values,
        np.sqrt(np.clip(np.diag(covariance), 0.0, None)),
        covariance,
        identification,
        mech,
        float(np.sqrt(np.mean(np.sum(positions0**2, axis=1)))),
        float(np.sqrt(np.mean(np.sum(positions**2, axis=1)))),
        rot0,
        rot1,
        method,
        requested_loss,
        converged,
        iterations,
        message,
        last_step,
        [data.pose_ids[k] for k in np.flatnonzero(~inliers)],
        worst_poses=worst,
        median_position_error=float(np.median(errors)) if errors.size else 0.0,
    )


def structural_identification(
    mech: Mechanism,
    params: ParameterSet,
    position_only: bool,
    ranges: dict[str, tuple[float, float]] | None = None,
    poses: int = 60,
    seed: int = 0,
) -> Identification:
    """What the model identifies from ``poses`` random workspace poses: the reference for data.

    Joints without limits are drawn within the default window around home
    (:meth:`Mechanism.sampling_range`) unless ``ranges`` names them.
    """
    from .simulation import reachable_poses, workspace

    space = workspace(mech, ranges, calibration=False)
    _, readings = reachable_poses(mech, space, np.random.default_rng(seed), poses)
    rows = 3 if position_only else 6
    blocks = observation_jacobian(mech, params, readings).reshape(poses, 6, len(params))[:, :rows]
    return identify(blocks.reshape(-1, len(params)), params.names, poses, pairs=0, reasons=False)


def _least_squares(problem: Problem, kept: ParameterSet, scales: np.ndarray, x0: np.ndarray, loss: str, max_evaluations: int):
    """scipy's trust-region least squares in scaled coordinates x = delta / scales.

    Returns (x, converged, evaluations, message, last step norm (m, rad)).
    """
    steps = [x0.copy()]

    def residual(x: np.ndarray) -> np.ndarray:
        steps.append(x.copy())
        return problem.evaluate(kept, x * scales, trial=True)[1]

    def jacobian(x: np.ndarray) -> np.ndarray:  # at a point just evaluated: Problem's memo
        return problem.evaluate(kept, x * scales, trial=True)[2] * scales

    solution = scipy.optimize.least_squares(
        residual,
        x0,
        jac=jacobian,
        method="trf",
        loss=loss,
        f_scale=ROBUST_SCALE if loss != "linear" else 1.0,
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=max_evaluations,
    )
    last_step = float(np.linalg.norm((steps[-1] - steps[-2]) * scales)) if len(steps) > 1 else 0.0
    converged, message = solution.status > 0, str(solution.message)
    rows = max(int(np.sum(problem.row_weight > 0)), 1)
    if not converged and float(solution.fun @ solution.fun) < NOISE_FLOOR**2 * rows:
        # Noise-free data: at a residual this far below the measurement SD the
        # relative tests (ftol, xtol) wait on round-off, not on the estimate.
        converged, message = True, f"weighted RMS residual below {NOISE_FLOOR:g} measurement SD"
    return solution.x, converged, int(solution.nfev), message, last_step


def _covariance(weighted_jacobian: np.ndarray, weighted_residual: np.ndarray) -> np.ndarray:
    """s^2 (J^T W J)^-1 with s^2 = RSS / (rows - parameters)."""
    rows, cols = weighted_jacobian.shape
    variance = float(weighted_residual @ weighted_residual) / max(rows - cols, 1)
    return variance * np.linalg.pinv(weighted_jacobian.T @ weighted_jacobian)


def _rms_rotation(raw_residual: np.ndarray, rows: int) -> float | None:
    if rows < 6:
        return None
    rotation = raw_residual.reshape(-1, rows)[:, 3:]
    return float(np.sqrt(np.mean(np.sum(rotation**2, axis=1))))
