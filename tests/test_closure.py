"""Loop closures: the residual's definition, its exact Jacobian, and the Newton solver.

The Jacobian is checked against central differences taken along
``pin.integrate`` at configurations that are NOT assembled (the derivative
must be exact everywhere, not only at closure; a 3d closure's rows are 0 for a
joint that turns frame 1 about its point), for 3d closures (MultiCraft),
6d closures (the 5-bar, a free-flying body) and models with free-flyer and
spherical joints.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin import closure
from mc_pin.closure import RESIDUAL_TOLERANCE, Closure, ClosureSystem, solve
from mc_pin.description import parse, read
from mc_pin.exceptions import ConvergenceError, OveractuatedError

from conftest import write


def fd_jacobian(system: ClosureSystem, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of the residual along pin.integrate, one velocity coordinate at a time."""
    model = system.model
    columns = []
    for k in range(model.nv):
        step = np.zeros(model.nv)
        step[k] = h
        plus = system.residual(pin.integrate(model, q, step))
        minus = system.residual(pin.integrate(model, q, -step))
        columns.append((plus - minus) / (2 * h))
    return np.column_stack(columns)


def random_configurations(model: pin.Model, around: np.ndarray, scale: float, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [pin.integrate(model, around, rng.normal(0.0, scale, model.nv)) for _ in range(count)]


def closure_points(system: ClosureSystem, q: np.ndarray) -> list[tuple[pin.SE3, pin.SE3]]:
    """World placements of frame 1 and frame 2 of every closure, by plain forward kinematics."""
    data = system.model.createData()
    pin.forwardKinematics(system.model, data, q)
    return [(data.oMi[c.joint1] * c.frame1_to_joint1, data.oMi[c.joint2] * c.frame2_to_joint2) for c in system.closures]


def reference_jacobian(system: ClosureSystem, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """What the Jacobian is, by central differences of the residual; in a 3d closure's rows, 0 in the columns that
    move neither of its points (found by forward kinematics alone): the world-axes error does not depend on them."""
    reference = fd_jacobian(system, q, h)
    model, rows = system.model, np.cumsum([0] + [c.size for c in system.closures])
    for k, closure_ in enumerate(system.closures):
        if closure_.kind != "3d":
            continue
        for v in range(model.nv):
            step = np.zeros(model.nv)
            step[v] = h
            moved = [closure_points(system, pin.integrate(model, q, sign * step))[k] for sign in (1, -1)]
            if max(np.linalg.norm(a.translation - b.translation) for a, b in zip(*moved)) < 1e-14:
                reference[rows[k] : rows[k] + 3, v] = 0.0
    return reference


def assert_jacobian_exact(system: ClosureSystem, configurations: list[np.ndarray]) -> None:
    for q in configurations:
        residual, jacobian = system.residual_and_jacobian(q)
        assert np.abs(residual).max() > 1e-3  # not assembled: the derivative must hold away from closure
        np.testing.assert_allclose(residual, system.residual(q), atol=1e-15)
        np.testing.assert_allclose(jacobian, reference_jacobian(system, q), atol=2e-7, rtol=0)


# --- the residual is what the module says -------------------------------------------


def test_3d_residual_is_frame2_origin_in_frame1(multicraft) -> None:
    system = multicraft.system
    for q in random_configurations(multicraft.model, multicraft.q_home, 0.2, 5, seed=1):
        expected = np.concatenate([m1.rotation.T @ (m2.translation - m1.translation) for m1, m2 in closure_points(system, q)])
        np.testing.assert_allclose(system.residual(q), expected, atol=1e-14)


def test_6d_residual_is_position_and_rotation_vector_of_frame2_in_frame1(fivebar) -> None:
    system = fivebar.system
    for q in random_configurations(fivebar.model, fivebar.q_home, 0.3, 5, seed=2):
        (m1, m2), = closure_points(system, q)
        relative = m1.inverse() * m2
        expected = np.concatenate([relative.translation, pin.log3(relative.rotation)])
        np.testing.assert_allclose(system.residual(q), expected, atol=1e-14)


# --- the Jacobian is exact ----------------------------------------------------------


def test_jacobian_3d_closures_multicraft(multicraft, multicraft6) -> None:
    for seed, mech in enumerate((multicraft, multicraft6)):
        assert_jacobian_exact(mech.system, random_configurations(mech.model, mech.q_home, 0.3, 6, seed=10 + seed))


def test_jacobian_6d_closure_fivebar(fivebar) -> None:
    model = fivebar.model
    # Small and large loop errors (rotation errors up to about 2 rad), and q = 0.
    configurations = random_configurations(model, fivebar.q_home, 0.05, 3, seed=3)
    configurations += random_configurations(model, fivebar.q_home, 0.6, 6, seed=4)
    configurations.append(pin.neutral(model))
    assert_jacobian_exact(fivebar.system, configurations)


# --- free-flyer and spherical joints ----------------------------------------------

#: A platform floating freely (URDF "floating": a Pinocchio free-flyer, nq 7, nv 6)
#: tied to the base by three U-P legs through 3d closures (spherical joints).
THREE_UPS = """<robot name="three_ups">
  <link name="base"/><link name="platform"/>
  <joint name="platform_free" type="floating"><parent link="base"/><child link="platform"/>
    <origin xyz="0 0 1.0"/></joint>
  {legs}
</robot>"""

LEG = """
  <link name="leg{i}_cardan"/><link name="leg{i}_cylinder"/><link name="leg{i}_rod"/>
  <joint name="leg{i}_u1" type="revolute"><parent link="base"/><child link="leg{i}_cardan"/>
    <origin xyz="{bx} {by} 0" rpy="0 0 {az}"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="leg{i}_u2" type="revolute"><parent link="leg{i}_cardan"/><child link="leg{i}_cylinder"/>
    <axis xyz="1 0 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="leg{i}_length" type="prismatic"><parent link="leg{i}_cylinder"/><child link="leg{i}_rod"/>
    <axis xyz="0 0 1"/><limit lower="0.2" upper="2.0" effort="1" velocity="1"/></joint>
  <transmission name="leg{i}_drive"><joint name="leg{i}_length"/></transmission>
  <loop_closure name="leg{i}" type="3d">
    <frame1 link="leg{i}_rod"/><frame2 link="platform" xyz="{px} {py} 0"/>
  </loop_closure>"""


def three_ups_text() -> str:
    legs = []
    for i, azimuth in enumerate((0.0, 2 * np.pi / 3, 4 * np.pi / 3), start=1):
        c, s = np.cos(azimuth), np.sin(azimuth)
        legs.append(LEG.format(i=i, bx=0.5 * c, by=0.5 * s, az=azimuth, px=0.2 * c, py=0.2 * s))
    return THREE_UPS.format(legs="".join(legs))


@pytest.fixture(scope="module")
def three_ups():
    description = parse(three_ups_text(), "three_ups.urdf")
    model = description.model
    assert model.joints[model.getJointId("platform_free")].shortname() == "JointModelFreeFlyer"
    assert (model.nq, model.nv) == (16, 15)
    return ClosureSystem(model, description.closures)


def test_jacobian_with_a_free_flyer(three_ups) -> None:
    model = three_ups.model
    # Random configurations with random platform attitudes (the quaternion part moves too).
    assert_jacobian_exact(three_ups, random_configurations(model, pin.neutral(model), 0.5, 6, seed=5))


def test_solver_moves_a_free_flyer_along_pin_integrate(three_ups) -> None:
    """Leg lengths fixed at 1 m, the platform's 6 coordinates and the U joints free (underdetermined)."""
    model = three_ups.model
    lengths = [model.joints[model.getJointId(f"leg{i}_length")].idx_q for i in (1, 2, 3)]
    q0 = pin.neutral(model)
    q0[lengths] = 1.0
    velocity_lengths = [model.joints[model.getJointId(f"leg{i}_length")].idx_v for i in (1, 2, 3)]
    free = np.setdiff1d(np.arange(model.nv), velocity_lengths)
    solution = solve(three_ups, q0, free)
    q = solution.q
    free_flyer = model.joints[model.getJointId("platform_free")]
    quaternion = q[free_flyer.idx_q + 3 : free_flyer.idx_q + 7]
    assert np.linalg.norm(quaternion) == pytest.approx(1.0, abs=1e-12)
    assert np.abs(quaternion[:3]).max() > 1e-6 or np.abs(q[free_flyer.idx_q : free_flyer.idx_q + 3]).max() > 1e-3
    np.testing.assert_array_equal(q[lengths], 1.0)  # fixed coordinates do not move
    for m1, m2 in closure_points(three_ups, q):
        assert np.linalg.norm(m1.translation - m2.translation) < 1e-11
    assert np.abs(solution.residual).max() < RESIDUAL_TOLERANCE


def spherical_model() -> tuple[pin.Model, list[Closure]]:
    """A rod on a ball joint at the origin, its tip tied (3d) to the end of a revolute-prismatic arm."""
    model = pin.Model()
    ball = model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    turn = model.addJoint(0, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.6, 0.0, 0.0])), "turn")
    slide = model.addJoint(turn, pin.JointModelPX(), pin.SE3.Identity(), "slide")
    for joint in (ball, turn, slide):
        model.appendBodyToJoint(joint, pin.Inertia.Random(), pin.SE3.Identity())
    tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5]))
    return model, [Closure("tip", "3d", ball, tip, slide, pin.SE3.Identity(), "rod", "slider")]


