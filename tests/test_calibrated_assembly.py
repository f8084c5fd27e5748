"""A calibrated loop robot exported then loaded alone keeps its assembly branch (issue #12).

The exported file carries the configuration the calibrated mechanism was
assembled from (``<group_state name="assembly">``, mc_pin.assembly); without
it a calibrated Cassie-like leg loaded from the mid-range guess closes on
another branch.  Compensation on the loaded file then gives commands that the
robot, moving from home, drives to the targets.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.assembly import ASSEMBLY_STATE, read_assembly
from mc_pin.compensation import REACHED, commands_for_poses
from mc_pin.derivatives import closable
from mc_pin.description import parse
from mc_pin.exceptions import RobotFileError
from mc_pin.export import to_urdf
from mc_pin.mechanism import Mechanism
from mc_pin.parameters import ParameterSet
from mc_pin.simulation import TEST_CONDITION, parameter_errors, reachable_poses, workspace

from conftest import REPO, along_straight_path


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict:
    """A Cassie-like leg with manufacturing errors (the robot), its export, and the export loaded alone."""
    nominal = mc_pin.load(REPO / "tests" / "models" / "cassie_like", tool="foot")
    params, _ = closable(ParameterSet(nominal))
    robot = params.apply(parameter_errors(params, np.random.default_rng(1)))
    path = tmp_path_factory.mktemp("assembly") / "calibrated.urdf"
    path.write_text(to_urdf(robot))
    return {"nominal": nominal, "robot": robot, "path": path, "loaded": mc_pin.load(path, tool="foot")}


def test_export_writes_the_assembly_and_load_closes_the_loops_from_it(exported) -> None:
    robot, loaded = exported["robot"], exported["loaded"]
    text = exported["path"].read_text()
    assert f'<group_state name="{ASSEMBLY_STATE}"' in text
    # Pinocchio's SRDF reader gives the configuration back, and the loops close there (same branch as the fit's).
    assert np.abs(read_assembly(loaded.model, text) - robot.q_home).max() < 1e-12
    assert np.abs(loaded.q_home - robot.q_home).max() < 1e-9
    # Without it the same file assembles elsewhere from the mid-range guess: what the element is for.
    plain = Mechanism(dataclasses.replace(loaded.description, assembly=None), "foot")
    assert np.abs(pin.difference(plain.model, plain.q_home, robot.q_home)).max() > 0.1


def test_loaded_file_predicts_the_robots_poses(exported) -> None:
    """g of the file loaded alone and of the mechanism it was exported from agree at the robot's own poses."""
    robot, loaded = exported["robot"], exported["loaded"]
    _, readings = reachable_poses(robot, workspace(robot, margin=0.05), np.random.default_rng(2), 6, TEST_CONDITION)
    for expected, got in zip(robot.tool_pose_from_readings(readings), loaded.tool_pose_from_readings(readings)):
        assert np.linalg.norm(got.translation - expected.translation) < 1e-9


def test_compensation_on_the_loaded_file_drives_the_robot_to_the_targets(exported) -> None:
    """Targets the robot reached: the commands computed on the loaded file move the robot (from home) onto them,
    and every residual reported is the miss the robot's own model finds."""
    robot, loaded = exported["robot"], exported["loaded"]
    _, readings = reachable_poses(robot, workspace(robot, margin=0.05), np.random.default_rng(3), 5, TEST_CONDITION)
    targets = [robot.tool_pose_at(along_straight_path(robot, r + robot.offsets)) for r in readings]
    commands, residuals = commands_for_poses(loaded, targets, position_only=True)
    for target, command, residual in zip(targets, commands, residuals):
        reached = robot.tool_pose_at(along_straight_path(robot, command + robot.offsets)).translation
        miss = float(np.linalg.norm(reached - target.translation))
        assert abs(miss - residual) < 1e-9  # the residual is the robot's miss, not a solver's internal figure
    assert np.mean(residuals <= REACHED) >= 0.8


def test_unreadable_assembly_names_the_element(tmp_path) -> None:
    text = (REPO / "tests" / "models" / "cassie_like" / "robot.urdf").read_text()
    bad = text.replace("</robot>", f'<group_state name="{ASSEMBLY_STATE}" group="all"><joint name="motor_knee" value="1 2"/></group_state></robot>')
    with pytest.raises(RobotFileError, match=ASSEMBLY_STATE):
        parse(bad, "bad.urdf")


def test_compensation_of_an_independent_leg_solves_each_pose_from_home(tmp_path) -> None:
    """Disney's leg (6 arm joints, 6 actuators): g^-1 of each target from home, not from the previous target,
    so that the robot, its readings solved from home, reaches every target (a chain drifted 0.2-0.3 m)."""
    nominal = mc_pin.load(REPO / "tests" / "models" / "disney_robot", tool="right_foot")
    assert nominal.independent
    params, _ = closable(ParameterSet(nominal))
    robot = params.apply(parameter_errors(params, np.random.default_rng(1)))
    path = tmp_path / "calibrated.urdf"
    path.write_text(to_urdf(robot))
    loaded = mc_pin.load(path, tool="right_foot")
    _, readings = reachable_poses(robot, workspace(robot, margin=0.05), np.random.default_rng(2), 10, TEST_CONDITION)
    targets = robot.tool_pose_from_readings(readings)
    commands, residuals = commands_for_poses(loaded, targets, position_only=True)
    for target, reached, residual in zip(targets, robot.tool_pose_from_readings(commands), residuals):
        assert residual <= REACHED
        assert np.linalg.norm(reached.translation - target.translation) < 1e-8


def test_compensation_reaches_every_target_the_robot_reached(exported) -> None:
    """Full tool poses the robot reached at commands across its window (the knee high, where the descent from home
    stops in a local minimum 0.3 rad short): the multi-start reaches every one, and the robot moved straight from
    home to the commands (an independent continuation) puts its tool on the target."""
    robot, loaded = exported["robot"], exported["loaded"]
    _, readings = reachable_poses(robot, workspace(robot, margin=0.05), np.random.default_rng(4), 12, TEST_CONDITION)
    targets = [robot.tool_pose_at(along_straight_path(robot, r + robot.offsets)) for r in readings]
    commands, residuals = commands_for_poses(loaded, targets)
    assert np.all(residuals <= REACHED), residuals
    for target, command in zip(targets, commands):
        reached = robot.tool_pose_at(along_straight_path(robot, command + robot.offsets))
        assert np.linalg.norm(reached.translation - target.translation) < 1e-8
        assert np.linalg.norm(pin.log3(reached.rotation @ target.rotation.T)) < 1e-6
