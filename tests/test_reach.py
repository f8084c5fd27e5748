"""Section 5.2 on a mechanism with fewer than 6 degrees of freedom: errors also measured from the actual robot's best reach.

A planar 2R arm (written here) whose perturbed joints tilt its plane: the
nominal's program poses sit off the actual plane, out of any controller's
reach.  Two controllers whose answer is known check the measure: one that
knows the actual robot (it reaches the best reach itself) and the
uncalibrated one used as the "calibrated" (no better than uncalibrated).
"""

from __future__ import annotations

import numpy as np

import mc_pin
from mc_pin.description import parse
from mc_pin.pipeline import draw_test_program, draw_truth, parameters
from mc_pin.validation import validate

_ARM = """<robot name="planar_2r">
  <link name="base"/><link name="upper"/><link name="fore"/><link name="tool"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0.1"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><axis xyz="0 0 1"/>
    <origin xyz="0.4 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="fore"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
  <transmission name="t1"><joint name="shoulder"/></transmission>
  <transmission name="t2"><joint name="elbow"/></transmission>
</robot>"""


def _setup():
    nominal = mc_pin.Mechanism(parse(_ARM, "planar_2r.urdf"), tool="tool")
    rng = np.random.default_rng(7)
    actual = draw_truth(parameters(nominal), rng, exact=("base", "tool")).actual
    return nominal, actual, draw_test_program(nominal, rng, count=8)


def test_a_controller_knowing_the_robot_reaches_its_best_reach() -> None:
    nominal, actual, program = _setup()
    result = validate(nominal, actual, actual, program)
    assert result.reach is not None
    floor = result.reach["floor"]
    assert floor.min() > 1e-5  # the tilted plane: the targets are out of reach
    assert np.abs(result.after - floor).max() < 1e-9 * max(1.0, floor.max()) + 1e-12  # the paper's delta^C is the floor
    assert result.reach["after"].max() < 1e-9 and result.reach_reduction_percent > 99.99
    assert result.reduction_percent < result.reach_reduction_percent


def test_the_uncalibrated_controller_gains_nothing_from_its_best_reach() -> None:
    nominal, actual, program = _setup()
    result = validate(nominal, nominal, actual, program)
    assert result.reach is not None
    assert np.abs(result.reach["after"] - result.reach["before"]).max() < 1e-9
    assert abs(result.reach_reduction_percent) < 1e-4
    assert "reduction_from_reach_percent" in result.summary()


def test_six_degrees_of_freedom_have_no_reach_figures() -> None:
    robot = mc_pin.load("ur5")
    rng = np.random.default_rng(2)
    actual = draw_truth(parameters(robot), rng).actual
    result = validate(robot, actual, actual, draw_test_program(robot, rng, count=3))
    assert result.reach is None and "reduction_from_reach_percent" not in result.summary()
    assert result.after.max() < 1e-9


def test_a_test_pose_the_calibrated_model_cannot_command_is_named_and_left_out() -> None:
    """A four-bar whose "calibrated" rocker is limited to +-0.02 rad: exactly the crank angles whose rocker
    (SciPy on Pinocchio frames) passes that are left out, named; the others are compensated exactly."""
    from test_simulated_commands import _FOURBAR, _LIMITED, _UNLIMITED, _rocker_angle

    free = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_UNLIMITED), "fourbar.urdf"), tool="tool")
    limited = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_LIMITED), "fourbar.urdf"), tool="tool")
    program = np.array([[-0.5], [-0.1], [0.0], [0.05], [0.3], [0.6]])  # none within the reading tolerance of the limit
    result = validate(free, limited, free, program)
    expected = [k for k, (crank,) in enumerate(program) if abs(_rocker_angle(crank)) > 0.02]
    assert expected and sorted(result.refused) == expected
    assert all("j3" in reason for reason in result.refused.values())
    assert result.after.size == len(program) - len(expected) and result.after.max() < 1e-9
    assert [r["pose"] for r in result.summary()["refused_by_calibrated"]] == expected
    # the nominal is the actual robot here: no error before, none after, a reduction of 0 % (not 0/0)
    assert result.before.max() < 1e-9 and all(np.isfinite(v) for v in result.summary().values() if isinstance(v, float))
