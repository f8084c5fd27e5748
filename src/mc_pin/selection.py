"""Model selection by cross-validation over poses, and k-fold held-out figures.

With a few dozen real poses and tens of parameters over-fitting is the
enemy: a parameter that only fits noise lowers the training residual and
raises the error at poses the fit has not seen.  So the parameter set is
chosen on the user's own data by k-fold cross-validation over poses (a pose
and all its markers are held out together; pose k is in fold k mod folds):

- levels, nested: ``base+tool`` (what registration sets); ``+offsets``
  (encoder offsets); ``+geometry`` (every identifiable parameter requested);
  ``+re-identified`` (what the identification at the ``+geometry`` estimate
  adds, pivots above REIDENTIFY_TOLERANCE);
- each level is fitted on all poses, then on each fold's training poses
  warm-started there, and scored by the pooled held-out position RMS;
- the best level is kept; a larger level must beat every smaller one by more
  than TIE (relative), so ties go to the smaller set; a nested level whose
  fit on all poses did not converge makes the estimate "not converged" (the
  comparison is then not finished); an unfinished ``+re-identified`` is
  listed, not chosen.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from .exceptions import EstimationError
from .identification import Identification
from .parameters import ParameterSet
from .problem import Problem

if TYPE_CHECKING:
    from .estimation import Fit

#: A larger level is chosen only if its held-out RMS is below (1 - TIE) times the smaller's.
TIE = 0.02
#: Re-identification at the estimate adds a parameter only with a pivot above this fraction of the largest.
REIDENTIFY_TOLERANCE = 1e-3
#: Evaluations and tolerance (xtol, ftol, gtol) of each fold's warm-started
#: fit: its held-out errors need a few digits, not round-off.
FOLD_EVALUATIONS = 20
FOLD_TOLERANCE = 1e-8


@dataclass(frozen=True)
class Fold:
    """Held-out figures of one fold: the poses left out and their position errors (m)."""

    index: int
    pose_ids: list[str]
    position_errors: np.ndarray
    rotation_errors: np.ndarray | None

    def summary(self) -> dict:
        return {
            "fold": self.index,
            "poses": self.pose_ids,
            "rms_position_m": float(np.sqrt(np.nanmean(self.position_errors**2))),
            "max_position_m": float(np.nanmax(self.position_errors)),
        }


@dataclass(frozen=True)
class CrossValidation:
    """k-fold held-out figures of one parameter set.

    Attributes:
        parameters: The names of the estimated parameters.
        folds: Per fold, its held-out poses and errors.
        train_rms: RMS position error of the fit on all poses (m).
        evaluations: Residual evaluations the folds took.
    """

    parameters: list[str]
    folds: list[Fold]
    train_rms: float
    evaluations: int = 0

    @property
    def position_errors(self) -> np.ndarray:
        """Held-out position errors of the poses the folds' models reach (m)."""
        errors = np.concatenate([fold.position_errors for fold in self.folds])
        return errors[np.isfinite(errors)]

    @property
    def unreached(self) -> int:
        """Held-out poses a fold's model could not assemble (left out of the figures)."""
        return int(sum(np.sum(~np.isfinite(fold.position_errors)) for fold in self.folds))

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
        return {
            "parameters": self.parameters,
            "count": len(self.parameters),
            "held_out_rms_position_m": self.rms,
            "held_out_max_position_m": self.max,
            "held_out_rms_rotation_rad": self.rms_rotation,
            "train_rms_position_m": self.train_rms,
            "held_out_unreached": self.unreached,
            "folds": [fold.summary() for fold in self.folds],
        }


@dataclass(frozen=True)
class Level:
    """One level of the selection and its cross-validation."""

    name: str
    validation: CrossValidation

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
    from .estimation import fit, full_vector

    count = len(problem.data)
    folds = min(folds, count)
    start = full_vector(params, result, problem.extra)
    out, evaluations = [], 0
    for index in range(folds):
        held = np.flatnonzero(np.arange(count) % folds == index)
        fold_problem = problem.subproblem(np.setdiff1d(np.arange(count), held))
        fold_fit = fit(fold_problem, params, result.identification, start, "lm", loss, FOLD_EVALUATIONS, FOLD_TOLERANCE)
        evaluations += fold_fit.evaluations
        out.append(_held_out(problem, fold_fit, held, index))
    return CrossValidation(result.params.names, out, result.evaluation.rms_position, evaluations)


