"""The level selection's cheap parts agree with what they stand in for.

- the signed-rank test without scipy.stats gives scipy.stats.wilcoxon's p-values;
- leave-one-out by the hat matrix (no evaluation) and, at a pose of leverage
  above its bound, by chord steps (one residual evaluation each, the fit's
  Jacobian frozen) agree with a full refit without the pose;
- lm's step test stops within its stated distance of the optimum;
- a problem re-weighted with other SDs re-uses its evaluations, rescaled, and
  they equal fresh ones.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from mc_pin import estimation
from mc_pin.estimation import _start, estimate, fit, full_vector
from mc_pin.problem import Noise, Problem
from mc_pin.selection import (
    CHORD_TOLERANCE,
    HAT_AGREEMENT,
    HAT_RELATIVE,
    LEVERAGE_REFIT,
    LEVERAGE_TOLERANCE,
    _held_out,
    chord_left_out,
    leave_one_out,
    signed_rank_greater,
)

from conftest import noisy_multicraft

SD_POS, SD_ROT = 1e-4, float(np.deg2rad(0.01))
#: What the chord's held-out errors are allowed to differ from a full refit's (measurement SDs):
#: the frozen Jacobian's fixed point is not the refit's (J(x*)^T r_t = 0, not J(x)^T r_t = 0),
#: which is 3e-3 SD at worst on these data.
CHORD_AGREEMENT = 1e-2


@pytest.mark.parametrize("seed", range(2))
def test_signed_rank_p_values_are_scipys(seed: int) -> None:
    """Exact (no ties, up to 50 differences), normal (beyond), and ties or zeros (scipy's own): the same p-value."""
    rng = np.random.default_rng(seed)
    for count in [2, 5, 13, 14, 30, 50, 51, 120]:
        shift = rng.normal(0.0, 0.5)
        samples = [rng.normal(shift, 1.0, count), np.round(rng.normal(shift, 1.0, count), 1)]  # the second with ties
        samples.append(np.concatenate([[0.0], samples[0][1:]]))  # a zero
        for differences in samples:
            expected = scipy.stats.wilcoxon(differences, alternative="greater").pvalue
            assert signed_rank_greater(differences) == pytest.approx(expected, rel=1e-12, abs=1e-15), (count, differences)


@pytest.fixture(scope="module")
def noisy_fit():
    """MultiCraft, 35 full poses at 0.1 mm and 0.01 deg, the fit of every identifiable parameter and its problem
    (``select="all"``: the 57 of the rank test, none left out for its SD under the noise as the levels do)."""
    nominal, params, data = noisy_multicraft(35, 7, SD_POS, SD_ROT)
    geometry = estimate(nominal, params, data, "lm", sd_pos=SD_POS, sd_rot=SD_ROT, structural=None, select="all").fit
    assert len(geometry.params) == 57
    problem = _start(nominal, params, data, "lm", SD_POS, SD_ROT).problem
    return params, problem, geometry


def _refit_held_out(problem, params, geometry, pose: int):
    """The held-out errors of ``pose`` after refitting ``geometry``'s set without it, to least_squares' own 1e-14."""
    others = problem.subproblem(np.setdiff1d(np.arange(len(problem.data)), [pose]))
    refit = fit(others, params, geometry.identification, full_vector(params, geometry, problem.extra), "lm", "linear", 200, 1e-14)
    return _held_out(problem, refit, np.array([pose]), 0), refit.evaluations


def test_hat_matrix_and_chord_agree_with_full_refits(noisy_fit, monkeypatch) -> None:
    """At every pose of leverage above 0.5 (at most LEVERAGE_REFIT here) the hat matrix's held-out
    position error (no evaluation) is within HAT_AGREEMENT SDs and HAT_RELATIVE of the refit without
    the pose, and so are chord steps (which settle); the chord costs a few residual evaluations where
    the refit took many with a Jacobian."""
    params, problem, geometry = noisy_fit
    leverages = np.linalg.eigvalsh(problem.pose_leverages(geometry.params, geometry.vector, LEVERAGE_TOLERANCE))[:, -1]
    high = np.flatnonzero(leverages > 0.5)
    assert high.size >= 5 and leverages.max() <= LEVERAGE_REFIT  # 57 parameters from 35 poses
    by_hat = np.concatenate([fold.position_errors for fold in leave_one_out(problem, geometry).folds])
    monkeypatch.setattr(estimation, "STEP_CHI2", 0.0)  # the reference: least_squares' own tests at 1e-14
    chord_evaluations = refit_evaluations = 0
    for pose in high:
        reference, used = _refit_held_out(problem, params, geometry, int(pose))
        expected = reference.position_errors[0]
        assert abs(by_hat[pose] - expected) < HAT_AGREEMENT * SD_POS + HAT_RELATIVE * expected, pose
        chord = chord_left_out(problem, geometry, int(pose))
        assert chord is not None and chord.settled and chord.change < CHORD_TOLERANCE
        assert abs(chord.fold.position_errors[0] - expected) < CHORD_AGREEMENT * SD_POS, pose
        assert abs(chord.fold.rotation_errors[0] - reference.rotation_errors[0]) < CHORD_AGREEMENT * SD_ROT, pose
        chord_evaluations += chord.evaluations
        refit_evaluations += used
    assert chord_evaluations < refit_evaluations


def test_poses_above_the_leverage_bound_are_left_out_by_chord_steps(monkeypatch) -> None:
    """Noise-free, 22 poses for 57 parameters: poses of leverage above LEVERAGE_REFIT, where (I - H_kk)^-1
    amplifies the distance lm stopped at beyond HAT_AGREEMENT, are left out by evaluating the model (chord
    steps); every pose's held-out error is then within HAT_AGREEMENT SDs of the refit without it."""
    nominal, params, data = noisy_multicraft(22, 5, 0.0, 0.0)
    problem = _start(nominal, params, data, "lm", SD_POS, SD_ROT).problem
    geometry = estimate(nominal, params, data, "lm", sd_pos=SD_POS, sd_rot=SD_ROT, structural=None, select="all").fit  # no SD judged
    leverages = np.linalg.eigvalsh(problem.pose_leverages(geometry.params, geometry.vector, LEVERAGE_TOLERANCE))[:, -1]
    above = np.flatnonzero(leverages > LEVERAGE_REFIT)
    assert above.size >= 1
    scored = leave_one_out(problem, geometry, params)
    assert scored.evaluations > 0  # the poses above the bound evaluated the model
    errors = np.concatenate([fold.position_errors for fold in scored.folds])
    monkeypatch.setattr(estimation, "STEP_CHI2", 0.0)
    for pose in [*above, int(np.argmax(np.where(leverages > LEVERAGE_REFIT, 0.0, leverages)))]:  # and the highest below it
        reference, _ = _refit_held_out(problem, params, geometry, int(pose))
        assert abs(errors[pose] - reference.position_errors[0]) < HAT_AGREEMENT * SD_POS, (pose, leverages[pose])


def test_lm_stops_within_its_step_test_of_the_optimum(noisy_fit, monkeypatch) -> None:
    """The default fit (stopped once the Gauss-Newton step left lowers chi-square by less than
    STEP_CHI2) is within 1e-2 SD of the optimum least_squares reaches at 1e-14, in the metric of
    the estimate's covariance (J^T J)^-1: sqrt(d^T J^T J d)."""
    params, problem, geometry = noisy_fit
    start = full_vector(params, geometry, problem.extra)
    start[: len(params)] *= 0.5  # half the estimated errors: a fit with a few steps to go
    default = fit(problem, params, geometry.identification, start, "lm", "linear", 200)
    monkeypatch.setattr(estimation, "STEP_CHI2", 0.0)
    tight = fit(problem, params, geometry.identification, start, "lm", "linear", 200, 1e-14)
    jacobian = problem.evaluate(tight.params, tight.vector).jacobian
    distance = float(np.linalg.norm(jacobian @ (default.vector - tight.vector)))
    assert default.converged and distance < 1e-2, distance
    assert default.evaluations < tight.evaluations


def test_a_fit_evaluates_each_point_once(noisy_fit, monkeypatch) -> None:
    """From a fresh start (half the estimated errors) every point the fit reaches is evaluated once: its
    start's branch, the one-shot step and least_squares' points are the problem's memo, not evaluated again."""
    params, problem, geometry = noisy_fit
    start = full_vector(params, geometry, problem.extra)
    start[: len(params)] *= 0.5
    points: list[bytes] = []
    evaluate = Problem._evaluate

    def spy(self, fitted, vector, *args, **kwargs):
        points.append(np.asarray(vector).tobytes())
        return evaluate(self, fitted, vector, *args, **kwargs)

    monkeypatch.setattr(Problem, "_evaluate", spy)
    result = fit(problem, params, geometry.identification, start, "lm", "linear", 200)
    assert result.converged and len(points) >= 3
    assert len(set(points)) == len(points), f"{len(points) - len(set(points))} points evaluated twice"


def test_problem_with_other_noise_reuses_its_evaluations_rescaled(noisy_fit) -> None:
    """The evaluation carried over by with_noise equals a fresh one of a problem built with that noise."""
    _, problem, geometry = noisy_fit
    held = problem.evaluate(geometry.params, geometry.vector)
    noise = Noise(2 * SD_POS, 0.5 * SD_ROT, True)
    reweighted = problem.with_noise(noise)
    before = reweighted.evaluations
    carried = reweighted.evaluate(geometry.params, geometry.vector)
    assert reweighted.evaluations == before  # from the memo
    fresh = Problem(problem.nominal, problem.params, problem.data, noise).evaluate(geometry.params, geometry.vector)
    # Equal within g's tolerance (the fresh problem solves the poses again, from its own starts): 1e-6 SD.
    np.testing.assert_allclose(carried.weighted, fresh.weighted, rtol=0, atol=1e-6)
    np.testing.assert_allclose(carried.jacobian, fresh.jacobian, rtol=0, atol=1e-6 * np.abs(fresh.jacobian).max())
    assert np.abs(carried.weighted - held.weighted).max() > 0.1  # the rows really were re-weighted
