"""Model selection by held-out error over poses, and k-fold held-out figures.

With a few dozen real poses and tens of parameters over-fitting is the
enemy: a parameter that only fits noise lowers the training residual and
raises the error at poses the fit has not seen.  So the parameter set is
chosen on the user's own data by its error at held-out poses (a pose and all
its markers are held out together):

- levels, nested: ``base+tool`` (what registration sets); ``+offsets``
  (encoder offsets); ``+geometry`` (every identifiable parameter requested);
  ``+re-identified`` (what identifications at the ``+geometry`` estimate,
  then at each refit's, add: pivots above REIDENTIFY_TOLERANCE and SDs from
  the data within the manufacturing tolerance); with the noise stated, each
  level without the parameters whose SD under it exceeds their manufacturing
  tolerance (:func:`noise_judged`), and the whole identifiable set, where
  that left some out, as a last level (WEAK_LEVEL);
- each level is fitted on all poses and scored by leave-one-pose-out, by the
  hat matrix (:func:`leave_one_out`: the refit without each pose in one SVD;
  a pose of leverage above LEVERAGE_REFIT by a few chord steps, :func:`chord_left_out`).
  k-fold (training poses refitted, warm-started; pose k in fold k mod folds)
  when ``folds`` is given: with a few dozen poses k-fold fits on (k-1)/k of
  them, which penalises a larger level more than leave-one-out's n - 1 and
  biases the choice towards the smaller sets;
- the levels are tried in order, each against the one kept so far, by a
  one-sided Wilcoxon signed-rank test of the paired held-out squared
  position errors (with the noise stated: the poses' chi-square, orientation
  rows too) at SIGNIFICANCE (:func:`_choose`); a level not
  significantly better is skipped, so ties and differences within the noise
  of the held-out poses go to the smaller set.  A nested level whose fit on all
  poses did not converge makes the estimate "not converged" (the comparison
  is then not finished); an unfinished ``+re-identified`` is listed, not
  chosen.

The rule was checked on data not used to set it (``scripts/selection_study.py``:
120 simulated campaigns on six example-robot-data arms with gear and elastic
errors no geometric model contains, test postures inside and outside the
training ranges): its test error is about 4 % above the best level's on
average, 1.6 times at worst (the full identifiable set: 17 % above outside
the ranges, base+tool: twice); the same test at 2.5 % or 5 % and a
one-standard-error rule differ from it by about 1 %, within the study's
sampling noise, so SIGNIFICANCE stays.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.special

from .exceptions import EstimationError
from .identification import Identification, noise_limited, observability_indices
from .parameters import ParameterSet
from .problem import Problem

if TYPE_CHECKING:
    from .estimation import Fit

#: A larger level is kept only if a one-sided signed-rank test at this level
#: says it predicts the held-out poses better.  1 %: the levels are tested in
#: a chain (up to three tests), so the chance of keeping a level that only
#: fits noise stays near 3 %; 2.5 % or 5 % predict no better (the selection
#: study of the module docstring).
SIGNIFICANCE = 0.01
#: Re-identification at the estimate adds a parameter only with a pivot above
#: this fraction of the largest (identification's RANK_TOLERANCE: whether a
#: weak direction is told from the noise is noise_limited's test, which judges
#: it with the data's own SDs) and an effect at its tolerance above
#: REIDENTIFY_EFFECT of the strongest column's (a placement's rotation about
#: its own joint axis acts only through the other errors, products of two
#: small errors: 2.7e-5 of the strongest on a planar delta at the truth, and
#: fitted it wanders to tenths of a radian); at most REIDENTIFY_ROUNDS rounds.
REIDENTIFY_TOLERANCE = 1e-5
REIDENTIFY_EFFECT = 1e-3
#: ... while the fit it extends leaves more than NOISE_FLOOR SDs; a fit at the floor gets one
#: round with pivots above REIDENTIFY_FIRST and its own variance factor (the rule of the
#: selection study; at the floor the weak directions fit the model's second-order remainder:
#: a Cassie-like leg's test poses 10 times worse for 35 nm instead of 22 nm on the training poses).
REIDENTIFY_FIRST = 1e-3
REIDENTIFY_ROUNDS = 4
#: Evaluations and tolerance (xtol, ftol, gtol) of each fold's warm-started
#: fit: its held-out errors need a few digits, not round-off.
FOLD_EVALUATIONS = 20
FOLD_TOLERANCE = 1e-8
#: Leave-one-out by the hat matrix: singular values below this fraction of the
#: largest span no column; a pose block whose I - H_kk is conditioned beyond
#: its inverse has no redundancy.
LEVERAGE_TOLERANCE = 1e-10
#: What the hat matrix's held-out errors may differ from refits without the pose by:
#: HAT_AGREEMENT measurement SDs plus HAT_RELATIVE of the error (the levels are compared
#: by the ranks of held-out errors of 1-10 SDs: a 1 % change swaps near ties only).
HAT_AGREEMENT = 1e-2
HAT_RELATIVE = 1e-2
#: The hat matrix's step is exact at the optimum of the linearised fit; lm stops
#: within sqrt(STEP_CHI2) = 1e-3 SD of it (|J d| for the step d left, of which the
#: pose's share J_k d), which (I - H_kk)^-1 amplifies by up to 1 / (1 - leverage).
#: A pose of leverage above this, where that can exceed HAT_AGREEMENT
#: (1 - 1e-3 / 1e-2), is left out by evaluating the model without it instead.
#: Below it the step's second-order remainder (what a refit adds) was 0.6 % of the
#: held-out error at most (6e-2 SD where a level misfits by 10 SDs) on MultiCraft
#: (22-35 poses, 57 parameters, noise 0-3 times its SD), and chord steps came no closer.
LEVERAGE_REFIT = 0.9
#: ... by chord steps (:func:`chord_left_out`), until the next would move its weighted
#: residual by less than this (measurement SDs: 0.1 um at 0.1 mm); a full refit after
#: CHORD_STEPS evaluations that have not settled.
CHORD_TOLERANCE = 1e-3
CHORD_STEPS = 4


@dataclass(frozen=True, slots=True)
class Fold:
    """Held-out figures of one fold: the poses left out, their position errors (m), rotation errors (rad)
    and ``chi2``: per pose, the sum of its squared weighted residual rows (position and orientation rows
    each divided by its SD: what the fit minimises; inf where the model does not reach the pose)."""

    index: int
    pose_ids: list[str]
    position_errors: np.ndarray
    rotation_errors: np.ndarray | None
    chi2: np.ndarray | None = None

    def summary(self) -> dict:
        """The fold's poses and held-out RMS / max position error (m) over the poses its model
        reached (None when it reached none)."""
        reached = self.position_errors[np.isfinite(self.position_errors)]
        return {
            "fold": self.index,
            "poses": self.pose_ids,
            "rms_position_m": float(np.sqrt(np.mean(reached**2))) if reached.size else None,
            "max_position_m": float(np.max(reached)) if reached.size else None,
        }


@dataclass(frozen=True)
class CrossValidation:
    """k-fold held-out figures of one parameter set.

    Attributes:
        parameters: The names of the estimated parameters.
        folds: Per fold, its held-out poses and errors.
        train_rms: RMS position error of the fit on all poses (m).
        evaluations: Residual evaluations the folds took.
        by_pose: Leave-one-out (a fold a pose): :meth:`summary` lists the poses' held-out
            errors as arrays, not a record a fold (100,000 poses: 100,000 records a level).
    """

    parameters: list[str]
    folds: list[Fold]
    train_rms: float
    evaluations: int = 0
    by_pose: bool = False

    @property
    def position_errors(self) -> np.ndarray:
        """Held-out position errors of the poses the folds' models reach (m)."""
        errors = np.concatenate([fold.position_errors for fold in self.folds])
        return errors[np.isfinite(errors)]

    @property
    def unreached(self) -> int:
        """Held-out poses not predicted: a fold's model could not assemble them, or (leave-one-out by
        the hat matrix) without them a parameter is not identified.  Left out of ``rms`` and ``max``,
        counted here and named by ``unreached_poses``; a level with any is never chosen."""
        return len(self.unreached_poses)

    @property
    def unreached_poses(self) -> list[str]:
        return [p for fold in self.folds for p, e in zip(fold.pose_ids, fold.position_errors) if not np.isfinite(e)]

    @property
    def rms(self) -> float:
        """Pooled held-out RMS position error (m); inf when no pose was reached."""
        errors = self.position_errors
        return float(np.sqrt(np.mean(errors**2))) if errors.size else np.inf

    @property
    def max(self) -> float:
        errors = self.position_errors
        return float(np.max(errors)) if errors.size else np.inf

    @property
    def rms_rotation(self) -> float | None:
        if any(fold.rotation_errors is None for fold in self.folds):
            return None
        rotations = np.concatenate([fold.rotation_errors for fold in self.folds])
        rotations = rotations[np.isfinite(rotations)]
        return float(np.sqrt(np.mean(rotations**2))) if rotations.size else None

    def summary(self) -> dict:
        """The figures; per fold its poses and errors, or (``by_pose``) ``held_out``: every pose's
        held-out position error (m; null where unreached) in pose order."""
        out = {
            "parameters": self.parameters,
            "count": len(self.parameters),
            "held_out_rms_position_m": self.rms,
            "held_out_max_position_m": self.max,
            "held_out_rms_rotation_rad": self.rms_rotation,
            "train_rms_position_m": self.train_rms,
            "held_out_unreached": self.unreached,
            "held_out_unreached_poses": self.unreached_poses,
        }
        if not self.by_pose:
            return {**out, "folds": [fold.summary() for fold in self.folds]}
        errors = np.concatenate([fold.position_errors for fold in self.folds]) if self.folds else np.zeros(0)
        poses = [pose for fold in self.folds for pose in fold.pose_ids]
        return {**out, "held_out": {"poses": poses, "position_m": [float(e) if np.isfinite(e) else None for e in errors]}}


