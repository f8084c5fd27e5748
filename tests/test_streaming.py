"""Streamed normal equations (mc_pin.streaming): the fit of a large data set never holds its Jacobian.

The streamed path is forced on a small simulated MultiCraft set (threshold 0,
three poses a chunk, QR reductions every few rows): every figure must equal
the dense path's, and no evaluation may hold more Jacobian rows than a chunk.
"""

from __future__ import annotations

import numpy as np
import pytest

from mc_pin import goodness, streaming
from mc_pin import problem as problem_module
from mc_pin.estimation import estimate, identify_set
from mc_pin.problem import Noise, Problem
from mc_pin.selection import leave_one_out
from mc_pin.streaming import Factor

from conftest import noisy_multicraft

CHUNK_POSES = 3


@pytest.fixture(scope="module")
def setting():
    """MultiCraft, every closable parameter, 40 noisy full poses (no SD stated: the variance components run too)."""
    return noisy_multicraft(40, 21)


@pytest.fixture
def streamed(monkeypatch):
    """Every Jacobian streamed, CHUNK_POSES poses a chunk, a QR reduction every 16 rows; the rows each chunk gave."""
    monkeypatch.setattr(problem_module, "STREAM_BYTES", 0)
    monkeypatch.setattr(problem_module, "STREAM_POSES", CHUNK_POSES)
    monkeypatch.setattr(streaming, "BLOCK_ROWS", 16)
    monkeypatch.setattr(problem_module, "SOLVE_BLOCK", 7)  # the starts solved from home, 7 poses a batch
    monkeypatch.setattr(goodness, "SOLVE_BLOCK", 7)  # the fit test's poses solved from home
    seen: list[int] = []
    add = Factor.add

    def spy(self, jacobian, residual):
        seen.append(np.asarray(jacobian).shape[0])
        add(self, jacobian, residual)

    monkeypatch.setattr(Factor, "add", spy)
    return seen


def test_factor_holds_the_normal_equations_of_its_rows():
    rng = np.random.default_rng(0)
    for rows in (4, 50):  # fewer rows than unknowns + 1, and many
        jacobian, residual = rng.normal(size=(rows, 7)), rng.normal(size=rows)
        factor = Factor(7, block_rows=5)
        for start in range(0, rows, 3):
            factor.add(jacobian[start : start + 3], residual[start : start + 3])
        matrix, vector = factor.compressed()
        assert matrix.shape == (8, 7) and factor.rows == rows
        np.testing.assert_allclose(matrix.T @ matrix, jacobian.T @ jacobian, rtol=0, atol=1e-12)
        np.testing.assert_allclose(matrix.T @ vector, jacobian.T @ residual, rtol=0, atol=1e-12)
        assert vector @ vector == pytest.approx(residual @ residual, rel=1e-13)
        # the least-squares solution of the compressed problem is that of the rows
        np.testing.assert_allclose(
            np.linalg.lstsq(matrix, vector, rcond=None)[0], np.linalg.lstsq(jacobian, residual, rcond=None)[0], rtol=1e-10, atol=1e-12
        )


def test_factor_refuses_mismatched_rows():
    with pytest.raises(ValueError, match="3 Jacobian rows but 2 residuals"):
        Factor(2).add(np.zeros((3, 2)), np.zeros(2))


def test_streamed_leverages_equal_the_hat_matrix_blocks(setting, streamed):
    nominal, params, data = setting
    dense = Problem(nominal, params, data, Noise())
    dense.stream_bytes = np.inf
    problem = Problem(nominal, params, data, Noise())
    # base and tool: full column rank, well conditioned, so (J^T J)^-1 by a plain solve is a reference
    frame = params.subset([k for k, group in enumerate(params.groups) if group in ("base", "tool")])
    point = np.random.default_rng(1).normal(0.0, 1e-4, len(frame))
    jacobian = dense.evaluate(frame, point).jacobian
    hat = jacobian @ np.linalg.solve(jacobian.T @ jacobian, jacobian.T)
    blocks = np.array([hat[k * 6 : (k + 1) * 6, k * 6 : (k + 1) * 6] for k in range(len(data))])
    assert problem.streams(len(frame))
    np.testing.assert_allclose(problem.pose_leverages(frame, point, 1e-10), blocks, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dense.pose_leverages(frame, point, 1e-10), blocks, rtol=0, atol=1e-12)
    assert streamed and max(streamed) <= CHUNK_POSES * problem.rows  # never more rows than a chunk at once
    # every parameter (rank deficient, singular values over 17 decades): the same truncated hat matrix
    point = np.random.default_rng(2).normal(0.0, 1e-5, len(params))
    leverages = problem.pose_leverages(params, point, 1e-10)
    np.testing.assert_allclose(leverages, dense.pose_leverages(params, point, 1e-10), rtol=0, atol=1e-7)


