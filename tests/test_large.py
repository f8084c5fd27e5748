"""Large data sets in two stages (estimation._two_stage): every stage on a spread subsample, the fit finished on every pose.

The thresholds are lowered so that a MultiCraft set of 300 noisy poses takes
the two-stage path (a subsample of 60).  Given the same identified set, its
answer must be the full fit's: the estimates within 1e-3 of their SDs.
Choosing on its own, it must choose the same level and rank (the subsample
may pick other twins of dependent parameters: the same model, other names),
and every fit must recover the actual robot on fresh poses.
"""

from __future__ import annotations

import numpy as np
import pytest

from mc_pin import estimation
from mc_pin.derivatives import closable
from mc_pin.estimation import estimate, spread_subsample
from mc_pin.paper.multicraft import load_multicraft, paper_workspace
from mc_pin.parameters import ParameterSet
from mc_pin.selection import OPTIONAL_LEVELS
from mc_pin.simulation import parameter_errors, simulate
from mc_pin.validation import validate

POSES, SUBSAMPLE, NOISE_POS, NOISE_ROT = 300, 60, 1e-4, float(np.deg2rad(0.01))


@pytest.fixture(scope="module")
def scenario():
    """MultiCraft with every closable parameter perturbed, POSES noisy full poses, 20 fresh test poses."""
    nominal = load_multicraft()
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(5)
    actual = params.apply(parameter_errors(params, rng))
    data = simulate(nominal, actual, paper_workspace(nominal), POSES, rng, NOISE_POS, NOISE_ROT).measurements(
        [j.name for j in nominal.actuated], False
    )
    program = paper_workspace(nominal, calibration=False).sample(rng, 20)
    return nominal, params, actual, data, program


@pytest.fixture(scope="module")
def fits(scenario):
    """The full fit; the two-stage one of its identified set, and the two-stage one choosing alone (noise stated: the same weights)."""
    nominal, params, _, data, _ = scenario
    full = estimate(nominal, params, data, sd_pos=NOISE_POS, sd_rot=NOISE_ROT, large=None)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(estimation, "SUBSAMPLE_POSES", SUBSAMPLE)
        level = params.subset([params.names.index(name) for name in full.identification.names])
        given = estimate(nominal, level, data, sd_pos=NOISE_POS, sd_rot=NOISE_ROT, identification=full.identification, large=SUBSAMPLE)
        alone = estimate(nominal, params, data, sd_pos=NOISE_POS, sd_rot=NOISE_ROT, large=SUBSAMPLE)
    return full, given, alone


def test_two_stages_give_the_full_fit(fits):
    full, given, _ = fits
    assert given.subsample == SUBSAMPLE and full.subsample == 0
    assert given.converged and full.converged
    assert given.params.names == full.params.names
    assert len(given.after.pose_ids) == POSES  # the figures of every pose, not of the subsample
    np.testing.assert_array_less(np.abs(given.values - full.values), 1e-3 * full.sd)
    np.testing.assert_allclose(given.sd, full.sd, rtol=1e-3)
    assert given.report()["subsample_poses"] == SUBSAMPLE


def test_the_subsample_chooses_the_full_fits_level(fits):
    full, _, alone = fits
    assert alone.converged and alone.subsample == SUBSAMPLE
    # the same level; its rank within one: with the noise stated a parameter whose SD sits at its tolerance
    # may be judged either way from the subsample's SDs (scaled to every pose, not every pose's own)
    assert alone.chosen_level == full.chosen_level and abs(len(alone.params) - len(full.params)) <= 1
    nested = [[level.name for level in result.levels if level.name not in OPTIONAL_LEVELS] for result in (alone, full)]
    assert nested[0] == nested[1]  # the levels tried where the chosen set's SDs allow (+re-identified, +all identifiable) may differ
    assert abs(alone.after.rms_position / full.after.rms_position - 1.0) < 1e-3  # the same model on every pose


def test_every_fit_recovers_the_actual_robot(scenario, fits):
    nominal, _, actual, _, program = scenario
    for result in fits:
        check = validate(nominal, result.mechanism, actual, program)
        # 0.1 mm noise on 300 poses: the calibrated controller's error a fraction of the noise, from millimetres
        assert float(np.sqrt(np.mean(check.after**2))) < 0.5 * NOISE_POS < 0.05 * float(np.mean(check.before))


def test_the_subsample_takes_one_pose_of_each_block():
    picked = spread_subsample(1003, 10)
    edges = (np.arange(11) * 1003) // 10
    assert np.all((picked >= edges[:-1]) & (picked < edges[1:]))
    np.testing.assert_array_equal(picked, spread_subsample(1003, 10))  # seeded: the same on the same file
    np.testing.assert_array_equal(spread_subsample(7, 10), np.arange(7))


def test_the_fits_configurations_give_the_diagnostics_and_registration_from_home(scenario, fits):
    """The report's predictions and the registration reuse the fit's configurations: the same figures as solving from home."""
    from mc_pin.diagnostics import Placement, diagnostics
    from mc_pin.registration import register

    nominal, params, _, data, _ = scenario
    full = fits[0]
    placement = Placement.of(full.registration)
    reused = diagnostics(nominal, full.mechanism, data, placement=placement, starts=(full.nominal_configurations, full.configurations))
    from_home = diagnostics(nominal, full.mechanism, data, placement=placement)
    for model in ("before", "after"):  # g stops within its closure tolerance: from other starts, answers 1e-11 apart
        np.testing.assert_allclose(reused["poses"][model]["residual"], from_home["poses"][model]["residual"], rtol=0, atol=1e-9)
    again = register(nominal, data)
    assert again.rms_position == pytest.approx(full.registration.rms_position, rel=1e-12)
    np.testing.assert_allclose(again.world_to_measurement.homogeneous, full.registration.world_to_measurement.homogeneous, rtol=0, atol=1e-12)


def test_poses_drawn_ahead_are_the_poses_drawn_one_at_a_time(monkeypatch):
    """The simulator draws and checks blocks of poses at once: the same poses, noise, redraws and generator state as one a time.

    A four-bar whose rocker limits refuse most crank angles: most blocks end at a refused pose, set the generator back and redraw.
    """
    from test_simulated_commands import _FOURBAR, _LIMITED

    import mc_pin
    from mc_pin import simulation
    from mc_pin.description import parse
    from mc_pin.pipeline import draw_truth, parameters

    nominal = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_LIMITED), "fourbar.urdf"), tool="tool")

    def run(block: int):
        monkeypatch.setattr(simulation, "SIMULATE_BLOCK", block)
        rng = np.random.default_rng(1)
        actual = draw_truth(parameters(nominal), rng, exact=("base", "tool")).actual
        data = simulation.simulate(nominal, actual, simulation.workspace(nominal), 40, rng, 1e-4, 1e-3)
        return data, rng.random()

    (ahead, after_ahead), (single, after_single) = run(simulation.SIMULATE_BLOCK), run(1)
    assert ahead.redrawn == single.redrawn > 40
    np.testing.assert_array_equal(ahead.readings, single.readings)
    np.testing.assert_array_equal([p.homogeneous for p in ahead.measured], [p.homogeneous for p in single.measured])
    assert after_ahead == after_single
