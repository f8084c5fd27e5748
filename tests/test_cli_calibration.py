"""The calibration commands end to end: simulate -> calibrate -> validate (issue "Calibrate from measurements").

Each command runs in-process through ``mc_pin.cli.main`` in a temporary
folder.  The figures it writes are checked against independent computations:
the report's estimates rebuild the calibrated robot, which must agree with the
calibrated URDF and reproduce the simulated measurements.  The shared data set
is the paper's MultiCraft protocol (``conftest.simulate_paper``: what
``mc-pin simulate`` writes, on the paper's extreme poses); the other data sets
come from ``mc-pin simulate`` itself.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mc_pin.cli import main
from mc_pin.derivatives import closable
from mc_pin.measurements import read
from mc_pin.mechanism import Mechanism
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot
from mc_pin.simulation import read_truth

from conftest import simulate_paper


def run(argv: list[str]) -> int:
    """Run ``mc-pin argv``; the exit status (0 when the command returns normally)."""
    try:
        main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
        return 0 if code is None else int(code)
    return 0


@pytest.fixture(scope="module")
def nominal():
    return load_robot("multicraft")


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("calibration")
    files = {name: folder / name for name in ("d.csv", "t.json", "cal.urdf", "r.json", "v.json")}
    simulate_paper(files["d.csv"], files["t.json"], 3)
    assert run(["calibrate", "multicraft", str(files["d.csv"]), "--out", str(files["cal.urdf"]), "--report", str(files["r.json"])]) == 0
    assert run(["validate", "multicraft", str(files["cal.urdf"]), "--truth", str(files["t.json"]), "--json", str(files["v.json"])]) == 0
    return files


def _load_json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def test_simulate_calibrate_validate(pipeline, nominal):
    summary = _load_json(pipeline["v.json"])
    assert summary["poses"] == 20
    assert summary["mean_error_before_m"] > 1e-4
    assert summary["mean_error_after_m"] < 1e-6
    assert summary["reduction_percent"] > 99.9
    # the figures agree with each other
    assert summary["reduction_percent"] == pytest.approx(100.0 * (1.0 - summary["mean_error_after_m"] / summary["mean_error_before_m"]))
    assert summary["max_error_after_m"] >= summary["mean_error_after_m"]
    # the truth file holds the true error of every parameter the CLI calibrates
    truth = _load_json(pipeline["t.json"])
    assert set(truth["parameters"]) == set(closable(ParameterSet(nominal))[0].names)
    assert truth["settings"]["poses"] == 35 and truth["settings"]["seed"] == 3


def test_report_contents(pipeline, nominal):
    report = _load_json(pipeline["r.json"])
    for key in ("identified", "dropped", "estimates", "rms_position_before_m", "rms_position_after_m", "condition_number", "observability"):
        assert key in report, key
    identified, dropped = report["identified"], report["dropped"]
    everything = closable(ParameterSet(nominal))[0].names
    assert set(identified) | set(dropped) == set(everything)
    assert set(identified).isdisjoint(dropped)
    assert all(isinstance(reason, str) and reason for reason in dropped.values())
    assert list(report["estimates"]) == identified
    for entry in report["estimates"].values():
        assert set(entry) >= {"value", "sd"}
        assert np.isfinite(entry["value"]) and entry["sd"] >= 0.0
    assert report["rms_position_before_m"] > 1e-4
    assert report["rms_position_after_m"] < 1e-3 * report["rms_position_before_m"]
    observability = report["observability"]
    assert set(observability) == {"O1", "O2", "O3", "O4", "O5"}
    assert all(value > 0.0 for value in observability.values())
    cond = report["condition_number"]
    assert 1.0 <= cond < 1e7
    # O2 (Driels-Pathre) is s_min / s_max, the inverse of the condition number
    assert observability["O2"] == pytest.approx(1.0 / cond, rel=1e-9)
    # O4 = s_min^2 / s_max = O2 * O3
    assert observability["O4"] == pytest.approx(observability["O2"] * observability["O3"], rel=1e-9)


def test_report_estimates_rebuild_the_calibrated_urdf(pipeline, nominal):
    report = _load_json(pipeline["r.json"])
    names = report["identified"]
    values = np.array([report["estimates"][n]["value"] for n in names])
    rebuilt = ParameterSet.from_names(nominal, names).apply(values)
    exported = Mechanism(load_robot(pipeline["cal.urdf"], "tool").description, "tool", q_guess=nominal.q_home)
    actual, _ = read_truth(pipeline["t.json"], "tool", q_guess=nominal.q_home)
    data = read(pipeline["d.csv"], [j.name for j in nominal.actuated])
    assert len(data) == 35 and not data.position_only
    np.testing.assert_allclose(exported.offsets, rebuilt.offsets, atol=1e-12)
    for reading, measured in zip(data.readings[:10], data.tool_poses()[:10]):
        from_report = rebuilt.tool_pose_at(rebuilt.configuration_from_actuators(reading + rebuilt.offsets))
        from_urdf = exported.tool_pose_at(exported.configuration_from_actuators(reading + exported.offsets))
        from_truth = actual.tool_pose_at(actual.configuration_from_actuators(reading + actual.offsets))
        assert np.abs(from_report.homogeneous - from_urdf.homogeneous).max() < 1e-9
        # noise-free data: the calibrated robot reproduces the measured (= actual) poses
        assert np.abs(from_truth.homogeneous - measured.homogeneous).max() < 1e-9
        assert np.linalg.norm(from_report.translation - measured.translation) < 1e-6


@pytest.fixture()
def small_data(tmp_path) -> Path:
    data = tmp_path / "d.csv"
    assert run(["simulate", "multicraft", "--out", str(data), "--truth", str(tmp_path / "t.json"), "--poses", "12", "--seed", "4"]) == 0
    return data


def _one_error_line(capsys) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("mc-pin: error: ")
    assert "Traceback" not in lines[0]
    return lines[0]


def test_calibrate_refuses_to_overwrite_its_input(small_data, capsys):
    before = small_data.read_bytes()
    capsys.readouterr()
    code = run(["calibrate", "multicraft", str(small_data), "--out", str(small_data), "--method", "linear"])
    assert code == 2
    line = _one_error_line(capsys)
    assert str(small_data) in line or small_data.name in line
    assert small_data.read_bytes() == before  # the input is untouched
    assert sorted(p.name for p in small_data.parent.iterdir()) == ["d.csv", "t.json"]  # and no stray temporary file


def test_calibrate_unknown_method_exits_2(small_data, tmp_path, capsys):
    capsys.readouterr()
    code = run(["calibrate", "multicraft", str(small_data), "--out", str(tmp_path / "cal.urdf"), "--method", "newton"])
    assert code == 2
    assert "newton" in _one_error_line(capsys)
    assert not (tmp_path / "cal.urdf").exists()
