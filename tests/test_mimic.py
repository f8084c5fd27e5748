"""``<mimic>`` joints (mc_pin.mimic): a mimic on the tool's path follows its leader everywhere.

The model: tests/models/mimic_arm.urdf, whose ``wrist_follow`` is ``-2 * elbow + 0.1`` on the
path to the tool, and whose gripper finger ``finger_b_joint`` mimics ``finger_a_joint`` off it.
The independent references are plain Pinocchio reading the same file without mimic joints (the
mimic's value set by hand) and yourdfpy (which applies ``<mimic>`` itself).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from lxml import etree

import mc_pin
from mc_pin.derivatives import observation_jacobian
from mc_pin.estimation import estimate
from mc_pin.exceptions import RobotFileError
from mc_pin.export import write_urdf
from mc_pin.measurements import read
from mc_pin.parameters import ParameterSet
from mc_pin.simulation import parameter_errors, reachable_poses, simulate, workspace

from conftest import run_cli as run
from conftest import write

MIMIC_ARM = Path(__file__).resolve().parent / "models" / "mimic_arm.urdf"
MULTIPLIER, OFFSET = -2.0, 0.1  # wrist_follow = MULTIPLIER * elbow + OFFSET, as the file says


@pytest.fixture(scope="module")
def arm():
    return mc_pin.load(MIMIC_ARM, tool="tool")


def _plain_pose(path: Path, mech, reading: np.ndarray, rising: dict[str, float] | None = None) -> pin.SE3:
    """Tool pose of plain Pinocchio (no mimic joints) with every mimic of the file set to multiplier * leader + offset."""
    model = pin.buildModelFromUrdf(str(path))
    root = etree.parse(str(path)).getroot()
    values = {j.name: float(r) + (rising or {}).get(j.name, 0.0) for j, r in zip(mech.actuated, reading)}
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if mimic is not None and mimic.get("joint") in values:
            values[joint.get("name")] = float(mimic.get("multiplier", 1)) * values[mimic.get("joint")] + float(mimic.get("offset", 0))
    q = pin.neutral(model)
    for name, value in values.items():
        q[model.joints[model.getJointId(name)].idx_q] = value
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId("tool", pin.BODY)]


def _yourdfpy_pose(path: Path, mech, reading: np.ndarray, rising: dict[str, float] | None = None) -> np.ndarray:
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False, load_collision_meshes=False)
    robot.update_cfg({j.name: float(r) + (rising or {}).get(j.name, 0.0) for j, r in zip(mech.actuated, reading)})
    return robot.get_transform(frame_to="tool", frame_from=robot.base_link)


def test_mimic_on_the_path_follows_its_leader_and_is_no_coordinate(arm):
    assert [j.name for j in arm.arm] == [j.name for j in arm.actuated] == ["base_yaw", "shoulder_pitch", "elbow", "wrist_roll"]
    [mimic] = arm.mimics
    assert (mimic.name, mimic.leader, mimic.multiplier, mimic.offset) == ("wrist_follow", "elbow", MULTIPLIER, OFFSET)
    assert [j.name for j in arm.chain] == ["base_yaw", "shoulder_pitch", "elbow", "wrist_follow", "wrist_roll"]
    # The off-path mimic finger is ignored like its leader; its transmission is no actuator.
    assert set(arm.ignored) == {"finger_a_joint", "finger_b_joint"}
    assert "a mimic of 'finger_a_joint'" in arm.ignored["finger_b_joint"]
    assert "wrist_follow" in arm.unread_columns
    rng = np.random.default_rng(0)
    for reading in workspace(arm).sample(rng, 5):
        expected = _plain_pose(MIMIC_ARM, arm, reading)
        assert arm.tool_pose(reading).isApprox(expected, 1e-12)
        np.testing.assert_allclose(_yourdfpy_pose(MIMIC_ARM, arm, reading), expected.homogeneous, atol=1e-12)


def test_tool_jacobian_carries_the_chain_rule(arm):
    """d tool / d elbow = (elbow's own column) + multiplier * (the mimic's column), from plain Pinocchio."""
    plain = pin.buildModelFromUrdf(str(MIMIC_ARM))
    reading = np.array([0.3, -0.4, 0.5, 0.7])
    q = pin.neutral(plain)
    for j, value in zip(arm.arm, reading):
        q[plain.joints[plain.getJointId(j.name)].idx_q] = value
    q[plain.joints[plain.getJointId("wrist_follow")].idx_q] = MULTIPLIER * reading[2] + OFFSET
    data = plain.createData()
    pin.computeJointJacobians(plain, data, q)
    pin.updateFramePlacements(plain, data)
    full = pin.getFrameJacobian(plain, data, plain.getFrameId("tool", pin.BODY), pin.LOCAL_WORLD_ALIGNED)
    column = {n: full[:, plain.joints[plain.getJointId(n)].idx_v] for n in ("base_yaw", "shoulder_pitch", "elbow", "wrist_roll", "wrist_follow")}
    elbow = column["elbow"] + MULTIPLIER * column["wrist_follow"]
    expected = np.column_stack([column["base_yaw"], column["shoulder_pitch"], elbow, column["wrist_roll"]])
    got = arm.tool_jacobian_at(arm.with_arm(arm.q_home, reading))[:, arm.arm_v]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_parameters_of_a_mimic_joint(arm):
    params = ParameterSet(arm)
    assert "wrist_follow.offset" not in params.names  # its value is its leader's: no encoder of its own
    assert "elbow.offset" in params.names
    # Its geometry is modified DH (its origin decomposes), with Hayati's beta: its axis is parallel to the elbow's.
    assert [n for n in params.names if n.startswith("wrist_follow.")] == [f"wrist_follow.{a}" for a in ("alpha", "a", "theta", "d", "beta")]
    assert params.select("wrist_follow.r*").names == ["wrist_follow.rx", "wrist_follow.ry", "wrist_follow.rz"]


def test_jacobians_agree_analytic_autodiff_and_finite_differences(arm):
    params = ParameterSet(arm)
    delta = parameter_errors(params, np.random.default_rng(1))
    perturbed = params.apply(delta)
    _, readings = reachable_poses(perturbed, workspace(perturbed), np.random.default_rng(2), 3)
    reference = observation_jacobian(perturbed, params, readings, "finite_diff", delta)
    scale = np.abs(reference).max()
    for method in ("pinocchio", "paper", "autodiff"):
        other = observation_jacobian(perturbed, params, readings, method, delta)
        assert np.abs(other - reference).max() <= 1e-6 * scale, method
    # The elbow offset's column carries the mimic: it differs from the elbow theta's by the mimic's motion.
    names = params.names
    offset, theta = reference[:, names.index("elbow.offset")], reference[:, names.index("elbow.theta")]
    assert np.abs(offset - theta).max() > 1e-3 * scale


def test_simulate_calibrate_validate_noise_free(tmp_path):
    data, truth, cal, report = (tmp_path / n for n in ("d.csv", "t.json", "c.urdf", "v.json"))
    model = str(MIMIC_ARM)
    assert run(["simulate", model, "--tool", "tool", "--out", str(data), "--truth", str(truth), "--poses", "30"]) == 0
    assert "wrist_follow" not in data.read_text().splitlines()[0].split(",")
    assert run(["calibrate", model, str(data), "--tool", "tool", "--out", str(cal)]) == 0
    assert run(["validate", model, str(cal), "--tool", "tool", "--truth", str(truth), "--poses", "10", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["reduction_percent"] > 99.9
    mimics = [j.find("mimic") for j in etree.parse(str(cal)).getroot().findall("joint") if j.find("mimic") is not None]
    assert [(m.get("joint"), m.get("multiplier"), m.get("offset")) for m in mimics] == [("elbow", "-2", "0.1"), ("finger_a_joint", None, None)]


def test_calibrated_file_reloads_with_the_same_tool_poses(arm, tmp_path):
    """Estimate a perturbed truth, export, reload: the same tool poses to 1e-9 m, and plain Pinocchio
    and yourdfpy (offsets added the ROS way) agree with it."""
    params = ParameterSet(arm)
    actual = params.apply(parameter_errors(params, np.random.default_rng(3)))
    names = [j.name for j in arm.actuated]
    measurements = simulate(arm, actual, workspace(arm), 30, np.random.default_rng(4)).measurements(names, False)
    result = estimate(arm, params, measurements)
    out = write_urdf(result.mechanism, tmp_path / "calibrated.urdf")
    again = mc_pin.load(out, tool="tool")
    assert [m.name for m in again.mimics] == ["wrist_follow"]
    root = etree.parse(str(out)).getroot()
    rising = {j.get("name"): float(j.find("calibration").get("rising")) for j in root.findall("joint") if j.find("calibration") is not None}
    assert "wrist_follow" not in rising
    for reading in measurements.readings[:5]:
        expected = result.mechanism.tool_pose_from_readings(reading)
        assert again.tool_pose_from_readings(reading).isApprox(expected, 1e-9)
        assert actual.tool_pose_from_readings(reading).isApprox(expected, 1e-9)
        assert np.abs(_plain_pose(out, again, reading, rising).homogeneous - expected.homogeneous).max() < 1e-9
        assert np.abs(_yourdfpy_pose(out, again, reading, rising) - expected.homogeneous).max() < 1e-9


def test_a_column_of_the_mimic_joint_is_ignored(arm, tmp_path):
    data = tmp_path / "d.csv"
    assert run(["simulate", str(MIMIC_ARM), "--tool", "tool", "--out", str(data), "--truth", str(tmp_path / "t.json"), "--poses", "3"]) == 0
    lines = data.read_text().splitlines()
    extra = tmp_path / "extra.csv"
    extra.write_text("\n".join([lines[0] + ",wrist_follow"] + [line + ",123.0" for line in lines[1:]]) + "\n")
    names = [j.name for j in arm.actuated]
    np.testing.assert_array_equal(read(extra, names, ignored=arm.unread_columns).readings, read(data, names).readings)


def _edited(tmp_path: Path, joint: str, **attributes: str) -> Path:
    root = etree.parse(str(MIMIC_ARM)).getroot()
    element = next(j for j in root.findall("joint") if j.get("name") == joint)
    for key, value in attributes.items():
        if key == "mimic":
            element.find("mimic").set("joint", value)
        else:
            element.set(key, value)
    return write(tmp_path, etree.tostring(root).decode(), f"{joint}_{'_'.join(attributes.values())}.urdf")


def test_a_mimic_of_a_mimic_composes(tmp_path):
    """wrist_roll = 0.5 * wrist_follow - 0.2 = 0.5 * (-2 * elbow + 0.1) - 0.2."""
    text = MIMIC_ARM.read_text().replace(
        '<limit lower="-3" upper="3" effort="10" velocity="1"/>\n  </joint>\n  <joint name="tool_joint"',
        '<limit lower="-3" upper="3" effort="10" velocity="1"/>\n    <mimic joint="wrist_follow" multiplier="0.5" offset="-0.2"/>\n'
        '  </joint>\n  <joint name="tool_joint"',
    )
    path = write(tmp_path, text)
    mech = mc_pin.load(path, tool="tool")
    assert [(m.name, m.leader) for m in mech.mimics] == [("wrist_follow", "elbow"), ("wrist_roll", "elbow")]
    assert [(m.multiplier, m.offset) for m in mech.mimics] == [(-2.0, 0.1), (-1.0, pytest.approx(-0.15, abs=1e-15))]
    assert [j.name for j in mech.arm] == ["base_yaw", "shoulder_pitch", "elbow"]
    for reading in workspace(mech).sample(np.random.default_rng(5), 3):
        assert mech.tool_pose(reading).isApprox(_plain_pose(path, mech, reading), 1e-12)


def test_a_mimic_that_moves_the_tool_and_cannot_follow_is_refused(tmp_path):
    # Pinocchio's mimic joints cannot follow a continuous joint.
    continuous = _edited(tmp_path, "elbow", type="continuous")
    with pytest.raises(RobotFileError, match="wrist_follow.*continuous"):
        mc_pin.load(continuous, tool="tool")
    # A leader that cannot move the tool: a joint on another branch of the base (first in Pinocchio's order).
    side = '<link name="side"/><joint name="aside_joint" type="revolute"><parent link="base"/><child link="side"/>' \
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
    text = _edited(tmp_path, "wrist_follow", mimic="aside_joint").read_text().replace('<link name="base"/>', '<link name="base"/>' + side)
    off_path = write(tmp_path, text, "off_path.urdf")
    with pytest.raises(RobotFileError, match="wrist_follow.*its leader 'aside_joint' does not"):
        mc_pin.load(off_path, tool="tool")
    assert run(["info", str(off_path), "--tool", "tool"]) == 2
    # A leader after it in the tree (Pinocchio cannot represent it).
    with pytest.raises(RobotFileError, match="wrist_follow.*comes after it"):
        mc_pin.load(_edited(tmp_path, "wrist_follow", mimic="finger_a_joint"), tool="tool")
    # Off the path the same mimic is ignored: a tool before it loads.
    assert [j.name for j in mc_pin.load(continuous, tool="forearm").arm] == ["base_yaw", "shoulder_pitch", "elbow"]


def _fivebar(tmp_path: Path, mimic_joint: str, leader: str, motors: str) -> Path:
    """The Gepetto 5-bar with ``mimic_joint`` a mimic of ``leader`` (-2 * leader + 0.1) and motors ``motors``."""
    folder = Path(__file__).resolve().parent / "models" / "5bar_linkage"
    text = (folder / "robot.urdf").read_text()
    head = f'<joint name="{mimic_joint}" type="revolute">'
    write(tmp_path, text.replace(head, head + f'<mimic joint="{leader}" multiplier="-2" offset="0.1"/>'))
    (tmp_path / "robot.yaml").write_text(f"closed_loop: [['closedloop1_A', 'closedloop1_B']]\ntype: ['6d']\nname_mot: [{motors}]\n")
    return tmp_path


def test_a_mimic_in_a_loop_follows_its_leader(tmp_path):
    """free1 = -2 * mot1 + 0.1 inside the 5-bar's loop, mot1 the only motor: the loop closes with the
    mimic at its value (checked on plain Pinocchio), and the Jacobians agree three ways."""
    mech = mc_pin.load(_fivebar(tmp_path, "free1", "mot1", "mot1"), tool="effector")
    assert [m.name for m in mech.mimics] == ["free1"] and mech.mobility == 1
    assert [j.name for j in mech.actuated] == ["mot1"] and "free1" not in mech.joints
    plain = pin.buildModelFromUrdf(str(tmp_path / "robot.urdf"))
    data = plain.createData()
    _, reached = reachable_poses(mech, workspace(mech), np.random.default_rng(2), 3)
    for (reading,) in reached:
        q = mech.configuration_from_actuators(np.array([reading]))
        full = pin.neutral(plain)
        for joint in mech.joints.values():
            full[plain.joints[plain.getJointId(joint.name)].idx_q] = q[joint.idx_q]
        full[plain.joints[plain.getJointId("free1")].idx_q] = MULTIPLIER * reading + OFFSET
        pin.framesForwardKinematics(plain, data, full)
        a, b = (data.oMf[plain.getFrameId(n)] for n in ("closedloop1_A", "closedloop1_B"))
        assert a.isApprox(b, 1e-10)  # the loop is closed with the mimic where its leader puts it
        assert mech.tool_pose_at(q).isApprox(data.oMf[plain.getFrameId("effector")], 1e-12)
    params = ParameterSet(mech).select("*.x", "*.y", "*.rz", "*.offset")  # in-plane: a planar loop closes under them
    delta = parameter_errors(params, np.random.default_rng(0))
    perturbed = params.apply(delta)
    _, readings = reachable_poses(perturbed, workspace(perturbed), np.random.default_rng(1), 3)
    reference = observation_jacobian(perturbed, params, readings, "finite_diff", delta)
    for method in ("pinocchio", "autodiff"):
        other = observation_jacobian(perturbed, params, readings, method, delta)
        assert np.abs(other - reference).max() <= 1e-6 * np.abs(reference).max(), method


def test_a_mimic_on_the_path_must_follow_an_arm_joint(tmp_path):
    """mot2 (on the path to the effector) following mot1 (off it): f(j_v) would not be a function of j_v."""
    with pytest.raises(RobotFileError, match="mot2.*its leader 'mot1' is not"):
        mc_pin.load(_fivebar(tmp_path, "mot2", "mot1", "mot1"), tool="effector")


def test_a_mimic_off_the_loops_is_ignored(tmp_path):
    folder = Path(__file__).resolve().parent / "models" / "5bar_linkage"
    text = (folder / "robot.urdf").read_text()
    (tmp_path / "robot.yaml").write_text((folder / "robot.yaml").read_text())
    finger = (
        '<link name="finger_a"/><link name="finger_b"/>'
        '<joint name="fa" type="prismatic"><parent link="effector"/><child link="finger_a"/><axis xyz="1 0 0"/>'
        '<limit lower="0" upper="0.01" effort="1" velocity="1"/></joint>'
        '<joint name="fb" type="prismatic"><parent link="effector"/><child link="finger_b"/><axis xyz="1 0 0"/>'
        '<limit lower="0" upper="0.01" effort="1" velocity="1"/><mimic joint="fa"/></joint></robot>'
    )
    write(tmp_path, text.replace("</robot>", finger))
    mech = mc_pin.load(tmp_path, tool="effector")
    assert {"fa", "fb"} <= set(mech.ignored) and not mech.mimics
