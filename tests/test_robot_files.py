"""Robot files written by others (issue "Real robot files, unchanged").

Joints without limits are drawn within a default window around the assembled
home configuration (``Mechanism.sampling_range``); ``--range`` overrides it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from lxml import etree

import mc_pin
from mc_pin.cli import main
from mc_pin.derivatives import observation_jacobian
from mc_pin.estimation import estimate
from mc_pin.exceptions import MeasurementError
from mc_pin.export import calibrated_tool_name, write_urdf
from mc_pin.measurements import read
from mc_pin.measurements import write as write_measurements
from mc_pin.mechanism import DEFAULT_WINDOW, LOOP_WINDOW
from mc_pin.parameters import PARALLEL_BOUND, ParameterSet
from mc_pin.robots import example_robot_data_dir, load_robot
from mc_pin.simulation import parameter_errors, reachable_poses, read_truth, simulate, workspace

from conftest import write

#: A serial arm whose joints have no limits: two continuous joints and a prismatic
#: joint whose <limit> gives only effort and velocity (lower = upper = 0).
UNLIMITED_ARM = """<robot name="unlimited">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tool"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0.3"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><axis xyz="1 0 0"/>
    <origin xyz="0 0 0.2" rpy="0 0.3 0"/><limit effort="1" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/><axis xyz="0 1 0"/>
    <origin xyz="0.4 0 0"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.1 0.05 0.2"/></joint>
</robot>
"""


def run(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exit_info:
        return 0 if exit_info.code is None else int(exit_info.code)
    return 0


@pytest.fixture(scope="module")
def unlimited(tmp_path_factory) -> Path:
    return write(tmp_path_factory.mktemp("unlimited"), UNLIMITED_ARM)


def test_default_window_is_home_plus_minus_the_window(unlimited):
    mech = mc_pin.load(unlimited, tool="tool")
    home = mech.arm_values(mech.q_home)
    space = workspace(mech)
    half = np.array([DEFAULT_WINDOW["m"] if j.unit == "m" else DEFAULT_WINDOW["rad"] for j in mech.arm])
    assert [j.unit for j in mech.arm] == ["rad", "m", "rad"]
    np.testing.assert_allclose(space.lower, home - half)
    np.testing.assert_allclose(space.upper, home + half)
    assert space.defaulted == ("j1", "j2", "j3")
    assert "j1, j2, j3" in space.note()


def test_range_overrides_the_default_window(unlimited):
    mech = mc_pin.load(unlimited, tool="tool")
    space = workspace(mech, {"j2": (-0.02, 0.05)})
    assert (space.lower[1], space.upper[1]) == (-0.02, 0.05)
    assert space.defaulted == ("j1", "j3")
    draws = space.sample(np.random.default_rng(0), 200)
    assert draws[:, 1].min() >= -0.02 and draws[:, 1].max() <= 0.05


def test_loop_mechanism_takes_the_narrower_window(fivebar):
    space = workspace(fivebar)
    home = fivebar.arm_values(fivebar.q_home)
    np.testing.assert_allclose(space.upper - home, LOOP_WINDOW["rad"])
    assert LOOP_WINDOW["rad"] < math.pi == DEFAULT_WINDOW["rad"]


def test_unlimited_arm_calibrates_without_range(unlimited, tmp_path, capsys):
    data, truth, cal, report = (tmp_path / n for n in ("d.csv", "t.json", "c.urdf", "v.json"))
    model = str(unlimited)
    assert run(["simulate", model, "--out", str(data), "--truth", str(truth), "--poses", "15"]) == 0
    assert "no limits on j1, j2, j3" in capsys.readouterr().out
    assert run(["calibrate", model, str(data), "--out", str(cal)]) == 0
    assert run(["validate", model, str(cal), "--truth", str(truth), "--poses", "10", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["reduction_percent"] > 99.9
    assert run(["plan", model, "--poses", "4", "--candidates", "20"]) == 0
    assert "no limits on j1, j2, j3" in capsys.readouterr().out


# ------------------------------------------------------------ joints that matter

#: example-robot-data files (installed, not copied) and their tool frames.
ERD_ROBOTS = {
    "tiago": ("tiago_description/robots/tiago.urdf", "wrist_ft_tool_link"),
    "tiago_pro": ("tiago_pro_description/robots/tiago_pro.urdf", "arm_right_tool_link"),
    "pr2": ("pr2_description/urdf/pr2.urdf", "r_gripper_palm_link"),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "talos": ("talos_data/robots/talos_full_v2.urdf", "wrist_left_ft_tool_link"),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
    "z1": ("z1_description/urdf/z1.urdf", "gripperStator"),
    "baxter": ("baxter_description/urdf/baxter.urdf", "right_gripper"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
}


def erd(name: str) -> tuple[Path, str]:
    relative, tool = ERD_ROBOTS[name]
    return example_robot_data_dir() / relative, tool


def test_mobile_manipulator_arm_is_the_path_to_the_tool():
    """TIAGo: the torso's prismatic joint is on the path and matters; wheels, head and fingers are ignored."""
    path, tool = erd("tiago")
    mech = mc_pin.load(path, tool=tool)
    model = mech.model
    # The path, computed independently: parent joints from the tool up to the root.
    expected, j = [], model.frames[model.getFrameId(tool, pin.BODY)].parentJoint
    while j > 0:
        expected.insert(0, model.names[j])
        j = model.parents[j]
    assert [a.name for a in mech.arm] == expected == [a.name for a in mech.actuated]
    assert mech.arm[0].unit == "m"  # the torso lift
    assert not mech.closures and not mech.passive
    assert set(mech.ignored) == set(model.names[1:]) - set(expected)
    assert all(reason.startswith("not on the path to the tool") for reason in mech.ignored.values())
    # Ignored joints never vetoed a pose: their limits are not checked, they stay neutral.
    q = mech.configuration_from_joints(mech.arm_values(mech.q_home) + 0.01)
    ignored_q = [model.joints[model.getJointId(n)].idx_q for n in mech.ignored]
    np.testing.assert_array_equal(q[ignored_q], pin.neutral(model)[ignored_q])


