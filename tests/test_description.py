"""Loading robot descriptions: joint classes, the Gepetto folder format, every rejection, `mc-pin info`.

Bad files are made by editing the expanded MultiCraft URDF (or the 5-bar's
YAML) and written to tmp_path; each rejection checks the exception type and
that the message names the element at fault.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from lxml import etree

import mc_pin
from mc_pin import cli
from mc_pin.description import parse, read
from mc_pin.exceptions import (
    ClosureTypeError,
    MalformedXMLError,
    McPinError,
    MissingFileError,
    MultipleParentsError,
    UnderdeterminedError,
    UnknownFrameError,
    UnknownJointError,
)
from mc_pin.robots import resolve

from conftest import FIVEBAR, REPO, write

LEGS = [f"leg{i}" for i in range(1, 6)]


def edited(text: str, change) -> str:
    """The URDF text after ``change(root)`` edits its lxml tree in place."""
    root = etree.fromstring(text.encode("utf-8"))
    change(root)
    return etree.tostring(root, encoding="unicode")


def only(root: etree._Element, path: str) -> etree._Element:
    found = root.findall(path)
    assert len(found) == 1, path
    return found[0]


# --- what a good file gives ----------------------------------------------------


def test_multicraft_joint_classes_follow_the_design(multicraft, multicraft6) -> None:
    """Arm = theta1, theta2, l, theta4, theta5 [, theta6]; actuators = the five legs [+ theta6]."""
    arm5 = ["arm_theta1", "arm_theta2", "arm_l", "arm_theta4", "arm_theta5"]
    assert [j.name for j in multicraft.arm] == arm5
    assert sorted(j.name for j in multicraft.actuated) == sorted(f"{leg}_length" for leg in LEGS)
    assert [j.name for j in multicraft6.arm] == arm5 + ["arm_theta6"]
    assert sorted(j.name for j in multicraft6.actuated) == sorted([f"{leg}_length" for leg in LEGS] + ["arm_theta6"])
    # Passive: the two revolute joints of each leg's proximal universal joint.
    assert sorted(j.name for j in multicraft.passive) == sorted(f"{leg}_u{k}" for leg in LEGS for k in (1, 2))
    # One 3d closure per leg, at the distal universal-joint centre.
    assert sorted(c.name for c in multicraft.closures) == LEGS
    assert all(c.kind == "3d" for c in multicraft.closures)
    assert (multicraft.mobility, multicraft6.mobility) == (5, 6)
    assert multicraft.independent and multicraft6.independent


def test_multicraft_home_is_assembled(multicraft) -> None:
    """At q_home every distal joint centre (rod end) coincides with its point on the arm, checked with frames."""
    model = multicraft.model
    data = model.createData()
    pin.forwardKinematics(model, data, multicraft.q_home)
    for closure in multicraft.closures:
        p1 = (data.oMi[closure.joint1] * closure.frame1_to_joint1).translation
        p2 = (data.oMi[closure.joint2] * closure.frame2_to_joint2).translation
        assert np.linalg.norm(p2 - p1) < 1e-11, closure.name


def test_fivebar_loads_from_its_folder(fivebar) -> None:
    """robot.urdf + robot.yaml: one 6d closure, motors mot1 and mot2, arm = path to `effector`."""
    assert [j.name for j in fivebar.actuated] == ["mot1", "mot2"]
    assert [j.name for j in fivebar.arm] == ["mot2", "free2"]
    assert len(fivebar.closures) == 1
    closure = fivebar.closures[0]
    assert closure.kind == "6d"
    assert {closure.link1, closure.link2} == {"closedloop1_A", "closedloop1_B"}
    assert fivebar.mobility == 2  # a planar 5-bar linkage has two degrees of freedom
    assert fivebar.independent


def test_fivebar_neutral_is_not_assembled_and_home_is(fivebar) -> None:
    """q = 0 leaves the closure frames 0.3 m apart; q_home makes them coincide (position and axes)."""
    model = fivebar.model
    data = model.createData()

    def frames(q):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        return [data.oMf[model.getFrameId(name)].copy() for name in ("closedloop1_A", "closedloop1_B")]

    a, b = frames(pin.neutral(model))
    assert np.linalg.norm(a.translation - b.translation) == pytest.approx(0.3, abs=1e-9)
    a, b = frames(fivebar.q_home)
    assert np.linalg.norm(a.translation - b.translation) < 1e-11
    assert np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)) < 1e-11


def test_xacro_and_expanded_urdf_give_the_same_model(multicraft, multicraft_urdf, tmp_path) -> None:
    path = write(tmp_path, multicraft_urdf)
    mech = mc_pin.load(path)
    assert mech.model.names.tolist() == multicraft.model.names.tolist()
    for i in range(1, mech.model.njoints):
        assert mech.model.jointPlacements[i].isApprox(multicraft.model.jointPlacements[i], 1e-12)
    assert [c.name for c in mech.closures] == [c.name for c in multicraft.closures]


def test_encoder_offsets_are_read_from_calibration_rising(multicraft_urdf) -> None:
    def add_offset(root):
        joint = only(root, "joint[@name='leg2_length']")
        etree.SubElement(joint, "calibration", rising="0.0015")

    description = parse(edited(multicraft_urdf, add_offset), "inline.urdf")
    assert description.offsets == {"leg2_length": 0.0015}


# --- rejections -----------------------------------------------------------------


def test_missing_file(tmp_path) -> None:
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(MissingFileError) as caught:
        mc_pin.load(path)
    assert str(path) in str(caught.value)


def test_folder_without_yaml_names_the_missing_file(tmp_path) -> None:
    folder = tmp_path / "robot"
    folder.mkdir()
    (folder / "robot.urdf").write_text((FIVEBAR / "robot.urdf").read_text(encoding="utf-8"), encoding="utf-8")
    with pytest.raises(MissingFileError) as caught:
        read(folder)
    assert "robot.yaml" in str(caught.value)


def test_malformed_xml_names_file_and_line(multicraft_urdf, tmp_path) -> None:
    text = multicraft_urdf.replace("<robot", "<robot\n", 1)
    cut = text.index('<joint name="arm_l"')
    path = write(tmp_path, text[:cut] + "<joint name='arm_l' type='prismatic'\n<parent/>" + text[cut:])
    with pytest.raises(MalformedXMLError) as caught:
        mc_pin.load(path)
    message = str(caught.value)
    assert str(path) in message
    assert f"{path}:" in message and "malformed XML" in message  # file:line


def test_xacro_error_is_a_malformed_file(tmp_path) -> None:
    path = write(tmp_path, '<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:oops/></robot>', "bad.urdf.xacro")
    with pytest.raises(MalformedXMLError) as caught:
        mc_pin.load(path)
    assert str(path) in str(caught.value)


def test_closure_naming_an_unknown_link(multicraft_urdf, tmp_path) -> None:
    def rename(root):
        only(root, "loop_closure[@name='leg2']/frame2").set("link", "no_such_tube")

    with pytest.raises(UnknownFrameError) as caught:
        mc_pin.load(write(tmp_path, edited(multicraft_urdf, rename)))
    assert "no_such_tube" in str(caught.value)
    assert "leg2" in str(caught.value)


def test_transmission_naming_an_unknown_joint(multicraft_urdf, tmp_path) -> None:
    def rename(root):
        only(root, "transmission[@name='leg3_drive']/joint").set("name", "leg9_length")

    with pytest.raises(UnknownJointError) as caught:
        mc_pin.load(write(tmp_path, edited(multicraft_urdf, rename)))
    assert "leg9_length" in str(caught.value)
    assert "leg3_drive" in str(caught.value)


def test_transmission_naming_a_fixed_joint_is_ignored(multicraft_urdf, multicraft, tmp_path) -> None:
    """A transmission on a fixed joint (a gripper's on a fixed finger) is no error: it is listed as ignored."""

    def add(root):
        transmission = etree.SubElement(root, "transmission", name="mount_drive")
        etree.SubElement(transmission, "joint", name="tool_mount")

    mech = mc_pin.load(write(tmp_path, edited(multicraft_urdf, add)))
    assert mech.ignored == {"tool_mount": "transmission on a fixed joint"}
    assert [j.name for j in mech.actuated] == [j.name for j in multicraft.actuated]


def test_link_with_two_parent_joints(multicraft_urdf, tmp_path) -> None:
    def second_parent(root):
        joint = etree.SubElement(root, "joint", name="tube_glue", type="fixed")
        etree.SubElement(joint, "parent", link="base")
        etree.SubElement(joint, "child", link="tube")

    with pytest.raises(MultipleParentsError) as caught:
        mc_pin.load(write(tmp_path, edited(multicraft_urdf, second_parent)))
    message = str(caught.value)
    assert "'tube'" in message
    assert "arm_l" in message and "tube_glue" in message


@pytest.mark.parametrize("kind", ["2d", "3 d", ""])
def test_closure_type_other_than_3d_or_6d(multicraft_urdf, tmp_path, kind) -> None:
    def retype(root):
        only(root, "loop_closure[@name='leg4']").set("type", kind)

    with pytest.raises(ClosureTypeError) as caught:
        mc_pin.load(write(tmp_path, edited(multicraft_urdf, retype)))
    assert "leg4" in str(caught.value)
    assert f"'{kind}'" in str(caught.value)


def test_actuators_that_do_not_determine_the_arm(multicraft_urdf, tmp_path) -> None:
    """Without leg 5's transmission its length is passive: the wrist keeps a free motion."""

    def remove(root):
        element = only(root, "transmission[@name='leg5_drive']")
        element.getparent().remove(element)

    with pytest.raises(UnderdeterminedError) as caught:
        mc_pin.load(write(tmp_path, edited(multicraft_urdf, remove)))
    message = str(caught.value)
    assert "arm_theta4" in message or "arm_theta5" in message
    # The base joints stay determined by legs 1-3.
    assert "arm_theta1" not in message and "arm_l" not in message


def test_serial_arm_with_a_transmission_on_one_joint_only_reads_every_arm_joint(tmp_path) -> None:
    text = """<robot name="rr">
      <link name="base"/><link name="l1"/><link name="tool"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="tool"/><origin xyz="0.5 0 0"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <transmission name="t1"><joint name="j1"/></transmission>
    </robot>"""
    # A tree (no loop closures): every arm joint is read by its encoder, with a
    # transmission or without (a mobile manipulator's file names its wheels,
    # head and gripper, not its arm).
    mech = mc_pin.load(write(tmp_path, text))
    assert [j.name for j in mech.actuated] == ["j1", "j2"] and mech.independent


def test_unknown_tool_frame(multicraft_urdf, tmp_path) -> None:
    with pytest.raises(UnknownFrameError) as caught:
        mc_pin.load(write(tmp_path, multicraft_urdf), tool="gripper")
    assert "gripper" in str(caught.value)


def _fivebar_copy(tmp_path: Path, yaml_text: str) -> Path:
    folder = tmp_path / "fivebar"
    folder.mkdir()
    (folder / "robot.urdf").write_text((FIVEBAR / "robot.urdf").read_text(encoding="utf-8"), encoding="utf-8")
    (folder / "robot.yaml").write_text(yaml_text, encoding="utf-8")
    return folder


@pytest.mark.parametrize(
    ("yaml_text", "error", "named"),
    [
        ("closed_loop: [['closedloop1_A', 'nowhere_B']]\ntype: ['6d']\nname_mot: ['mot1', 'mot2']\n", UnknownFrameError, "nowhere_B"),
        ("closed_loop: [['closedloop1_A', 'closedloop1_B']]\ntype: ['4d']\nname_mot: ['mot1', 'mot2']\n", ClosureTypeError, "4d"),
        ("closed_loop: [['closedloop1_A', 'closedloop1_B']]\ntype: ['6d']\nname_mot: ['mot1', 'mot7']\n", UnknownJointError, "mot7"),
        ("closed_loop: [['closedloop1_A', 'closedloop1_B']]\ntype: ['6d']\nname_mot: [mot1\n", MalformedXMLError, "robot.yaml"),
    ],
)
def test_gepetto_sidecar_rejections(tmp_path, yaml_text, error, named) -> None:
    folder = _fivebar_copy(tmp_path, yaml_text)
    with pytest.raises(error) as caught:
        mc_pin.load(folder, tool="effector")
    assert named in str(caught.value)
    assert "robot.yaml" in str(caught.value)


def test_every_rejection_is_a_project_error() -> None:
    """The command line turns McPinError into one line and status 2: every rejection must be one."""
    for error in (ClosureTypeError, MalformedXMLError, MissingFileError, MultipleParentsError, UnderdeterminedError,
                  UnknownFrameError, UnknownJointError):
        assert issubclass(error, McPinError)


# --- mc-pin info ------------------------------------------------------------------


def run_cli(argv: list[str]) -> int:
    """Run the command line in-process; its exit status."""
    try:
        cli.main(argv)
    except SystemExit as done:
        return 0 if done.code is None else int(done.code)
    return 0


def urdf_movable_joints(path: Path) -> list[str]:
    root = etree.parse(str(path)).getroot()
    return [j.get("name") for j in root.findall("joint") if j.get("type") != "fixed"]


def test_info_multicraft_json(tmp_path, capsys) -> None:
    out = tmp_path / "info.json"
    assert run_cli(["info", "multicraft", "--json", str(out)]) == 0
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert [j["name"] for j in summary["arm_joints"]] == ["arm_theta1", "arm_theta2", "arm_l", "arm_theta4", "arm_theta5"]
    assert sorted(j["name"] for j in summary["actuated_joints"]) == sorted(f"{leg}_length" for leg in LEGS)
    assert sorted(c["name"] for c in summary["closures"]) == LEGS
    assert summary["mobility"] == 5
    # The actuator ranges g^-1 reaches over the arm limits lie within the legs' own limits.
    mech = mc_pin.load(resolve("multicraft").path, xacro_args={"wrist_rotation": "false"})
    limits = {j.name: (j.lower, j.upper) for j in mech.actuated}
    for name, (low, high) in summary["actuator_ranges_over_arm_limits"].items():
        assert limits[name][0] - 1e-9 <= low < high <= limits[name][1] + 1e-9
    assert "leg1_length" in capsys.readouterr().out


def test_info_fivebar_folder_json(tmp_path) -> None:
    out = tmp_path / "info.json"
    assert run_cli(["info", str(FIVEBAR), "--tool", "effector", "--json", str(out)]) == 0
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert [j["name"] for j in summary["actuated_joints"]] == ["mot1", "mot2"]
    assert [j["name"] for j in summary["arm_joints"]] == ["mot2", "free2"]
    assert [(c["type"], c["frame1"], c["frame2"]) for c in summary["closures"]] == [("6d", "closedloop1_A", "closedloop1_B")]
    assert summary["mobility"] == 2


def test_info_ur5_json(tmp_path) -> None:
    out = tmp_path / "info.json"
    assert run_cli(["info", "ur5", "--json", str(out)]) == 0
    summary = json.loads(out.read_text(encoding="utf-8"))
    joints = urdf_movable_joints(resolve("ur5").path)
    assert [j["name"] for j in summary["arm_joints"]] == joints
    assert [j["name"] for j in summary["actuated_joints"]] == joints
    assert summary["closures"] == []
    assert summary["mobility"] == len(joints) == 6


def test_info_on_a_missing_file_is_one_line_and_status_2(tmp_path) -> None:
    missing = tmp_path / "missing.urdf"
    done = subprocess.run(
        [sys.executable, "-m", "mc_pin.cli", "info", str(missing)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("mc-pin: error: ")
    assert str(missing) in lines[0]
    assert "Traceback" not in done.stderr


def test_info_on_a_bad_file_in_process(multicraft_urdf, tmp_path, capsys) -> None:
    def retype(root):
        only(root, "loop_closure[@name='leg1']").set("type", "7d")

    path = write(tmp_path, edited(multicraft_urdf, retype))
    assert run_cli(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mc-pin: error: ") and "leg1" in err[0]
