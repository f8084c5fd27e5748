"""The maps g, g^-1 and f of a Mechanism, checked against independent computations.

- g(g^-1(j_v)) = j_v over the paper's workspace (batch API, warm starts);
- g^-1 against leg lengths and f against the tool point computed in plain
  numpy from MultiCraft's nominal geometry, written out here (not from the model);
- sanity figures of the nominal design (leg-length ranges, conditioning of dg^-1/dj_v);
- dg^-1/dj_v (analytic, from the closure Jacobian) against central
  differences of g^-1, and dg/da_v against central differences of g;
- the 5-bar linkage: g^-1(g(a_v)) = a_v in a box of motor angles;
- the kinematic errors: NotIndependentError, ConvergenceError, limits.
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.exceptions import (
    ActuatorLimitError,
    ConvergenceError,
    KinematicsError,
    NotIndependentError,
    WorkspaceError,
)

from conftest import L_MAX, L_MIN, THETA_MAX, paper_poses, write

LEG_NAMES = [f"leg{i}_length" for i in range(1, 6)]

# --- the nominal geometry in plain numpy ----------------------------------------

BASE_RADIUS, TUBE_RADIUS, TUBE_DROP = 0.50, 0.12, 0.10
WRIST_RADIUS, WRIST_DROP, TOOL_BASE_RADIUS = 0.20, 0.40, 0.15
TOOL_LENGTH = 0.10
BASE_AZIMUTHS, WRIST_AZIMUTHS = (90.0, 210.0, 330.0), (90.0, 0.0)


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def radial(radius: float, azimuth_deg: float, z: float = 0.0) -> np.ndarray:
    a = np.radians(azimuth_deg)
    return np.array([radius * np.cos(a), radius * np.sin(a), z])


def reference_kinematics(j_v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leg lengths 1-5, tool point and tool z axis from the nominal geometry, in numpy.

    Tube axes R_tube = Rx(theta1) Ry(theta2), upper U centre u = l R_tube e_z,
    tool-base axes R_tube Rx(theta4) Ry(theta5); tube and tool-base axes
    coincide with the world axes at j_v = 0, azimuths are measured in them.
    theta6 (about the tool z) moves neither the legs nor the tool point.
    """
    theta1, theta2, length, theta4, theta5 = j_v[:5]
    tube = rot_x(theta1) @ rot_y(theta2)
    upper = length * tube[:, 2]
    tool_base = tube @ rot_x(theta4) @ rot_y(theta5)
    legs = []
    for azimuth in BASE_AZIMUTHS:
        proximal = radial(BASE_RADIUS, azimuth)
        distal = upper + tube @ radial(TUBE_RADIUS, azimuth, -TUBE_DROP)
        legs.append(np.linalg.norm(distal - proximal))
    for azimuth in WRIST_AZIMUTHS:
        proximal = upper + tube @ radial(WRIST_RADIUS, azimuth, -WRIST_DROP)
        distal = upper + tool_base @ radial(TOOL_BASE_RADIUS, azimuth)
        legs.append(np.linalg.norm(distal - proximal))
    return np.array(legs), upper + TOOL_LENGTH * tool_base[:, 2], tool_base[:, 2]


def leg_columns(mech) -> list[int]:
    """Columns of a_v holding legs 1..5."""
    names = [j.name for j in mech.actuated]
    return [names.index(name) for name in LEG_NAMES]


def workspace_grid() -> np.ndarray:
    """Corners, edge middles and centre of the paper's workspace (3^5 poses)."""
    thetas, lengths = (-THETA_MAX, 0.0, THETA_MAX), (L_MIN, 0.5 * (L_MIN + L_MAX), L_MAX)
    return np.array(list(itertools.product(thetas, thetas, lengths, thetas, thetas)))


def central_differences(function, x: np.ndarray, h: float) -> np.ndarray:
    columns = []
    for k in range(x.size):
        step = np.zeros(x.size)
        step[k] = h
        columns.append((function(x + step) - function(x - step)) / (2 * h))
    return np.column_stack(columns)