@dataclass(frozen=True)
class Level:
    """One level of the selection: its name, its cross-validation, its fit on all poses, and the
    residual evaluations its fit and scoring took (those of a re-identification's rounds not included)."""

    name: str
    validation: CrossValidation
    fit: Fit | None = field(default=None, repr=False, compare=False)
    evaluations: int = 0

    def summary(self) -> dict:
        return {"level": self.name, **self.validation.summary()}


@dataclass
class Selection:
    """The chosen fit (on all poses), every level scored, the chosen level's name."""

    fit: Fit
    levels: list[Level] = field(default_factory=list)
    chosen: str = ""
    evaluations: int = 0


def cross_validate(problem: Problem, params: ParameterSet, result, folds: int, loss: str = "linear") -> CrossValidation:
    """k-fold held-out errors of ``result`` (a Fit on all of ``problem``'s poses over ``params``).

    Each fold refits the same identified set on its training poses, from
    ``result``'s values, and predicts its held-out poses.
    """
    count = len(problem.data)
    folds = min(folds, count)
    out, evaluations = [], 0
    for index in range(folds):
        fold, used = _refitted(problem, params, result, np.flatnonzero(np.arange(count) % folds == index), index, loss)
        out.append(fold)
        evaluations += used
    return CrossValidation(result.params.names, out, result.evaluation.rms_position, evaluations)