def _held_out(problem: Problem, fold_fit, held: np.ndarray, index: int) -> Fold:
    """Errors at the held-out poses (NaN where the fold's model cannot reach one)."""
    positions, rotations = [], []
    for found in _evaluated(problem, fold_fit, np.asarray(held, dtype=int)):
        if found is None:
            positions.append(np.nan)
            rotations.append(np.nan)
            continue
        residuals, row = found
        positions.append(float(np.sqrt(np.mean(np.sum(residuals.position_errors[row] ** 2, axis=1)))))
        rotations.append(np.nan if residuals.rotation_errors is None else float(np.linalg.norm(residuals.rotation_errors[row])))
    rotation = None if problem.data.position_only else np.array(rotations)
    return Fold(index, [problem.data.pose_ids[k] for k in held], np.array(positions), rotation)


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
    folds: int,
    progress=None,
) -> Selection:
    """Fit and cross-validate the nested levels; keep the best (ties to the smaller)."""
    from .estimation import fit, full_vector, identify_set

    report = progress or (lambda text: None)
    levels: list[Level] = []
    fits = []
    evaluations = 0
    previous: list[str] = []
    vector = start
    for name, level_params, level_identification in _levels(problem, params, identification, start):
        if level_identification is None:
            level_identification = identify_set(problem, level_params, _restrict(params, level_params, vector, problem.extra))
        level_start = _restrict(params, level_params, vector, problem.extra)
        report(f"level {name}")
        level_fit = fit(problem, level_params, level_identification, level_start, "lm", loss, max_evaluations)
        if level_fit.params.names == previous:
            continue
        previous = level_fit.params.names
        evaluations += level_fit.evaluations
        validation = cross_validate(problem, level_params, level_fit, folds, loss)
        evaluations += validation.evaluations
        levels.append(Level(name, validation))
        fits.append((level_params, level_fit))
        vector = full_vector(params, level_fit, problem.extra)
    more = reidentified(problem, params, fits[-1][1], loss, max_evaluations) if levels else None
    if more is not None:
        report("level +re-identified")
        evaluations += more.evaluations
        validation = cross_validate(problem, params, more, folds, loss)
        evaluations += validation.evaluations
        levels.append(Level("+re-identified", validation))
        fits.append((params, more))
    chosen = 0
    for k in range(1, len(levels)):
        optional = levels[k].name == "+re-identified"  # an unfinished addition is listed, not chosen
        if (fits[k][1].converged or not optional) and levels[k].validation.rms < (1.0 - TIE) * levels[chosen].validation.rms:
            chosen = k
    result = fits[chosen][1]
    failed = [(level.name, f) for level, (_, f) in zip(levels, fits) if not f.converged and level.name != "+re-identified"]
    if failed:  # a comparison with an unfinished fit is not a selection: say so
        name, other = failed[0]
        result = replace(result, converged=False, message=f"level {name}: {other.message}", last_step=other.last_step)
    return Selection(result, levels, levels[chosen].name, evaluations)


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
    """The fit with what an identification at the geometry estimate adds, or None when it adds nothing.

    Identifiability depends on the model it is judged at: at the nominal a
    parameter can have no effect (a tool point on the last joint axis) that
    the estimate gives it.
    """
    from .estimation import fit, full_vector, identify_set

    vector = full_vector(params, geometry, problem.extra)
    keep = [int(k) for k in geometry.identification.kept if k < len(params)]
    again = identify_set(problem, params, vector, tolerance=REIDENTIFY_TOLERANCE, keep=keep)
    if len(again.kept) <= len(geometry.identification.kept):
        return None
    return fit(problem, params, again, vector, "lm", loss, max_evaluations)


__all__ = ["select_level", "cross_validate", "CrossValidation", "Level", "Selection", "Fold", "TIE"]
