"""Stacked kinematics and Jacobians over poses (mc_pin.batched) against the single-pose code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mc_pin import batched
from mc_pin.derivatives import Linearization, closable, pose_error, stacked_jacobians
from mc_pin.paper.multicraft import load_multicraft
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot
from mc_pin.simulation import reachable_poses, workspace

MODELS = Path(__file__).resolve().parent / "models"
FIVE_BAR = MODELS / "5bar_linkage"


def _readings(mech, count: int, seed: int, spread: float | None = None) -> np.ndarray:
    if not mech.independent:  # the arm joints are not coordinates: poses drawn from the actuators
        return reachable_poses(mech, workspace(mech), np.random.default_rng(seed), count)[1]
    if spread is None:
        draws = workspace(mech).sample(np.random.default_rng(seed), count)
    else:  # no joint limits: near the assembled home pose
        draws = mech.arm_values(mech.q_home) + np.random.default_rng(seed).uniform(-spread, spread, (3 * count, mech.n_arm))
    batch = mech.actuators_from_joints(draws, on_error="skip")
    return batch.values[:count] - mech.offsets


@pytest.fixture(scope="module")
def robots() -> dict:
    """name -> (mechanism, parameters, readings): 3d closures, 6d closures (rectangular and square blocks), a serial arm.

    MultiCraft gets more poses than one chunk, so that chunk boundaries are crossed.
    """
    out = {}
    for name, mech, count, spread in (
        ("multicraft", load_multicraft(), batched.CHUNK + 7, None),
        ("fivebar", load_robot(FIVE_BAR, "effector"), 12, 0.2),
        ("digit", load_robot(MODELS / "digit_like_2legs_6D", "foot"), 8, None),
        ("ur5", load_robot("ur5"), 12, None),
    ):
        params = ParameterSet(mech)
        readings = _readings(mech, count, len(out), spread)
        assert len(readings) == count
        out[name] = (mech, closable(params)[0] if mech.closures else params, readings)
    return out


@pytest.mark.parametrize("robot", ["multicraft", "fivebar", "digit", "ur5"])
def test_stacked_jacobians_equal_the_single_pose_linearization(robots, robot):
    """At a perturbed model, pose by pose: the stacked pinocchio method equals Linearization.pinocchio()."""
    nominal, params, readings = robots[robot]
    delta = np.random.default_rng(5).normal(0.0, 1e-4, len(params))
    mech = params.apply(delta)
    solutions = [mech.solver.solution_from_actuators(r + mech.offsets) for r in readings]
    stacked = stacked_jacobians(mech, params, delta, solutions)
    for solution, block in zip(solutions, stacked):
        single = Linearization(mech, params, delta, solution.q).pinocchio()
        assert np.abs(block - single).max() <= 1e-12 * np.abs(single).max()


@pytest.mark.parametrize("robot", ["multicraft", "digit"])
def test_a_singular_closure_block_takes_the_minimum_norm_route(robots, robot):
    """One pose's closure block made singular: that pose by least squares, the others folded, each as the direct computation."""
    mech, params, readings = robots[robot]
    delta = np.zeros(len(params))
    solutions = [mech.solver.solution_from_actuators(r + mech.offsets) for r in readings[:6]]
    kin = batched.pose_kinematics(mech, [s.q for s in solutions], [s.jacobian for s in solutions])
    free = mech.nonactuated_v
    kin.closure_jacobian[2, :, free[0]] = kin.closure_jacobian[2, :, free[1]]  # two equal columns
    out = batched.observation_jacobians(mech, params, delta, kin)
    closure_effect, tool_effect = batched.direct_effects(mech, params, kin, batched.world_twists(mech, params, delta, kin))
    for k in range(len(solutions)):
        dq_free = -np.linalg.lstsq(kin.closure_jacobian[k][:, free], closure_effect[k], rcond=1e-10)[0]
        expected = tool_effect[k] + kin.tool_jacobian[k][:, free] @ dq_free
        assert np.abs(out[k] - expected).max() <= 1e-12 * np.abs(expected).max()


