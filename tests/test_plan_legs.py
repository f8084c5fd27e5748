"""``mc-pin plan`` on legs whose loops constrain the arm (issue #12): candidates drawn as ``simulate`` draws poses."""

from __future__ import annotations

import csv

import numpy as np

import mc_pin

from conftest import REPO, run_cli

CASSIE = REPO / "tests" / "models" / "cassie_like"


def test_plan_on_a_constrained_leg_chooses_poses_the_leg_reaches(tmp_path) -> None:
    out = tmp_path / "poses.csv"
    assert run_cli(["plan", CASSIE, "--tool", "foot", "--poses", "6", "--candidates", "20", "--out", out]) == 0
    mech = mc_pin.load(CASSIE, tool="foot")
    rows = list(csv.DictReader(out.open()))
    readings = np.array([[float(row[j.name]) for j in mech.actuated] for row in rows])
    assert len(rows) == 6 and len({tuple(r) for r in readings}) == 6
    poses = mech.tool_pose_from_readings(readings)  # every chosen pose assembles from home
    assert len(poses) == 6