def test_jacobian_and_solver_with_a_spherical_joint() -> None:
    model, closures = spherical_model()
    system = ClosureSystem(model, closures)
    assert model.joints[1].nq == 4 and model.joints[1].nv == 3
    configurations = random_configurations(model, pin.neutral(model), 0.7, 6, seed=6)
    configurations = [q for q in configurations if np.abs(system.residual(q)).max() > 1e-3]
    assert_jacobian_exact(system, configurations)
    # Ball and turn free, the slide fixed at 0.4 m: the rod tip must reach the slider
    # (from turn = 90 deg: at turn = 0 the tip swings to a stationary point of the distance).
    q0 = pin.neutral(model)
    q0[model.joints[2].idx_q] = 0.5 * np.pi
    q0[model.joints[3].idx_q] = 0.4
    solution = solve(system, q0, np.array([0, 1, 2, 3]))
    assert np.linalg.norm(solution.q[:4]) == pytest.approx(1.0, abs=1e-12)
    (m1, m2), = closure_points(system, solution.q)
    assert np.linalg.norm(m1.translation - m2.translation) < 1e-11
    assert solution.q[model.joints[3].idx_q] == 0.4


#: A one-joint arm whose link carries a free-flying block through a 6d closure.
FLOATING_BLOCK = """<robot name="floating_block">
  <link name="base"/><link name="link1"/><link name="tool"/><link name="block"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/><limit lower="-1.2" upper="1.2" effort="1" velocity="1"/></joint>
  <joint name="tool_mount" type="fixed"><parent link="link1"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
  <joint name="block_free" type="floating"><parent link="base"/><child link="block"/></joint>
  <transmission name="j1_drive"><joint name="j1"/></transmission>
  <loop_closure name="grip" type="6d">
    <frame1 link="link1" xyz="0.5 0 0.1" rpy="0.3 0 0"/><frame2 link="block"/>
  </loop_closure>
</robot>"""


