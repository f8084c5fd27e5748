"""The paper's section 5 on MultiCraft, reproduced and beaten (issue "Reproduce the paper's section 5").

- The sensitivity ranking behind the paper's "10 critical a_f" does not
  depend on which random poses it averages over.
- Paper mode (30 parameters, angle reduction, one-shot pseudo-inverse) drops
  near-dependent columns, which shrinks the pseudo-inverse; mc-pin mode (all
  parameters, automatic identifiable subset, lm) does better on the same data.
- Planned calibration poses are more informative than random ones.

Only the noise-free row of Table II is run (``ROWS[:1]``): the other rows
differ by the data alone, which test_estimation.py covers.
"""

from __future__ import annotations

import numpy as np
import pytest

from mc_pin.derivatives import closable
from mc_pin.paper.multicraft import load_multicraft, paper_parameters, paper_workspace
from mc_pin.paper.study import ROWS, paper_set, run_seed
from mc_pin.parameters import ParameterSet
from mc_pin.planning import plan
from mc_pin.sensitivity import sensitivity


@pytest.fixture(scope="module")
def nominal():
    return load_multicraft()


# ------------------------------------------------------------ sensitivity


def test_sensitivity_ranking_is_stable_across_seeds(nominal):
    params = ParameterSet(nominal)
    first = sensitivity(params, poses=50, seed=0)
    second = sensitivity(params, poses=50, seed=1)
    top_first, top_second = set(first.top(10, "a_f")), set(second.top(10, "a_f"))
    assert len(top_first) == len(top_second) == 10
    assert len(top_first & top_second) >= 8
    # a ranking: every parameter once, largest first, the groups of the parameter set
    assert sorted(first.names) == sorted(params.names)
    assert np.all(np.diff(first.values) <= 0.0)
    assert all(g == "a_f" for g in (dict(zip(first.names, first.groups))[n] for n in top_first))
    # the effects are the tool error a one-tolerance error causes: of the order of the tolerance (0.1 mm)
    assert 1e-5 < first.values[0] < 1e-2


def test_paper_set_has_the_papers_thirty_parameters(nominal):
    paper = paper_set()
    groups = paper_parameters(nominal)
    assert len(paper.names) == 30 and len(set(paper.names)) == 30
    assert len(paper.critical_a_f) == 10
    assert paper.names[:5] == groups["a_v"].names
    assert paper.names[-15:] == groups["j_f"].names
    assert set(paper.critical_a_f) <= set(groups["a_f"].names)
    # a leg's own prismatic placement along the leg duplicates its encoder offset: never counted as critical
    assert not any(name.endswith("_length.z") for name in paper.critical_a_f)


# ------------------------------------------------------------- the study


@pytest.fixture(scope="module")
def noise_free_row():
    result = run_seed(0, paper_set(), rows=ROWS[:1])
    rows = {row["mode"]: row for row in result["rows"]}
    assert set(rows) == {"paper", "mc-pin"}
    return rows


def test_paper_mode_reduces_its_parameter_set(noise_free_row):
    paper = noise_free_row["paper"]
    assert paper["poses"] == ROWS[0][2] and paper["noise_pos_m"] == 0.0
    assert paper["identified"] < 30
    assert paper["identified"] + len(paper["dropped"]) == 30
    # dropping the near-dependent columns shrinks the pseudo-inverse (its largest singular value)
    assert paper["pinv_norm_after"] < paper["pinv_norm_before"]
    # the one-shot estimate on the reduced set still reduces the error (the paper reports 60-90 %)
    assert 0.0 < paper["reduction_percent"] < 100.0
    assert paper["av_after_m"] < paper["av_before_m"]


def test_mcpin_mode_beats_paper_mode_on_noise_free_data(noise_free_row):
    paper, ours = noise_free_row["paper"], noise_free_row["mc-pin"]
    # same actual robot and test poses for both modes
    assert ours["av_before_m"] == paper["av_before_m"] and ours["max_before_m"] == paper["max_before_m"]
    assert ours["reduction_percent"] > 99.9
    assert ours["av_after_m"] < paper["av_after_m"]
    assert ours["max_after_m"] < paper["max_after_m"]
    assert ours["identified"] > paper["identified"]
    # noise-free data: the covariance predicts (almost) no error
    assert ours["predicted_rms_m"] < 1e-6


# -------------------------------------------------------------- planning


@pytest.fixture(scope="module")
def planning_setup(nominal):
    params = closable(ParameterSet(nominal))[0]
    space = paper_workspace(nominal)
    draws = space.sample(np.random.default_rng(101), 30)
    batch = nominal.actuators_from_joints(draws, on_error="skip")
    random_readings = batch.values - nominal.offsets
    assert len(random_readings) == 30
    return params, space, random_readings


@pytest.mark.parametrize("criterion", ["O1", "O3"])
def test_planned_poses_beat_random_poses(nominal, planning_setup, criterion):
    params, space, random_readings = planning_setup
    chosen = plan(params, space, 30, candidates=120, criterion=criterion, rng=np.random.default_rng(7), position_only=True)
    assert len(chosen.index) == 30 and len(set(chosen.index.tolist())) == 30
    # the readings are the nominal controller's commands for the chosen arm poses
    np.testing.assert_allclose(chosen.readings, nominal.actuators_from_joints(chosen.draws).values - nominal.offsets, atol=1e-9)
    assert chosen.observability == pytest.approx(chosen.measure.observability(chosen.readings), rel=1e-9)
    random = chosen.measure.observability(random_readings)
    assert chosen.observability[criterion] > random[criterion]
