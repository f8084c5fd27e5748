"""Calibrated URDF export: round trips through mc_pin.load, what is kept, what is refused."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from lxml import etree

import mc_pin
from mc_pin.assembly import ASSEMBLY_STATE
from mc_pin.exceptions import OutputError
from mc_pin.export import BASE_LINK, check_tool_exportable, to_urdf, write_urdf
from mc_pin.paper.multicraft import L_RANGE, THETA_MAX, load_multicraft
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot, resolve

from conftest import write

FIVE_BAR = Path(__file__).parent / "models" / "5bar_linkage"


@pytest.fixture(scope="module")
def multicraft_cal(multicraft):
    params = ParameterSet(multicraft)
    delta = np.random.default_rng(11).normal(0.0, 1e-3, len(params))
    return params.apply(delta)


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def ur5_cal(ur5):
    params = ParameterSet(ur5)
    assert {f"base.{a}" for a in ("x", "y", "z", "rx", "ry", "rz")} <= set(params.names)
    assert {f"tool.{a}" for a in ("x", "y", "z", "rx", "ry", "rz")} <= set(params.names)
    delta = np.random.default_rng(12).normal(0.0, 1e-3, len(params))
    return params.apply(delta)


def arm_poses(mech, count: int, seed: int) -> np.ndarray:
    """Random arm joints in the paper's workspace (theta in [-45, 45] deg, l in [0.8, 1.4] m)."""
    rng = np.random.default_rng(seed)
    j_v = rng.uniform(-THETA_MAX, THETA_MAX, (count, mech.n_arm))
    for k, joint in enumerate(mech.arm):
        if joint.name == "arm_l":
            j_v[:, k] = rng.uniform(*L_RANGE, count)
    return j_v


def max_difference(a: pin.SE3, b: pin.SE3) -> float:
    return float(np.abs(a.homogeneous - b.homogeneous).max())


def assert_same_mechanism(cal, back, readings: np.ndarray, tol: float = 1e-12) -> None:
    """Same closures, actuators, offsets, geometry and tool poses at the given encoder readings."""
    assert [(c.name, c.kind, c.link1, c.link2) for c in back.closures] == [
        (c.name, c.kind, c.link1, c.link2) for c in cal.closures
    ]
    assert [j.name for j in back.actuated] == [j.name for j in cal.actuated]
    assert [j.name for j in back.arm] == [j.name for j in cal.arm]
    np.testing.assert_array_equal(back.offsets, cal.offsets)
    for j in range(1, cal.model.njoints):
        assert max_difference(back.model.jointPlacements[j], cal.model.jointPlacements[j]) < tol
    assert max_difference(back.model.frames[back.tool_frame].placement, cal.model.frames[cal.tool_frame].placement) < tol
    for c_back, c_cal in zip(back.closures, cal.closures):
        assert max_difference(c_back.frame1_to_joint1, c_cal.frame1_to_joint1) < tol
        assert max_difference(c_back.frame2_to_joint2, c_cal.frame2_to_joint2) < tol
    q_cal = q_back = None
    for reading in readings:
        q_cal = cal.configuration_from_actuators(reading + cal.offsets, q_cal)
        q_back = back.configuration_from_actuators(reading + back.offsets, q_back)
        assert max_difference(cal.tool_pose_at(q_cal), back.tool_pose_at(q_back)) < tol


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("wrist", [False, True])
def test_multicraft_round_trip(tmp_path, multicraft, multicraft_cal, wrist):
    nominal = multicraft if not wrist else load_multicraft(wrist_rotation=True)
    if wrist:
        params = ParameterSet(nominal)
        cal = params.apply(np.random.default_rng(13).normal(0.0, 1e-3, len(params)))
    else:
        cal = multicraft_cal
    path = write_urdf(cal, tmp_path / "cal.urdf")
    assert path == tmp_path / "cal.urdf"
    back = mc_pin.load(path)
    # encoder readings of random poses in the paper's workspace
    readings = cal.actuators_from_joints(arm_poses(cal, 12, 5)).values - cal.offsets
    assert_same_mechanism(cal, back, readings)
    # the calibration is not a no-op: the nominal robot is far off
    q_nom = nominal.configuration_from_actuators(readings[0] + nominal.offsets)
    q_cal = cal.configuration_from_actuators(readings[0] + cal.offsets)
    assert max_difference(nominal.tool_pose_at(q_nom), cal.tool_pose_at(q_cal)) > 1e-4