@pytest.mark.parametrize("robot", ["multicraft", "digit", "ur5"])
def test_tool_frame_rotations_leave_the_tool_point_exactly(robots, robot):
    """At the nominal, rotating the tool frame about its origin does not move the tool point: exact zeros, as the identification must see them."""
    mech, params, readings = robots[robot]
    delta = np.zeros(len(params))
    rotations = [k for k, p in enumerate(params.parameters) if p.kind == "tool" and p.unit == "rad"]
    assert rotations
    solutions = [mech.solver.solution_from_actuators(r + mech.offsets) for r in readings[:5]]
    stacked = stacked_jacobians(mech, params, delta, solutions)
    assert np.all(stacked[:, :3, rotations] == 0.0)
    assert np.abs(stacked[:, 3:, rotations]).max() > 0.5


def test_closure_jacobians_of_the_solves_are_the_kinematics_jacobians(robots):
    """The closure Jacobians reused from the solves equal those computed afresh at the answers."""
    mech, _, readings = robots["multicraft"]
    solutions = [mech.solver.solution_from_actuators(r + mech.offsets) for r in readings[:5]]
    reused = batched.pose_kinematics(mech, [s.q for s in solutions], [s.jacobian for s in solutions])
    fresh = batched.pose_kinematics(mech, [s.q for s in solutions])
    np.testing.assert_allclose(reused.closure_jacobian, fresh.closure_jacobian, rtol=0, atol=1e-12)


def test_tool_pose_errors_equal_pose_error(robots):
    mech, _, readings = robots["fivebar"]
    rng = np.random.default_rng(3)
    qs = [mech.configuration_from_actuators(r + mech.offsets) for r in readings]
    kin = batched.pose_kinematics(mech, qs)
    references = [mech.tool_pose_at(q) for q in qs]
    rotations = np.array([ref.rotation @ np.linalg.qr(np.eye(3) + 0.1 * rng.normal(size=(3, 3)))[0] for ref in references])
    rotations *= np.sign(np.linalg.det(rotations))[:, None, None]  # proper rotations
    translations = np.array([ref.translation for ref in references]) + rng.normal(0, 1e-3, (len(qs), 3))
    errors = batched.tool_pose_errors(kin, rotations, translations)
    import pinocchio as pin

    for k, q in enumerate(qs):
        expected = pose_error(mech.tool_pose_at(q), pin.SE3(rotations[k], translations[k]))
        np.testing.assert_allclose(errors[k], expected, rtol=0, atol=1e-14)


def test_implicit_solve_falls_back_to_minimum_norm_least_squares():
    """A singular square block, a regular one and a rectangular stack: each pose as numpy's lstsq gives it."""
    rng = np.random.default_rng(0)
    regular = rng.normal(size=(4, 4))
    singular = regular.copy()
    singular[3] = singular[0] + singular[1]  # consistent, rank 3
    rhs = rng.normal(size=(2, 4, 3))
    rhs[1, 3] = rhs[1, 0] + rhs[1, 1]
    out = batched.implicit_solve(np.stack([regular, singular]), rhs)
    for k, matrix in enumerate((regular, singular)):
        expected = np.linalg.lstsq(matrix, rhs[k], rcond=1e-10)[0]
        np.testing.assert_allclose(out[k], expected, rtol=0, atol=1e-12)
    wide = rng.normal(size=(3, 2, 4))
    right = rng.normal(size=(3, 2, 5))
    out = batched.implicit_solve(wide, right)
    for k in range(3):
        np.testing.assert_allclose(out[k], np.linalg.lstsq(wide[k], right[k], rcond=1e-10)[0], rtol=0, atol=1e-12)