def _refitted(problem: Problem, params: ParameterSet, result, held: np.ndarray, index: int, loss: str) -> tuple[Fold, int]:
    """The fold of poses ``held``: the identified set refitted without them (warm-started at ``result``), and its evaluations."""
    from .estimation import fit, full_vector

    start = full_vector(params, result, problem.extra)
    fold_problem = problem.subproblem(np.setdiff1d(np.arange(len(problem.data)), held))
    fold_fit = fit(fold_problem, params, result.identification, start, "lm", loss, FOLD_EVALUATIONS, FOLD_TOLERANCE)
    return _held_out(problem, fold_fit, held, index), fold_fit.evaluations


def leave_one_out(problem: Problem, result, params: ParameterSet | None = None, loss: str = "linear") -> CrossValidation:
    """Leave-one-pose-out held-out errors of ``result`` (a Fit on ``problem``'s poses), by the hat matrix.

    Removing pose k (its block of rows r_k, weighted) from a least-squares fit
    moves the estimate by one Gauss-Newton step, and the refit's residual at
    pose k is (I - H_kk)^-1 r_k, H_kk the pose's block of the hat matrix
    J (J^T J)^-1 J^T (the block-deletion form of Allen's PRESS; exact for the
    linearised problem at its optimum, within HAT_AGREEMENT SDs and
    HAT_RELATIVE of refits, and free: one SVD).  Where the pose's leverage (largest eigenvalue of H_kk)
    exceeds LEVERAGE_REFIT, (I - H_kk)^-1 amplifies the distance lm stopped
    at from the optimum beyond that: with ``params`` (the set ``result`` was
    identified from) such a pose is left out by chord steps from the hat
    matrix's (:func:`chord_left_out`, a few residual evaluations), or
    refitted without it where they do not settle.  A pose whose block has no redundancy (I - H_kk singular:
    without it a parameter is not identified) gets an infinite error: the
    level cannot be scored there.  Rejected poses are left out.
    """
    leverages = problem.pose_leverages(result.params, result.vector, LEVERAGE_TOLERANCE)  # (K, rows, rows), H_kk
    residuals = at_fit = problem.evaluate(result.params, result.vector)  # held from pose_leverages (or streamed)
    rows, count = problem.rows, len(problem.data)
    position = ~problem.rotation_rows()[:rows]
    poses = np.flatnonzero(problem.used_poses())
    # Every pose at once (stacked eigenvalues, conditions and solves): K small systems, no Python loop.
    largest = np.linalg.eigvalsh(leverages[poses])[:, -1] if poses.size else np.zeros(0)
    spared = np.eye(rows) - leverages[poses]
    solvable = np.linalg.cond(spared) <= 1.0 / LEVERAGE_TOLERANCE if poses.size else np.zeros(0, dtype=bool)
    errors = np.full((poses.size, rows), np.inf)
    weighted = residuals.weighted.reshape(count, rows)[poses]
    held_weighted = np.linalg.solve(spared[solvable], weighted[solvable][..., None])[..., 0]
    errors[solvable] = held_weighted * problem.row_sd.reshape(count, rows)[poses][solvable]
    chi2 = np.full(poses.size, np.inf)
    chi2[solvable] = np.sum(held_weighted**2, axis=1)
    position_errors = np.sqrt(np.mean(np.sum(errors[:, position].reshape(poses.size, -1, 3) ** 2, axis=2), axis=1))
    rotation_errors = None if problem.data.position_only else np.linalg.norm(errors[:, 3:6], axis=1)
    out: list[Fold] = []
    evaluations = 0
    for i, k in enumerate(poses):
        if params is not None and largest[i] > LEVERAGE_REFIT:
            fold, used = _left_out(problem, params, result, at_fit, int(k), len(out), loss)
            out.append(fold)
            evaluations += used
            continue
        rotation = None if rotation_errors is None else rotation_errors[i : i + 1]
        out.append(Fold(len(out), [problem.data.pose_ids[k]], position_errors[i : i + 1], rotation, chi2[i : i + 1]))
    return CrossValidation(result.params.names, out, result.evaluation.rms_position, evaluations, by_pose=True)


