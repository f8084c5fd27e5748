"""Named geometric parameters: selection, modified DH, and applying errors (issue "Jacobians four ways").

Every check compares two independent computations: a placement built from
elementary transforms against ``mdh_placement``, a DH error against the joint
variable it is the offset of, a base or tool error against the pose it should
move, a snapshot of the nominal mechanism against itself after ``apply``.
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mc_pin.exceptions import ParameterError
from mc_pin.paper.multicraft import load_multicraft
from mc_pin.parameters import AXES_6D, ParameterSet, decompose_mdh, mdh_placement
from mc_pin.robots import load_robot
from mc_pin.simulation import parameter_errors, workspace

FIVE_BAR = Path(__file__).resolve().parent / "models" / "5bar_linkage"


@pytest.fixture(scope="module")
def multicraft():
    """MultiCraft n = 5, shared read-only within this module."""
    return load_multicraft()


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _rx(angle: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("x", angle), np.zeros(3))


def _rz(angle: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", angle), np.zeros(3))


def _tx(length: float) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([length, 0.0, 0.0]))


def _tz(length: float) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([0.0, 0.0, length]))


def _same(a: pin.SE3, b: pin.SE3, tol: float = 1e-12) -> bool:
    return float(np.abs(a.homogeneous - b.homogeneous).max()) < tol


# ------------------------------------------------------------ modified DH


def test_mdh_placement_is_the_product_of_its_four_elementary_transforms():
    rng = np.random.default_rng(0)
    for _ in range(20):
        alpha, theta = rng.uniform(-np.pi, np.pi, 2)
        a, d = rng.uniform(-1.0, 1.0, 2)
        expected = _rx(alpha) * _tx(a) * _rz(theta) * _tz(d)
        assert _same(mdh_placement(alpha, a, theta, d), expected)


def test_decompose_mdh_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        values = np.array([rng.uniform(-3.1, 3.1), rng.uniform(-1, 1), rng.uniform(-3.1, 3.1), rng.uniform(-1, 1)])
        recovered = decompose_mdh(mdh_placement(*values))
        assert recovered is not None
        np.testing.assert_allclose(recovered, np.r_[values, 0.0], atol=1e-12)  # Hayati's beta: 0
        # and the placement rebuilt from the recovered values is the same placement
        assert _same(mdh_placement(*recovered), mdh_placement(*values))


def test_decompose_mdh_refuses_placements_that_are_not_mdh():
    # A rotation about y puts a non-zero entry at R[0, 2]: no Rx Tx Rz Tz form.
    assert decompose_mdh(pin.SE3(pin.utils.rotate("y", 0.3), np.zeros(3))) is None
    # MDH translations are (a, -d sin(alpha), d cos(alpha)): with alpha = 0 there is no y offset.
    assert decompose_mdh(pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3]))) is None
    # A random rotation is (almost surely) not of the form Rx Rz.
    rotation = pin.exp3(np.array([0.3, -0.4, 0.5]))
    assert decompose_mdh(pin.SE3(rotation, np.zeros(3))) is None


def test_multicraft_arm_is_written_in_modified_dh(multicraft):
    params = ParameterSet(multicraft)
    frames = params.dh_frames
    assert set(frames) == {j.id for j in multicraft.arm}
    nominal = dict(zip(params.names, params.nominal))
    for joint in multicraft.arm:
        frame = frames[joint.id]
        # prefix * Rx Tx Rz Tz is the joint placement of the model
        assert _same(frame.prefix * mdh_placement(*frame.values), multicraft.model.jointPlacements[joint.id])
        for axis, value in zip(("alpha", "a", "theta", "d"), frame.values):
            assert nominal[f"{joint.name}.{axis}"] == pytest.approx(value, abs=0.0)
            assert f"{joint.name}.x" not in nominal  # DH instead of 6D, not both


def test_dh_parameter_on_a_joint_that_does_not_decompose(multicraft, ur5):
    names = ParameterSet(ur5).names
    # UR5's shoulder lift origin has rpy (0, pi/2, 0): it is parameterised in 6D.
    lift = ur5.joints["shoulder_lift_joint"]
    assert decompose_mdh(ur5.model.jointPlacements[lift.id]) is None
    assert "shoulder_lift_joint.x" in names and "shoulder_lift_joint.alpha" not in names
    with pytest.raises(ParameterError, match="shoulder_lift_joint") as error:
        ParameterSet.from_names(ur5, ["shoulder_lift_joint.alpha"])
    assert "DH" in str(error.value)
    # A MultiCraft leg joint never has a DH form (only arm joints do).
    with pytest.raises(ParameterError, match="leg1_u1"):
        ParameterSet.from_names(multicraft, ["arm_theta1.alpha", "leg1_u1.theta"])


def test_from_names_keeps_the_given_order_and_refuses_unknown_names(multicraft):
    names = ["tool.z", "leg3_length.offset", "arm_l.alpha", "leg2.frame2.y"]
    assert ParameterSet.from_names(multicraft, names).names == names
    with pytest.raises(ParameterError, match="no_such_joint.x"):
        ParameterSet.from_names(multicraft, ["tool.z", "no_such_joint.x"])


# -------------------------------------------------------------- selection


def test_glob_selection(multicraft):
    params = ParameterSet(multicraft)
    chosen = params.select("leg*.offset", "arm*")
    offsets = [f"{j.name}.offset" for j in multicraft.actuated]
    arm = [n for n in params.names if n.split(".")[0] in {j.name for j in multicraft.arm}]
    assert set(chosen.names) == set(offsets) | set(arm)
    assert len(chosen) == len(offsets) + len(arm) == 5 + 20
    # in set order, whatever the order of the patterns, without repeats
    assert chosen.names == [n for n in params.names if n in set(chosen.names)]
    assert params.select("arm*", "leg*.offset", "leg1_length.offset").names == chosen.names
    assert set(chosen.groups) == {"a_v", "j_f"}
    # a glob with a dot matches names; fnmatch agrees
    legs = params.select("leg?_u1.r*")
    assert legs.names == [n for n in params.names if fnmatch.fnmatchcase(n, "leg?_u1.r*")]
    assert len(legs) == 5 * 3


def test_unknown_glob_raises_parameter_error(multicraft):
    params = ParameterSet(multicraft)
    with pytest.raises(ParameterError, match="nothing_like_this"):
        params.select("nothing_like_this*")
    with pytest.raises(ParameterError, match="leg9"):
        params.select("leg*.offset", "leg9*")


def test_parameter_set_refuses_duplicates_and_bad_deltas(multicraft):
    params = ParameterSet(multicraft)
    with pytest.raises(ParameterError):
        ParameterSet(multicraft, [params.parameters[0], params.parameters[0]])
    with pytest.raises(ParameterError, match="expected"):
        params.apply(np.zeros(len(params) - 1))
    bad = np.zeros(len(params))
    bad[3] = np.nan
    with pytest.raises(ParameterError, match="finite"):
        params.apply(bad)


# ---------------------------------------------------------------- apply


def _snapshot(mech) -> dict:
    model = mech.model
    return {
        "placements": [model.jointPlacements[j].homogeneous.copy() for j in range(model.njoints)],
        "frames": [f.placement.homogeneous.copy() for f in model.frames],
        "tool": model.frames[mech.tool_frame].placement.homogeneous.copy(),
        "closures": [
            (c.name, c.kind, c.joint1, c.joint2, c.frame1_to_joint1.homogeneous.copy(), c.frame2_to_joint2.homogeneous.copy())
            for c in mech.closures
        ],
        "offsets": mech.offsets.copy(),
        "q_home": mech.q_home.copy(),
    }


def _assert_same_snapshot(a: dict, b: dict) -> None:
    for key in ("placements", "frames"):
        assert len(a[key]) == len(b[key])
        for x, y in zip(a[key], b[key]):
            assert np.array_equal(x, y), key
    assert np.array_equal(a["tool"], b["tool"])
    assert len(a["closures"]) == len(b["closures"])
    for x, y in zip(a["closures"], b["closures"]):
        assert x[:4] == y[:4]
        assert np.array_equal(x[4], y[4]) and np.array_equal(x[5], y[5])
    assert np.array_equal(a["offsets"], b["offsets"])
    assert np.array_equal(a["q_home"], b["q_home"])


@pytest.mark.parametrize("robot", ["multicraft", "ur5", "fivebar"])
def test_apply_never_mutates_the_nominal_mechanism(robot):
    from mc_pin.derivatives import closable

    mech = {"multicraft": load_multicraft, "ur5": lambda: load_robot("ur5"), "fivebar": lambda: load_robot(FIVE_BAR, "effector")}[robot]()
    params = closable(ParameterSet(mech))[0] if robot == "fivebar" else ParameterSet(mech)
    before = _snapshot(mech)
    delta = parameter_errors(params, np.random.default_rng(5))
    assert np.all(delta != 0.0)
    changed = params.apply(delta)
    _assert_same_snapshot(before, _snapshot(mech))
    # Not vacuous: the new mechanism differs where the errors are.
    assert changed.model is not mech.model
    placements = zip(changed.model.jointPlacements[1:], mech.model.jointPlacements[1:])
    moved = [not np.allclose(new.homogeneous, old.homogeneous) for new, old in placements]
    assert any(moved)
    assert not np.allclose(changed.model.frames[mech.tool_frame].placement.homogeneous, before["tool"])
    for k, p in enumerate(params.parameters):
        if p.kind == "offset":
            assert changed.offsets[p.index] - mech.offsets[p.index] == pytest.approx(delta[k], rel=1e-12)
    # A second application of zero errors rebuilds the nominal geometry.
    _assert_same_snapshot_placements(params.apply(np.zeros(len(params))), mech)


def _assert_same_snapshot_placements(a, b) -> None:
    for j in range(1, b.model.njoints):
        assert _same(a.model.jointPlacements[j], b.model.jointPlacements[j])
    assert _same(a.model.frames[b.tool_frame].placement, b.model.frames[b.tool_frame].placement)
    np.testing.assert_array_equal(a.offsets, b.offsets)


def _arm_configuration(mech, seed: int) -> np.ndarray:
    """An assembled nominal configuration at a random workspace pose."""
    draw = workspace(mech).sample(np.random.default_rng(seed), 1)[0]
    return mech.configuration_from_joints(draw)


@pytest.mark.parametrize(("name", "joint"), [("arm_theta2.theta", "arm_theta2"), ("arm_theta4.theta", "arm_theta4"), ("arm_l.d", "arm_l")])
def test_dh_error_of_the_joint_variable_is_a_joint_offset(multicraft, name, joint):
    """Rz(theta) Tz(d) commutes with the joint motion: a theta (or d for arm_l) error shifts the joint."""
    params = ParameterSet.from_names(multicraft, [name])
    q = _arm_configuration(multicraft, 3)
    step = 2e-3
    changed = params.apply(np.array([step]))
    shifted = q.copy()
    shifted[multicraft.joints[joint].idx_q] += step
    assert _same(changed.tool_pose_at(q), multicraft.tool_pose_at(shifted))
    assert not _same(changed.tool_pose_at(q), multicraft.tool_pose_at(q), 1e-6)


def test_base_and_tool_errors_move_the_tool_as_documented(multicraft):
    q = _arm_configuration(multicraft, 4)
    nominal_pose = multicraft.tool_pose_at(q)
    xi = np.array([1e-3, -2e-3, 3e-3, 0.01, -0.02, 0.015])
    base = ParameterSet.from_names(multicraft, [f"base.{a}" for a in AXES_6D]).apply(xi)
    # base: world to root left-multiplies everything
    assert _same(base.tool_pose_at(q), pin.exp6(xi) * nominal_pose)
    tool = ParameterSet.from_names(multicraft, [f"tool.{a}" for a in AXES_6D]).apply(xi)
    # tool: right-multiplied on the tool frame
    assert _same(tool.tool_pose_at(q), nominal_pose * pin.exp6(xi))


def test_offset_errors_add_to_the_offsets(multicraft):
    params = ParameterSet(multicraft).select("*.offset")
    delta = np.array([1e-4, -2e-4, 3e-4, -4e-4, 5e-4])
    changed = params.apply(delta)
    np.testing.assert_allclose(changed.offsets, multicraft.offsets + delta, atol=0.0)
    # a leg offset changes where the same reading puts the tool (the true actuator value is reading + offset)
    reading = multicraft.actuator_values(_arm_configuration(multicraft, 6)) - multicraft.offsets
    moved = changed.tool_pose_at(changed.configuration_from_actuators(reading + changed.offsets))
    assert not _same(moved, multicraft.tool_pose_at(multicraft.configuration_from_actuators(reading + multicraft.offsets)), 1e-6)


MODELS = Path(__file__).resolve().parent / "models"


def _derived_cases():
    return {
        "multicraft": load_multicraft,
        "ur5": lambda: load_robot("ur5"),
        "fivebar": lambda: load_robot(FIVE_BAR, "effector"),
        "cassie": lambda: load_robot(MODELS / "cassie_like", "foot"),
        "mimic": lambda: load_robot(MODELS / "mimic_arm.urdf", "tool"),
    }


@pytest.mark.parametrize("robot", ["multicraft", "ur5", "fivebar", "cassie", "mimic"])
def test_apply_equals_a_rebuild_from_the_new_description(robot):
    """params.apply derives the mechanism from the nominal's tree (placements changed in place on a copy):
    every attribute, home and the solves equal those of a mechanism rebuilt from the new description."""
    from mc_pin.derivatives import closable
    from mc_pin.mechanism import Mechanism

    nominal = _derived_cases()[robot]()
    params = closable(ParameterSet(nominal))[0] if nominal.closures else ParameterSet(nominal)
    delta = parameter_errors(params, np.random.default_rng(3))
    derived = params.apply(delta)
    rebuilt = Mechanism(derived.description, nominal.tool_name, q_guess=nominal.q_home)
    rebuilt.world_to_root = derived.world_to_root
    assert sorted(vars(derived)) == sorted(vars(rebuilt))
    assert derived._workspaces is nominal._workspaces  # the tree's Pinocchio datas, shared (test_threads)
    for name, value in vars(rebuilt).items():
        if name in ("_local", "_workspaces"):
            continue
        mine = getattr(derived, name)
        if isinstance(value, np.ndarray):
            assert np.array_equal(mine, value), name
        elif isinstance(value, pin.SE3):
            assert np.array_equal(mine.homogeneous, value.homogeneous), name
        elif name == "closures":
            assert [(c.name, c.joint1, c.joint2) for c in mine] == [(c.name, c.joint1, c.joint2) for c in value]
            for a, b in zip(mine, value):
                assert np.array_equal(a.frame1_to_joint1.homogeneous, b.frame1_to_joint1.homogeneous)
                assert np.array_equal(a.frame2_to_joint2.homogeneous, b.frame2_to_joint2.homogeneous)
        elif name not in ("model", "description"):
            assert mine == value, name
    assert derived.model is rebuilt.model  # the rebuild was made from the derived description
    assert not np.array_equal(derived.q_home, nominal.q_home) or not nominal.closures  # not vacuous: home moved
    # The solves from the derived mechanism are those of the rebuilt one, bit for bit.
    readings = np.array([nominal.actuator_values(nominal.q_home) + 0.01 * k for k in range(3)])
    for reading in readings:
        a = derived.solver.solution_from_actuators(reading + derived.offsets)
        b = rebuilt.solver.solution_from_actuators(reading + rebuilt.offsets)
        assert np.array_equal(a.q, b.q) and np.array_equal(a.jacobian, b.jacobian)
    assert np.array_equal(derived.home_closure_jacobian, rebuilt.system.residual_and_jacobian(rebuilt.q_home)[1])
