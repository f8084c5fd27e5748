"""Compensation: commands of the calibrated controller reach the targets on the calibrated robot."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.cli import main
from mc_pin.compensation import (
    commands_for_joints,
    commands_for_poses,
    read_targets,
    write_commands,
)
from mc_pin.exceptions import KinematicsError, MeasurementError, OutputError, WorkspaceError
from mc_pin.export import write_urdf
from mc_pin.paper.multicraft import L_RANGE, THETA_MAX
from mc_pin.parameters import ParameterSet


@pytest.fixture(scope="module")
def nominal(multicraft):
    return multicraft  # the session's (conftest)


@pytest.fixture(scope="module")
def cal(nominal):
    """The actual (perturbed) MultiCraft: the paper's tolerances, x 10."""
    params = ParameterSet(nominal)
    rng = np.random.default_rng(21)
    return params.apply(rng.normal(0.0, 1.0, len(params)) * 10 * params.tolerances)


@pytest.fixture(scope="module")
def nominal6(multicraft6):
    return multicraft6


@pytest.fixture(scope="module")
def cal6(nominal6):
    params = ParameterSet(nominal6)
    return params.apply(np.random.default_rng(22).normal(0.0, 1.0, len(params)) * 10 * params.tolerances)


def workspace_poses(mech, count: int, seed: int) -> np.ndarray:
    """Random arm joints in the paper's test workspace: theta in [-45, 45] deg, l in [0.8, 1.4] m."""
    rng = np.random.default_rng(seed)
    j_v = rng.uniform(-THETA_MAX, THETA_MAX, (count, mech.n_arm))
    for k, joint in enumerate(mech.arm):
        if joint.name == "arm_l":
            j_v[:, k] = rng.uniform(*L_RANGE, count)
    return j_v


def executed(mech, commands: np.ndarray) -> list[pin.SE3]:
    """Tool poses the robot ``mech`` reaches when sent ``commands``: true actuators = command + offsets."""
    poses, guess = [], None
    for command in commands:
        guess = mech.configuration_from_actuators(command + mech.offsets, guess)
        poses.append(mech.tool_pose(mech.arm_values(guess)))
    return poses


def position_errors(reached: list[pin.SE3], targets: list[pin.SE3]) -> np.ndarray:
    return np.array([np.linalg.norm(a.translation - b.translation) for a, b in zip(reached, targets)])


def rotation_errors(reached: list[pin.SE3], targets: list[pin.SE3]) -> np.ndarray:
    return np.array([np.linalg.norm(pin.log3(a.rotation @ b.rotation.T)) for a, b in zip(reached, targets)])


# --------------------------------------------------------------------- library


def test_positions_reached_on_the_calibrated_robot(nominal, cal):
    targets = [nominal.tool_pose(j) for j in workspace_poses(nominal, 20, 1)]
    commands, residuals = commands_for_poses(cal, targets, position_only=True)
    assert commands.shape == (20, 5) and residuals.shape == (20,)
    assert residuals.max() < 1e-9
    assert position_errors(executed(cal, commands), targets).max() < 1e-9
    # the nominal controller misses by about a millimetre: compensation matters
    nominal_commands = nominal.actuators_from_joints(workspace_poses(nominal, 20, 1)).values - nominal.offsets
    assert position_errors(executed(cal, nominal_commands), targets).mean() > 1e-4


def test_positions_do_not_depend_on_row_order(nominal, cal):
    """Tool positions leave two of five joints free: each pose starts from the same guess."""
    targets = [nominal.tool_pose(j) for j in workspace_poses(nominal, 6, 2)]
    forward, _ = commands_for_poses(cal, targets, position_only=True)
    backward, _ = commands_for_poses(cal, targets[::-1], position_only=True)
    np.testing.assert_allclose(forward, backward[::-1], atol=1e-9)


