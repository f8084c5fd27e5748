"""The fit on loop robots written by others: exact rotation derivatives, errors attributed, rank tests.

Each test compares two computations (an analytic Jacobian with central
differences of the same residual) or checks the specific error and message.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.derivatives import closable
from mc_pin.estimation import Problem, estimate
from mc_pin.exceptions import EstimationError, IdentifiabilityError
from mc_pin.identification import RANK_TOLERANCE, check_coverage, identify, reference_tolerance
from mc_pin.measurements import Measurements
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot
from mc_pin.simulation import parameter_errors, simulate, workspace

from conftest import FIVEBAR, REPO


def _measurements(mech, poses: list[pin.SE3], readings: np.ndarray) -> Measurements:
    quaternions = np.array([np.roll(pin.Quaternion(p.rotation).normalized().coeffs(), 1) for p in poses])
    return Measurements(
        "synthetic", [f"p{k}" for k in range(len(poses))], readings, np.array([p.translation for p in poses]), quaternions,
        actuated=[j.name for j in mech.actuated],
    )


def test_fit_jacobian_is_the_derivative_of_its_residual_far_from_the_measurement() -> None:
    """Measured rotations 0.3 rad away: the rotation rows need Jlog3(M) M^T, not the identity."""
    ur5 = load_robot("ur5")
    params = ParameterSet(ur5).select("base.*", "tool.*", "*.offset")
    readings = np.random.default_rng(1).uniform(-1.0, 1.0, (4, 6))
    measured = [ur5.tool_pose(r) * pin.SE3(pin.exp3(np.array([0.2, -0.3, 0.1])), np.array([0.01, 0.0, -0.02])) for r in readings]
    problem = Problem(ur5, params, _measurements(ur5, measured, readings))
    delta = np.random.default_rng(2).normal(0.0, 1e-3, len(params))
    jacobian = problem.evaluate(params, delta).jacobian
    step = 1e-6
    for k in range(len(params)):
        shift = np.zeros(len(params))
        shift[k] = step
        plus = problem.evaluate(params, delta + shift, jacobian=False).weighted
        minus = problem.evaluate(params, delta - shift, jacobian=False).weighted
        assert np.abs((plus - minus) / (2 * step) - jacobian[:, k]).max() < 1e-6 * np.abs(jacobian).max(), params.names[k]


def test_inverse_tool_pose_jacobian_is_the_derivative_of_its_residual() -> None:
    ur5 = load_robot("ur5")
    target = ur5.tool_pose(np.array([0.3, -0.5, 0.8, 0.1, 0.4, -0.2])) * pin.SE3(pin.exp3(np.array([0.4, 0.2, -0.3])), np.zeros(3))
    q = ur5.with_arm(ur5.q_home, np.array([0.2, -0.4, 0.7, 0.2, 0.3, -0.1]))
    residual, jacobian = ur5.solver._pose_error(q, target, slice(0, 6))
    step = 1e-7
    for k in [j.idx_v for j in ur5.arm]:
        tangent = np.zeros(ur5.model.nv)
        tangent[k] = step
        plus = ur5.solver._pose_error(pin.integrate(ur5.model, q, tangent), target, slice(0, 6))[0]
        minus = ur5.solver._pose_error(pin.integrate(ur5.model, q, -tangent), target, slice(0, 6))[0]
        assert np.abs((plus - minus) / (2 * step) - jacobian[:, k]).max() < 1e-7


def test_a_trial_the_loops_cannot_absorb_is_the_fit_s_fault_not_the_file_s() -> None:
    """A step that breaks the 5-bar's loop: an infinite trial residual, or an error naming the values tried."""
    fivebar = mc_pin.load(FIVEBAR, tool="effector")
    params, _ = closable(ParameterSet(fivebar))
    readings = fivebar.actuator_values(fivebar.q_home)[None, :] - fivebar.offsets
    problem = Problem(fivebar, params, _measurements(fivebar, [fivebar.tool_pose_at(fivebar.q_home)], readings))
    huge = np.zeros(len(params))
    huge[params.names.index("mot2.x")] = 5.0  # one motor 5 m away: its leg cannot reach the other
    residual = problem.evaluate(params, huge, trial=True).weighted
    assert np.all(np.isinf(residual))
    with pytest.raises(EstimationError) as caught:
        problem.evaluate(params, huge)
    assert "parameter values tried by the fit" in str(caught.value) and "cannot be assembled" in str(caught.value)
    assert "robot.urdf: cannot assemble" not in str(caught.value)