def _left_out(problem: Problem, params: ParameterSet, result, at_fit, pose: int, index: int, loss: str) -> tuple[Fold, int]:
    """The fold of one high-leverage pose: by chord steps (:func:`chord_left_out`) where they settle,
    else refitted without it (:func:`_refitted`); and the evaluations spent."""
    chord = chord_left_out(problem, result, pose, index, at_fit) if loss == "linear" else None
    if chord is not None and chord.settled:
        return chord.fold, chord.evaluations
    fold, used = _refitted(problem, params, result, np.array([pose]), index, loss)
    return fold, used + (chord.evaluations if chord is not None else 0)


@dataclass(frozen=True)
class Chord:
    """Leave-one-out of one pose by chord steps (:func:`chord_left_out`).

    Attributes:
        fold: The pose's held-out errors at the last point evaluated.
        settled: Whether the next step would move its weighted residual by less than CHORD_TOLERANCE.
        change: That step's largest move of its weighted residual rows (measurement SDs).
        evaluations: Residual evaluations spent (no Jacobian).
    """

    fold: Fold
    settled: bool
    change: float
    evaluations: int


def chord_left_out(problem: Problem, result, pose: int, index: int = 0, at_fit=None) -> Chord | None:
    """The held-out errors of ``pose`` after the fit ``result`` is refitted without it, by chord steps.

    Gauss-Newton on the other poses with the Jacobian J of the fit on all of
    them, frozen (a chord method): x <- x - J_t^+ r_t(x), J_t and r_t the
    weighted rows of the other poses.  The first step is the hat matrix's
    (:func:`leave_one_out`: r_k + J_k s_1 = (I - H_kk)^-1 r_k); each step then
    costs one residual evaluation of the problem (every pose, no Jacobian), and
    the pose's residual is read at each point reached.  It has settled when the
    next step would move that residual by less than CHORD_TOLERANCE measurement
    SDs (J_k s, the error left in it to first order): in one or two steps on
    35 MultiCraft poses and 57 parameters, where a full refit takes four
    evaluations, Jacobians included.  The frozen Jacobian's fixed point
    (J(x*)^T r_t = 0) is not quite the refit's (J(x)^T r_t = 0) where the
    residual is not zero: 3e-3 SD apart at worst there, the tested agreement
    1e-2 SD (tests/test_selection.py).  None when J is not held (streamed:
    refit instead); not settled when a step leaves the model's reach, raises
    the other poses' residual, or CHORD_STEPS pass.  ``at_fit``: the
    evaluation at ``result`` with its Jacobian, when at hand.
    """
    at_fit = problem.evaluate(result.params, result.vector) if at_fit is None else at_fit
    if at_fit.jacobian is None:
        return None
    rows = problem.rows
    held = np.zeros(at_fit.weighted.size, dtype=bool)
    held[pose * rows : (pose + 1) * rows] = True
    training = np.where(held[:, None], 0.0, at_fit.jacobian)
    norms = np.linalg.norm(training, axis=0)
    scales = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)
    u, singular, vt = np.linalg.svd(training * scales, full_matrices=False)
    spanned = singular > singular[0] * LEVERAGE_TOLERANCE if singular.size else np.zeros(0, dtype=bool)
    u, singular, vt = u[:, spanned], singular[spanned], vt[spanned]

    def step(weighted: np.ndarray) -> np.ndarray:  # -J_t^+ r_t in the unknowns
        return -scales * (vt.T @ ((u.T @ np.where(held, 0.0, weighted)) / singular))

    vector, residuals, evaluations = result.vector, at_fit, 0
    cost = float(np.sum(np.where(held, 0.0, at_fit.weighted) ** 2))
    change = np.inf
    for _ in range(CHORD_STEPS):
        move = step(residuals.weighted)
        change = float(np.max(np.abs(at_fit.jacobian[held] @ move)))
        if evaluations and change < CHORD_TOLERANCE:
            break
        vector = vector + move
        residuals = problem.evaluate(result.params, vector, jacobian=False, trial=True)
        evaluations += 1
        trained = float(np.sum(np.where(held, 0.0, residuals.weighted) ** 2))
        if not np.isfinite(trained) or trained > cost * (1.0 + 1e-9) + 1e-12:
            return Chord(_pose_fold(problem, residuals, pose, index), False, np.inf, evaluations)
        cost = trained
    else:
        change = float(np.max(np.abs(at_fit.jacobian[held] @ step(residuals.weighted))))
    return Chord(_pose_fold(problem, residuals, pose, index), change < CHORD_TOLERANCE, change, evaluations)