def test_full_poses_reached_with_six_joints(nominal6, cal6):
    targets = [nominal6.tool_pose(j) for j in workspace_poses(nominal6, 15, 3)]
    commands, residuals = commands_for_poses(cal6, targets)
    assert residuals.max() < 1e-9
    reached = executed(cal6, commands)
    assert position_errors(reached, targets).max() < 1e-9
    assert rotation_errors(reached, targets).max() < 1e-9


def test_full_poses_with_five_joints_put_the_position_first(nominal, cal):
    """Five joints cannot reach every pose: the position is reached, the orientation as closely as possible."""
    targets = [nominal.tool_pose(j) for j in workspace_poses(nominal, 8, 4)]
    commands, residuals = commands_for_poses(cal, targets)
    reached = executed(cal, commands)
    assert position_errors(reached, targets).max() < 1e-7
    assert rotation_errors(reached, targets).max() < 0.05
    assert residuals.max() > 0.0  # reported, not hidden


def test_commands_for_joints(cal):
    j_v = workspace_poses(cal, 10, 5)
    commands = commands_for_joints(cal, j_v)
    guess = None
    for command, expected in zip(commands, j_v):
        guess = cal.configuration_from_actuators(command + cal.offsets, guess)
        np.testing.assert_allclose(cal.arm_values(guess), expected, atol=1e-9)
    np.testing.assert_allclose(commands_for_joints(cal, j_v[0]), commands[:1], atol=1e-12)


def test_serial_arm(tmp_path):
    """UR5: g^-1 is the identity, the commands are f^-1 minus the offsets."""
    from mc_pin.robots import load_robot

    ur5 = load_robot("ur5")
    params = ParameterSet(ur5)
    cal = params.apply(np.random.default_rng(6).normal(0.0, 1e-3, len(params)))
    candidates = np.random.default_rng(7).uniform(-1.5, 1.5, (40, 6))
    # away from the singularities (stretched elbow, wrist centre on the shoulder axis)
    well_conditioned = [
        j for j in candidates if np.linalg.svd(ur5.tool_jacobian_at(ur5.with_arm(ur5.q_home, j)), compute_uv=False).min() > 0.05
    ]
    j_v = np.array(well_conditioned[:8])
    targets = [ur5.tool_pose(j) for j in j_v]
    commands, residuals = commands_for_poses(cal, targets, guess=j_v)
    reached = executed(cal, commands)
    assert position_errors(reached, targets).max() < 1e-9
    assert rotation_errors(reached, targets).max() < 1e-9


def test_errors_name_the_pose(nominal, cal):
    j_v = workspace_poses(cal, 3, 8)
    j_v[1, 0] = 1.2  # beyond the 50 deg limit
    with pytest.raises(WorkspaceError, match="pose 1"):
        commands_for_joints(cal, j_v)
    with pytest.raises(WorkspaceError, match="target B"):
        commands_for_joints(cal, j_v, labels=["target A", "target B", "target C"])
    far = pin.SE3(np.eye(3), np.array([0.0, 0.0, 5.0]))
    targets = [nominal.tool_pose(workspace_poses(nominal, 1, 9)[0]), far]
    with pytest.raises(KinematicsError, match="pose 1"):
        commands_for_poses(cal, targets, position_only=True, max_residual=1e-6)
    with pytest.raises(KinematicsError, match="pose 0"):
        commands_for_poses(cal, [pin.SE3(np.eye(3), np.array([np.nan, 0.0, 1.0]))])
    with pytest.raises(KinematicsError):
        commands_for_joints(cal, np.zeros((2, 4)))


# ----------------------------------------------------------------------- files


