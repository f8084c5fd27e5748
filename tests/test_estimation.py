"""Calibration from measurements (issue "Calibrate from measurements").

A simulated actual robot (every parameter perturbed: lengths 0.1 mm, angles
0.1 deg, offsets 0.1 mm) is measured; the estimate must recover it well enough
that the section 5.2 test on fresh poses shows the calibrated controller's
error collapse.  With noise, the error must match what the covariance
predicts; with outliers, a robust loss must keep it near the clean result.
The identifiability analysis must drop parameters with no effect and exact
duplicates, with reasons, and refuse data that are too few.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mc_pin.derivatives import closable, observation_jacobian
from mc_pin.estimation import Problem, estimate
from mc_pin.exceptions import EstimationError, IdentifiabilityError, KinematicsError, MeasurementError
from mc_pin.identification import identify
from mc_pin.paper.multicraft import load_multicraft, paper_workspace
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot
from mc_pin.simulation import TEST_CONDITION, parameter_errors, reachable_poses, simulate, workspace
from mc_pin.validation import validate

TEST_POSES = 20


class Scenario:
    """An actual robot of a nominal one, its 20 test poses, and simulated data sets."""

    def __init__(self, nominal, params: ParameterSet, seed: int, well_conditioned: bool = False) -> None:
        self.nominal, self.params = nominal, params
        self.rng = np.random.default_rng(seed)
        self.delta = parameter_errors(params, self.rng)
        self.actual = params.apply(self.delta)
        if well_conditioned:
            # Serial arms: test poses inside the limits and away from arm singularities, where no
            # controller can compensate (what ``mc-pin validate`` draws).
            space = workspace(nominal, margin=0.05)
            self.program, _ = reachable_poses(nominal, space, self.rng, TEST_POSES, TEST_CONDITION)
            self.space = workspace(nominal)
        else:  # MultiCraft: the paper's test and calibration distributions (section 5)
            self.program = paper_workspace(nominal, calibration=False).sample(self.rng, TEST_POSES)
            self.space = paper_workspace(nominal)
        self.actuated = [j.name for j in nominal.actuated]

    def data(self, poses: int, position_only: bool, noise_pos: float = 0.0, noise_rot: float = 0.0):
        sim = simulate(self.nominal, self.actual, self.space, poses, self.rng, noise_pos, noise_rot)
        return sim.measurements(self.actuated, position_only)

    def validate(self, calibrated):
        return validate(self.nominal, calibrated, self.actual, self.program)

    def test_readings(self) -> np.ndarray:
        return self.nominal.actuators_from_joints(self.program).values - self.nominal.offsets


@pytest.fixture(scope="module")
def nominal():
    return load_multicraft()


@pytest.fixture(scope="module")
def params(nominal):
    """Every parameter the loops can absorb (what the command line uses by default)."""
    chosen, refused = closable(ParameterSet(nominal))
    assert not refused  # MultiCraft's loops absorb every error
    return chosen


# ------------------------------------------------------------ noise-free


@pytest.mark.parametrize(("poses", "position_only"), [(35, False), (70, True)])
def test_noise_free_calibration_removes_the_error(nominal, params, poses, position_only):
    scenario = Scenario(nominal, params, seed=11 if position_only else 10)
    data = scenario.data(poses, position_only)
    assert data.position_only == position_only and len(data) == poses
    result = estimate(nominal, params, data, "lm")
    assert result.converged
    check = scenario.validate(result.mechanism)
    assert np.mean(check.before) > 3e-4  # the uncalibrated robot is about a millimetre off
    assert np.mean(check.after) < 1e-6
    assert check.reduction_percent > 99.9
    # the fit reproduces the measurements and estimated only the identifiable subset
    assert result.rms_position_after < 1e-3 * result.rms_position_before
    assert result.params.names == result.identification.kept_names
    assert set(result.identification.dropped).isdisjoint(result.params.names)
    assert len(result.params) + len(result.identification.dropped) == len(params)


def test_ur5_calibrates_the_same_way():
    ur5 = load_robot("ur5")
    params = ParameterSet(ur5)
    assert not ur5.closures and closable(params)[0].names == params.names
    scenario = Scenario(ur5, params, seed=12, well_conditioned=True)
    result = estimate(ur5, params, scenario.data(35, False), "lm")
    assert result.converged
    check = scenario.validate(result.mechanism)
    assert np.mean(check.before) > 3e-4
    assert check.reduction_percent > 99.9


def test_linear_one_shot_estimate_is_first_order_accurate(nominal, params):
    """The paper's pseudo-inverse is exact to first order: residual errors are second order in the 0.1 mm errors."""
    scenario = Scenario(nominal, params, seed=13)
    data = scenario.data(35, False)
    linear = estimate(nominal, params, data, "linear")
    check = scenario.validate(linear.mechanism)
    assert linear.iterations == 1
    assert check.reduction_percent > 90.0
    assert np.mean(check.after) < 0.1 * np.mean(check.before)