def test_ur5_round_trip_with_base_and_tool(tmp_path, ur5, ur5_cal):
    back = mc_pin.load(write_urdf(ur5_cal, tmp_path / "ur5_cal.urdf"), tool="tool0")
    rng = np.random.default_rng(3)
    ranges = ur5.actuator_ranges()
    readings = rng.uniform(np.maximum(ranges[:, 0], -3.0), np.minimum(ranges[:, 1], 3.0), (20, ur5.n_actuated))
    assert_same_mechanism(ur5_cal, back, readings)
    # base.* and tool.* really moved the robot
    assert max_difference(ur5_cal.tool_pose(np.zeros(6)), ur5.tool_pose(np.zeros(6))) > 1e-4


def test_base_and_tool_alone(tmp_path, ur5):
    params = ParameterSet(ur5).select("base", "tool")
    cal = params.apply(np.full(len(params), 2e-3))
    back = mc_pin.load(write_urdf(cal, tmp_path / "cal.urdf"), tool="tool0")
    readings = np.random.default_rng(4).uniform(-2.0, 2.0, (10, 6))
    assert_same_mechanism(cal, back, readings)


def test_export_of_an_export(tmp_path, multicraft_cal):
    """Recalibrating a calibrated file: offsets updated in place, one provenance comment."""
    first = write_urdf(multicraft_cal, tmp_path / "cal1.urdf")
    loaded = mc_pin.load(first)
    params = ParameterSet(loaded)
    again = params.apply(np.random.default_rng(7).normal(0.0, 1e-4, len(params)))
    second = write_urdf(again, tmp_path / "cal2.urdf", inputs=[first])
    text = second.read_text()
    assert text.count("Calibrated by mc-pin") == 1
    root = etree.fromstring(text.encode())
    for joint in again.actuated:
        element = root.find(f"joint[@name='{joint.name}']")
        assert len(element.findall("calibration")) == 1
    readings = again.actuators_from_joints(arm_poses(again, 4, 6)).values - again.offsets
    assert_same_mechanism(again, mc_pin.load(second), readings)


def test_five_bar_sidecar(tmp_path):
    nominal = mc_pin.load(FIVE_BAR, tool="effector")
    params = ParameterSet(nominal).select("base", "*.offset", "tool")
    cal = params.apply(np.random.default_rng(8).normal(0.0, 1e-3, len(params)))
    folder = tmp_path / "calibrated"
    folder.mkdir()
    shutil.copy(FIVE_BAR / "robot.yaml", folder / "robot.yaml")
    write_urdf(cal, folder / "robot.urdf")
    back = mc_pin.load(folder, tool="effector")
    readings = (cal.actuator_values(cal.q_home) - cal.offsets)[None, :] + np.array([[0.0, 0.0], [0.05, -0.03]])
    assert_same_mechanism(cal, back, readings)


def test_five_bar_sidecar_frame2_refused(tmp_path):
    """Sidecar closures name frames: a moved closure frame cannot be written (and is no parameter)."""
    nominal = mc_pin.load(FIVE_BAR, tool="effector")
    assert not any(".frame2." in name for name in ParameterSet(nominal).names)
    closure = nominal.closures[0]
    moved = closure.with_frame2(closure.frame2_to_joint2 * pin.exp6(np.array([0, 0, 0, 0, 0, 1e-4])))
    cal = nominal.derived(pin.Model(nominal.model), [moved])
    with pytest.raises(OutputError, match="loop1"):
        to_urdf(cal)
    assert not (tmp_path / "robot.urdf").exists()