def _matrix(third_column_share: float, poses: int = 40) -> np.ndarray:
    """Three columns; the third is the first plus an independent part of relative size ``third_column_share``."""
    rng = np.random.default_rng(5)
    a, b, c = rng.normal(size=(3, 6 * poses))
    return np.column_stack([a, b, a + third_column_share * np.linalg.norm(a) * c / np.linalg.norm(c)]) * 1e-5


def _identification(third_column_share: float, poses: int = 40):
    return identify(_matrix(third_column_share, poses), ["a", "b", "c"], poses)  # the rank test ignores the matrix's scale


def test_coverage_check_tolerates_a_pivot_just_under_the_threshold() -> None:
    reference = _identification(1.0)
    assert len(reference.kept) == 3
    just_under = _identification(0.5 * RANK_TOLERANCE)
    assert len(just_under.kept) == 2
    check_coverage(just_under, reference, 40)  # the direction is there


def test_coverage_check_names_itself_and_the_missing_parameter() -> None:
    with pytest.raises(IdentifiabilityError) as caught:
        check_coverage(_identification(1e-12), _identification(1.0), 40)
    message = str(caught.value)
    assert "data-coverage check" in message and "rank 2" in message and "c" in message.split("poses:")[-1]


def test_the_data_are_cut_at_the_reference_rank_when_the_coverage_check_lets_a_direction_through() -> None:
    """A pivot under RANK_TOLERANCE but within the coverage slack: the data keep as many directions as the reference."""
    reference, weak = _identification(1.0), _identification(0.05 * RANK_TOLERANCE)
    tolerance = reference_tolerance(weak, reference)
    assert tolerance is not None and 0.01 * RANK_TOLERANCE < tolerance < RANK_TOLERANCE
    assert len(identify(_matrix(0.05 * RANK_TOLERANCE), ["a", "b", "c"], 40, tolerance=tolerance).kept) == 3
    assert reference_tolerance(reference, reference) is None  # the data already have the reference's rank
    assert reference_tolerance(_identification(1e-12), reference) is None  # no such direction: the check refuses them


def test_a_column_that_moves_the_tool_only_at_second_order_is_not_identified() -> None:
    """Independent of the others but 1e-8 of their size at the manufacturing tolerances: dropped, with its reason.

    Unit-norm scaling alone keeps it (its direction is new); judged at the
    parameters' tolerances it is dropped, unless an earlier identification
    kept it.
    """
    rng = np.random.default_rng(7)
    a, b, c = rng.normal(size=(3, 240))
    matrix = 1e3 * np.column_stack([a, b, 1e-8 * c])
    tolerances = np.array([1e-4, 1e-4, 1e-4])
    assert len(identify(matrix, ["a", "b", "c"], 40).kept) == 3
    judged = identify(matrix, ["a", "b", "c"], 40, tolerances=tolerances)
    assert judged.kept.tolist() == [0, 1] and "second order" in judged.dropped["c"]
    assert identify(matrix, ["a", "b", "c"], 40, tolerances=tolerances, keep=[2]).kept.tolist() == [0, 1, 2]
    # an angle of 1e-3 the size per unit is as strong as a length at 0.1 mm / 0.1 deg: kept
    angle = 1e3 * np.column_stack([a, b, 1e-4 / np.deg2rad(0.1) * c])
    assert len(identify(angle, ["a", "b", "c"], 40, tolerances=np.array([1e-4, 1e-4, np.deg2rad(0.1)])).kept) == 3