# --- g and g^-1 on MultiCraft ------------------------------------------------------


@pytest.mark.parametrize("wrist_rotation", [False, True], ids=["n5", "n6_wrist_rotation"])
def test_round_trip_over_the_paper_workspace(request, wrist_rotation) -> None:
    """g(g^-1(j_v)) = j_v to 1e-10 at 1000 random poses, batch API with warm starts."""
    mech = request.getfixturevalue("multicraft6" if wrist_rotation else "multicraft")
    poses = paper_poses(1000, seed=20 + wrist_rotation, wrist_rotation=wrist_rotation)
    actuators = mech.actuators_from_joints(poses)
    assert not actuators.errors
    np.testing.assert_array_equal(actuators.index, np.arange(len(poses)))
    joints = mech.joints_from_actuators(actuators.values)
    assert not joints.errors
    assert np.abs(joints.values - poses).max() < 1e-10
    if wrist_rotation:  # theta6 is actuated directly: its actuator value is the joint value
        column = [j.name for j in mech.actuated].index("arm_theta6")
        np.testing.assert_array_equal(actuators.values[:, column], poses[:, 5])
    # Every returned configuration is assembled and carries its pose.
    for q, j_v, a_v in zip(joints.configurations[::50], poses[::50], actuators.values[::50]):
        assert np.abs(mech.system.residual(q)).max() < 1e-12
        np.testing.assert_allclose(mech.actuator_values(q), a_v, atol=1e-14)
        np.testing.assert_allclose(mech.arm_values(q), j_v, atol=1e-10)


def test_batch_and_single_solves_agree(multicraft) -> None:
    """Warm starts change the path of the solver, not its answer."""
    poses = paper_poses(40, seed=3)
    batch = multicraft.actuators_from_joints(poses)
    single = np.array([multicraft.actuators_from_joints(j_v) for j_v in poses])
    assert np.abs(batch.values - single).max() < 1e-11
    batch_g = multicraft.joints_from_actuators(single)
    single_g = np.array([multicraft.joints_from_actuators(a_v) for a_v in single])
    assert np.abs(batch_g.values - single_g).max() < 1e-10


def test_a_far_guess_gives_the_same_answer(multicraft) -> None:
    """A warm start from the opposite corner of the workspace still finds the pose."""
    near, far = np.array([0.7, 0.7, 1.35, 0.7, 0.7]), np.array([-0.7, -0.7, 0.85, -0.7, -0.7])
    q_far = multicraft.configuration_from_joints(far)
    cold = multicraft.actuators_from_joints(near)
    np.testing.assert_allclose(multicraft.actuators_from_joints(near, guess=q_far), cold, atol=1e-12)
    np.testing.assert_allclose(multicraft.joints_from_actuators(cold, guess=q_far), near, atol=1e-10)
    np.testing.assert_allclose(multicraft.joints_from_actuators(cold, guess=far), near, atol=1e-10)


@pytest.mark.parametrize("wrist_rotation", [False, True], ids=["n5", "n6_wrist_rotation"])
def test_leg_lengths_and_tool_point_match_the_design_geometry(request, wrist_rotation) -> None:
    """g^-1 = distances between joint centres, f = tool point, both computed in numpy from the nominal geometry."""
    mech = request.getfixturevalue("multicraft6" if wrist_rotation else "multicraft")
    poses = np.vstack([paper_poses(200, seed=30 + wrist_rotation, wrist_rotation=wrist_rotation)])
    grid = workspace_grid()[::7]
    if wrist_rotation:
        grid = np.column_stack([grid, np.linspace(-np.pi, np.pi, len(grid))])
    poses = np.vstack([poses, grid, np.r_[0.0, 0.0, 1.1, 0.0, 0.0, 0.0][: mech.n_arm]])
    actuators = mech.actuators_from_joints(poses)
    assert not actuators.errors
    columns = leg_columns(mech)
    for j_v, a_v in zip(poses, actuators.values):
        legs, tool_point, tool_z = reference_kinematics(j_v)
        np.testing.assert_allclose(a_v[columns], legs, atol=1e-10, rtol=0)
        pose = mech.tool_pose(j_v)
        np.testing.assert_allclose(pose.translation, tool_point, atol=1e-12, rtol=0)
        np.testing.assert_allclose(pose.rotation[:, 2], tool_z, atol=1e-12, rtol=0)