def csv_file(tmp_path: Path, *lines: str, name: str = "targets.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


ARM = ["arm_theta1", "arm_theta2", "arm_l", "arm_theta4", "arm_theta5"]


def test_read_targets(tmp_path):
    positions = read_targets(csv_file(tmp_path, "pose,x,y,z", "a,0.1,0.2,1.1", "", "b,-0.1,0,1.2"), ARM)
    assert positions.pose_ids == ["a", "b"] and positions.rows == [2, 4] and positions.position_only
    np.testing.assert_array_equal(positions.poses[1].translation, [-0.1, 0.0, 1.2])
    poses = read_targets(csv_file(tmp_path, "z,y,x,pose,qx,qy,qz,qw", "1.1,0.2,0.1,p,1,0,0,0"), ARM)
    assert not poses.position_only
    np.testing.assert_allclose(poses.poses[0].rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    np.testing.assert_array_equal(poses.poses[0].translation, [0.1, 0.2, 1.1])
    joints = read_targets(csv_file(tmp_path, "pose," + ",".join(ARM), "p1,0.1,0.2,1.1,0.3,0.4"), ARM)
    assert joints.poses is None and joints.arm_joints == ARM
    np.testing.assert_array_equal(joints.joints, [[0.1, 0.2, 1.1, 0.3, 0.4]])
    assert joints.labels == [f"{tmp_path / 'targets.csv'}:row 2, pose 'p1'"]


@pytest.mark.parametrize(
    "lines, where, what",
    [
        (["pose,x,y,z,w", "a,0,0,1,0"], "column 'w'", "unknown column 'w'"),
        (["pose,x,y", "a,0,0"], "column 'z'", "missing column 'z'"),
        (["x,y,z", "0,0,1"], "column 'pose'", "missing column 'pose'"),
        (["pose,x,y,z", "a,0,zero,1"], "row 2, column 'y'", "'zero' is not a number"),
        (["pose,x,y,z", "a,0,0,1", "b,0,nan,1"], "row 3, column 'y'", "not a finite number"),
        (["pose,x,y,z", "a,0,inf,1"], "row 2, column 'y'", "not a finite number"),
        (["pose,x,y,z", "a,0,,1"], "row 2, column 'y'", "blank cell"),
        (["pose,x,y,z", "a,0,0,1", "a,0,0,1"], "row 3, column 'pose'", "duplicate pose id 'a'"),
        (["pose,x,y,z,qw,qx", "a,0,0,1,1,0"], "column 'qy'", "quaternion columns must be all four"),
        (["pose,x,y,z,qw,qx,qy,qz", "a,0,0,1,1,1,0,0"], "row 2, column 'qw'", "norm"),
        (["pose,x,y,z", "a,0,0,1200"], "row 2, column 'z'", "millimetres"),
        (["pose,x,y,z,arm_l", "a,0,0,1,1"], "column 'arm_l'", "not both"),
        (["pose,arm_theta1,arm_theta2,arm_l", "a,0,0,1"], "column 'arm_theta4'", "missing column 'arm_theta4'"),
        (["pose,x,y,z", "a,0,0"], "row 2", "3 cells, but the header has 4 columns"),
        (["pose,x,y,z"], "row 1", "header only"),
        (["pose,x,x,y,z", "a,0,0,0,1"], "column 'x'", "duplicate column"),
    ],
)
def test_read_targets_errors(tmp_path, lines, where, what):
    path = csv_file(tmp_path, *lines)
    with pytest.raises(MeasurementError) as info:
        read_targets(path, ARM)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert where in message and what in message, message


def test_read_targets_missing_and_empty(tmp_path):
    with pytest.raises(MeasurementError, match="cannot read"):
        read_targets(tmp_path / "none.csv", ARM)
    with pytest.raises(MeasurementError, match="empty file"):
        read_targets(csv_file(tmp_path, ""), ARM)


def test_write_commands(tmp_path):
    path = write_commands(tmp_path / "out.csv", ["a", "b"], ["m1", "m2"], np.array([[0.1, 1 / 3], [-0.0, 2.0]]), [1e-14, 0.0])
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["pose", "m1", "m2", "ik_residual"]
    assert float(rows[1][2]) == 1 / 3 and rows[2][1] == "0.0"
    with pytest.raises(OutputError, match="refusing to overwrite"):
        write_commands(path, ["a"], ["m1"], np.zeros((1, 1)), inputs=[path])
    with pytest.raises(OutputError, match="reserved"):
        write_commands(tmp_path / "x.csv", ["a"], ["pose"], np.zeros((1, 1)))


# ------------------------------------------------------------------ command line


def run(argv: list[str]) -> int:
    try:
        main([str(a) for a in argv])
    except SystemExit as exit:
        return int(exit.code or 0)
    return 0


def read_commands(path: Path, actuated: list[str]) -> tuple[list[str], np.ndarray, np.ndarray]:
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0]) == ["pose", *actuated, "ik_residual"]
    commands = np.array([[float(r[name]) for name in actuated] for r in rows])
    return [r["pose"] for r in rows], commands, np.array([float(r["ik_residual"]) for r in rows])