def test_serial_arm_without_transmissions(tmp_path):
    """The arm joints are the motors: transmissions are added so that the offsets load back."""
    links = "".join(f'<link name="l{k}"/>' for k in range(4)) + '<link name="tool"/>'
    joints = "".join(
        f'<joint name="j{k}" type="revolute"><parent link="l{k}"/><child link="l{k + 1}"/>'
        + ('<origin xyz="0 0 0.3" rpy="0 0 0"/>' if k else "")  # j0 has no origin: one is created
        + f'<axis xyz="{"0 0 1" if k % 2 == 0 else "0 1 0"}"/>'
        f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        for k in range(3)
    )
    tool = '<joint name="tool_mount" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.1 0 0"/></joint>'
    # a camera on the tool: the calibrated tool frame moves, the camera stays (the mechanism says so)
    tool += (
        '<link name="camera"/><joint name="camera_mount" type="fixed"><parent link="tool"/><child link="camera"/>'
        '<origin xyz="0 0.05 0" rpy="0.1 0 0"/></joint>'
    )
    source = tmp_path / "arm.urdf"
    source.write_text(f'<robot name="arm">{links}{joints}{tool}</robot>')
    nominal = mc_pin.load(source)
    params = ParameterSet(nominal)
    cal = params.apply(np.random.default_rng(9).normal(0.0, 1e-3, len(params)))
    assert np.all(cal.offsets != 0.0)
    out = write_urdf(cal, tmp_path / "cal.urdf")
    text = out.read_text()
    assert text.count("<transmission") == 3
    back = mc_pin.load(out)
    readings = np.random.default_rng(10).uniform(-2.0, 2.0, (10, 3))
    assert_same_mechanism(cal, back, readings)
    camera_cal, camera_back = (m.model.frames[m.model.getFrameId("camera", pin.BODY)] for m in (cal, back))
    assert max_difference(camera_back.placement, camera_cal.placement) < 1e-15


# ---------------------------------------------------------- what is kept as is


def test_nominal_export_keeps_every_number(multicraft, ur5):
    for mech in (multicraft, ur5):
        original = etree.fromstring(mech.description.urdf.encode())
        exported = etree.fromstring(to_urdf(mech).encode())
        for a, b in zip(original.iter("origin", "frame1", "frame2"), exported.iter("origin", "frame1", "frame2")):
            assert (a.get("xyz"), a.get("rpy")) == (b.get("xyz"), b.get("rpy"))
        assert exported.find(".//calibration") is None


def test_other_elements_survive(tmp_path, ur5, ur5_cal, multicraft, multicraft_cal):
    for nominal, cal in ((ur5, ur5_cal), (multicraft, multicraft_cal)):
        parser = etree.XMLParser(remove_comments=False)
        original = etree.fromstring(nominal.description.urdf.encode(), parser)
        exported = etree.fromstring(to_urdf(cal).encode(), parser)
        # A mechanism with loops gets its assembly configuration (mc_pin.assembly), one <joint> per joint.
        states = exported.findall("group_state")
        assert len(states) == (1 if cal.closures else 0)
        for state in states:
            assert state.get("name") == ASSEMBLY_STATE
            exported.remove(state)
        # The base correction is written once, at the root: one new link and fixed joint when the
        # root link's children are not a single fixed joint (export.BASE_LINK).
        added = {"link": [BASE_LINK], "joint": [BASE_LINK + "_joint"]}
        for tag in ("link", "joint", "transmission", "loop_closure", "limit", "axis", "visual", "collision", "inertial", "mimic"):
            names = [e.get("name") for e in exported.findall(f".//{tag}") if e.get("name") not in added.get(tag, [])]
            assert len(original.findall(f".//{tag}")) == len(names), tag
        assert [etree.tostring(e) for e in original.iter("transmission")] == [
            etree.tostring(e) for e in exported.iter("transmission")
        ]
        assert [dict(e.attrib) for e in original.iter("limit")] == [dict(e.attrib) for e in exported.iter("limit")]
        assert [dict(e.attrib) for e in original.iter("loop_closure")] == [dict(e.attrib) for e in exported.iter("loop_closure")]
        # every comment kept, one added
        comments = [c.text for c in original.getroottree().iter(etree.Comment)]
        exported_comments = [c.text for c in exported.getroottree().iter(etree.Comment)]
        assert len(exported_comments) == len(comments) + 1
        assert set(comments) <= set(exported_comments)
        # visuals and inertials untouched (only joint origins are rewritten)
        for tag in ("visual", "inertial", "collision"):
            assert [etree.tostring(e) for e in original.iter(tag)] == [etree.tostring(e) for e in exported.iter(tag)]
        # encoder offsets as ROS robot_calibration writes them
        for joint, offset in zip(cal.actuated, cal.offsets):
            assert float(exported.find(f"joint[@name='{joint.name}']/calibration").get("rising")) == offset


