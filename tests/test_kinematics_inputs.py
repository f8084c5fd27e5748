"""Public kinematics functions given NaN or infinity raise NonFiniteInputError (never
return NaN); f and f^-1 say, on request, when their answer leaves the joint limits."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mc_pin.derivatives import closable, observation_jacobian
from mc_pin.exceptions import NonFiniteInputError, WorkspaceError
from mc_pin.parameters import ParameterSet

J_V = np.array([0.3, -0.2, 1.0, 0.4, -0.3])


def calls(mech):
    """(name, function of one array argument, a good argument) for each public function."""
    a_v = mech.actuators_from_joints(J_V)
    q = mech.configuration_from_joints(J_V)
    params, _ = closable(ParameterSet(mech))
    return [
        ("tool_pose", mech.tool_pose, J_V),
        ("tool_pose_at", mech.tool_pose_at, q),
        ("tool_jacobian_at", mech.tool_jacobian_at, q),
        ("actuators_from_joints", mech.actuators_from_joints, J_V),
        ("actuators_from_joints batch", mech.actuators_from_joints, np.vstack([J_V, J_V])),
        ("configuration_from_joints", mech.configuration_from_joints, J_V),
        ("joints_from_actuators", mech.joints_from_actuators, a_v),
        ("configuration_from_actuators", mech.configuration_from_actuators, a_v),
        ("assemble", mech.assemble, a_v),
        ("joints_from_tool_pose", lambda x: mech.joints_from_tool_pose(pin.SE3(np.eye(3), x[:3])), np.array([0.0, 0.0, 1.1])),
        ("observation_jacobian", lambda x: observation_jacobian(mech, params, x, "pinocchio"), a_v - mech.offsets),
    ]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("index", range(11))
def test_every_kinematics_function_refuses_non_finite_input(multicraft, index, bad) -> None:
    name, function, good = calls(multicraft)[index]
    function(good)  # the good argument works
    broken = np.array(good, dtype=float)
    broken.flat[broken.size // 2] = bad
    with pytest.raises(NonFiniteInputError, match="NaN or infinite"):
        function(broken)


def test_f_and_f_inverse_say_when_the_answer_leaves_the_limits(multicraft) -> None:
    beyond = np.array([0.95, 0.0, 1.1, 0.0, 0.0])  # theta1 past its 50 deg limit
    tool = multicraft.tool_pose(beyond)  # f is defined anywhere
    with pytest.raises(WorkspaceError, match="arm_theta1"):
        multicraft.tool_pose(beyond, within_limits=True)
    j_v, residual = multicraft.joints_from_tool_pose(tool, guess=beyond)
    assert residual < 1e-9 and np.abs(j_v[[0, 1, 3, 4]]).max() > np.radians(50)  # an answer beyond the limits
    with pytest.raises(WorkspaceError, match="beyond their limits"):
        multicraft.joints_from_tool_pose(tool, guess=beyond, within_limits=True)
    inside = multicraft.tool_pose(J_V, within_limits=True)
    j_in, _ = multicraft.joints_from_tool_pose(inside, within_limits=True)
    assert np.allclose(multicraft.tool_pose(j_in).translation, inside.translation, atol=1e-9)
