"""compensate on a linkage that reaches a tool point with several actuator pairs: the data's pair, and a warning.

A perfect calibration (the actual robot of a simulated planar delta) is
given the measured tool positions of its own calibration data as targets:
the data's readings reach them exactly, and so do other actuator pairs of
the delta's folded workspace (a motor 2 rad away).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from conftest import REPO, run_cli

DELTA = REPO / "tests" / "models" / "robot_delta"


@pytest.fixture(scope="module")
def delta_data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("delta")
    data, truth = folder / "d.csv", folder / "t.json"
    assert run_cli(["simulate", DELTA, "--tool", "eff", "--out", data, "--truth", truth, "--seed", 1]) == 0
    perfect = folder / "perfect.urdf"  # the actual robot: the data's readings reach the measured poses exactly
    perfect.write_text(json.loads(truth.read_text())["actual_urdf"])
    rows = list(csv.DictReader(data.open()))
    targets = folder / "targets.csv"
    targets.write_text("pose,x,y,z\n" + "".join(f"{r['pose']},{r['x']},{r['y']},{r['z']}\n" for r in rows))
    readings = np.array([[float(r["mot1_rod1"]), float(r["mot1_rod2"])] for r in rows])
    return folder, data, perfect, targets, readings


def _compensate(folder, perfect, targets, name: str, *extra) -> tuple[np.ndarray, np.ndarray, dict]:
    out, summary = folder / f"{name}.csv", folder / f"{name}.json"
    assert run_cli(["compensate", perfect, targets, "--tool", "eff", "--out", out, "--json", summary, *extra]) == 0
    rows = list(csv.DictReader(out.open()))
    commands = np.array([[float(r["mot1_rod1"]), float(r["mot1_rod2"])] for r in rows])
    return commands, np.array([float(r["ik_residual"]) for r in rows]), json.loads(summary.read_text())


def test_compensate_with_the_data_returns_the_data_readings(delta_data) -> None:
    folder, data, perfect, targets, readings = delta_data
    commands, residuals, summary = _compensate(folder, perfect, targets, "with_data", "--data", data)
    assert np.max(residuals) < 1e-9
    assert np.max(np.abs(commands - readings)) < 1e-6  # the calibration's own working mode, pose by pose
    assert summary["outside_covered_range"] == [] and str(data) in summary["covered_range"]["source"]


def test_compensate_warns_when_a_command_leaves_the_covered_range(delta_data, capsys) -> None:
    folder, data, perfect, targets, readings = delta_data
    capsys.readouterr()
    commands, residuals, summary = _compensate(folder, perfect, targets, "without_data")
    printed = " ".join(capsys.readouterr().out.split())
    assert np.max(residuals) < 1e-9  # every command reaches its target ...
    other = np.flatnonzero(np.abs(commands - readings).max(axis=1) > 1e-3)
    assert other.size  # ... some with another actuator pair than the data's
    window = summary["covered_range"]
    beyond = [k for k, c in enumerate(commands) if not all(window[n][0] <= v <= window[n][1] for n, v in zip(("mot1_rod1", "mot1_rod2"), c))]
    assert beyond and set(beyond) <= set(other.tolist())  # the data's readings lie in the window; the far pairs do not
    pose_ids = [f"p{k:03d}" for k in beyond]
    assert summary["outside_covered_range"] == pose_ids
    assert f"warning: {len(beyond)} commands leave the range" in printed and pose_ids[0] in printed
