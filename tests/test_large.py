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
