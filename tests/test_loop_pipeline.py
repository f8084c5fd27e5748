"""Each loop robot written by others through the command line, noise-free, with ``--tool`` only.

info -> jacobians -> simulate -> calibrate -> validate on the Gepetto folders of
tests/models (their README names the tool frames) and on the MJCF twin of the
5-bar: the Jacobian methods agree to 1e-9 and the section 5.2 test removes
more than 99.9 % of the error (below 6 DOF, of the error measured from the
actual robot's best reach).  The planar ones add ``--exact base --exact
tool`` (their tool cannot leave its plane, so the out-of-plane base and tool
errors are unobservable).  The 5-bar, its MJCF twin and the Cassie-like leg
run in ``make test``; the others, minutes each, with ``-m loop_robots``.
"""

from __future__ import annotations

import json

import pytest

from conftest import REPO, run_cli

MODELS = REPO / "tests" / "models"

#: (model, tool, planar)
FAST = [("5bar_linkage", "effector", True), ("5bar_linkage.xml", "effector", True), ("cassie_like", "foot", False)]
HEAVY = [
    ("robot_delta", "eff", True),
    ("digit_like_2legs_6D", "foot", False),
    ("disney_robot", "right_foot", False),
    ("wl16_like", "foot", False),
]
#: Seeds of the heavy set: the Cassie-like leg's seed 1 has a direction its training
#: poses barely excite (pivot 1.4e-6) that the test poses do; the Disney leg's seed 1
#: a training pose that Newton from home misses; the delta's seeds 1, 2, 4 and 5 poses near its
#: flat parallelogram (seeds 3 and 4 stopped in a local minimum, seed 5 lost test poses
#: to it; seed 3 runs in ``make test``, tests/test_singular_poses.py).
SEEDS = [("cassie_like", "foot", False, 1), ("disney_robot", "right_foot", False, 1)]
SEEDS += [("robot_delta", "eff", True, seed) for seed in (1, 2, 4, 5)]


def _pipeline(tmp_path, model: str, tool: str, planar: bool, seed: int = 0) -> None:
    folder = MODELS / model
    assert run_cli(["info", folder, "--tool", tool, "--json", tmp_path / "info.json"]) == 0
    assert json.loads((tmp_path / "info.json").read_text())["closures"]
    assert run_cli(["jacobians", folder, "--tool", tool, "--poses", "2", "--json", tmp_path / "jac.json"]) == 0
    differences = json.loads((tmp_path / "jac.json").read_text())["max_rel_diff"]
    assert differences["autodiff"] < 1e-9, differences
    exact = ["--exact", "base", "--exact", "tool"] if planar else []
    data, truth, calibrated = tmp_path / "data.csv", tmp_path / "truth.json", tmp_path / "cal.urdf"
    assert run_cli(["simulate", folder, "--tool", tool, "--out", data, "--truth", truth, "--poses", "35", "--seed", str(seed), *exact]) == 0
    assert run_cli(["calibrate", folder, data, "--tool", tool, "--out", calibrated, "--report", tmp_path / "report.json"]) == 0
    validation = tmp_path / "validation.json"
    assert run_cli(["validate", folder, calibrated, "--tool", tool, "--truth", truth, "--json", validation]) == 0
    figures = json.loads(validation.read_text())
    # Below 6 DOF a program pose can be out of the actual robot's reach (no controller does better):
    # the calibration is judged from the actual robot's best reach there.
    assert figures.get("reduction_from_reach_percent", figures["reduction_percent"]) > 99.9, figures
    _recalibrate(tmp_path, calibrated, data, tool)


def _recalibrate(tmp_path, calibrated, data, tool: str) -> None:
    """Calibrating again from the exported file on the data it was fitted to: its poses are solved on the branches
    the fit used (the one assembly-branch rule, mc_pin.branch), so it predicts them within the fit and finds no error."""
    first = json.loads((tmp_path / "report.json").read_text())
    again, report = tmp_path / "again.urdf", tmp_path / "again.json"
    assert run_cli(["calibrate", calibrated, data, "--tool", tool, "--out", again, "--report", report]) == 0
    figures = json.loads(report.read_text())
    assert figures["converged"], figures["message"]
    # The exported file predicts its data as the fit did (a pose on another branch is millimetres off).
    assert figures["rms_position_nominal_m"] < 2.0 * first["rms_position_after_m"] + 1e-7, figures["before_raw"]
    assert max(abs(e["value"]) for e in figures["estimates"].values()) < 1e-6, figures["estimates"]


@pytest.mark.parametrize(("model", "tool", "planar"), FAST)
def test_loop_robot_pipeline(tmp_path, model, tool, planar) -> None:
    _pipeline(tmp_path, model, tool, planar)


@pytest.mark.loop_robots
@pytest.mark.parametrize(("model", "tool", "planar"), HEAVY)
def test_heavy_loop_robot_pipeline(tmp_path, model, tool, planar) -> None:
    _pipeline(tmp_path, model, tool, planar)


@pytest.mark.loop_robots
@pytest.mark.parametrize(("model", "tool", "planar", "seed"), SEEDS)
def test_heavy_loop_robot_pipeline_other_seeds(tmp_path, model, tool, planar, seed) -> None:
    _pipeline(tmp_path, model, tool, planar, seed)


def test_noisy_cassie_calibration_improves_every_figure(tmp_path) -> None:
    """0.1 mm / 0.01 deg noise on the Cassie-like leg: the calibrated controller's mean and max test errors are both
    below the uncalibrated ones (data, fit and test poses on one assembly-branch rule; with simulate and the fit
    solving from home directly, this seed's calibrated max was 11.7 mm against 9.7 mm uncalibrated)."""
    folder, sd = MODELS / "cassie_like", ["--sd-pos", "1e-4", "--sd-rot", "1.7453e-4"]
    data, truth, calibrated, validation = tmp_path / "n.csv", tmp_path / "t.json", tmp_path / "c.urdf", tmp_path / "v.json"
    noise = ["--noise-pos", "1e-4", "--noise-rot", "1.7453e-4"]
    assert run_cli(["simulate", folder, "--tool", "foot", "--out", data, "--truth", truth, "--poses", "35", "--seed", "0", *noise]) == 0
    assert run_cli(["calibrate", folder, data, "--tool", "foot", "--out", calibrated, *sd]) == 0
    assert run_cli(["validate", folder, calibrated, "--tool", "foot", "--truth", truth, "--json", validation]) == 0
    figures = json.loads(validation.read_text())
    assert figures["max_error_after_m"] < figures["max_error_before_m"], figures
    assert figures["mean_error_after_m"] < 0.1 * figures["mean_error_before_m"], figures