def test_batched_closure_solves_equal_the_single_pose_solver(robots):
    """Warm (a perturbed model's solutions as guesses) and cold starts: the same configurations, iterations and checks."""
    nominal, params, readings = robots["multicraft"]
    rng = np.random.default_rng(7)
    before = params.apply(rng.normal(0.0, 1e-4, len(params)))
    after = params.apply(rng.normal(0.0, 1e-4, len(params)))
    guesses = [before.configuration_from_actuators(r + before.offsets) for r in readings]
    targets = readings + after.offsets
    for starts in (guesses, None):
        many, errors = after.solver.solutions_from_actuators(targets, starts)
        assert errors == {}
        for k, solution in enumerate(many):
            single = after.solver.solution_from_actuators(targets[k], None if starts is None else starts[k])
            np.testing.assert_allclose(solution.q, single.q, rtol=0, atol=1e-12)
            assert solution.iterations == single.iterations
            np.testing.assert_allclose(solution.jacobian, single.jacobian, rtol=0, atol=1e-12)


def test_batched_closure_solves_report_each_failure_as_the_single_solver_does(robots):
    """Beyond an actuator limit, unreachable, singular: the errors of the single-pose solver, by row; the rest solved."""
    mech, _, readings = robots["multicraft"]
    targets = readings[:6] + mech.offsets
    targets[1, 0] = mech.actuator_ranges()[0, 1] + 0.05  # beyond its limit
    targets[3, :3] = targets[3, :3] * 0.5  # legs too short for each other: not closable
    many, errors = mech.solver.solutions_from_actuators(targets, wheres=[f"row {k}" for k in range(6)])
    for k in range(6):
        try:
            single = mech.solver.solution_from_actuators(targets[k], where=f"row {k}")
        except Exception as error:  # noqa: BLE001 - compared with the batch's error
            assert many[k] is None and type(errors[k]) is type(error) and str(errors[k]) == str(error)
        else:
            assert k not in errors
            np.testing.assert_allclose(many[k].q, single.q, rtol=0, atol=1e-12)
    assert 1 in errors and 3 in errors


def test_serial_arm_batch_matches_single_pose_solves() -> None:
    """A serial arm's poses go through the batched path (limits judged at once): the single-pose answers and errors."""
    from mc_pin.exceptions import KinematicsError

    mech = load_robot("ur10")
    readings = np.random.default_rng(5).uniform(-3.0, 3.0, (40, mech.n_actuated))
    readings[7, 2] = 10.0  # beyond a joint limit
    solutions, errors = mech.solver.solutions_from_actuators(readings)
    for k, reading in enumerate(readings):
        try:
            single = mech.solver.solution_from_actuators(reading)
        except KinematicsError as error:
            assert type(errors[k]) is type(error) and solutions[k] is None
            continue
        assert k not in errors
        np.testing.assert_array_equal(solutions[k].q, single.q)
    assert list(errors) == [7]


def test_condition_bound_decides_as_the_singular_values() -> None:
    """The batched check's Frobenius bound passes only what the 2-norm condition number passes, and decides the rest by it."""
    from mc_pin.solvers import SINGULARITY_BOUND, _conditioned

    rng = np.random.default_rng(3)
    u, _ = np.linalg.qr(rng.normal(size=(60, 5, 5)))
    v, _ = np.linalg.qr(rng.normal(size=(60, 5, 5)))
    # Condition numbers from 1 to 1e6, some just either side of the bound, one exactly singular.
    conds = np.concatenate([np.logspace(0, 6, 54), SINGULARITY_BOUND * np.array([0.999, 0.9999, 1.0001, 1.001, 0.5])])
    singular = np.exp(-np.log(conds)[:, None] * np.linspace(0.0, 1.0, 5))
    matrices = np.concatenate([u[:59] * singular[:, None, :] @ v[:59], np.zeros((1, 5, 5))])
    expected = np.linalg.cond(matrices[:59]) < SINGULARITY_BOUND
    got = _conditioned(matrices)
    np.testing.assert_array_equal(got[:59], expected)
    assert not got[59]
    rectangular = rng.normal(size=(4, 5, 3))
    np.testing.assert_array_equal(_conditioned(rectangular), np.linalg.cond(rectangular) < SINGULARITY_BOUND)