def _pose_fold(problem: Problem, residuals, pose: int, index: int) -> Fold:
    """The fold of one held-out pose from an evaluation of every pose."""
    position = np.sqrt(np.mean(np.sum(residuals.position_errors[pose] ** 2, axis=1)))
    rotation = None if residuals.rotation_errors is None else np.array([np.linalg.norm(residuals.rotation_errors[pose])])
    chi2 = float(np.sum(residuals.weighted.reshape(len(problem.data), problem.rows)[pose] ** 2))
    return Fold(index, [problem.data.pose_ids[pose]], np.array([position]), rotation, np.array([chi2]))


def _score(problem: Problem, params: ParameterSet, result, folds: int | None, loss: str) -> CrossValidation:
    """Leave-one-out by the hat matrix when ``folds`` is None, else k-fold refits."""
    return leave_one_out(problem, result, params, loss) if folds is None else cross_validate(problem, params, result, folds, loss)


def _held_out(problem: Problem, fold_fit, held: np.ndarray, index: int) -> Fold:
    """Errors at the held-out poses (NaN where the fold's model cannot reach one)."""
    positions, rotations, chi2 = [], [], []
    for found in _evaluated(problem, fold_fit, np.asarray(held, dtype=int)):
        if found is None:
            positions.append(np.nan)
            rotations.append(np.nan)
            chi2.append(np.inf)
            continue
        residuals, row = found
        positions.append(float(np.sqrt(np.mean(np.sum(residuals.position_errors[row] ** 2, axis=1)))))
        rotations.append(np.nan if residuals.rotation_errors is None else float(np.linalg.norm(residuals.rotation_errors[row])))
        chi2.append(float(np.sum(residuals.weighted.reshape(-1, problem.rows)[row] ** 2)))
    rotation = None if problem.data.position_only else np.array(rotations)
    return Fold(index, [problem.data.pose_ids[k] for k in held], np.array(positions), rotation, np.array(chi2))


def _evaluated(problem: Problem, fold_fit, poses: np.ndarray) -> list:
    """Per pose, (its evaluation, its row there), or None where the fold's model cannot reach it.

    All poses are evaluated at once (one model built, one batched solve);
    when one of them cannot be reached, each half is evaluated in turn, so a
    few unreachable poses cost a few evaluations, not one per pose.
    """
    try:
        residuals = problem.subproblem(poses).evaluate(fold_fit.params, fold_fit.vector, jacobian=False)
    except EstimationError:
        if len(poses) == 1:
            return [None]
        half = len(poses) // 2
        return _evaluated(problem, fold_fit, poses[:half]) + _evaluated(problem, fold_fit, poses[half:])
    return [(residuals, row) for row in range(len(poses))]


def select_level(
    problem: Problem,
    params: ParameterSet,
    start: np.ndarray,
    identification: Identification,
    loss: str,
    max_evaluations: int,
    folds: int | None,
    progress=None,
    share: float = 1.0,
) -> Selection:
    """Fit and cross-validate the nested levels; keep the best (ties to the smaller).

    ``share``: the fraction of the poses the data are (a large data set's subsample, whose set is
    fitted on every pose after): the SDs the noise gives are judged as on every pose.

    Each level's set is judged with the noise (:func:`noise_judged`); where that leaves
    parameters of the identifiable set out, the whole set is tried after the others as
    WEAK_LEVEL, and like ``+re-identified`` it is listed, chosen only when converged and
    significantly better (the robot's errors may be larger than their tolerance), and its
    unfinished fit does not make the estimate unconverged.
    """
    from .estimation import fit, full_vector, identify_set

    report = progress or (lambda text: None)
    levels: list[Level] = []
    fits: list[Fit] = []  # the levels' fits, in their order
    previous: list[str] = []
    vector, unjudged = start, None
    variance = noise_variance(problem, share)
    for name, level_params, level_identification in _levels(problem, params, identification, start):
        level_start = _restrict(params, level_params, vector, problem.extra)
        if level_identification is None:
            level_identification = identify_set(problem, level_params, level_start)
        judged = level_identification if variance is None else noise_judged(problem, level_params, level_identification, level_start, variance)
        if name == "+geometry" and judged is not level_identification:
            unjudged = level_identification
        report(f"level {name}")
        level_fit = fit(problem, level_params, judged, level_start, "lm", loss, max_evaluations)
        if level_fit.params.names == previous:
            continue
        previous = level_fit.params.names
        levels.append(_scored(problem, name, level_params, level_fit, folds, loss))
        fits.append(level_fit)
        vector = full_vector(params, level_fit, problem.extra)
    geometry = fits[-1]
    wider = reidentified(problem, params, geometry, loss, max_evaluations)
    if wider is not None:
        report("level +re-identified")
        validation = _score(problem, params, wider.fit, folds, loss)
        levels.append(Level("+re-identified", validation, wider.fit, validation.evaluations))
        fits.append(wider.fit)
    if unjudged is not None:
        report(f"level {WEAK_LEVEL}")
        weak = fit(problem, params, unjudged, full_vector(params, geometry, problem.extra), "lm", loss, max_evaluations)
        levels.append(_scored(problem, WEAK_LEVEL, params, weak, folds, loss))
        fits.append(weak)
    evaluations = sum(level.evaluations for level in levels) + (wider.evaluations if wider is not None else 0)
    eligible = [f.converged or level.name not in OPTIONAL_LEVELS for level, f in zip(levels, fits)]
    chosen = _choose(levels, eligible, weighted=problem.noise.stated)
    result = fits[chosen]
    failed = [(level.name, f) for level, f in zip(levels, fits) if not f.converged and level.name not in OPTIONAL_LEVELS]
    if failed:  # a comparison with an unfinished fit is not a selection: say so
        name, other = failed[0]
        result = replace(result, converged=False, message=f"level {name}: {other.message}", last_step=other.last_step)
    return Selection(result, levels, levels[chosen].name, evaluations)


