"""Calibrations a robotics engineer can trust on noisy measurements: what the defaults estimate, and the fit test.

- A closed-loop leg measured with noise (the Cassie-like leg, 0.1 mm / 0.17 mrad
  stated): the defaults estimate no robot parameter whose SD under the stated
  noise exceeds its manufacturing tolerance, lm converges within its budget, and
  the calibrated model is better than the nominal at fresh test poses, mean and
  max.
- With the noise stated, the level selection compares the held-out poses in
  measurement SDs, positions and orientations both: a level that only improves
  the orientations is kept.
- The fit test judges the position and the orientation rows each against their
  stated SD: orientations 3.5 times their SD fail it while the pooled variance
  factor stays under its bound.
"""

from __future__ import annotations

import json

import numpy as np

import mc_pin
from mc_pin.pipeline import parameters
from mc_pin.selection import CrossValidation, Fold, Level, _choose

from conftest import REPO, run_cli

CASSIE = REPO / "tests" / "models" / "cassie_like"
SD_POS, SD_ROT = 1e-4, 1.7e-4


def test_noisy_cassie_defaults_beat_the_nominal_at_test_poses(tmp_path) -> None:
    """Seed 1 (before: 42 parameters, SDs up to 5 cm and 0.1 rad, lm out of evaluations, a 20 mm test
    error against 7 mm uncalibrated): every robot parameter kept is told from its tolerance by the data."""
    data, truth, calibrated, report = tmp_path / "d.csv", tmp_path / "t.json", tmp_path / "c.urdf", tmp_path / "r.json"
    noise = ["--noise-pos", str(SD_POS), "--noise-rot", str(SD_ROT)]
    assert run_cli(["simulate", CASSIE, "--tool", "foot", "--out", data, "--truth", truth, "--seed", "1", *noise]) == 0
    stated = ["--sd-pos", str(SD_POS), "--sd-rot", str(SD_ROT)]
    assert run_cli(["calibrate", CASSIE, data, "--tool", "foot", "--out", calibrated, "--report", report, *stated]) == 0
    document = json.loads(report.read_text())
    assert document["converged"] and not document["fit_test"]["poor"]
    params = parameters(mc_pin.load(CASSIE, "foot"))
    tolerance = dict(zip(params.names, params.tolerances))
    robot = {name: e for name, e in document["estimates"].items() if name in tolerance and not name.startswith(("base.", "tool."))}
    assert robot and all(e["sd"] <= tolerance[name] for name, e in robot.items()), robot
    validation = tmp_path / "v.json"
    assert run_cli(["validate", CASSIE, calibrated, "--tool", "foot", "--truth", truth, "--json", validation]) == 0
    figures = json.loads(validation.read_text())
    assert figures["mean_error_after_m"] < figures["mean_error_before_m"], figures
    assert figures["max_error_after_m"] < figures["max_error_before_m"], figures


def _level(name: str, positions: np.ndarray, chi2: np.ndarray) -> Level:
    folds = [Fold(k, [f"p{k:03d}"], positions[k : k + 1], np.zeros(1), chi2[k : k + 1]) for k in range(positions.size)]
    return Level(name, CrossValidation([name], folds, 0.0, by_pose=True))


def test_selection_weighs_the_orientation_rows_under_stated_noise() -> None:
    """Two levels with the same held-out positions: with the noise stated the one whose held-out orientations
    sit at the noise is kept (chi-square 3 a pose against 12), as the fit weighs them; positions alone tie."""
    rng = np.random.default_rng(0)
    positions = rng.uniform(1e-4, 3e-4, 30)
    position_chi2 = 3.0 * (positions / SD_POS) ** 2
    smaller = _level("base+tool", positions, position_chi2 + rng.uniform(8.0, 16.0, 30))
    larger = _level("+geometry", positions, position_chi2 + rng.uniform(1.0, 5.0, 30))
    assert _choose([smaller, larger], [True, True], weighted=True) == 1
    assert _choose([smaller, larger], [True, True], weighted=False) == 0  # the positions alone: a tie, to the smaller set


def test_orientations_far_above_their_stated_noise_fail_the_fit_test(tmp_path, capsys) -> None:
    """UR5 orientations simulated at 3.5 times the stated SD, positions at theirs: the pooled variance factor
    (about 7) is under its bound of 9, the orientation rows alone (about 12) are not; no file is written."""
    data, truth, out = tmp_path / "d.csv", tmp_path / "t.json", tmp_path / "c.urdf"
    noise = ["--noise-pos", str(SD_POS), "--noise-rot", str(3.5 * SD_ROT)]
    assert run_cli(["simulate", "ur5", "--out", data, "--truth", truth, "--seed", "3", *noise]) == 0
    capsys.readouterr()
    assert run_cli(["calibrate", "ur5", data, "--out", out, "--sd-pos", str(SD_POS), "--sd-rot", str(SD_ROT)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("mc-pin: error:") and "orientation rows alone: variance factor" in line, line
    assert "pooled: variance factor" in line and not out.exists(), line
