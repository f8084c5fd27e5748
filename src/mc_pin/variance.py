"""Relative weights of positions and orientations estimated from the data (variance components).

A pose measured with its orientation gives rows in metres and rows in
radians.  The least-squares estimate depends on their relative weight, the
ratio sd_pos / sd_rot: with the defaults (0.1 mm, 0.01 deg) a motion-capture
orientation noisier than that drags the fit towards the orientations and
away from the positions it should predict.  When neither SD is stated (not
by the user, not by the file's columns) the ratio is estimated from the data
by variance component estimation (Helmert's, in Foerstner's form): for each
group g of rows (positions, orientations),

    s_g^2 = sum_{i in g} v_i^2 / sum_{i in g} r_i,    r_i = 1 - h_ii,

v the weighted residual and h_ii the diagonal of the hat matrix
J (J^T J)^-1 J^T (r_i the row's redundancy: the share of the row the fit
cannot absorb).  sd_g is scaled by s_g and the fit repeated until the ratio
settles.  The fit is that of the base and tool alone (the registration's
unknowns): the model with the most redundancy, which cannot pass noise into
joint parameters.  Its residual holds the robot's geometric error as well as
the noise; only the ratio is used: sd_pos keeps its default, so every figure
in position units is unchanged and the noise stays "not stated".
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .parameters import ParameterSet
from .problem import Noise, Problem

#: Rounds of variance component estimation; the ratio settles within a few per cent in two.
ROUNDS = 4
#: Evaluations of each round's fit.
ROUND_EVALUATIONS = 30


def estimable(problem: Problem, sd_pos: float | None, sd_rot: float | None) -> bool:
    """Whether the weight of the orientations is left to the data: orientations measured, no SD stated anywhere."""
    data = problem.data
    return not data.position_only and sd_pos is None and sd_rot is None and data.sd_pos is None and data.sd_rot is None


def component_factors(problem: Problem, params: ParameterSet, vector: np.ndarray) -> tuple[float, float]:
    """(s_pos^2, s_rot^2) at the unknowns ``vector`` of ``params``: each group's RSS over its redundancy,
    in units of its current variance.

    r_i = 1 - h_ii, h the hat matrix of the weighted Jacobian (its rank: the
    singular values above max(rows, unknowns) eps times the largest), from the
    pose blocks of :meth:`~mc_pin.problem.Problem.pose_leverages` (streamed on
    large problems).
    """
    weighted = problem.evaluate(params, vector).weighted
    used = problem.row_weight > 0
    relative = max(int(np.sum(used)), len(params) + problem.extra) * np.finfo(float).eps
    diagonal = np.einsum("kii->ki", problem.pose_leverages(params, vector, relative)).reshape(-1)
    share = np.where(used, 1.0 - diagonal, 0.0)
    rotation = problem.rotation_rows() & used
    position = ~problem.rotation_rows() & used
    factors = []
    for mask in (position, rotation):
        factors.append(float(weighted[mask] @ weighted[mask]) / max(float(np.sum(share[mask])), 1.0))
    return factors[0], factors[1]


def estimate_noise(problem: Problem, params: ParameterSet, start: np.ndarray) -> Noise:
    """The noise with sd_rot = sd_pos times the estimated ratio sd_rot / sd_pos (see the module docstring).

    ``start``: the unknowns over ``params`` and the markers (the registration).
    Returns ``problem.noise`` unchanged when ``params`` has no base and tool
    errors to fit or a round's fit cannot be evaluated.
    """
    from .estimation import fit, full_vector, identify_set
    from .selection import _restrict

    columns = [k for k, group in enumerate(params.groups) if group in ("base", "tool")]
    if not columns:
        return problem.noise
    level = params.subset(columns)
    vector = _restrict(params, level, start, problem.extra)
    noise, current = problem.noise, problem
    for _ in range(ROUNDS):
        current = current.with_noise(noise)  # g's starts solved once; the last round's evaluations re-weighted, not redone
        identification = identify_set(current, level, vector)
        result = fit(current, level, identification, vector, "lm", "linear", ROUND_EVALUATIONS)
        if not np.all(np.isfinite(current.evaluate(result.params, result.vector, jacobian=False).weighted)):
            return problem.noise
        s_pos, s_rot = component_factors(current, result.params, result.vector)
        if not (s_pos > 0 and s_rot > 0):
            return problem.noise
        ratio = (noise.sd_rot * np.sqrt(s_rot)) / (noise.sd_pos * np.sqrt(s_pos))
        noise = replace(noise, sd_rot=float(noise.sd_pos * ratio), estimated=True)
        vector = full_vector(level, result, problem.extra)
    return noise


__all__ = ["estimate_noise", "estimable", "component_factors", "ROUNDS"]