def test_home_pose_points_the_tool_up(multicraft) -> None:
    """At j_v = (0, 0, l, 0, 0) the tube is vertical and the tool axes are the world axes."""
    pose = multicraft.tool_pose(np.array([0.0, 0.0, 1.1, 0.0, 0.0]))
    np.testing.assert_allclose(pose.translation, [0.0, 0.0, 1.2], atol=1e-14)
    np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-14)


def test_sanity_figures_of_the_design(multicraft) -> None:
    """Leg ranges 0.30-1.74 m and 0.31-0.51 m; cond of the base 3x3 and wrist 2x2 blocks of
    dg^-1/dj_v at most about 8.5 and 7.5 (central differences of g^-1, SI units); the analytic
    dg^-1/dj_v from the closure Jacobian agrees with the differences."""
    mech = multicraft
    poses = np.vstack([workspace_grid(), paper_poses(150, seed=4)])
    result = mech.actuators_from_joints(poses)
    assert not result.errors
    legs = result.values[:, leg_columns(mech)]
    base, wrist = legs[:, :3], legs[:, 3:]
    assert 0.28 <= base.min() <= 0.32 and 1.72 <= base.max() <= 1.76
    assert 0.29 <= wrist.min() <= 0.33 and 0.49 <= wrist.max() <= 0.53
    columns = leg_columns(mech)
    worst_base = worst_wrist = worst_gap = 0.0
    for j_v, q in zip(poses, result.configurations):
        numeric = central_differences(lambda x, q=q: mech.actuators_from_joints(x, guess=q)[columns], j_v, 1e-5)
        worst_base = max(worst_base, np.linalg.cond(numeric[:3, :3]))
        worst_wrist = max(worst_wrist, np.linalg.cond(numeric[3:, 3:]))
        analytic = mech.inverse_jacobian(mech.system.residual_and_jacobian(q)[1])[columns]
        worst_gap = max(worst_gap, np.abs(analytic - numeric).max())
    assert worst_base <= 8.5
    assert worst_wrist <= 7.5
    assert worst_base > 4.0 and worst_wrist > 4.0  # the bounds are not vacuous
    assert worst_gap < 1e-6


def test_dg_da_is_the_inverse_of_dginv_dj(multicraft6) -> None:
    """Eq. 8: dg/da_v = [dg^-1/dj_v]^-1, with dg/da_v by central differences of g (n = 6: unit theta6 row)."""
    mech = multicraft6
    for j_v in paper_poses(5, seed=5, wrist_rotation=True):
        q = mech.configuration_from_joints(j_v)
        dginv = mech.inverse_jacobian(mech.system.residual_and_jacobian(q)[1])
        theta6 = [j.name for j in mech.actuated].index("arm_theta6")
        np.testing.assert_array_equal(dginv[theta6], np.eye(6)[5])
        numeric = central_differences(lambda a, q=q: mech.joints_from_actuators(a, guess=q), mech.actuator_values(q), 1e-6)
        np.testing.assert_allclose(numeric @ dginv, np.eye(6), atol=1e-6)


# --- the 5-bar ---------------------------------------------------------------------