def test_stacked_position_view_reads_every_closure() -> None:
    """MultiCraft's residual read through one view of the constraint datas equals the per-closure concatenation."""
    mech = load_multicraft()
    system = mech.system
    assert system._stacked_positions is not None
    q = mech.q_home + np.random.default_rng(4).uniform(-0.1, 0.1, mech.model.nq)
    residual = system.residual(q)
    np.testing.assert_array_equal(residual, np.concatenate(system._positions))
    assert residual is not system.residual(q)  # a copy, not the view


def test_chord_steps_from_carried_inverses_reach_the_single_pose_solutions(robots):
    """Warm starts with the closure inverses of a nearby model's batched solves (a fit's next evaluation): the single-pose
    solver's configurations within what the closure tolerance allows, its checks, and the inverse at the answer exact."""
    from mc_pin.closure import RESIDUAL_TOLERANCE

    nominal, params, readings = robots["multicraft"]
    rng = np.random.default_rng(11)
    before = params.apply(rng.normal(0.0, 1e-4, len(params)))
    after = params.apply(rng.normal(0.0, 1e-4, len(params)))
    previous, errors = before.solver.solutions_from_actuators(readings + before.offsets, keep_inverses=True)
    assert errors == {} and all(s.inverse is not None for s in previous)
    targets = readings + after.offsets
    many, errors = after.solver.solutions_from_actuators(targets, [s.q for s in previous], inverses=[s.inverse for s in previous])
    assert errors == {}
    free = after.nonactuated_v
    for k, solution in enumerate(many):
        single = after.solver.solution_from_actuators(targets[k], previous[k].q)
        exact = np.linalg.inv(single.jacobian[:, free])
        # Both residuals below the tolerance: the configurations differ by at most |A^-1| times their difference.
        bound = 2.0 * np.linalg.norm(exact, 2) * np.sqrt(len(single.residual)) * RESIDUAL_TOLERANCE
        assert np.abs(solution.q - single.q).max() <= bound
        assert np.abs(solution.residual).max() < RESIDUAL_TOLERANCE
        np.testing.assert_allclose(solution.jacobian, after.system.residual_and_jacobian(solution.q)[1], rtol=0, atol=1e-12)
        assert np.abs(solution.inverse - np.linalg.inv(solution.jacobian[:, free])).max() <= 1e-12 * np.abs(exact).max()


def test_bad_inverses_fall_back_to_newton(robots):
    """Inverses that approximate nothing (zeros, noise, the wrong shape) cost iterations, never answers."""
    nominal, params, readings = robots["multicraft"]
    targets = readings[:8] + nominal.offsets
    plain, _ = nominal.solver.solutions_from_actuators(targets)
    size, free = nominal.system.size, nominal.nonactuated_v.size
    rng = np.random.default_rng(2)
    for inverses in ([np.zeros((free, size))] * 8, list(rng.normal(size=(8, free, size))), [np.eye(3)] * 8):
        many, errors = nominal.solver.solutions_from_actuators(targets, inverses=inverses)
        assert errors == {}
        for solution, reference in zip(many, plain):
            np.testing.assert_allclose(solution.q, reference.q, rtol=0, atol=1e-10)
            np.testing.assert_allclose(solution.inverse, np.linalg.inv(solution.jacobian[:, nominal.nonactuated_v]), rtol=0, atol=1e-9)


