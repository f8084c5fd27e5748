"""The structural reference of the data-coverage check: what random workspace poses identify.

A direction that one draw alone carries is a special configuration, not what
the workspace identifies: with it in the reference, the planar delta's
reference said 25 parameters where every simulated data set shows 22, and
``calibrate`` refused simulate's own data.
"""

from __future__ import annotations

import numpy as np

from mc_pin import load
from mc_pin.estimation import _carried_alone, _noise, identify_set, structural_identification
from mc_pin.pipeline import draw_truth, parameters, simulate_measurements
from mc_pin.problem import Problem
from mc_pin.simulation import workspace

from conftest import REPO


def test_a_pose_that_alone_sees_a_direction_is_found() -> None:
    rng = np.random.default_rng(0)
    blocks = rng.normal(size=(20, 6, 5))
    blocks[:, :, 4] = 0.0
    blocks[7, 2, 4] = 1e-3  # only pose 7 moves the last column
    assert list(_carried_alone(blocks, np.arange(5))) == [7]
    assert _carried_alone(blocks, np.arange(4)).size == 0  # without that column, no pose is alone


def test_the_delta_reference_is_what_its_simulated_data_identify() -> None:
    mech = load(REPO / "tests" / "models" / "robot_delta", tool="eff")
    params = parameters(mech, None)  # what the loops can absorb, as calibrate takes them
    reference = structural_identification(mech, params, False)
    rng = np.random.default_rng(1)
    truth = draw_truth(params, rng, exact=("base", "tool"))
    _, data = simulate_measurements(mech, truth, workspace(mech, None), 35, rng)
    problem = Problem(mech, params, data, _noise(data, None, None))
    identified = identify_set(problem, params, np.zeros(len(params) + problem.extra))
    assert len(reference.kept) == len(identified.kept)


def test_the_reference_is_linearised_where_its_draws_were_assembled() -> None:
    """custom_1 draws arm joints (its ball on the tool path among them) and assembles them by g^-1; g from
    those readings alone, along the actuators' straight path from home, fails at some of them.  The reference is
    linearised at the drawn configurations (g from each keeps it), so it exists and identifies parameters."""
    from mc_pin.simulation import draw_poses

    mech = load(REPO / "tests/models/custom_1", tool="bout_pied")
    params = parameters(mech, None)
    drawn = draw_poses(mech, workspace(mech, None), np.random.default_rng(0), 60)
    _, blind = mech.solver.solutions_from_actuators(drawn.readings + mech.offsets, None)
    assert blind, "g from the readings alone solves every draw: this test no longer exercises the two rules"
    solutions, errors = mech.solver.solutions_from_actuators(drawn.readings + mech.offsets, list(drawn.configurations))
    assert not errors
    assert max(float(np.abs(s.q - q).max()) for s, q in zip(solutions, drawn.configurations)) < 1e-9
    reference = structural_identification(mech, params, position_only=False)
    assert reference is not None and 0 < len(reference.kept) <= len(params)