def _compare(dense, streamed_estimate, relative=1e-6):
    """The two fits' answers agree to ``relative``.

    Each evaluation's g starts from the previous evaluation's solutions and
    stops below the closure tolerance (1e-12), so a residual carries
    path-dependent round-off of that order: two fits whose steps differ at
    round-off (QR of the streamed factor against J's) stop about 1e-9 (m,
    rad) apart, 1e-7 of the largest estimate and 1e-4 of the smallest
    standard deviation.
    """
    assert streamed_estimate.params.names == dense.params.names
    assert streamed_estimate.noise.sd_rot == pytest.approx(dense.noise.sd_rot, rel=1e-9)
    scale = np.abs(dense.fit.vector).max()
    np.testing.assert_allclose(streamed_estimate.fit.vector, dense.fit.vector, rtol=relative, atol=relative * scale)
    np.testing.assert_allclose(streamed_estimate.covariance, dense.covariance, rtol=1e-6, atol=1e-9 * np.abs(dense.covariance).max())
    assert streamed_estimate.after.weighted_rss == pytest.approx(dense.after.weighted_rss, rel=1e-9)


@pytest.fixture(scope="module")
def dense_estimate(setting):
    """The dense estimate of every identifiable parameter (registration, variance components, lm, covariance)."""
    nominal, params, data = setting
    result = estimate(nominal, params, data, "lm", select="all")
    assert result.converged and result.noise.estimated
    return result


def test_streamed_calibration_equals_the_dense_one(setting, dense_estimate, streamed, monkeypatch):
    """The same identified set: every Jacobian streamed, none held, the same estimate to 1e-6."""
    nominal, params, data = setting
    held: list[bool] = []
    evaluate = Problem._evaluate

    def spy(self, *args, **kwargs):
        result = evaluate(self, *args, **kwargs)
        held.append(result.jacobian is not None)
        return result

    monkeypatch.setattr(Problem, "_evaluate", spy)
    streamed_estimate = estimate(nominal, params, data, "lm", identification=dense_estimate.identification)
    assert streamed_estimate.converged
    assert held and not any(held)  # no evaluation held a Jacobian
    assert max(streamed) <= CHUNK_POSES * 6  # nor more rows than a chunk's at once
    # lm stops on ftol 1e-12, where the cost is flat to its round-off: one more step of either fit moves
    # the weak directions by 1e-7 relative (1e-7 of their SDs), so the estimates agree to 1e-6, not 1e-9
    _compare(dense_estimate, streamed_estimate, relative=1e-6)


def test_streamed_identification_finds_the_same_rank(setting, dense_estimate, streamed):
    """Pivoted QR of the streamed factor keeps as many parameters, spanning the same directions.

    Which of two nearly dependent parameters carries their direction is decided
    by round-off (pivots within 1e-7 of each other), in the dense path too: the
    fits' minima agree, not necessarily the carriers.
    """
    nominal, params, data = setting
    start = np.zeros(len(params))
    problem = Problem(nominal, params, data, dense_estimate.noise)
    dense = Problem(nominal, params, data, dense_estimate.noise)
    dense.stream_bytes = np.inf
    mine, theirs = identify_set(problem, params, start), identify_set(dense, params, start)
    assert streamed and len(mine.kept) == len(theirs.kept)
    jacobian = dense.evaluate(params, start).jacobian * theirs.scales
    spans = [np.linalg.svd(jacobian[:, kept], full_matrices=False)[0] for kept in (mine.kept, theirs.kept)]
    np.testing.assert_allclose(np.linalg.svd(spans[0].T @ spans[1], compute_uv=False), 1.0, atol=1e-6)  # principal angles 0


def test_streamed_leave_one_out_equals_the_dense_one(setting, dense_estimate, streamed):
    """The held-out errors of the level selection, by the hat matrix's pose blocks."""
    nominal, params, data = setting
    problem = Problem(nominal, params, data, dense_estimate.noise)
    assert problem.streams(len(dense_estimate.params))
    mine = leave_one_out(problem, dense_estimate.fit)
    dense = Problem(nominal, params, data, dense_estimate.noise)
    dense.stream_bytes = np.inf
    theirs = leave_one_out(dense, dense_estimate.fit)
    errors = np.concatenate([f.position_errors for f in theirs.folds])
    assert np.all(np.isfinite(errors)) and errors.size == len(data)
    np.testing.assert_allclose(np.concatenate([f.position_errors for f in mine.folds]), errors, rtol=1e-6, atol=1e-9)  # m


def test_a_robust_loss_keeps_the_rows_and_the_same_answer(setting, dense_estimate, streamed):
    """soft_l1 reweights rows: least_squares gets them (dense), the rest (covariance, the refit without
    outliers) is streamed.  To 1e-6: the robust fit stops on ftol along weakly identified directions
    (condition number 1e11), where the two paths' round-off moves the stopping point."""
    nominal, params, data = setting
    options = {"loss": "soft_l1", "sd_pos": 1e-4, "sd_rot": np.deg2rad(0.01), "identification": dense_estimate.identification}
    streamed_estimate = estimate(nominal, params, data, "lm", **options)
    assert streamed  # the covariance streamed
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(problem_module, "STREAM_BYTES", np.inf)
        dense = estimate(nominal, params, data, "lm", **options)
    _compare(dense, streamed_estimate, relative=1e-6)