#: The level of the whole identifiable set where the stated noise left parameters out of +geometry.
WEAK_LEVEL = "+all identifiable"
#: Levels listed and chosen only when converged: an unfinished one leaves the estimate converged.
OPTIONAL_LEVELS = ("+re-identified", WEAK_LEVEL)


def _scored(problem: Problem, name: str, params: ParameterSet, level_fit: Fit, folds: int | None, loss: str) -> Level:
    """The level of ``level_fit`` (a fit over a subset of ``params``), scored held out."""
    validation = _score(problem, params, level_fit, folds, loss)
    return Level(name, validation, level_fit, level_fit.evaluations + validation.evaluations)


def noise_judged(
    problem: Problem, params: ParameterSet, identification: Identification, start: np.ndarray, variance: float = 1.0
) -> Identification:
    """``identification`` without the parameters the noise leaves unidentified (a level's set under noise).

    Rank and conditioning judge identifiability noise-free: a direction can
    be independent and still carry an SD under the stated noise far above any
    error the parameter can plausibly have (a Cassie-like leg at 0.1 mm /
    0.17 mrad: SDs of 5 cm on a rod placement, 0.1 rad on the foot's tilt).
    Estimating such a parameter adds variance and no information (the
    bias/variance argument behind the paper's choice of identifiable
    parameters, section 5.1): where its SD exceeds its manufacturing
    tolerance, its nominal value (error 0, off by one tolerance) is the
    better guess.  So each robot parameter's SD from these data at ``start``
    (``variance`` s^2 times (J^T W J)^-1: :func:`noise_variance`; base, tool
    and markers projected out, never dropped: registration sets them, no
    tolerance bounds them) is compared with its tolerance and the worst
    dropped until every one is within it
    (:func:`~mc_pin.identification.noise_limited`).
    """
    size = len(params)
    kept = np.asarray(identification.kept, dtype=int)
    free = [int(k) for k in kept if k >= size or params.groups[k] in ("base", "tool")]
    if len(free) == kept.size:
        return identification
    matrix = problem.evaluate(params, start, trial=True).compressed()[0]
    prior = np.concatenate([params.tolerances, np.full(problem.extra, np.inf)])
    judged, limited = noise_limited(matrix, kept, free, prior, variance)
    if not limited:
        return identification
    names = identification.names
    dropped = {**identification.dropped, **{names[k]: reason for k, reason in limited.items()}}
    singular = np.linalg.svd(matrix[:, judged] * identification.scales[judged], compute_uv=False)
    return replace(
        identification,
        kept=judged,
        dropped=dropped,
        singular_values=singular,
        condition_number=float(singular[0] / singular[-1]),
        observability=observability_indices(singular, len(problem.data)),
    )


def noise_variance(problem: Problem, share: float = 1.0) -> float | None:
    """The variance factor s^2 the levels' SDs are judged with (:func:`noise_judged`), or None: not judged.

    Stated noise: 1 (the SDs are the user's; the fit test checks them)
    times ``share`` (the data are this fraction of the poses the set will be
    fitted on, a subsample: the SDs are those of every pose).  Unstated:
    None.  The noise a fit of the whole set leaves (Mallows' C_p) was tried
    and rejected: on the real UR10e data it carries what no geometric model
    holds, the judged +geometry beats base and tool in 4 of 23 leave-one-out
    calibrations, and the held-out error rises from 4.07 to 4.21 mm.
    """
    return share if problem.noise.stated else None