#: Box of motor angles, relative to the actuator values at the assembled home,
#: where g^-1(g(a_v)) = a_v (found by scanning a 0.1 rad grid over +-1.2 rad and
#: checked on 2000 random points).  Home itself (free1 = -0.17, free2 = 0.20 rad)
#: lies close to the stretched-leg singularities free1 = 0 and free2 = 0, where
#: g^-1 has two branches (elbow left or right) and g can move from one to the
#: other: round trips near home switch branch.  In the box g keeps the home
#: branch with both elbows well bent (free1 in [-1.72, -0.62] rad, free2 in
#: [0.40, 1.80] rad), and beyond mot1 + 0.7 and mot2 - 1.0 the loop stops closing.
FIVEBAR_BOX = (np.array([0.3, -0.8]), np.array([0.6, 0.0]))


def fivebar_box_points(fivebar, count: int, seed: int) -> np.ndarray:
    home = fivebar.actuator_values(fivebar.q_home)
    low, high = home + FIVEBAR_BOX[0], home + FIVEBAR_BOX[1]
    corners = np.array(list(itertools.product(*zip(low, high))))
    rng = np.random.default_rng(seed)
    return np.vstack([corners, rng.uniform(low, high, (count, 2))])


def test_fivebar_round_trip_in_the_box(fivebar) -> None:
    motors = fivebar_box_points(fivebar, 150, seed=6)
    joints = fivebar.joints_from_actuators(motors)
    assert not joints.errors
    back = fivebar.actuators_from_joints(joints.values)
    assert not back.errors
    assert np.abs(back.values - motors).max() < 1e-10
    model, data = fivebar.model, fivebar.model.createData()
    free1, free2 = fivebar.joints["free1"].idx_q, fivebar.joints["free2"].idx_q
    for q in joints.configurations:
        # Assembled (frames coincide, by plain forward kinematics) and on the home branch.
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        a = data.oMf[model.getFrameId("closedloop1_A")]
        b = data.oMf[model.getFrameId("closedloop1_B")]
        assert a.isApprox(b, 1e-10)
        assert q[free1] < -0.3 and q[free2] > 0.3
    # Single calls agree with the batch.
    for a_v, j_v in zip(motors[:10], joints.values[:10]):
        np.testing.assert_allclose(fivebar.joints_from_actuators(a_v), j_v, atol=1e-10)


def test_fivebar_derivatives(fivebar) -> None:
    """Analytic dg^-1/dj_v against central differences of g^-1 (rank-deficient 6d loop: least squares)."""
    for a_v in fivebar_box_points(fivebar, 4, seed=7)[::2]:
        q = fivebar.configuration_from_actuators(a_v)
        j_v = fivebar.arm_values(q)
        numeric = central_differences(lambda x, q=q: fivebar.actuators_from_joints(x, guess=q), j_v, 1e-6)
        analytic = fivebar.inverse_jacobian(fivebar.system.residual_and_jacobian(q)[1])
        np.testing.assert_allclose(analytic, numeric, atol=1e-6)
        np.testing.assert_array_equal(analytic[1], [1.0, 0.0])  # mot2 is an arm joint


# --- errors --------------------------------------------------------------------------

#: A planar 3R arm (j1, j2, j3 to the tool) whose elbow at the end of link 2 is
#: held by a passive one-link leg (p1): j1 and j3 actuated.  The actuators fix
#: every arm joint, but the loop ties j1 and j2, so arm values are not
#: independent coordinates and g^-1 is undefined.
PLANAR_3R = """<robot name="planar_3r_2m">
  <link name="base"/><link name="link1"/><link name="link2"/><link name="link3"/><link name="tool"/><link name="leg"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="tool_mount" type="fixed"><parent link="link3"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
  <joint name="p1" type="revolute"><parent link="base"/><child link="leg"/>
    <origin xyz="1.0 0.5 0" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <transmission name="t1"><joint name="j1"/></transmission>
  <transmission name="t3"><joint name="j3"/></transmission>
  <loop_closure name="elbow" type="3d">
    <frame1 link="leg" xyz="0.5 0 0"/><frame2 link="link3"/>
  </loop_closure>
</robot>"""