def test_lm_converges_noise_free_on_the_cassie_like_leg() -> None:
    """Gepetto's Cassie-like leg (5 motors, two 6d loops), --tool foot only: converged, below 1 um."""
    nominal = mc_pin.load(REPO / "tests" / "models" / "cassie_like", tool="foot")
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(3)
    actual = params.apply(parameter_errors(params, rng))
    data = simulate(nominal, actual, workspace(nominal), 35, rng).measurements([j.name for j in nominal.actuated], False)
    result = estimate(nominal, params, data)
    # the chosen level's own fit (base and tool kept before leg placements: 80 evaluations)
    assert result.converged and result.fit.evaluations <= 100
    assert result.rms_position_before > 1e-3 and result.rms_position_after < 1e-6


# --- validate and compensate when the loops constrain the arm ---------------------


@pytest.fixture(scope="module")
def cassie():
    return mc_pin.load(REPO / "tests" / "models" / "cassie_like", tool="foot")


def test_constrained_commands_reach_targets_of_the_true_model(cassie) -> None:
    """Commands solved with closures and actuators free: the robot they were solved on reaches the targets."""
    from mc_pin.compensation import commands_for_poses
    from mc_pin.simulation import TEST_CONDITION, reachable_poses

    assert not cassie.independent and cassie.n_actuated < 6
    params, _ = closable(ParameterSet(cassie))
    actual = params.apply(parameter_errors(params, np.random.default_rng(4)))
    _, readings = reachable_poses(cassie, workspace(cassie, margin=0.05), np.random.default_rng(5), 4, TEST_CONDITION)
    starts = [cassie.configuration_from_actuators(r + cassie.offsets) for r in readings]
    targets = [cassie.tool_pose_at(q) for q in starts]
    commands, residuals = commands_for_poses(actual, targets, guess=np.array(starts))
    for target, command, start in zip(targets, commands, starts):
        reached = actual.tool_pose_at(actual.configuration_from_actuators(command + actual.offsets, start))
        assert np.linalg.norm(reached.translation - target.translation) < 1e-8  # the position first (5 DOF)
    assert np.all(residuals < 1e-4)  # the rest: the orientation the leg cannot match, at 1e-3 m/rad


def test_conditioning_filter_uses_the_actuators_of_a_constrained_arm_and_names_itself(cassie) -> None:
    from mc_pin.exceptions import KinematicsError
    from mc_pin.simulation import TEST_CONDITION, reachable_poses

    space = workspace(cassie, margin=0.05)
    draws, _ = reachable_poses(cassie, space, np.random.default_rng(7), 5, TEST_CONDITION)
    assert len(draws) == 5
    with pytest.raises(KinematicsError) as caught:
        reachable_poses(cassie, space, np.random.default_rng(7), 5, max_condition=1.0)
    assert "conditioning filter" in str(caught.value) and "only 0 of 5" in str(caught.value)


# --- g on home's assembly branch ----------------------------------------------------


def test_registration_of_random_poses_is_no_worse_than_the_nominal(cassie) -> None:
    """Every pose solved from home, as the fit solves it: the best-fit frame cannot be worse than none.

    Warm-started from the previous random pose, one Cassie-like pose flipped to
    the leg's other branch (the tool 0.3 m off) and the registration ended 52 mm off.
    """
    from mc_pin.registration import register, tool_poses

    params, _ = closable(ParameterSet(cassie))
    rng = np.random.default_rng(0)
    actual = params.apply(parameter_errors(params, rng))
    data = simulate(cassie, actual, workspace(cassie), 35, rng).measurements([j.name for j in cassie.actuated], False)
    alone = [cassie.tool_pose_at(cassie.configuration_from_actuators(r + cassie.offsets)) for r in data.readings]
    for together, single in zip(tool_poses(cassie, data), alone):
        assert np.abs(together.homogeneous - single.homogeneous).max() < 1e-9
    nominal_rms = np.sqrt(np.mean(np.sum((np.array([p.translation for p in alone]) - data.marker_positions[:, 0]) ** 2, axis=1)))
    assert register(cassie, data).rms_position <= nominal_rms


