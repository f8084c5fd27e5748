"""Encoder readings of revolute actuators are angles: a whole turn more or less is the same placement.

Pinocchio's revolute joints are 2 pi periodic.  Readings an encoder reports
in (-pi, pi] and the same readings some turns away (what g's Newton may land
on when a mechanism is assembled: Gepetto's Cassie-like leg assembles its
ankle motor at -6.39 rad) must give the same configurations, the same fit
and the same calibration; ``simulate`` writes readings as an encoder reports
them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.derivatives import closable
from mc_pin.description import parse
from mc_pin.estimation import estimate
from mc_pin.parameters import ParameterSet
from mc_pin.simulation import parameter_errors, simulate, workspace

from conftest import REPO


@pytest.fixture(scope="module")
def cassie():
    return mc_pin.load(REPO / "tests" / "models" / "cassie_like", tool="foot")


@pytest.fixture(scope="module")
def cassie_data(cassie):
    """Noise-free data of a perturbed Cassie-like leg (the seed of the loop-fit test), and its parameters."""
    params, _ = closable(ParameterSet(cassie))
    rng = np.random.default_rng(3)
    actual = params.apply(parameter_errors(params, rng))
    data = simulate(cassie, actual, workspace(cassie), 35, rng).measurements([j.name for j in cassie.actuated], False)
    return params, data


def _turned(readings: np.ndarray, seed: int) -> np.ndarray:
    """The readings with a random number of whole turns (-8 to 8) added to every entry."""
    return readings + 2.0 * np.pi * np.random.default_rng(seed).integers(-8, 9, readings.shape)


def test_the_assembled_leg_has_an_actuator_some_turns_away(cassie) -> None:
    """The premise: home's motor angles are not all in (-pi, pi], so starts from home meet wrapped readings."""
    assert np.abs(cassie.actuator_values(cassie.q_home)).max() > np.pi


def test_simulated_readings_are_what_an_encoder_reports(cassie, cassie_data) -> None:
    """Every simulated reading of an unlimited revolute actuator in (-pi, pi], and each one the actual pose's."""
    _, data = cassie_data
    assert np.all((data.readings > -np.pi) & (data.readings <= np.pi))
    # a turn away from home's ankle angle: the readings were drawn around -6.39 rad and written wrapped
    home = cassie.actuator_values(cassie.q_home)
    assert np.any(np.abs(data.readings - home).max(axis=0) > np.pi)


def test_g_is_periodic_in_revolute_readings(cassie, cassie_data) -> None:
    """g at readings some turns away puts the tool where it is at the wrapped readings (every pose from home)."""
    _, data = cassie_data
    wrapped = cassie.configurations_from_readings(data.readings)
    turned = cassie.configurations_from_readings(_turned(data.readings, 1))
    for a, b in zip(wrapped, turned):
        assert np.abs(cassie.tool_pose_at(a).homogeneous - cassie.tool_pose_at(b).homogeneous).max() < 1e-9


def test_the_calibration_does_not_depend_on_the_readings_turns(cassie, cassie_data) -> None:
    """The same poses with readings whole turns apart: the same converged fit, the same estimates."""
    params, data = cassie_data
    turned = replace(data, readings=_turned(data.readings, 2))
    first, second = (estimate(cassie, params, d, select="all", structural=None) for d in (data, turned))
    assert first.converged and second.converged and first.rms_position_after < 1e-6
    assert second.rms_position_after < 1e-6
    assert first.params.names == second.params.names
    assert np.abs(first.values - second.values).max() < 1e-7


_ROCKER = """<robot name="rocker">
  <link name="ground"/><link name="arm"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="ground"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/></joint>
  <joint name="tool_frame" type="fixed"><parent link="arm"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
</robot>"""


def test_encoder_readings_take_whole_turns_off() -> None:
    """Within the limits where a turn fits there; in (-pi, pi] without limits; else unchanged."""
    limited = mc_pin.Mechanism(parse(_ROCKER.format(lower=2.5, upper=4.0), "rocker.urdf"), tool="tool")
    assert limited.encoder_readings(np.array([3.0 - 2 * np.pi]))[0] == pytest.approx(3.0)
    assert limited.encoder_readings(np.array([1.0]))[0] == 1.0  # no turn brings it inside: left for the limit check
    free = mc_pin.Mechanism(parse(_ROCKER.replace('lower="{lower}" upper="{upper}" ', ""), "rocker.urdf"), tool="tool")
    for angle in (3.0 + 4 * np.pi, -3.0 - 6 * np.pi, np.pi, -np.pi):
        reading = free.encoder_readings(np.array([angle]))[0]
        assert -np.pi < reading <= np.pi
        assert np.allclose(pin.exp3(np.array([0, 0, reading])), pin.exp3(np.array([0, 0, angle])))
