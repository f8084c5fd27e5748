"""The section 5.2 test on the assembly branch of the nominal's commands.

Validating the actual robot against itself is a perfect calibration: from
the actual robot's best reach, the calibrated controller misses by nothing
(100 % reduction), and no program pose is farther out of reach than the
uncalibrated controller lands (its point is one the actual robot reaches).
A 5-bar's IK whose legs were closed from home instead of from the nominal's
configuration put one test pose on the other elbow (mot1 -0.222 rad against
1.074), the tool a metre away.
"""

from __future__ import annotations

import numpy as np
import pytest

import mc_pin
from mc_pin.pipeline import draw_test_program, draw_truth, parameters
from mc_pin.validation import validate

from conftest import FIVEBAR


@pytest.fixture(scope="module")
def fivebar():
    return mc_pin.load(FIVEBAR, tool="effector")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_actual_robot_validated_against_itself_is_perfect_from_its_best_reach(fivebar, seed) -> None:
    actual = draw_truth(parameters(fivebar), np.random.default_rng(seed)).actual
    program = draw_test_program(fivebar, np.random.default_rng(1), 20)
    result = validate(fivebar, actual, actual, program)
    assert result.reach is not None and not result.refused
    assert np.abs(result.reach["after"]).max() < 1e-9  # the calibrated controller lands on the best reach
    assert result.reach_reduction_percent == pytest.approx(100.0, abs=1e-6)
    # the best reach is the nearest reachable point: the uncalibrated point is no nearer the target
    assert np.all(result.reach["floor"] <= result.before + 1e-9)
    assert np.allclose(result.after, result.reach["floor"], atol=1e-9)


def test_the_calibrated_commands_keep_the_nominal_elbows(fivebar) -> None:
    """Every calibrated command within a few hundredths of a radian of the nominal's (0.1 mm / 0.1 deg errors)."""
    from mc_pin.compensation import commands_for_poses

    actual = draw_truth(parameters(fivebar), np.random.default_rng(1)).actual
    program = draw_test_program(fivebar, np.random.default_rng(1), 20)
    configurations = [fivebar.configuration_from_joints(row) for row in program]
    targets = [fivebar.tool_pose_at(q) for q in configurations]
    commands, _ = commands_for_poses(actual, targets, branch=np.array(configurations))
    nominal = np.array([fivebar.actuator_values(q) - fivebar.offsets for q in configurations])
    assert np.abs(commands - nominal).max() < 0.05