def test_mechanism_with_a_free_flying_passive_body(tmp_path) -> None:
    """Assembly and g move the free-flyer (6d closure) with pin.integrate; its Jacobian is exact."""
    mech = mc_pin.load(write(tmp_path, FLOATING_BLOCK))
    assert [j.name for j in mech.arm] == ["j1"] and [j.name for j in mech.actuated] == ["j1"]
    assert mech.mobility == 1 and mech.independent
    assert_jacobian_exact(mech.system, random_configurations(mech.model, pin.neutral(mech.model), 0.6, 5, seed=7))
    model, data = mech.model, mech.model.createData()
    offset = pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.0, 0.0), np.array([0.5, 0.0, 0.1]))
    for angle in (-1.0, 0.0, 0.4, 1.1):
        q = mech.configuration_from_actuators(np.array([angle]))
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        block = data.oMf[model.getFrameId("block")]
        expected = data.oMf[model.getFrameId("link1")] * offset
        assert block.isApprox(expected, 1e-11)
        start = mech.joints["block_free"].idx_q
        assert np.linalg.norm(q[start + 3 : start + 7]) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(mech.actuators_from_joints(mech.joints_from_actuators([angle])), [angle], atol=1e-12)


# --- the solver ---------------------------------------------------------------------


def test_solver_assembles_the_fivebar_from_neutral(fivebar) -> None:
    """A planar loop closed in 6d: rank-deficient but consistent Jacobian, every coordinate free."""
    system, model = fivebar.system, fivebar.model
    _, jacobian = system.residual_and_jacobian(fivebar.q_home)
    assert np.linalg.matrix_rank(jacobian, 1e-9) < min(jacobian.shape)
    solution = solve(system, pin.neutral(model), np.arange(model.nv))
    (m1, m2), = closure_points(system, solution.q)
    assert m1.isApprox(m2, 1e-11)