def test_yourdfpy_loads_the_export_and_agrees(tmp_path, ur5_cal, multicraft_cal):
    """Other URDF tools ignore the extra elements, and see the calibrated serial chain."""
    for cal, tool in ((ur5_cal, "tool0"), (multicraft_cal, "tool")):
        path = write_urdf(cal, tmp_path / f"{tool}.urdf")
        robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True, load_collision_meshes=False)
        assert set(robot.joint_names) == {e.get("name") for e in etree.parse(str(path)).getroot().findall("joint")}
        readings = (
            cal.actuators_from_joints(arm_poses(cal, 3, 1)).values - cal.offsets
            if cal.closures
            else np.random.default_rng(2).uniform(-2.0, 2.0, (3, 6))
        )
        for reading in readings:
            q = cal.configuration_from_actuators(reading + cal.offsets)
            config = {name: float(q[joint.idx_q]) for name, joint in cal.joints.items()}
            robot.update_cfg({name: config[name] for name in robot.actuated_joint_names})
            expected = cal.tool_pose_at(q).homogeneous
            np.testing.assert_allclose(robot.get_transform(tool, robot.base_link), expected, atol=1e-9)


# ---------------------------------------------------------------------- refusals


def test_refuses_to_overwrite_inputs(tmp_path, multicraft_cal):
    data = tmp_path / "data.csv"
    data.write_text("pose\n")
    with pytest.raises(OutputError, match="refusing to overwrite"):
        write_urdf(multicraft_cal, data, inputs=[data])
    assert data.read_text() == "pose\n"


def test_refuses_to_overwrite_the_robot_file(tmp_path, ur5):
    source = tmp_path / "ur5.urdf"
    shutil.copy(resolve("ur5").path, source)
    mech = mc_pin.load(source, tool="tool0")
    cal = ParameterSet(mech).select("shoulder_pan_joint.offset").apply([1e-3])
    before = source.read_bytes()
    with pytest.raises(OutputError, match="refusing to overwrite"):
        write_urdf(cal, source)
    link = tmp_path / "link.urdf"
    link.symlink_to(source)
    with pytest.raises(OutputError, match="refusing to overwrite"):
        write_urdf(cal, link)
    assert source.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_missing_folder(tmp_path, ur5_cal):
    with pytest.raises(OutputError, match="does not exist"):
        write_urdf(ur5_cal, tmp_path / "nowhere" / "cal.urdf")


def test_tool_on_a_movable_joint_gets_its_own_link(ur5, tmp_path):
    mech = load_robot("ur5", tool="wrist_3_link")
    params = ParameterSet(mech)
    moved = params.select("tool.x").apply([1e-3])
    text = to_urdf(moved)
    back = mc_pin.load(write(tmp_path, text), tool="wrist_3_link_calibrated")
    assert back.tool_pose_at(mech.q_home).isApprox(moved.tool_pose_at(mech.q_home), 1e-12)
    # A second calibration at the moving link: the new link's name is taken, refused before any fit.
    with pytest.raises(OutputError, match="--tool wrist_3_link_calibrated"):
        check_tool_exportable(mc_pin.load(write(tmp_path, text, "again.urdf"), tool="wrist_3_link"))
    # the joints alone are fine
    joints = params.select("wrist_3_joint")
    cal = joints.apply(np.full(len(joints), 1e-3))
    back_text = to_urdf(cal)
    assert "Calibrated by mc-pin" in back_text


def moved_body_frame(mech, link: str):
    model = pin.Model(mech.model)
    frame_id = model.getFrameId(link, pin.BODY)
    frame = model.frames[frame_id]
    frame.placement = frame.placement * pin.SE3(np.eye(3), np.array([1e-3, 0.0, 0.0]))
    model.frames[frame_id] = frame
    return mech.derived(model, mech.closures), frame_id


def test_moved_link_frames(tmp_path, ur5):
    """A link after a fixed joint moves with its joint's origin; one at a movable joint cannot move."""
    moved, frame_id = moved_body_frame(ur5, "ee_link")
    back = mc_pin.load(write_urdf(moved, tmp_path / "cal.urdf"), tool="tool0")
    assert max_difference(back.model.frames[frame_id].placement, moved.model.frames[frame_id].placement) < 1e-15
    odd, _ = moved_body_frame(ur5, "wrist_3_link")
    with pytest.raises(OutputError, match="wrist_3_link"):
        to_urdf(odd)
