"""Every mechanism, the same pipeline: Jacobians agree, noise-free calibration removes the error.

The 5-bar, a hexapod on a virtual 3P3R arm, a Tricept-like arm, and serial arms
from example-robot-data (UR5, UR10, Panda).  Simulated with the paper's
protocol, noise-free, all identifiable parameters, ``lm``; validated by the
section 5.2 test on fresh poses.
"""

from __future__ import annotations

import numpy as np
import pytest

from mc_pin.derivatives import closable, observation_jacobian
from mc_pin.estimation import estimate
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot
from mc_pin.simulation import TEST_CONDITION, parameter_errors, reachable_poses, simulate, workspace
from mc_pin.validation import validate

FIVE_BAR = "tests/models/5bar_linkage"
#: The 5-bar's joints have no limits: a reachable box around its home pose.
FIVE_BAR_RANGES = {"mot2": (-0.2, 0.3), "free2": (0.0, 0.4)}

CASES = {
    # name: (model, tool, ranges, exact groups, poses)
    # A planar linkage reaches only its plane: out-of-plane base and tool
    # errors cannot be compensated by any controller, so they stay exact.
    "5bar": (FIVE_BAR, "effector", FIVE_BAR_RANGES, ("base", "tool"), 30),
    "hexapod": ("hexapod", None, None, (), 30),
    "tricept": ("tricept", None, None, (), 30),
    "ur5": ("ur5", None, None, (), 25),
    "ur10": ("ur10", None, None, (), 25),
    "panda": ("panda", None, None, (), 25),
}


@pytest.mark.parametrize("case", list(CASES))
def test_noise_free_calibration_removes_the_error(case):
    model, tool, ranges, exact, poses = CASES[case]
    nominal = load_robot(model, tool)
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(7)
    actual = params.apply(parameter_errors(params, rng, exact=exact))
    data = simulate(nominal, actual, workspace(nominal, ranges), poses, rng).measurements(
        [j.name for j in nominal.actuated], position_only=False
    )
    result = estimate(nominal, params, data, "lm")
    assert result.converged
    program, _ = reachable_poses(nominal, workspace(nominal, ranges, margin=0.05), rng, 10, TEST_CONDITION)
    check = validate(nominal, result.mechanism, actual, program)
    assert np.mean(check.before) > 1e-5  # the errors were real
    assert check.reduction_percent > 99.9, check.summary()


@pytest.mark.parametrize("case", ["5bar", "hexapod", "tricept"])
def test_jacobian_methods_agree(case):
    model, tool, ranges, _, _ = CASES[case]
    mech = load_robot(model, tool)
    params, _ = closable(ParameterSet(mech))
    _, readings = reachable_poses(mech, workspace(mech, ranges), np.random.default_rng(3), 2)
    reference = observation_jacobian(mech, params, readings, "pinocchio")
    scale = np.abs(reference).max()
    for method, tolerance in (("paper", 1e-9), ("autodiff", 1e-9), ("finite_diff", 1e-6)):
        other = observation_jacobian(mech, params, readings, method)
        assert np.abs(other - reference).max() / scale < tolerance, method


def test_hexapod_arm_joints_are_the_platform_pose():
    """g^-1 is the classical inverse kinematics: leg lengths are distances between joint centres."""
    mech = load_robot("hexapod")
    pose = np.array([0.03, -0.02, 0.62, 0.05, -0.04, 0.1])
    q = mech.configuration_from_joints(pose)
    data = mech.model.createData()
    import pinocchio as pin

    pin.forwardKinematics(mech.model, data, q)
    for closure, joint in zip(mech.closures, mech.actuated):
        distal = (data.oMi[closure.joint2] * closure.frame2_to_joint2).translation
        proximal = data.oMi[mech.model.getJointId(joint.name.replace("_length", "_u1"))].translation
        assert abs(np.linalg.norm(distal - proximal) - q[joint.idx_q]) < 1e-12
    assert np.allclose(mech.joints_from_actuators(mech.actuator_values(q)), pose, atol=1e-10)