def test_solver_keeps_fixed_coordinates(multicraft) -> None:
    mech = multicraft
    q0 = mech.with_arm(mech.q_home, np.array([0.3, -0.2, 1.2, 0.1, 0.4]))
    solution = solve(mech.system, q0, mech.nonarm_v)
    np.testing.assert_array_equal(mech.arm_values(solution.q), [0.3, -0.2, 1.2, 0.1, 0.4])
    assert np.abs(mech.system.residual(solution.q)).max() < RESIDUAL_TOLERANCE
    np.testing.assert_allclose(solution.jacobian, mech.system.residual_and_jacobian(solution.q)[1], atol=1e-14)


def test_convergence_error_names_residual_and_iterations(fivebar) -> None:
    """Six loop equations and one free coordinate (mot1) from q = 0: the loop cannot close."""
    system, model = fivebar.system, fivebar.model
    with pytest.raises(ConvergenceError) as caught:
        solve(system, pin.neutral(model), np.array([0]), where="test pose")
    error = caught.value
    assert error.residual > 1e-3
    assert 0 <= error.iterations <= 50
    message = str(error)
    assert message.startswith("test pose: ")
    assert f"residual {error.residual:.3g}" in message and f"after {error.iterations} iterations" in message


def test_iteration_limit_is_a_convergence_error(multicraft) -> None:
    mech = multicraft
    q0 = mech.with_arm(mech.q_home, np.array([0.7, -0.7, 1.35, 0.7, -0.7]))
    with pytest.raises(ConvergenceError) as caught:
        solve(mech.system, q0, mech.nonarm_v, max_iterations=1)
    assert caught.value.iterations == 1
    assert caught.value.residual > RESIDUAL_TOLERANCE
    assert solve(mech.system, q0, mech.nonarm_v).iterations > 1


@pytest.mark.parametrize("robot", ["multicraft", "digit"])
def test_chord_steps_land_where_newton_does_with_fewer_jacobians(robot, monkeypatch) -> None:
    """Where a chord step (the last Jacobian) is predicted to converge the solver takes it: the configurations of plain
    Newton (a Jacobian after every step) to 1e-12, with fewer Jacobian evaluations; warm and cold starts."""
    import mc_pin.closure as closure
    from mc_pin.paper.multicraft import load_multicraft
    from mc_pin.parameters import ParameterSet
    from mc_pin.simulation import workspace

    from conftest import REPO

    mech = load_multicraft() if robot == "multicraft" else mc_pin.load(REPO / "tests" / "models" / "digit_like_2legs_6D", tool="foot")
    nearby = ParameterSet(mech).apply(np.full(len(ParameterSet(mech)), 1e-6))
    system, free, rng = mech.system, mech.nonactuated_v, np.random.default_rng(2)
    draws = workspace(mech).sample(rng, 6)
    targets = mech.actuators_from_joints(draws, on_error="skip").configurations if mech.independent else [mech.q_home]
    warm = [nearby.solver.solution_from_actuators(mech.actuator_values(q) - mech.offsets + nearby.offsets).q for q in targets]
    starts = [*(mech.solver._first_starts(np.array([mech.actuator_values(q)]), [w])[0] for q, w in zip(targets, warm)),
              *(mech.solver._first_starts(np.array([mech.actuator_values(q)]), [None])[0] for q in targets)]  # fmt: skip
    counted = {"calls": 0}
    jacobian = system._jacobian

    def count():
        counted["calls"] += 1
        return jacobian()

    monkeypatch.setattr(system, "_jacobian", count)
    results = {}
    for chord in (0.0, closure.CHORD_SAFETY):  # 0: no chord step is predicted to converge
        monkeypatch.setattr(closure, "CHORD_SAFETY", chord)
        counted["calls"] = 0
        results[chord] = ([solve(system, q, free) for q in starts], counted["calls"])
    (newton, newton_calls), (chord, chord_calls) = results[0.0], results[closure.CHORD_SAFETY]
    for a, b in zip(newton, chord):
        np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-12 * max(1.0, np.abs(a.q).max()))  # round-off of |q|
        assert np.abs(b.residual).max() < RESIDUAL_TOLERANCE
        np.testing.assert_array_equal(b.jacobian, system.residual_and_jacobian(b.q)[1])  # the solution's own Jacobian
    # MultiCraft's warm starts (1e-5 m, 1e-10, then a chord step to 1e-15) save a Jacobian each; the Digit-like
    # legs' one pose at home converges without a chord step: the same Jacobians, never more.
    assert chord_calls < newton_calls if robot == "multicraft" else chord_calls <= newton_calls