UNCOUPLED_LOOP = """
  <link name="a1"/><link name="b1"/>
  <joint name="a_joint" type="revolute"><parent link="base"/><child link="a1"/><origin xyz="2 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="b_joint" type="revolute"><parent link="base"/><child link="b1"/><origin xyz="2 1 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <loop_closure name="gripper_loop" type="3d">
    <frame1 link="a1" xyz="0 0.5 0"/><frame2 link="b1" xyz="0 -0.5 0"/>
  </loop_closure>
</robot>"""


def test_loop_not_coupled_to_the_path_is_ignored(multicraft_urdf, multicraft, tmp_path):
    path = write(tmp_path, multicraft_urdf.replace("</robot>", UNCOUPLED_LOOP))
    mech = mc_pin.load(path)
    assert mech.ignored == {name: "in a loop not coupled to the tool's path" for name in ("a_joint", "b_joint")}
    assert mech.ignored_closures == ("gripper_loop",)
    assert [c.name for c in mech.closures] == [c.name for c in multicraft.closures]
    assert [j.name for j in mech.actuated] == [j.name for j in multicraft.actuated]
    assert {j.name for j in mech.passive} == {j.name for j in multicraft.passive}
    readings = multicraft.actuators_from_joints(np.array([0.3, -0.2, 1.0, 0.4, -0.3]))
    assert mech.tool_pose_at(mech.configuration_from_actuators(readings)).isApprox(
        multicraft.tool_pose_at(multicraft.configuration_from_actuators(readings)), 1e-12
    )
    assert run(["info", str(path), "--json", str(tmp_path / "info.json")]) == 0
    info = json.loads((tmp_path / "info.json").read_text())
    assert {row["name"] for row in info["ignored_joints"]} == {"a_joint", "b_joint"}
    assert info["ignored_closures"] == ["gripper_loop"]


