"""Simulated commands are commands the robot takes: actuators inside their limits, unlimited angles in (-pi, pi].

A four-bar written here: the tool on the crank (the arm, one joint), the
rocker actuated.  Drawn crank angles whose rocker falls outside the rocker's
limits are redrawn (the reading tolerance of measured data is no licence for
simulated commands); the readings are checked independently against the
closure solved by SciPy on Pinocchio frames.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.description import parse
from mc_pin.exceptions import WorkspaceError
from mc_pin.pipeline import draw_truth, parameters
from mc_pin.simulation import commanded_reading, simulate, workspace

_FOURBAR = """<robot name="fourbar_rocker">
  <link name="ground"/><link name="crank"/><link name="coupler"/><link name="rocker"/><link name="pin"/>
  <link name="coupler_end"/><link name="pin_end"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="ground"/><child link="crank"/><axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="1" velocity="1"/></joint>
  <joint name="tool_frame" type="fixed"><parent link="crank"/><child link="tool"/><origin xyz="0.08 0.01 0"/></joint>
  <joint name="j2" type="revolute"><parent link="crank"/><child link="coupler"/><origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="coupler_end_frame" type="fixed"><parent link="coupler"/><child link="coupler_end"/><origin xyz="0.2 0.1 0"/></joint>
  <joint name="j3" type="revolute"><parent link="ground"/><child link="rocker"/><origin xyz="0.3 -0.15 0"/><axis xyz="0 0 1"/>
    {limit}</joint>
  <joint name="j4" type="revolute"><parent link="rocker"/><child link="pin"/><origin xyz="0 0.25 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="pin_end_frame" type="fixed"><parent link="pin"/><child link="pin_end"/></joint>
  <loop_closure name="loop" type="6d"><frame1 link="coupler_end" xyz="0 0 0" rpy="0 0 0"/>
    <frame2 link="pin_end" xyz="0 0 0" rpy="0 0 0"/></loop_closure>
  <transmission name="t3"><joint name="j3"/></transmission>
</robot>"""
_UNLIMITED = '<limit effort="1" velocity="1"/>'
_LIMITED = '<limit lower="-0.02" upper="0.02" effort="1" velocity="1"/>'


def _rocker_angle(crank: float) -> float:
    """The rocker angle closing the loop at a crank angle (SciPy on Pinocchio frames, from 0)."""
    from scipy.optimize import least_squares

    model = pin.buildModelFromXML(_FOURBAR.format(limit=_LIMITED))
    data = model.createData()
    a, b = model.getFrameId("coupler_end"), model.getFrameId("pin_end")

    def residual(x: np.ndarray) -> np.ndarray:
        q = np.array([crank, x[0], x[1], x[2]])  # j1, j2, j3, j4 in file order
        pin.framesForwardKinematics(model, data, q)
        return pin.log6(data.oMf[a].inverse() * data.oMf[b]).vector

    return float(least_squares(residual, np.zeros(3), xtol=1e-15, ftol=1e-15).x[1])


def test_simulated_readings_stay_inside_the_actuator_limits() -> None:
    nominal = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_LIMITED), "fourbar.urdf"), tool="tool")
    assert nominal.independent and [j.name for j in nominal.arm] == ["j1"]
    rng = np.random.default_rng(3)
    actual = draw_truth(parameters(nominal), rng, exact=("base", "tool")).actual
    data = simulate(nominal, actual, workspace(nominal), 20, rng)
    assert data.redrawn > 0  # crank angles whose rocker passes +-0.02 rad were drawn, and redrawn
    assert np.all(np.abs(data.readings[:, 0]) <= 0.02)
    for crank, reading in zip(data.commanded[:, 0], data.readings[:, 0]):
        assert abs(reading - _rocker_angle(crank)) < 1e-6


def test_an_unlimited_actuator_is_read_in_minus_pi_to_pi() -> None:
    nominal = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_UNLIMITED), "fourbar.urdf"), tool="tool")
    q = nominal.configuration_from_joints(np.array([0.3]))
    turned = q.copy()
    turned[nominal.actuated[0].idx_q] += 4 * np.pi
    assert np.allclose(commanded_reading(nominal, turned), commanded_reading(nominal, q))
    assert abs(commanded_reading(nominal, q)[0] - _rocker_angle(0.3)) < 1e-6


def test_an_actuator_outside_its_limits_is_no_command() -> None:
    nominal = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_LIMITED), "fourbar.urdf"), tool="tool")
    assert abs(_rocker_angle(0.3)) > 0.02  # a crank angle inside its limits takes the rocker past its own
    with pytest.raises(WorkspaceError, match="j3"):
        commanded_reading(nominal, _closed_at(0.3))


def _closed_at(crank: float) -> np.ndarray:
    """The closed configuration at a crank angle past the rocker's limits (assembled with the limits lifted)."""
    free = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_UNLIMITED), "fourbar.urdf"), tool="tool")
    return free.configuration_from_joints(np.array([crank]))


def test_test_poses_keep_their_actuators_inside_the_limits_less_the_margin() -> None:
    """The section 5.2 program (arm draws) keeps the rocker LIMIT_MARGIN inside its limits, as the arm joints."""
    from mc_pin.pipeline import LIMIT_MARGIN, draw_test_program

    nominal = mc_pin.Mechanism(parse(_FOURBAR.format(limit=_LIMITED), "fourbar.urdf"), tool="tool")
    program = draw_test_program(nominal, np.random.default_rng(8), 12)
    bound = 0.02 - LIMIT_MARGIN * 0.04
    rockers = np.array([_rocker_angle(crank) for (crank,) in program])
    assert np.all(np.abs(rockers) <= bound + 1e-9)