# --- loops the file closes only to its precision -------------------------------------

ROBOT_SIMPLE = Path(__file__).parent / "models" / "robot_simple"  # Gepetto's planar 5-bar, closed in 3d, rpy="1.5708"


def _robot_simple_rewritten(tmp_path: Path, old: str, new: str) -> Path:
    """A copy of robot_simple with ``old`` replaced by ``new`` in its URDF."""
    folder = tmp_path / "robot_simple"
    shutil.copytree(ROBOT_SIMPLE, folder)
    urdf = folder / "robot.urdf"
    text = urdf.read_text(encoding="utf-8")
    assert old in text
    urdf.write_text(text.replace(old, new), encoding="utf-8")
    return folder


def _robot_simple_exact(tmp_path: Path) -> Path:
    """robot_simple with its motors' angles written in full (pi/2 to 17 digits, not 1.5708)."""
    folder = _robot_simple_rewritten(tmp_path, 'rpy="1.5708 -0 1.5708"', f'rpy="{np.pi / 2!r} -0 {np.pi / 2!r}"')
    urdf = folder / "robot.urdf"
    urdf.write_text(urdf.read_text(encoding="utf-8").replace('rpy="-1.5708 -0 -1.5708"', f'rpy="{-np.pi / 2!r} -0 {-np.pi / 2!r}"'))
    return folder