@dataclass(frozen=True)
class Reidentified:
    """What :func:`reidentified` adds: the fit of its last round and the evaluations of every round."""

    fit: Fit
    evaluations: int
    rounds: int


def _squared(level: Level, weighted: bool) -> np.ndarray:
    """Per held-out pose, squared position error (m^2), or with ``weighted`` its squared weighted error
    (``Fold.chi2``: positions and orientations in their SDs, what the fit minimises); inf where the
    level's model did not reach it.

    Weighted where the noise is stated: the SDs are then the user's, and the held-out chi-square is the
    likelihood the fit maximises; the positions alone ignore the orientation rows (a planar 5-bar
    measured in 6D kept base and tool, 1 mrad left for a stated 0.17 mrad, over its geometry because
    the positions could not tell them apart).  Unstated, the orientations' weight is an estimate from
    the residuals (:mod:`mc_pin.variance`) that carries what the model lacks, and the positions (what
    a calibration is used for) decide: on the real UR10e data, orientations weighted so pick +geometry
    in 5 of 23 leave-one-out calibrations and the held-out error rises from 4.07 to 4.45 mm."""
    folds = level.validation.folds
    if not weighted or any(fold.chi2 is None for fold in folds):
        errors = np.concatenate([fold.position_errors for fold in folds])
        return np.where(np.isfinite(errors), errors, np.inf) ** 2
    chi2 = np.concatenate([fold.chi2 for fold in folds])
    return np.where(np.isfinite(chi2), chi2, np.inf)


def _choose(levels: list[Level], eligible: list[bool], significance: float = SIGNIFICANCE, weighted: bool = False) -> int:
    """Index of the kept level: each next level must predict significantly better than the one kept so far.

    Wilcoxon's signed-rank test, one-sided, over the held-out poses, of the
    paired differences d_k = e_k^2(kept) - e_k^2(next) of squared position
    errors, or (``weighted``: the noise stated) squared weighted errors
    (:func:`_squared`): the next level is kept when the test rejects "no
    better" at SIGNIFICANCE.  A rank test, not a t-test: held-out errors are
    heavy-tailed (one far pose of a level that misses a parameter outweighs
    every other in a mean and its SD, and hides a gain at every pose).  A
    level that fails the test (or cannot be scored at every pose, or is not
    eligible) is skipped and the next is compared with the one kept (encoder
    offsets may add nothing where joint placements add much): ties, and
    differences within the noise of the held-out poses, go to the smaller set.
    """
    chosen = 0
    for k in range(1, len(levels)):
        gain = _squared(levels[chosen], weighted) - _squared(levels[k], weighted)
        if not eligible[k] or not np.all(np.isfinite(gain)) or np.count_nonzero(gain) < 2:
            continue
        if signed_rank_greater(gain) < significance:
            chosen = k
    return chosen


#: Up to this many differences the signed-rank p-value is exact (scipy.stats.wilcoxon's "auto").
EXACT_SIGNED_RANK = 50


def signed_rank_greater(differences: np.ndarray) -> float:
    """One-sided p-value of Wilcoxon's signed-rank test that ``differences`` are centred above 0.

    What ``scipy.stats.wilcoxon(differences, alternative="greater").pvalue`` returns
    (its default "auto" method), without importing scipy.stats (0.4-0.5 s, most of a
    small calibration's start) where the answer is a few lines: with no zero and no
    tied magnitude, the exact null distribution of the rank sum of the positive
    differences, T+, up to EXACT_SIGNED_RANK differences (the coefficients of
    prod_i (1 + x^i) / 2, one convolution per rank), the normal approximation
    N(n(n+1)/4, n(n+1)(2n+1)/24) beyond.  Zeros or ties (a permutation test or a
    tie-corrected variance): scipy.stats itself.
    """
    differences = np.asarray(differences, dtype=float)
    magnitudes = np.abs(differences)
    order = np.argsort(magnitudes)
    if np.any(magnitudes == 0) or np.any(np.diff(magnitudes[order]) == 0):
        from scipy.stats import wilcoxon

        return float(wilcoxon(differences, alternative="greater").pvalue)
    count = differences.size
    ranks = np.empty(count)
    ranks[order] = np.arange(1, count + 1)
    statistic = float(np.sum(ranks[differences > 0]))
    if count > EXACT_SIGNED_RANK:
        mean, variance = count * (count + 1) / 4, count * (count + 1) * (2 * count + 1) / 24
        return float(scipy.special.ndtr(-(statistic - mean) / np.sqrt(variance)))
    probabilities = np.ones(1)
    for rank in range(1, count + 1):  # P(T+ = t) over the ranks 1..rank, each positive with probability 1/2
        probabilities = 0.5 * (np.concatenate([probabilities, np.zeros(rank)]) + np.concatenate([np.zeros(rank), probabilities]))
    return float(min(np.sum(probabilities[int(np.floor(statistic)) :]), 1.0))