def test_a_perturbed_leg_spin_stays_internal() -> None:
    """The WL16-like foot with placement errors: its legs' spins move the tool at second order only."""
    nominal = mc_pin.load(REPO / "tests" / "models" / "wl16_like", tool="foot")
    params, _ = closable(ParameterSet(nominal))
    actual = params.apply(parameter_errors(params, np.random.default_rng(0)))
    # the bent spin turns every revolute of the leg's end spheres a little, not only the one on its axis
    assert nominal.internal_arm_joints and set(nominal.internal_arm_joints) <= set(actual.internal_arm_joints)


def test_a_perturbed_foot_keeps_the_mobility_of_its_nominal() -> None:
    """Mobility of the WL16-like foot, nominal and perturbed: the foot's six degrees of freedom, no leg spin counted.

    Checked against an independent figure: the rank of the foot's twist per
    actuator motion, J_tool dq/da (the implicit function theorem on the
    closures), which the spins cannot change.  An absolute rank test on the
    perturbed closures counted each leg's second-order spin as a degree of freedom (12).
    """
    nominal = mc_pin.load(REPO / "tests" / "models" / "wl16_like", tool="foot")
    params, _ = closable(ParameterSet(nominal))
    actual = params.apply(parameter_errors(params, np.random.default_rng(0)))
    for mech in (nominal, actual):
        twist_per_actuator = mech.tool_jacobian_at(mech.q_home) @ mech.configuration_from_actuator_tangent(mech.q_home)
        s = np.linalg.svd(twist_per_actuator, compute_uv=False)
        assert mech.mobility == int(np.sum(s > 1e-6 * s[0])) == 6


def test_simulated_poses_stay_on_the_nominal_assembly_branch() -> None:
    """The planar delta, whose only joint limit cuts an assembly branch: the true errors reproduce the data exactly.

    Solved from the nominal's configuration, the actual robot at one pose
    (seed 0) passed the limit of free2_rod1 on the nominal's branch; the solver
    then fell back to starts from home and landed on another assembly mode,
    millimetres away.  The fit, which follows the nominal's branch continuously,
    could not reach that pose at the true parameters.  Such a pose is redrawn.
    """
    delta_robot = mc_pin.load(REPO / "tests" / "models" / "robot_delta", tool="eff")
    params, _ = closable(ParameterSet(delta_robot))
    rng = np.random.default_rng(0)
    true_errors = parameter_errors(params, rng, exact=("base", "tool"))
    actual = params.apply(true_errors)
    data = simulate(delta_robot, actual, workspace(delta_robot), 35, rng).measurements([j.name for j in delta_robot.actuated], False)
    at_truth = Problem(delta_robot, params, data).evaluate(params, true_errors, jacobian=False)
    assert np.abs(at_truth.position_errors).max() < 1e-9
    assert np.abs(at_truth.rotation_errors).max() < 1e-9


# --- warm starts of g from the previous evaluation -----------------------------------


def _delta_problem(poses: int = 12):
    """The planar delta (assembly modes a few radians apart), its closable parameters, data of a perturbed robot."""
    nominal = mc_pin.load(REPO / "tests" / "models" / "robot_delta", tool="eff")
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(0)
    errors = parameter_errors(params, rng)
    data = simulate(nominal, params.apply(errors), workspace(nominal), poses, rng).measurements([j.name for j in nominal.actuated], False)
    return nominal, params, errors, data


