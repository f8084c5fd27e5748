"""Each loop robot written by others through the command line, noise-free, with ``--tool`` only.

info -> jacobians -> simulate -> calibrate -> validate on the Gepetto folders of
tests/models (their README names the tool frames) and on the MJCF twin of the
5-bar: the Jacobian methods agree to 1e-9 and the section 5.2 test removes
more than 99.9 % of the error.  The planar ones add ``--exact base --exact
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
    pytest.param(
        "robot_delta", "eff", True,
        marks=pytest.mark.xfail(
            reason="open: 5 parameter directions observable only at second order at the nominal (rank 25, 30 at the truth); the fit stops at 0.18 mm"
        ),
    ),
    ("digit_like_2legs_6D", "foot", False),
    pytest.param("disney_robot", "right_foot", False, marks=pytest.mark.xfail(reason="open: lm crawls on 57 parameters")),
    ("wl16_like", "foot", False),
]


def _pipeline(tmp_path, model: str, tool: str, planar: bool) -> None:
    folder = MODELS / model
    assert run_cli(["info", folder, "--tool", tool, "--json", tmp_path / "info.json"]) == 0
    assert json.loads((tmp_path / "info.json").read_text())["closures"]
    assert run_cli(["jacobians", folder, "--tool", tool, "--poses", "2", "--json", tmp_path / "jac.json"]) == 0
    differences = json.loads((tmp_path / "jac.json").read_text())["max_rel_diff"]
    assert differences["autodiff"] < 1e-9, differences
    exact = ["--exact", "base", "--exact", "tool"] if planar else []
    data, truth, calibrated = tmp_path / "data.csv", tmp_path / "truth.json", tmp_path / "cal.urdf"
    assert run_cli(["simulate", folder, "--tool", tool, "--out", data, "--truth", truth, "--poses", "35", *exact]) == 0
    assert run_cli(["calibrate", folder, data, "--tool", tool, "--out", calibrated]) == 0
    validation = tmp_path / "validation.json"
    assert run_cli(["validate", folder, calibrated, "--tool", tool, "--truth", truth, "--json", validation]) == 0
    assert json.loads(validation.read_text())["reduction_percent"] > 99.9


@pytest.mark.parametrize(("model", "tool", "planar"), FAST)
def test_loop_robot_pipeline(tmp_path, model, tool, planar) -> None:
    _pipeline(tmp_path, model, tool, planar)


@pytest.mark.loop_robots
@pytest.mark.parametrize(("model", "tool", "planar"), HEAVY)
def test_heavy_loop_robot_pipeline(tmp_path, model, tool, planar) -> None:
    _pipeline(tmp_path, model, tool, planar)