def _levels(problem: Problem, params: ParameterSet, identification: Identification, start: np.ndarray):
    """(name, parameters, identification or None) of the nested levels present in ``params``."""
    groups = params.groups
    out: list[tuple[str, ParameterSet, Identification | None]] = []
    base_tool = [k for k, g in enumerate(groups) if g in ("base", "tool")]
    offsets = base_tool + [k for k, g in enumerate(groups) if g == "a_v"]
    for name, columns in (("base+tool", base_tool), ("+offsets", offsets)):
        if columns and len(columns) < len(params):
            out.append((name, params.subset(columns), None))
    out.append(("+geometry", params, identification))
    return out


def _restrict(params: ParameterSet, level_params: ParameterSet, vector: np.ndarray, extra: int) -> np.ndarray:
    """The unknowns of ``level_params`` (and the markers) taken from a vector over ``params``."""
    index = {name: k for k, name in enumerate(params.names)}
    values = np.array([vector[index[name]] for name in level_params.names])
    return np.concatenate([values, vector[len(params) : len(params) + extra]])


def reidentified(problem: Problem, params: ParameterSet, geometry, loss: str, max_evaluations: int):
    """The fit with what identifications at the estimate add, round after round, or None when they add nothing.

    Identifiability depends on the model it is judged at: at the nominal a
    parameter can have no effect (a tool point on the last joint axis) that
    the estimate gives it, and at a symmetric nominal whole directions act
    only at second order (a planar delta: rank 25 at the nominal, 30 at the
    truth), their pivots growing as the estimate leaves the nominal.  So each
    round identifies at the last round's estimate, keeping what it fitted,
    and fits from there (on the branch the fit followed), up to
    REIDENTIFY_ROUNDS rounds or until nothing is added.  What is added is
    judged with the noise: a parameter whose SD from these data
    (:func:`_variance_with`) exceeds its manufacturing tolerance is not added
    (:func:`~mc_pin.identification.noise_limited`); a column whose effect is
    below REIDENTIFY_EFFECT of the strongest is second order there.
    """
    from .estimation import NOISE_FLOOR, fit, full_vector, identify_set

    result, evaluations, rounds, misfit = geometry, 0, 0, True
    while rounds < REIDENTIFY_ROUNDS and misfit:
        vector = full_vector(params, result, problem.extra)
        keep = [int(k) for k in result.identification.kept if k < len(params)]
        misfit = result.evaluation.weighted_rss > NOISE_FLOOR**2 * result.evaluation.rows
        # At the noise floor one round of the first rule (pivots above REIDENTIFY_FIRST, the fit's own
        # variance factor); above it, rounds with the weak directions and the larger model's variance.
        tolerance = REIDENTIFY_TOLERANCE if misfit else REIDENTIFY_FIRST
        candidates = identify_set(problem, params, vector, tolerance=tolerance, keep=keep, effect_tolerance=REIDENTIFY_EFFECT)
        if len(candidates.kept) <= len(result.identification.kept):
            break
        # what is added must be told from its tolerance by these data
        variance = _variance_with(problem, params, vector, candidates) if misfit else result.evaluation.variance_factor
        again = identify_set(problem, params, vector, tolerance=tolerance, keep=keep, variance=variance, effect_tolerance=REIDENTIFY_EFFECT)
        if len(again.kept) <= len(result.identification.kept):
            break
        result = fit(problem, params, again, vector, "lm", loss, max_evaluations)
        evaluations, rounds = evaluations + result.evaluations, rounds + 1
    return None if result is geometry else Reidentified(result, evaluations, rounds)


def _variance_with(problem: Problem, params: ParameterSet, vector: np.ndarray, candidates: Identification) -> float:
    """The variance factor s^2 a fit of every candidate column would leave, from one Gauss-Newton step at ``vector``.

    Judged at the fit it extends, the misfit of the parameters it lacks would
    count as noise and hide them (on noise-free data of a planar delta, SDs
    of 2 to 20 times their tolerance from a variance factor that is all
    misfit); as in Mallows' C_p, the noise is estimated from the larger model:
    the residual left by the linearised fit of ``candidates.kept``, over its
    degrees of freedom.
    """
    matrix, residual = problem.evaluate(params, vector, trial=True).compressed()
    if not np.all(np.isfinite(residual)):
        return float("inf")  # not reached on the branch the fit followed: nothing is told from it
    columns = matrix[:, candidates.kept]
    step = np.linalg.lstsq(columns, -residual, rcond=None)[0]
    rows = int(np.sum(problem.row_weight > 0))
    return float(np.sum((residual + columns @ step) ** 2)) / max(rows - len(candidates.kept), 1)


__all__ = ["select_level", "cross_validate", "CrossValidation", "Level", "Selection", "Fold", "SIGNIFICANCE", "leave_one_out", "signed_rank_greater"]