@pytest.mark.parametrize("robot", ["robot_delta", "cassie_like"])
def test_warm_started_evaluations_equal_evaluations_from_the_nominal(robot) -> None:
    """A sequence of evaluations moving towards the truth, each g started from the same pose's previous solution:
    the tool poses, residuals and Jacobians of solves from the nominal's configurations, in fewer Newton iterations."""
    from mc_pin.problem import ESTIMATION_ARM_MARGIN

    tool = {"robot_delta": "eff", "cassie_like": "foot"}[robot]
    nominal = mc_pin.load(REPO / "tests" / "models" / robot, tool=tool)
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(4)
    errors = parameter_errors(params, rng)
    data = simulate(nominal, params.apply(errors), workspace(nominal), 20, rng).measurements([j.name for j in nominal.actuated], False)
    warm = Problem(nominal, params, data)
    warm_iterations = cold_iterations = 0
    for fraction in (0.5, 0.8, 0.9, 0.95, 1.0):
        mech = params.apply(fraction * errors)
        mech.arm_limit_margin = ESTIMATION_ARM_MARGIN
        cold = Problem(nominal, params, data)._solve(mech)  # a new problem: every pose from the nominal's configuration
        got = warm._solve(mech)
        # Both solves converged to closure residuals below 1e-12 from different starts: the tool poses
        # agree to that times the conditioning (the planar delta's legs, closed in 6d, keep a near-internal
        # motion along which Newton's minimum-norm steps leave each start's own configuration).
        for a, b in zip(got, cold):
            assert np.abs(mech.tool_pose_at(a.q).homogeneous - mech.tool_pose_at(b.q).homogeneous).max() < 1e-9
        cold_iterations += sum(s.iterations for s in cold)
        warm_iterations += sum(s.iterations for s in got)
    assert warm_iterations < cold_iterations
    expected = Problem(nominal, params, data).evaluate(params, errors)
    result = warm.evaluate(params, errors)
    assert np.abs(result.position_errors - expected.position_errors).max() < 1e-9
    assert np.abs(result.rotation_errors - expected.rotation_errors).max() < 1e-9
    assert np.abs(result.jacobian - expected.jacobian).max() <= 1e-6 * np.abs(expected.jacobian).max()


def test_a_warm_start_whose_solve_jumps_is_solved_again_from_the_nominal() -> None:
    """A pose's previous solution replaced by a start from which Newton lands on another assembly mode: that
    answer jumped more than WARM_START_STEP, so the pose is solved from the nominal's configuration instead."""
    from mc_pin.problem import WARM_START_STEP

    nominal, params, errors, data = _delta_problem()
    problem = Problem(nominal, params, data)
    vector = 0.5 * errors
    expected = Problem(nominal, params, data).evaluate(params, vector, jacobian=False)
    problem.evaluate(params, 0.4 * errors, jacobian=False)  # previous solutions for every pose
    mech, rng = params.apply(vector), np.random.default_rng(1)
    free_q = [j.idx_q for j in nominal.joints.values() if j.idx_v in nominal.nonactuated_v]
    readings = data.readings[:1] + mech.offsets
    for _ in range(100):  # a start 1.5 rad off, from which Newton finds the other mode
        start = problem.starts()[0].copy()
        start[free_q] += rng.uniform(-1.5, 1.5, len(free_q))
        other = mech.solver.solutions_from_actuators(readings, [start], retry=False)[0][0]
        if other is not None and np.abs(other.q - expected_q(problem, mech)).max() > 1e-3:
            break
    else:
        pytest.fail("no start found that leads to another assembly mode")
    assert np.abs(other.q - start).max() > WARM_START_STEP
    problem._previous[0] = start
    got = problem.evaluate(params, vector, jacobian=False)
    assert np.abs(got.position_errors - expected.position_errors).max() < 1e-10
    assert problem._previous[0] is start  # the jump is not continued: the next evaluation starts there again


def expected_q(problem: Problem, mech) -> np.ndarray:
    """Pose 0's configuration of ``mech`` solved from the nominal's configuration there."""
    readings = problem.data.readings[:1] + mech.offsets
    return mech.solver.solutions_from_actuators(readings, problem.starts()[:1])[0][0].q
