"""MJCF: equality constraints as loop closures, actuators from <actuator>; the 5-bar's MJCF twin is its URDF.

tests/models/5bar_linkage.xml was written from the Gepetto folder's robot.urdf
(the same body placements and hinge axes) with the folder's 6d closure as a
``<weld>`` and its motors as ``<motor>`` actuators.  Two independent readers
(the URDF + robot.yaml loader, Pinocchio's MJCF parser) must give the same
mechanism, the same Jacobians and the same calibration.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.derivatives import closable, observation_jacobian
from mc_pin.description import read
from mc_pin.estimation import estimate
from mc_pin.exceptions import MalformedXMLError
from mc_pin.parameters import ParameterSet
from mc_pin.simulation import parameter_errors, simulate, workspace

from conftest import FIVEBAR, REPO

MJCF = REPO / "tests" / "models" / "5bar_linkage.xml"


@pytest.fixture(scope="module")
def twins():
    return mc_pin.load(FIVEBAR, tool="effector"), mc_pin.load(MJCF, tool="effector")


def _readings(mech, count: int, seed: int) -> np.ndarray:
    space = workspace(mech)
    return np.array([mech.actuator_values(mech.configuration_from_actuators(a)) for a in space.sample(np.random.default_rng(seed), count)])


def test_the_mjcf_twin_is_the_same_mechanism(twins) -> None:
    urdf, mjcf = twins
    assert [(c.kind, c.name) for c in mjcf.closures] == [(c.kind, c.name) for c in urdf.closures] == [("6d", "loop1")]
    for kind in ("arm", "actuated", "passive"):
        assert [j.name for j in getattr(mjcf, kind)] == [j.name for j in getattr(urdf, kind)]
    assert (mjcf.mobility, mjcf.independent) == (urdf.mobility, urdf.independent) == (2, True)
    for a_v in _readings(urdf, 5, 0):
        expected, got = urdf.tool_pose_at(urdf.configuration_from_actuators(a_v)), mjcf.tool_pose_at(mjcf.configuration_from_actuators(a_v))
        assert np.abs(expected.homogeneous - got.homogeneous).max() < 1e-12


def test_the_mjcf_twin_has_the_same_jacobians(twins) -> None:
    urdf, mjcf = twins
    p_urdf, p_mjcf = ParameterSet(urdf), ParameterSet(mjcf)
    common = [n for n in p_urdf.names if n in p_mjcf.names]
    assert len(common) >= 0.9 * len(p_urdf.names)
    readings = _readings(urdf, 4, 1)
    j_urdf = observation_jacobian(urdf, p_urdf, readings)[:, [p_urdf.names.index(n) for n in common]]
    j_mjcf = observation_jacobian(mjcf, p_mjcf, readings)[:, [p_mjcf.names.index(n) for n in common]]
    assert np.abs(j_urdf - j_mjcf).max() < 1e-9 * np.abs(j_urdf).max()


def test_the_mjcf_twin_calibrates_as_its_urdf(twins) -> None:
    """Data simulated on a perturbed URDF: both models fit them below 1 um and predict the same tool poses."""
    urdf, mjcf = twins
    params, _ = closable(ParameterSet(urdf))
    rng = np.random.default_rng(2)
    actual = params.apply(parameter_errors(params, rng))
    data = simulate(urdf, actual, workspace(urdf), 30, rng).measurements([j.name for j in urdf.actuated], False)
    fits = [estimate(mech, closable(ParameterSet(mech))[0], data, select="all") for mech in (urdf, mjcf)]
    for fit in fits:
        assert fit.converged and fit.rms_position_after < 1e-6 < fit.rms_position_before
    fresh = _readings(urdf, 5, 3)
    for a_v in fresh:
        a, b = (f.mechanism.tool_pose_from_readings(a_v - f.mechanism.offsets) for f in fits)
        assert np.linalg.norm(a.translation - b.translation) < 1e-6


def test_connect_is_a_3d_closure(tmp_path) -> None:
    text = MJCF.read_text().replace(
        '<weld name="loop1" body1="sphere" body2="sphere_2" relpose="0 0 0 1 0 0 0"/>',
        '<connect name="pin" body1="sphere" body2="sphere_2" anchor="0 0 0"/>',
    )
    path = tmp_path / "connect.xml"
    path.write_text(text)
    description = read(path)
    assert [(c.kind, c.name, c.link1, c.link2) for c in description.closures] == [("3d", "pin", "sphere", "sphere_2")]


def test_an_actuator_on_an_unknown_joint_is_refused(tmp_path) -> None:
    path = tmp_path / "bad.xml"
    path.write_text(MJCF.read_text().replace('joint="mot2"', 'joint="no_such_joint"'))
    with pytest.raises(MalformedXMLError) as caught:
        mc_pin.load(path, tool="effector")
    assert "no_such_joint" in str(caught.value) and "motor2" in str(caught.value)


CASSIE = REPO / "tests" / "models" / "cassie_menagerie.xml"


def test_mujoco_menageries_cassie_loads_with_its_springs_rigid() -> None:
    """Menagerie's Cassie (connect constraints, ball joints, springs, a free joint, joints named as their bodies):
    each leg's springs (stiffness, no actuator) are rigid, its two loops close, its 5 motors move the foot."""
    mech = mc_pin.load(CASSIE, tool="left-foot")
    assert {"left-shin", "left-heel-spring"} <= {n for n, k in mech.description.rebuilt.items() if k == "fixed"}
    assert mech.description.rebuilt["left-achilles-rod"] == "spherical"
    assert [j.name for j in mech.actuated] == ["left-hip-roll", "left-hip-yaw", "left-hip-pitch", "left-knee", "left-foot"]
    assert mech.mobility == 5 and len(mech.closures) == 2
    assert np.abs(mech.system.residual(mech.q_home)).max() < 1e-12
    # The link and the joint of one name (a body and its joint) keep their names through the springs' reduction.
    assert mech.model.existFrame("left-knee", pin.BODY) and mech.model.existJointName("left-knee")