def test_g_inverse_needs_independent_arm_joints(tmp_path) -> None:
    path = write(tmp_path, PLANAR_3R)
    mech = mc_pin.load(path)
    assert [j.name for j in mech.arm] == ["j1", "j2", "j3"]
    assert mech.mobility == 2 and not mech.independent
    # g works: the elbow (end of link 2) lies on the leg's circle, radius 0.5 about (1.0, 0.5).
    j_v = mech.joints_from_actuators(np.array([0.2, 0.3]))
    assert j_v[0] == 0.2 and j_v[2] == 0.3
    elbow = 0.5 * np.array([np.cos(j_v[0]), np.sin(j_v[0])]) + 0.5 * np.array([np.cos(j_v[0] + j_v[1]), np.sin(j_v[0] + j_v[1])])
    assert np.linalg.norm(elbow - [1.0, 0.5]) == pytest.approx(0.5, abs=1e-12)
    with pytest.raises(NotIndependentError) as caught:
        mech.actuators_from_joints(j_v)
    assert "arm joints" in str(caught.value)
    assert str(path) in str(caught.value)
    with pytest.raises(NotIndependentError):
        mech.actuators_from_joints(np.array([j_v, j_v]))


UNREACHABLE = np.array([0.26, 1.84, 1.84, 0.40, 0.40])  # leg 1 short, legs 2-3 long: the tube cannot be placed


def test_unreachable_actuators_raise_a_convergence_error(multicraft) -> None:
    limits = multicraft.actuator_ranges()
    assert np.all((limits[:, 0] < UNREACHABLE) & (UNREACHABLE < limits[:, 1]))  # each value within its limits
    with pytest.raises(ConvergenceError) as caught:
        multicraft.joints_from_actuators(UNREACHABLE)
    error = caught.value
    assert error.residual > 1e-3 and error.iterations >= 1
    assert f"residual {error.residual:.3g}" in str(error) and f"{error.iterations} iterations" in str(error)


def test_batch_skips_or_raises_on_failures(multicraft) -> None:
    good = multicraft.actuators_from_joints(paper_poses(4, seed=8)).values
    inputs = np.vstack([good[:2], UNREACHABLE, good[2:]])
    result = multicraft.joints_from_actuators(inputs, on_error="skip")
    assert list(result.errors) == [2] and isinstance(result.errors[2], ConvergenceError)
    assert "pose 2" in str(result.errors[2])
    np.testing.assert_array_equal(result.index, [0, 1, 3, 4])
    assert result.values.shape == (4, 5) and result.configurations.shape == (4, multicraft.model.nq)
    with pytest.raises(ConvergenceError):
        multicraft.joints_from_actuators(inputs)


def test_inputs_outside_the_limits(multicraft) -> None:
    with pytest.raises(WorkspaceError) as caught:
        multicraft.actuators_from_joints(np.array([1.2, 0.0, 1.1, 0.0, 0.0]))
    assert "arm_theta1" in str(caught.value)
    with pytest.raises(ActuatorLimitError) as caught:
        multicraft.joints_from_actuators(np.array([1.0, 1.0, 1.0, 0.4, 0.9]))
    assert "leg5_length" in str(caught.value)
    with pytest.raises(KinematicsError):
        multicraft.actuators_from_joints(np.array([0.0, np.nan, 1.1, 0.0, 0.0]))
    with pytest.raises(KinematicsError):
        multicraft.actuators_from_joints(np.array([0.0, 0.0, 1.1]))


def test_revolute_solutions_are_kept_within_their_range(multicraft) -> None:
    """A solve from a guess with every leg angle one turn away still returns in-range angles."""
    j_v = np.array([0.4, -0.3, 1.0, 0.2, -0.5])
    expected = multicraft.configuration_from_joints(j_v)
    guess = expected.copy()
    for joint in multicraft.passive:
        guess[joint.idx_q] += 2 * np.pi
    q = multicraft.configuration_from_joints(j_v, guess=guess)
    np.testing.assert_allclose(q, expected, atol=1e-10)
