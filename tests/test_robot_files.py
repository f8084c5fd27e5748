"""Robot files written by others (issue "Real robot files, unchanged").

Joints without limits are drawn within a default window around the assembled
home configuration (``Mechanism.sampling_range``); ``--range`` overrides it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import mc_pin
from mc_pin.cli import main
from mc_pin.mechanism import DEFAULT_WINDOW, LOOP_WINDOW
from mc_pin.simulation import workspace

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