def test_columns_of_ignored_joints_are_optional(tmp_path):
    path, tool = erd("tiago")
    mech = mc_pin.load(path, tool=tool)
    data = tmp_path / "d.csv"
    assert run(["simulate", str(path), "--tool", tool, "--out", str(data), "--truth", str(tmp_path / "t.json"), "--poses", "3"]) == 0
    lines = data.read_text().splitlines()
    wheel = next(iter(mech.ignored))
    extra = tmp_path / "extra.csv"
    extra.write_text("\n".join([lines[0] + f",{wheel}"] + [line + ",not-a-number" for line in lines[1:]]) + "\n")
    actuated = [j.name for j in mech.actuated]
    with pytest.raises(MeasurementError, match=wheel):
        read(extra, actuated)
    kept = read(extra, actuated, ignored=list(mech.ignored))
    np.testing.assert_array_equal(kept.readings, read(data, actuated).readings)


@pytest.mark.parametrize("name", sorted(ERD_ROBOTS))
def test_example_robot_data_file_calibrates_with_tool_only(name, tmp_path):
    """simulate -> calibrate -> validate, noise-free, on the installed file with --tool only."""
    path, tool = erd(name)
    data, truth, cal, report = (tmp_path / n for n in ("d.csv", "t.json", "c.urdf", "v.json"))
    common = [str(path), "--tool", tool]
    assert run(["simulate", *common, "--out", str(data), "--truth", str(truth), "--poses", "20"]) == 0
    assert run(["calibrate", str(path), str(data), "--tool", tool, "--out", str(cal)]) == 0
    assert run(["validate", str(path), str(cal), "--tool", tool, "--truth", str(truth), "--poses", "10", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["reduction_percent"] > 99.9


# ------------------------------------------------------------- readings at limits


def _reading_past_the_limit(tmp_path: Path, excess: float) -> tuple[Path, Path, str, float]:
    """TIAGo data whose pose p000 reads its torso ``excess`` past the upper limit, measured on the actual robot."""
    path, tool = erd("tiago")
    data, truth = tmp_path / "d.csv", tmp_path / "t.json"
    assert run(["simulate", str(path), "--tool", tool, "--out", str(data), "--truth", str(truth), "--poses", "20", "--seed", "4"]) == 0
    nominal = mc_pin.load(path, tool=tool)
    actual, _ = read_truth(truth, tool, q_guess=nominal.q_home)
    torso = nominal.arm[0]
    measurements = read(data, [j.name for j in nominal.actuated])
    readings = measurements.readings.copy()
    readings[0, 0] = torso.upper + excess - nominal.offsets[0]
    poses = measurements.tool_poses()
    poses[0] = actual.tool_pose(readings[0] + actual.offsets)  # f of a tree: its arm joints are its actuators
    edited = tmp_path / "edited.csv"
    write_measurements(edited, measurements.pose_ids, [j.name for j in nominal.actuated], readings, poses, False)
    return path, edited, tool, float(readings[0, 0])


def test_reading_a_little_past_a_limit_calibrates_with_a_warning(tmp_path, capsys):
    path, data, tool, reading = _reading_past_the_limit(tmp_path, 2e-4)
    cal = tmp_path / "c.urdf"
    capsys.readouterr()
    assert run(["calibrate", str(path), str(data), "--tool", tool, "--out", str(cal)]) == 0
    out = capsys.readouterr().out
    assert "1 poses read a little beyond a joint limit" in out and "p000" in out
    calibrated = mc_pin.load(cal, tool=tool)
    reading_row = read(data, [j.name for j in calibrated.actuated]).readings[0]
    assert reading_row[0] == reading
    calibrated.configuration_from_actuators(reading_row + calibrated.offsets)  # accepted, no error


def test_reading_far_past_a_limit_is_refused_naming_pose_and_column(tmp_path, capsys):
    path, data, tool, _ = _reading_past_the_limit(tmp_path, 0.05)
    capsys.readouterr()
    assert run(["calibrate", str(path), str(data), "--tool", tool, "--out", str(tmp_path / "c.urdf")]) == 2
    error = capsys.readouterr().err
    torso = mc_pin.load(path, tool=tool).arm[0]
    assert f"pose p000, column '{torso.name}'" in error and "beyond" in error
    assert not (tmp_path / "c.urdf").exists()


# ------------------------------------------------------------------ Hayati's beta

UR10E = Path(__file__).resolve().parent / "models" / "ur10e_on_support.urdf"


def _angle_between_axes(mech, first: str, second: str) -> float:
    """Angle between two arm joints' axes at home, from Pinocchio's joint Jacobians (rad)."""
    data = mech.model.createData()
    pin.computeJointJacobians(mech.model, data, mech.q_home)
    axes = [pin.getJointJacobian(mech.model, data, mech.joints[n].id, pin.WORLD)[3:, mech.joints[n].idx_v] for n in (first, second)]
    return float(np.arctan2(np.linalg.norm(np.cross(*axes)), np.dot(*axes)))


def test_ur10e_parallel_axes_get_hayati_beta_and_30_parameters(tmp_path):
    mech = mc_pin.load(UR10E, tool="tool0")
    params = ParameterSet(mech)
    # Hayati's beta exactly where consecutive axes are parallel (computed here from the axes).
    parallel = [b.name for a, b in zip(mech.arm, mech.arm[1:]) if _angle_between_axes(mech, a.name, b.name) < PARALLEL_BOUND]
    assert [n for n in params.names if n.endswith(".beta")] == [f"{n}.beta" for n in parallel] and len(parallel) == 2
    data, truth, report = tmp_path / "d.csv", tmp_path / "t.json", tmp_path / "r.json"
    assert run(["simulate", str(UR10E), "--tool", "tool0", "--out", str(data), "--truth", str(truth), "--poses", "25"]) == 0
    assert run(["calibrate", str(UR10E), str(data), "--tool", "tool0", "--out", str(tmp_path / "c.urdf"), "--report", str(report)]) == 0
    assert len(json.loads(report.read_text())["estimates"]) == 30


def test_tilted_elbow_is_recovered_through_beta():
    """An elbow axis tilted 1 mrad out of parallel: beta is identified, and the calibrated axes show the tilt."""
    nominal = mc_pin.load(UR10E, tool="tool0")
    params = ParameterSet(nominal)
    beta = next(n for n in params.names if n.endswith(".beta"))  # the first joint parallel to its predecessor
    elbow = beta.split(".")[0]
    names = [j.name for j in nominal.arm]
    previous = names[names.index(elbow) - 1]
    actual = params.apply(np.where(np.array(params.names) == beta, 1e-3, 0.0))
    assert _angle_between_axes(actual, previous, elbow) == pytest.approx(1e-3, rel=1e-6)
    rng = np.random.default_rng(2)
    space = workspace(nominal)
    data = simulate(nominal, actual, space, 25, rng).measurements([j.name for j in nominal.actuated], False)
    result = estimate(nominal, params, data)
    assert beta in result.params.names
    assert result.values[result.params.names.index(beta)] == pytest.approx(1e-3, rel=1e-6)
    assert _angle_between_axes(result.mechanism, previous, elbow) == pytest.approx(1e-3, rel=1e-6)


def test_6d_kinds_on_request_on_a_modified_dh_joint():
    mech = mc_pin.load(UR10E, tool="tool0")
    params = ParameterSet(mech)
    elbow = next(n for n in params.names if n.endswith(".beta")).split(".")[0]
    assert f"{elbow}.rx" not in params.names
    chosen = params.select(f"{elbow}.r*", f"{elbow}.alpha")
    assert chosen.names == [f"{elbow}.alpha", f"{elbow}.rx", f"{elbow}.ry", f"{elbow}.rz"]
    assert params.select(elbow).names == [n for n in params.names if n.startswith(elbow + ".")]  # by owner: the default kinds
    # A 6D error on the MDH joint moves the tool as the same right-multiplied error of its placement.
    delta = np.array([0.0, 1e-3, -2e-3, 0.5e-3])
    moved = chosen.apply(delta)
    expected = pin.Model(mech.model)
    joint = mech.joints[elbow].id
    expected.jointPlacements[joint] = expected.jointPlacements[joint] * pin.exp6(pin.Motion(np.r_[0, 0, 0, delta[1:]]))
    data = expected.createData()
    pin.framesForwardKinematics(expected, data, mech.q_home)
    assert moved.tool_pose_at(mech.q_home).isApprox(data.oMf[mech.tool_frame], 1e-12)


def test_beta_columns_agree_four_ways_at_a_tilted_model():
    """The Jacobian with Hayati's beta, at a model whose beta is not 0: analytic, CasADi and finite differences agree."""
    nominal = mc_pin.load(UR10E, tool="tool0")
    params = ParameterSet(nominal)
    delta = np.where([n.endswith(".beta") for n in params.names], 0.05, 0.0)
    tilted = params.apply(delta)
    _, readings = reachable_poses(tilted, workspace(tilted), np.random.default_rng(3), 2)
    reference = observation_jacobian(tilted, params, readings, "pinocchio", delta)
    for method in ("paper", "autodiff", "finite_diff"):
        other = observation_jacobian(tilted, params, readings, method, delta)
        assert np.abs(other - reference).max() <= 1e-6 * np.abs(reference).max(), method


# ------------------------------------------------------------------------ export


def _perturbed(mech, seed: int):
    """``mech`` with every parameter (offsets, base, tool included) perturbed: what a calibration writes."""
    params = ParameterSet(mech)
    return params.apply(parameter_errors(params, np.random.default_rng(seed)))


def _rising(path: Path) -> dict[str, float]:
    """``<calibration rising>`` per joint, read with lxml (the ROS convention: true = reading + rising)."""
    root = etree.parse(str(path)).getroot()
    return {
        joint.get("name"): float(joint.find("calibration").get("rising"))
        for joint in root.findall("joint")
        if joint.find("calibration") is not None and joint.find("calibration").get("rising") is not None
    }


def _consumers_agree(calibrated, path: Path, tool_link: str, readings: np.ndarray) -> None:
    """Plain Pinocchio and yourdfpy read ``path`` and give the calibrated mechanism's tool poses to 1e-9 m."""
    rising = _rising(path)
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False, load_collision_meshes=False)
    root_link = robot.base_link
    names = [j.name for j in calibrated.actuated]
    for reading in readings:
        q_mc = calibrated.configuration_from_actuators(reading + calibrated.offsets)
        expected = calibrated.tool_pose_at(q_mc)
        # Joint values the ROS way: actuators = reading + rising; the others (passive, ignored) from mc-pin's q.
        values = {n: float(r) + rising.get(n, 0.0) for n, r in zip(names, reading)}
        for joint in calibrated.joints.values():
            if joint.name not in values and joint.nq == 1:
                values[joint.name] = float(q_mc[joint.idx_q])
        q = pin.neutral(model)
        for name, value in values.items():
            q[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        got = data.oMf[model.getFrameId(tool_link, pin.BODY)]
        assert np.abs(got.translation - expected.translation).max() < 1e-9
        assert np.abs(got.rotation - expected.rotation).max() < 1e-9
        robot.update_cfg({n: v for n, v in values.items() if n in robot.actuated_joint_names})
        transform = robot.get_transform(frame_to=tool_link, frame_from=root_link)
        assert np.abs(transform[:3, 3] - expected.translation).max() < 1e-9
        assert np.abs(transform[:3, :3] - expected.rotation).max() < 1e-9


@pytest.mark.parametrize("robot", ["multicraft", "ur10e", "tiago", "ur10e moving tool"])
def test_export_read_by_plain_pinocchio_and_yourdfpy(robot, tmp_path):
    if robot == "multicraft":
        nominal, tool = load_robot("multicraft"), "tool"
    elif robot == "tiago":
        path, tool = erd("tiago")
        nominal = mc_pin.load(path, tool=tool)
    else:
        tool = "wrist_3_link" if robot.endswith("moving tool") else "tool0"
        nominal = mc_pin.load(UR10E, tool=tool)
    calibrated = _perturbed(nominal, 5)
    out = write_urdf(calibrated, tmp_path / "calibrated.urdf")
    tool_link = calibrated_tool_name(pin.buildModelFromUrdf(str(out)), tool)
    assert (tool_link != tool) == robot.endswith("moving tool")
    _, readings = reachable_poses(calibrated, workspace(calibrated), np.random.default_rng(6), 4)
    _consumers_agree(calibrated, out, tool_link, readings)
    # And mc-pin reads it back with the documented --tool.
    again = load_robot(str(out), tool_link)
    for reading in readings:
        q = again.configuration_from_actuators(reading + again.offsets)
        assert again.tool_pose_at(q).isApprox(calibrated.tool_pose_at(calibrated.configuration_from_actuators(reading + calibrated.offsets)), 1e-9)


@pytest.mark.parametrize("robot", ["multicraft", "ur10e"])
def test_base_correction_is_written_once_at_the_root(robot, tmp_path):
    nominal = load_robot("multicraft") if robot == "multicraft" else mc_pin.load(UR10E, tool="tool0")
    params = ParameterSet(nominal).select("base")
    moved = params.apply(np.array([0.01, -0.02, 0.03, 0.01, 0.02, -0.03]))
    out = write_urdf(moved, tmp_path / "c.urdf")
    origins = {}
    for text in (nominal.description.urdf, out.read_text()):
        root = etree.fromstring(text.encode())
        origins[len(origins)] = {
            j.get("name"): etree.tostring(j.find("origin")) if j.find("origin") is not None else None for j in root.findall("joint")
        }
    changed = [name for name in origins[1] if origins[0].get(name, "new") != origins[1][name]]
    assert len(changed) == 1  # one joint carries the base: the root's only fixed joint, or the new one
    back = mc_pin.load(out, tool=nominal.tool_name)
    for k in range(3):
        q = moved.configuration_from_actuators(back.actuator_values(back.q_home) * (1 + 0.01 * k))
        assert back.tool_pose_at(back.configuration_from_actuators(moved.actuator_values(q))).isApprox(moved.tool_pose_at(q), 1e-9)


def test_planar_base_on_the_path_is_held_at_neutral(tmp_path):
    """A mobile base joint (planar) from an odometry frame: not measured, the base parameters take its place."""
    path, tool = erd("tiago")
    root = etree.parse(str(path)).getroot()
    children = {j.find("child").get("link") for j in root.findall("joint")}
    first = next(link.get("name") for link in root.findall("link") if link.get("name") not in children)
    planar = f'<joint name="odom_joint" type="planar"><parent link="odom"/><child link="{first}"/></joint>'
    root.insert(0, etree.fromstring(planar))
    root.insert(0, etree.fromstring('<link name="odom"/>'))
    edited = tmp_path / "mobile.urdf"
    edited.write_bytes(etree.tostring(root))
    mech = mc_pin.load(edited, tool=tool)
    assert "odom_joint" in mech.ignored and "odom_joint" not in [j.name for j in mech.arm]
    assert [j.name for j in mech.arm] == [j.name for j in mc_pin.load(path, tool=tool).arm]
    data, truth, cal, report = (tmp_path / n for n in ("d.csv", "t.json", "c.urdf", "v.json"))
    assert run(["simulate", str(edited), "--tool", tool, "--out", str(data), "--truth", str(truth), "--poses", "20"]) == 0
    assert run(["calibrate", str(edited), str(data), "--tool", tool, "--out", str(cal)]) == 0
    assert run(["validate", str(edited), str(cal), "--tool", tool, "--truth", str(truth), "--poses", "10", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["reduction_percent"] > 99.9


def test_calibrate_names_the_tool_of_a_moving_link_export(tmp_path, capsys):
    """``--tool wrist_3_link``: calibrate says which --tool gives the calibrated tool, and that tool loads."""
    data, truth, cal = tmp_path / "d.csv", tmp_path / "t.json", tmp_path / "c.urdf"
    assert run(["simulate", str(UR10E), "--tool", "wrist_3_link", "--out", str(data), "--truth", str(truth), "--poses", "20"]) == 0
    capsys.readouterr()
    assert run(["calibrate", str(UR10E), str(data), "--tool", "wrist_3_link", "--out", str(cal)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    tool = calibrated_tool_name(pin.buildModelFromUrdf(str(cal)), "wrist_3_link")
    assert tool != "wrist_3_link" and f"load it with --tool {tool}" in out
    actual, _ = read_truth(truth, "wrist_3_link")
    readings = read(data, [j.name for j in actual.actuated]).readings[:3]
    calibrated = mc_pin.load(cal, tool=tool)
    for reading in readings:
        assert calibrated.tool_pose_from_readings(reading).isApprox(actual.tool_pose_from_readings(reading), 1e-9)