@pytest.fixture(scope="module")
def calibrated_file(tmp_path_factory, cal):
    return write_urdf(cal, tmp_path_factory.mktemp("cal") / "cal.urdf")


def test_cli_positions(tmp_path, nominal, cal, calibrated_file):
    j_v = workspace_poses(nominal, 6, 10)
    targets = [nominal.tool_pose(j) for j in j_v]
    lines = ["pose,x,y,z"] + [f"t{k}," + ",".join(repr(float(v)) for v in t.translation) for k, t in enumerate(targets)]
    target_file = csv_file(tmp_path, *lines)
    out, summary = tmp_path / "commands.csv", tmp_path / "summary.json"
    assert run(["compensate", calibrated_file, target_file, "--out", out, "--json", summary]) == 0
    actuated = [j.name for j in cal.actuated]
    poses, commands, residuals = read_commands(out, actuated)
    assert poses == [f"t{k}" for k in range(6)] and residuals.max() < 1e-9
    back = mc_pin.load(calibrated_file)
    assert position_errors(executed(back, commands), targets).max() < 1e-9
    assert '"poses": 6' in summary.read_text()


def test_cli_full_poses_and_joints(tmp_path, nominal, cal, calibrated_file):
    j_v = workspace_poses(nominal, 4, 11)
    lines = ["pose,x,y,z,qw,qx,qy,qz"]
    for k, j in enumerate(j_v):
        pose = nominal.tool_pose(j)
        x, y, z, w = pin.Quaternion(pose.rotation).coeffs()
        lines.append(f"p{k}," + ",".join(repr(float(v)) for v in (*pose.translation, w, x, y, z)))
    out = tmp_path / "poses_out.csv"
    assert run(["compensate", calibrated_file, csv_file(tmp_path, *lines, name="poses.csv"), "--out", out]) == 0
    _, _, residuals = read_commands(out, [j.name for j in cal.actuated])
    assert np.all(residuals > 0.0)  # 5 joints cannot reach every orientation
    joint_lines = ["pose," + ",".join(j.name for j in cal.arm)] + [f"j{k}," + ",".join(repr(float(v)) for v in j) for k, j in enumerate(j_v)]
    out = tmp_path / "joints_out.csv"
    assert run(["compensate", calibrated_file, csv_file(tmp_path, *joint_lines, name="joints.csv"), "--out", out]) == 0
    _, commands, residuals = read_commands(out, [j.name for j in cal.actuated])
    np.testing.assert_allclose(commands, commands_for_joints(cal, j_v), atol=1e-12)
    assert np.all(residuals == 0.0)


def test_cli_errors(tmp_path, calibrated_file, capsys):
    bad = csv_file(tmp_path, "pose,x,y,z", "a,0,0,one")
    assert run(["compensate", calibrated_file, bad, "--out", tmp_path / "o.csv"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mc-pin: error:") and "row 2, column 'z'" in err and "\n" not in err
    good = csv_file(tmp_path, "pose,x,y,z", "a,0,0,1.2", name="good.csv")
    assert run(["compensate", calibrated_file, good, "--out", good]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert good.read_text() == "pose,x,y,z\na,0,0,1.2\n"
    assert run(["compensate", calibrated_file, good, "--out", calibrated_file]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()