# ----------------------------------------------------------------- noise


@pytest.fixture(scope="module")
def noisy(nominal, params):
    """Position-only data, 0.1 mm noise, K = 70, and its (clean) lm estimate.

    Also the clean reference of the outlier tests.
    """
    scenario = Scenario(nominal, params, seed=2)
    data = scenario.data(70, True, noise_pos=1e-4, noise_rot=0.0)
    result = estimate(nominal, params, data, "lm", select="all")
    return scenario, data, result, scenario.validate(result.mechanism)


def test_noisy_error_matches_the_covariance_prediction(noisy):
    scenario, data, result, check = noisy
    assert result.converged
    rms_error = float(np.sqrt(np.mean(check.after**2)))
    predicted = float(np.sqrt(np.mean(result.predicted_position_sd(scenario.test_readings()) ** 2)))
    assert 0.5 < rms_error / predicted < 2.0
    # the noise floor is well above the noise-free result and well below the uncalibrated error
    assert 1e-6 < rms_error < 0.2 * np.mean(check.before)
    # the residual RMS per coordinate is the measurement noise (0.1 mm), fewer degrees of freedom aside
    per_coordinate = result.rms_position_after / np.sqrt(3.0)
    assert 0.7e-4 < per_coordinate < 1.2e-4


@pytest.fixture(scope="module")
def outliers(nominal, params, noisy):
    """The noisy data with 5 % of the poses (4 of 70) moved by 5 mm, fitted with soft_l1 and with linear loss."""
    scenario, data, _, clean = noisy
    rng = np.random.default_rng(3)
    corrupted_rows = rng.choice(len(data), int(round(0.05 * len(data))), replace=False)
    directions = rng.normal(size=(corrupted_rows.size, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    positions = data.positions.copy()
    positions[corrupted_rows] += 5e-3 * directions
    corrupted = replace(data, positions=positions)
    robust = scenario.validate(estimate(nominal, params, corrupted, "lm", loss="soft_l1", select="all").mechanism)
    try:
        plain = float(np.mean(scenario.validate(estimate(nominal, params, corrupted, "lm", loss="linear", select="all").mechanism).after))
    except KinematicsError:  # so ruined that the calibrated controller cannot reach a test pose
        plain = np.inf
    return float(np.mean(clean.after)), float(np.mean(robust.after)), plain


def test_outliers_ruin_the_linear_loss_and_soft_l1_resists(outliers):
    clean, robust, plain = outliers
    assert plain > 1.2 * clean  # linear loss: more than 20 % worse than the clean result (here about 6 x)
    # soft_l1 removes most of the damage: its excess error is a small fraction of the linear loss's
    assert robust - clean < 0.35 * (plain - clean)


def test_soft_l1_stays_within_20_percent_of_the_clean_result(outliers):
    """The robust fit, then the refit without the poses still beyond 5 SD."""
    clean, robust, _ = outliers
    assert robust < 1.2 * clean


# -------------------------------------------------------- identification


@pytest.fixture(scope="module")
def analysis(nominal, params):
    """The identifiability analysis of 35 noise-free full poses, and the raw Jacobian."""
    scenario = Scenario(nominal, params, seed=14)
    data = scenario.data(35, False)
    weighted = Problem(nominal, params, data).evaluate(params, np.zeros(len(params))).jacobian
    raw = observation_jacobian(nominal, params, data.readings, "pinocchio")
    return data, identify(weighted, params.names, len(data)), raw


def test_additions_the_data_cannot_tell_from_their_tolerance_are_dropped():
    """Judged with the noise: an added column whose SD (given the kept ones) exceeds its tolerance is dropped,
    with the SD ratio of the full least-squares covariance (an independent computation: the Schur complement)."""
    from mc_pin.identification import noise_limited

    rng = np.random.default_rng(4)
    matrix = rng.normal(size=(60, 6)) * 50.0
    matrix[:, 5] = 0.9 * matrix[:, 0] + 0.02 * rng.normal(size=60)  # almost what column 0 does: weakly determined
    prior = np.full(6, 1e-2)
    kept, limited = noise_limited(matrix, np.arange(6), [0, 1, 2], prior, variance=1.0)
    full_sd = np.sqrt(np.diag(np.linalg.inv(matrix.T @ matrix)))
    assert full_sd[5] > prior[5] and np.all(full_sd[3:5] < prior[3:5])
    assert list(limited) == [5] and kept.tolist() == [0, 1, 2, 3, 4]
    assert f"{full_sd[5] / prior[5]:.3g} times its manufacturing tolerance" in limited[5]
    # a smaller variance factor (less noise) tells it apart: kept
    kept, limited = noise_limited(matrix, np.arange(6), [0, 1, 2], prior, variance=0.5 * (prior[5] / full_sd[5]) ** 2)
    assert not limited and kept.tolist() == list(range(6))


def test_parameter_without_effect_is_dropped(nominal, params, analysis):
    data, identification, raw = analysis
    scale = np.abs(raw).max()
    zero = [params.names[k] for k in range(len(params)) if np.abs(raw[:, k]).max() < 1e-12 * scale]
    # A leg's proximal universal joint rotated about its own centre: the rod still joins the same two points.
    assert "leg1_u1.ry" in zero
    for name in zero:
        assert name not in identification.kept_names
        assert "no effect" in identification.dropped[name]
    # independent check: a large error of that parameter leaves every measured pose where it was
    k = params.names.index("leg1_u1.ry")
    step = np.zeros(len(params))
    step[k] = 1e-2
    moved = params.apply(step)
    for reading in data.readings[:5]:
        before = nominal.tool_pose_at(nominal.configuration_from_actuators(reading + nominal.offsets))
        after = moved.tool_pose_at(moved.configuration_from_actuators(reading + moved.offsets))
        assert np.abs(after.homogeneous - before.homogeneous).max() < 1e-10


def test_exact_duplicates_are_dropped_naming_their_twin(params, analysis):
    _, identification, raw = analysis
    kept = set(identification.kept_names)
    for leg in range(1, 6):
        z, offset = f"leg{leg}_length.z", f"leg{leg}_length.offset"
        i, j = params.names.index(z), params.names.index(offset)
        # the prismatic placement along the leg and the encoder offset have the same column
        np.testing.assert_allclose(raw[:, i], raw[:, j], atol=1e-10 * np.abs(raw[:, j]).max())
        assert not (z in kept and offset in kept)
        for name, twin in ((z, offset), (offset, z)):
            if name in kept:
                continue
            reason = identification.dropped[name]
            assert reason.startswith("depends on")
            if twin in kept:
                assert twin in reason
            else:  # the twin is dropped too: the reason names a kept parameter with the same column
                named = [n for n in kept if n in reason]
                column = raw[:, params.names.index(name)]
                assert any(np.allclose(raw[:, params.names.index(n)], column, atol=1e-10 * np.abs(column).max()) for n in named)


def test_round_off_does_not_change_which_twin_is_kept(nominal, params, analysis):
    """Exact twins (a universal joint's two placements along one axis): the same set whatever the round-off.

    The weighted Jacobian perturbed by 1e-13 of each column's norm (random, ten draws) identifies
    the same parameters; LAPACK's pivoting (no tie tolerance) chose between the twins by round-off.
    Of each pair of twins the earlier parameter is kept (the documented tie rule).
    """
    from mc_pin.identification import priority_groups

    data, _, _ = analysis
    weighted = Problem(nominal, params, data).evaluate(params, np.zeros(len(params))).jacobian
    groups = priority_groups(params.groups)
    reference = identify(weighted, params.names, len(data), priority=groups).kept_names
    scale = np.linalg.norm(weighted, axis=0) / np.sqrt(len(weighted))
    for seed in range(10):
        noise = 1e-13 * scale * np.random.default_rng(seed).normal(size=weighted.shape)
        assert identify(weighted + noise, params.names, len(data), priority=groups).kept_names == reference
    chosen = 0
    for leg in range(1, 6):
        first, second = (params.names.index(f"leg{leg}_u{u}.y") for u in (1, 2))
        np.testing.assert_allclose(weighted[:, first], weighted[:, second], rtol=0, atol=1e-12 * np.abs(weighted).max())
        assert params.names[second] not in reference  # never both; never the later one
        chosen += params.names[first] in reference
    assert chosen >= 2  # the fixture has twins to choose between


def test_pivoting_without_ties_is_lapacks():
    """Away from ties the pivoted QR is LAPACK's (scipy's geqp3): same order, same |R_kk|; a tie goes to the earlier column."""
    import scipy.linalg

    from mc_pin.identification import pivoted_qr

    matrix = np.random.default_rng(5).normal(size=(80, 30)) * np.linspace(1.0, 3.0, 30)
    order, diagonal = pivoted_qr(matrix)
    _, r, lapack = scipy.linalg.qr(matrix, mode="economic", pivoting=True)
    assert order.tolist() == lapack.tolist()
    np.testing.assert_allclose(diagonal, np.abs(np.diag(r)), rtol=1e-12)
    twins = np.column_stack([matrix[:, :4], matrix[:, 2] * (1.0 + 1e-14), matrix[:, 2]])
    for sign in (1.0, -1.0):
        order, diagonal = pivoted_qr(twins * np.r_[1.0, 1.0, 1.0 + sign * 1e-15, 1.0, 1.0, 1.0])
        assert 2 in order[:4].tolist() and diagonal[4] < 1e-12 * diagonal[0]


def test_too_few_poses_for_the_identifiable_set_are_refused(nominal, params, analysis):
    """With the identifiable set fixed from a good data set, 3 poses (18 rows) cannot estimate it."""
    data, identification, _ = analysis
    assert len(identification.kept) > 18
    with pytest.raises((IdentifiabilityError, MeasurementError), match=r"rank|rows|poses") as error:
        estimate(nominal, params, data.subset(range(3)), "lm", identification=identification)
    assert str(len(identification.kept)) in str(error.value)


def test_three_poses_alone_are_refused(nominal, params, analysis):
    """The data are compared with what the model identifies on rich random poses."""
    data, _, _ = analysis
    with pytest.raises((IdentifiabilityError, MeasurementError), match=r"rank|rows|poses"):
        estimate(nominal, params, data.subset(range(3)), "lm")


def test_unknown_method_and_loss_are_refused(nominal, params, analysis):
    data, _, _ = analysis
    with pytest.raises(EstimationError, match="method"):
        estimate(nominal, params, data, "gauss")
    with pytest.raises(EstimationError, match="loss"):
        estimate(nominal, params, data, "lm", loss="cauchy")


def test_held_out_poses_evaluated_together_match_one_by_one(nominal, params) -> None:
    """Cross-validation predicts a fold's held-out poses together, halving around unreachable ones:
    the figures of evaluating each pose alone, NaN exactly at the pose the model cannot reach."""
    from mc_pin.exceptions import EstimationError
    from mc_pin.problem import Problem
    from mc_pin.selection import _evaluated

    scenario = Scenario(nominal, params, seed=11)
    data = scenario.data(12, position_only=False)
    data.readings[5, 2] = 10.0  # far beyond the leg's stroke: unreachable
    problem = Problem(nominal, params, data)
    fold_fit = type("FoldFit", (), {"params": params, "vector": np.zeros(len(params) + problem.extra)})
    together = _evaluated(problem, fold_fit, np.arange(len(data)))
    for k, found in enumerate(together):
        try:
            alone = problem.subproblem([k]).evaluate(params, fold_fit.vector, jacobian=False)
        except EstimationError:
            assert found is None and k == 5
            continue
        residuals, row = found
        np.testing.assert_allclose(residuals.position_errors[row], alone.position_errors[0], rtol=0, atol=1e-12)
    assert together[5] is None


# ------------------------------------------------------------ stated noise


def _chi2_bounds(dof: int, probability: float = 1e-3) -> tuple[float, float]:
    """Two-sided bounds of a variance factor s^2 = chi2_dof / dof at ``probability`` each side."""
    import scipy.stats

    return float(scipy.stats.chi2.ppf(probability, dof)) / dof, float(scipy.stats.chi2.ppf(1.0 - probability, dof)) / dof


def test_simulated_noise_is_the_noise_the_fit_is_told():
    """At the true parameters, the residual of simulated data weighted by the simulation's SDs is chi-square:
    each of position and orientation rows, independently (a rotation noise applied at the world origin
    would move the positions by eps_r x p too: at 1 mrad and 0.8 m, 8 times the 0.1 mm stated)."""
    from mc_pin.problem import Noise

    ur5 = load_robot("ur5")
    params = ParameterSet(ur5)
    scenario = Scenario(ur5, params, seed=21, well_conditioned=True)
    data = scenario.data(200, False, noise_pos=1e-4, noise_rot=1e-3)
    assert np.median(np.linalg.norm(data.positions, axis=1)) > 0.4  # the tool far from the world origin
    residual = Problem(ur5, params, data, Noise(1e-4, 1e-3, True)).evaluate(params, scenario.delta, jacobian=False).weighted
    rows = residual.reshape(len(data), 6)
    for group in (rows[:, :3], rows[:, 3:]):
        low, high = _chi2_bounds(group.size)
        assert low < np.mean(group**2) < high
    # positions and orientations independent: their cross-correlation is that of independent samples
    correlation = np.corrcoef(rows[:, :3].T, rows[:, 3:].T)[:3, 3:]
    assert np.abs(correlation).max() < 4.0 / np.sqrt(len(data))


@pytest.mark.parametrize("seed", [2, 5])
def test_multicraft_at_the_papers_pose_count_with_stated_noise_is_an_honest_fit(seed):
    """K = 35 full poses, 0.1 mm and 0.01 deg stated: the default calibration (level selection) passes
    its fit test with a variance factor inside its chi-square bounds, recovers the true errors within
    its own SDs, and cuts the error at fresh test poses.

    The true errors of all 142 parameters are compared in the identified set: the least-squares
    combination of the identified columns that moves the tool poses as the true errors do (the
    dropped parameters' effect carried by those they depend on).
    """
    from mc_pin.pipeline import round_trip

    nominal = load_multicraft()
    noise = {"noise_pos": 1e-4, "noise_rot": np.deg2rad(0.01), "sd_pos": 1e-4, "sd_rot": np.deg2rad(0.01)}
    trip = round_trip(nominal, np.random.default_rng(seed), poses=35, **noise)
    result = trip.estimate
    assert result.converged and result.test is not None and not result.test.poor, result.test.verdict()
    low, high = _chi2_bounds(result.test.dof)
    assert low < result.test.variance_factor < high
    everything = trip.truth.params
    jacobian = Problem(nominal, everything, trip.data, result.noise).evaluate(everything, np.zeros(len(everything))).jacobian
    identified = [everything.names.index(name) for name in result.params.names]
    equivalent = np.linalg.lstsq(jacobian[:, identified], jacobian @ trip.truth.delta, rcond=None)[0]
    standardised = (result.values - equivalent) / result.sd
    assert np.mean(np.abs(standardised) < 3.0) > 0.95
    assert np.sqrt(np.mean(standardised**2)) < 1.5
    assert trip.validation.reduction_percent > 50.0