def test_rounded_axes_close_in_least_squares() -> None:
    """rpy="1.5708" tilts the planar 5-bar's axes by 3.7e-6 rad: its loop, redundant in 3d, stays open by ~1e-7 m.

    g closes it in least squares: the residual left is what SciPy's least squares over the same passive joints
    leaves too (nothing smaller exists), above the exact tolerance and within the loop's bound."""
    from scipy.optimize import least_squares

    mech = mc_pin.load(ROBOT_SIMPLE, tool="effecteur")
    assert mech.mobility == 2 and mech.n_actuated == 2
    bound = mech.system.bounds[0]
    assert bound == pytest.approx(closure.CLOSURE_PRECISION * closure.loop_length(mech.model, mech.closures[0]))
    rng, left = np.random.default_rng(0), []
    for a_v in mech.actuator_values(mech.q_home) + rng.uniform(-0.3, 0.3, (5, 2)):
        q = mech.configuration_from_actuators(a_v)
        residual = mech.system.residual(q)
        free = mech.nonactuated_v

        def open_by(x, q=q, free=free):
            trial = q.copy()
            trial[free] = x  # revolute joints: configuration and velocity indices agree
            return mech.system.residual(trial)

        best = least_squares(open_by, q[free], xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert np.linalg.norm(residual) <= np.linalg.norm(best.fun) * (1 + 1e-6) + 1e-15
        assert np.abs(residual).max() <= bound
        left.append(np.abs(residual).max())
    assert max(left) > 1e3 * RESIDUAL_TOLERANCE  # really least squares: the rounding, not round-off


def test_exact_axes_close_exactly(tmp_path) -> None:
    """The same 5-bar with its angles written in full closes to round-off: the residual above is the rounding's."""
    mech = mc_pin.load(_robot_simple_exact(tmp_path), tool="effecteur")
    for a_v in mech.actuator_values(mech.q_home) + np.random.default_rng(0).uniform(-0.3, 0.3, (5, 2)):
        assert np.abs(mech.system.residual(mech.configuration_from_actuators(a_v))).max() < RESIDUAL_TOLERANCE


def test_a_loop_open_beyond_its_bound_is_refused(tmp_path) -> None:
    """An axis off by 1e-2 rad (not a rounding) makes the loop a one-degree-of-freedom one: refused, the closure
    named; and a solve that can only reach a least-squares point above the bound fails with its residual."""
    folder = _robot_simple_rewritten(tmp_path, '"1.5708 -0 1.5708"', '"1.5808 -0 1.5708"')
    with pytest.raises(OveractuatedError, match="closure 'loop1'"):
        mc_pin.load(folder, tool="effecteur")
    description = read(folder)
    system = ClosureSystem(description.model, description.closures)
    assembled = solve(system, pin.neutral(description.model), np.arange(description.model.nv)).q  # the 1-DoF loop closes
    moved = assembled.copy()
    moved[[0, 3]] += [0.2, -0.1]  # both motors moved: the loop can only be closed in least squares, far above its bound
    with pytest.raises(ConvergenceError) as caught:
        solve(system, moved, np.array([1, 2, 4, 5]))
    assert caught.value.residual > system.bounds.max()


def test_loop_length_is_the_sum_of_the_links_whatever_the_configuration() -> None:
    """loop_length from the placements equals the sum of the distances between consecutive joint origins on the
    loop (and the closure frames), measured by forward kinematics at random configurations."""
    mech = mc_pin.load(ROBOT_SIMPLE, tool="effecteur")
    model, data, closure_ = mech.model, mech.model.createData(), mech.closures[0]
    for q in random_configurations(model, pin.neutral(model), 1.0, 3, seed=1):
        pin.forwardKinematics(model, data, q)
        one, two = list(model.supports[closure_.joint1])[1:], list(model.supports[closure_.joint2])[1:]
        chain = [data.oMi[closure_.joint1] * closure_.frame1_to_joint1, *(data.oMi[j] for j in reversed(one))]
        chain += [*(data.oMi[j] for j in two), data.oMi[closure_.joint2] * closure_.frame2_to_joint2]
        measured = sum(np.linalg.norm(a.translation - b.translation) for a, b in zip(chain[:-1], chain[1:]))
        assert closure.loop_length(model, closure_) == pytest.approx(measured, rel=1e-12)


def test_the_joint_a_3d_loop_is_closed_at_does_not_spin() -> None:
    """robot_simple's loop is closed at a revolute joint's origin: turning that joint moves nothing, and
    Gauss-Newton must not use it (the exact derivative of R1^T (p2 - p1) made it spin by radians, and the
    solve stray by turns).  g^-1 at arm poses keeps it at home."""
    mech = mc_pin.load(ROBOT_SIMPLE, tool="effecteur")
    spin = mech.model.joints[mech.closures[0].joint1].idx_q
    # Home has the passive chain nearly straight (at its reach): about half the arm poses around it are out of reach.
    draws = mech.arm_values(mech.q_home) + np.random.default_rng(3).uniform(-0.4, 0.4, (16, 2))
    solved = mech.actuators_from_joints(draws, on_error="skip").configurations
    assert len(solved) >= 5
    for q in solved:
        assert q[spin] == pytest.approx(mech.q_home[spin], abs=1e-9)


def test_the_rounding_does_not_change_which_parameters_the_loops_absorb(tmp_path) -> None:
    """closable on robot_simple as written and with its angles in full: the same parameters are calibrated (the
    in-plane ones), the same are left out (those that tilt the plane: the loop, redundant in 3d, cannot absorb them)."""
    from mc_pin.derivatives import closable
    from mc_pin.parameters import ParameterSet

    exact = _robot_simple_exact(tmp_path)
    left_out = [set(closable(ParameterSet(mc_pin.load(folder, tool="effecteur")))[1]) for folder in (ROBOT_SIMPLE, exact)]
    assert left_out[0] == left_out[1]
    assert {"mot1.z", "mot1.rx", "libre2.ry"} <= left_out[0] and not {"mot1.x", "mot1.offset", "libre2.rz"} & left_out[0]
    summary = mc_pin.load(ROBOT_SIMPLE, tool="effecteur").describe()["closures"][0]
    assert summary["open_at_home"] <= summary["bound"]