def test_refined_inverses_converge_from_nearby_and_give_up_from_afar() -> None:
    """Newton-Schulz from a perturbed inverse: LAPACK's inverse to round-off; from a far guess: marked for another route."""
    from mc_pin.closure import refine_inverses

    rng = np.random.default_rng(8)
    matrices = rng.normal(size=(20, 15, 15)) + 6.0 * np.eye(15)
    exact = np.linalg.inv(matrices)
    near = exact @ (np.eye(15) + 1e-3 * rng.normal(size=(20, 15, 15)))
    refined, ok = refine_inverses(matrices, near)
    assert ok.all()
    assert np.abs(refined - exact).max() <= 1e-13 * np.abs(exact).max()
    far = rng.normal(size=(20, 15, 15))
    _, ok = refine_inverses(matrices, far)
    assert not ok.any()


def test_checks_from_inverses_pass_only_what_the_direct_check_passes(robots):
    """The batched check through the solves' inverses (dg/da) clears a pose only where the direct route
    (dg^-1/dj_v by LU) passes it too, including a pose moved next to a singular configuration."""
    mech, _, readings = robots["multicraft"]
    solutions, _ = mech.solver.solutions_from_actuators(readings + mech.offsets, keep_inverses=True)
    poses = np.arange(len(solutions))
    cleared = mech.solver._cleared_by_inverses(solutions, poses)
    direct = mech.solver._conditioned_directly(solutions)
    assert cleared.any() and not (cleared & ~direct).any()
    assert (cleared == direct).all()  # MultiCraft is well conditioned in its workspace: the bound clears all
    # A Jacobian whose arm block is nearly singular (two equal columns up to 1e-9): neither route passes it.
    from dataclasses import replace

    bent = solutions[0].jacobian.copy()
    bent[:, mech.arm_v[1]] = bent[:, mech.arm_v[0]] * (1.0 + 1e-9)
    free = mech.nonactuated_v
    singular = replace(solutions[0], jacobian=bent, inverse=np.linalg.pinv(bent[:, free]))
    assert not mech.solver._cleared_by_inverses([singular], np.arange(1))[0]


def test_stacked_jacobians_from_carried_inverses_equal_the_single_pose_linearization(robots):
    """The observation Jacobian with A^-1 from the closure solves (refined inverses) equals Linearization.pinocchio()."""
    nominal, params, readings = robots["multicraft"]
    delta = np.random.default_rng(6).normal(0.0, 1e-4, len(params))
    mech = params.apply(delta)
    near, _ = nominal.solver.solutions_from_actuators(readings + nominal.offsets, keep_inverses=True)
    solutions, _ = mech.solver.solutions_from_actuators(readings + mech.offsets, [s.q for s in near], inverses=[s.inverse for s in near])
    assert batched.solution_inverses(mech, solutions) is not None
    stacked = stacked_jacobians(mech, params, delta, solutions)
    for solution, block in zip(solutions, stacked):
        single = Linearization(mech, params, delta, solution.q).pinocchio()
        assert np.abs(block - single).max() <= 1e-12 * np.abs(single).max()


@pytest.mark.parametrize("robot", ["multicraft", "fivebar", "digit", "ur5"])
def test_joint_placements_read_through_one_view_equal_pinocchios(robots, robot):
    """pose_kinematics reads every joint's oMi through one view of Pinocchio's vector: the placements of a separate pass."""
    import pinocchio as pin

    mech, _, readings = robots[robot]
    assert batched.placements_view(mech.linearization_data.oMi.tolist()) is not None
    configurations = [mech.configuration_from_actuators(r + mech.offsets) for r in readings[:5]]
    kin = batched.pose_kinematics(mech, configurations)
    data = mech.model.createData()
    for k, q in enumerate(configurations):
        pin.forwardKinematics(mech.model, data, q)
        for joint in range(mech.model.njoints):
            np.testing.assert_array_equal(kin.joint_rotation[k, joint], data.oMi[joint].rotation)
            np.testing.assert_array_equal(kin.joint_translation[k, joint], data.oMi[joint].translation)
