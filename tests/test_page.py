"""The HTML report (issue "A calibration report a person would rather look at").

A noisy MultiCraft calibration runs through the command line once; its page is
checked against its REPORT.json: every number the page shows from the report
equals the report's value, the page's own figures (max residual, the 3D
view's data) equal what the report's per-pose data give, the per-pose
diagnostics agree with the estimator's own RMS, the skeleton's loops are
closed, and the page refers to nothing outside itself.
"""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from mc_pin import palette
from mc_pin.page.render import format_number, page

from conftest import run_cli


class Numbers(HTMLParser):
    """Collects elements with data-key: (JSON path, data-value, data-scale, shown text); ids and the scene island."""

    def __init__(self) -> None:
        super().__init__()
        self.numbers: list[tuple[list, float, float, str]] = []
        self.ids: set[str] = set()
        self._open: list | None = None
        self._island = False
        self.island = ""

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        if "id" in attributes:
            self.ids.add(attributes["id"])
        if "data-key" in attributes:
            self._open = [json.loads(attributes["data-key"]), float(attributes["data-value"]), float(attributes["data-scale"]), ""]
        self._island = attributes.get("id") == "scene-data"

    def handle_data(self, data):
        if self._open is not None:
            self._open[3] += data
        if self._island:
            self.island += data

    def handle_endtag(self, tag):
        if self._open is not None:
            self.numbers.append(tuple(self._open))
            self._open = None
        self._island = False


def _lookup(report: dict, key: list):
    value = report
    for part in key:
        value = value[part]
    return value


def page_numbers(report: dict, text: str) -> set[tuple]:
    """Every number the page shows from the report equals the report's value (times its scale,
    to the digits shown); the JSON paths shown."""
    parser = Numbers()
    parser.feed(text)
    assert parser.numbers
    for key, value, scale, shown in parser.numbers:
        assert value == _lookup(report, key), key
        assert float(shown) == pytest.approx(value * scale, rel=5e-3), key
    return {tuple(key) for key, *_ in parser.numbers}


def assert_self_contained(text: str) -> None:
    """No URL, no external source, style sheet or frame; every reference is into the page itself."""
    assert not re.search(r"https?://|//[a-z0-9.-]+\.[a-z]{2,}/", text, re.I)
    assert not re.search(r"\bsrc\s*=", text, re.I)
    assert not re.search(r"@import|<link\b|<iframe\b", text, re.I)
    for target in re.findall(r'href="([^"]*)"', text) + re.findall(r"url\(([^)]*)\)", text):
        if target.startswith("data:image/png;base64,"):  # inline data (a heatmap's pixels)
            continue
        assert target.startswith("#") and f'id="{target[1:]}"' in text, target[:80]


def test_page_numbers_equal_the_report(calibration):
    report = calibration["report"]
    keys = page_numbers(report, calibration["text"])
    assert len(keys) > 2 * len(report["estimates"])
    for name in report["estimates"]:
        assert ("estimates", name, "value") in keys and ("estimates", name, "sd") in keys
    assert ("rms_position_after_m",) in keys and ("condition_number",) in keys


def test_diagnostics_agree_with_the_estimator(calibration):
    """RMS of the per-pose residuals (models re-assembled from the readings) = the fit's own RMS."""
    report = calibration["report"]
    poses = report["diagnostics"]["poses"]
    inliers = ~np.array(poses["outlier"])
    for which, key in (("before", "rms_position_before_m"), ("after", "rms_position_after_m")):
        residual = np.array(poses[which]["residual"])[:, :3]
        predicted_minus_measured = np.array(poses[which]["predicted_m"]) - np.array(poses["measured_m"])
        np.testing.assert_allclose(residual, predicted_minus_measured, atol=1e-12)
        rows = residual[inliers] if which == "after" else residual
        expected = report[key]
        if which == "before" and poses["before"]["model"] == "nominal" and "before_raw" in report:
            expected = report["before_raw"]["rms_position_m"]  # the report's before is then the placed nominal
        assert np.sqrt(np.mean(np.sum(rows**2, axis=1))) == pytest.approx(expected, rel=1e-9)


def test_summary_shows_the_largest_residual(calibration):
    poses = calibration["report"]["diagnostics"]["poses"]
    largest = 1e3 * np.linalg.norm(np.array(poses["after"]["residual"])[:, :3], axis=1).max()
    assert f"max {format_number(largest)}" in calibration["text"]


def test_scene_is_the_reports_data(calibration):
    report, parser = calibration["report"], Numbers()
    parser.feed(calibration["text"])
    scene = json.loads(parser.island)
    poses, skeleton = report["diagnostics"]["poses"], report["diagnostics"]["skeleton"]
    assert scene["measured"] == poses["measured_m"] and scene["after"] == poses["after"]["predicted_m"]
    assert scene["poses"] == skeleton["poses"] and scene["parents"] == skeleton["parents"]
    assert len(scene["poses"]) == 3 and scene["magnify"] >= 1
    for entry in skeleton["poses"]:
        # The skeleton is the robot assembled at that pose: its loops are closed, its tool is the prediction.
        for frame1, frame2 in entry["after"]["closures"]:
            assert np.linalg.norm(np.subtract(frame1, frame2)) < 1e-9
        assert entry["after"]["tool"] == pytest.approx(poses["after"]["predicted_m"][entry["index"]], abs=1e-12)


def test_correlation_is_the_covariance_normalised(calibration):
    corr = calibration["report"]["diagnostics"]["correlation"]
    matrix = np.array(corr["matrix"])
    assert corr["names"] == list(calibration["report"]["estimates"])
    np.testing.assert_allclose(np.diag(matrix), 1.0, atol=1e-12)
    np.testing.assert_allclose(matrix, matrix.T, atol=1e-12)
    assert np.all(np.abs(matrix) <= 1 + 1e-12)


def test_page_is_self_contained(calibration):
    assert_self_contained(calibration["text"])


def test_report_redraws_the_same_page(calibration):
    assert run_cli(["report", calibration["r.json"], "--html", calibration["again.html"]]) == 0
    assert calibration["again.html"].read_text(encoding="utf-8") == calibration["text"]


def test_report_without_diagnostics_says_not_available(calibration):
    report = dict(calibration["report"])
    report.pop("diagnostics")
    text = page(report)
    assert "per-pose residuals (the report has no diagnostics): not available" in text
    assert "<svg" not in text and 'id="scene-data">null<' in text


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "cannot read the report"),
        ("{not json", "not a JSON file"),
        ('{"rows": []}', "not a calibration report"),
    ],
)
def test_bad_report_files_are_refused(tmp_path, capsys, content, message):
    path = tmp_path / "r.json"
    if content is not None:
        path.write_text(content, encoding="utf-8")
    assert run_cli(["report", path, "--html", tmp_path / "r.html"]) == 2
    error = capsys.readouterr().err
    assert error.startswith("mc-pin: error: ") and message in error and error.count("\n") == 1
    assert not (tmp_path / "r.html").exists()


def test_inconsistent_diagnostics_name_the_field(calibration, tmp_path, capsys):
    report = json.loads(json.dumps(calibration["report"]))
    report["diagnostics"]["poses"]["after"]["residual"].pop()
    path = tmp_path / "r.json"
    path.write_text(json.dumps(report), encoding="utf-8")
    assert run_cli(["report", path, "--html", tmp_path / "r.html"]) == 2
    assert "diagnostics.poses.after.residual" in capsys.readouterr().err


def test_html_onto_an_input_is_refused(calibration, capsys):
    assert run_cli(["report", calibration["r.json"], "--html", calibration["r.json"]]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err


def test_palette_has_one_colour_per_mode():
    assert len(set(palette.MODES.values())) == len(palette.MODES)
    assert palette.mode_colour("paper, after reduction") == palette.MODES["paper"]
    assert palette.BEFORE == palette.mode_colour("uncalibrated") and palette.AFTER == palette.mode_colour("mc-pin")


def test_paper_study_plots_take_the_mode_colours(tmp_path):
    """The reduction plot colours each mode's bars with its palette colour and names it in the legend."""
    import matplotlib

    from mc_pin.plots import reduction_plot

    rows = [
        {"noise_pos_m": 1e-4, "position_only": False, "mode": mode, "reduction_percent": 50.0 + k}
        for k, mode in enumerate(("paper", "mc-pin", "mc-pin planned poses"))
    ]
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # legend labels as text
        text = reduction_plot(rows, tmp_path / "r.svg").read_text(encoding="utf-8").lower()
    for row in rows:
        assert palette.mode_colour(row["mode"]).lower() in text and f">{row['mode']}<" in text
    assert palette.MODES["mc-pin random poses"].lower() not in text


def test_before_with_a_best_fit_base_and_tool_is_the_placed_nominal(multicraft):
    """A placement moves the nominal's predictions and skeleton rigidly: M * f * T, point by point."""
    import pinocchio as pin

    from mc_pin.diagnostics import Placement, predict, skeleton_points
    from mc_pin.measurements import Measurements

    rng = np.random.default_rng(4)
    readings = multicraft.actuators_from_joints(
        multicraft.arm_ranges().mean(axis=1)[None, :] + 0.05 * rng.standard_normal((3, multicraft.n_arm))
    ).values
    readings -= multicraft.offsets
    data = Measurements(source="d", pose_ids=["a", "b", "c"], readings=readings, positions=rng.normal(size=(3, 3)))
    placement = Placement(pin.SE3.Random(), pin.SE3(np.eye(3), np.array([0.01, -0.02, 0.03])))
    raw, placed = predict(multicraft, data), predict(multicraft, data, placement)
    for k, q in enumerate(raw.configurations):
        tool = multicraft.tool_pose_at(q)
        expected = placement.world_to_measurement.act(tool.act(placement.tool_offset.translation))
        np.testing.assert_allclose(placed.positions[k], expected, atol=1e-12)
        np.testing.assert_allclose(placed.residuals[k], placed.positions[k] - data.positions[k], atol=1e-12)
        plain, moved = skeleton_points(multicraft, q), skeleton_points(multicraft, q, placement)
        for a, b in zip(plain["joints"], moved["joints"]):
            np.testing.assert_allclose(placement.world_to_measurement.act(np.array(a)), b, atol=1e-12)
        np.testing.assert_allclose(moved["tool"], expected, atol=1e-12)


def test_outliers_are_flagged_and_marked(calibration, tmp_path):
    """A pose 5 mm off: the robust fit leaves it out, the diagnostics flag it, the bars draw it in the outlier colour."""
    lines = calibration["d.csv"].read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    cells = lines[5].split(",")
    column = header.index("x")
    cells[column] = repr(float(cells[column]) + 5e-3)
    lines[5] = ",".join(cells)
    data = tmp_path / "d.csv"
    data.write_text("\n".join(lines) + "\n", encoding="utf-8")
    report, html = tmp_path / "r.json", tmp_path / "r.html"
    assert run_cli(["calibrate", "multicraft", data, "--out", tmp_path / "c.urdf", "--loss", "soft_l1", "--report", report, "--html", html]) == 0
    document = json.loads(report.read_text(encoding="utf-8"))
    poses = document["diagnostics"]["poses"]
    assert document["outliers"] == [cells[header.index("pose")]]
    assert [p for p, flag in zip(poses["ids"], poses["outlier"]) if flag] == document["outliers"]
    text = html.read_text(encoding="utf-8")
    assert "after, outlier left out of the fit" in text and palette.OUTLIER.lower() in text.lower()


def test_diagnostics_of_marker_data_are_at_the_tool_point(multicraft):
    """Several markers per pose: the residuals drawn are the tool point's (marker 1), 3 rows per pose."""
    from mc_pin.diagnostics import diagnostics
    from mc_pin.measurements import Measurements

    rng = np.random.default_rng(5)
    readings = multicraft.actuators_from_joints(
        multicraft.arm_ranges().mean(axis=1)[None, :] + 0.05 * rng.standard_normal((3, multicraft.n_arm))
    ).values - multicraft.offsets
    positions, others = rng.normal(size=(3, 3)), rng.normal(size=(3, 2, 3))
    data = Measurements(source="d", pose_ids=["a", "b", "c"], readings=readings, positions=positions, other_markers=others)
    poses = diagnostics(multicraft, multicraft, data)["poses"]
    residual = np.array(poses["after"]["residual"])
    assert residual.shape == (3, 3) and data.rows_per_pose == 9
    np.testing.assert_allclose(residual, np.array(poses["after"]["predicted_m"]) - positions, atol=1e-12)


def test_paper_study_error_and_singular_value_plots_take_the_mode_colours(tmp_path):
    """Per-pose errors and singular values: each mode in its palette colour, named in the legend;
    a mode's second series (after its reduction) in the same colour."""
    import matplotlib

    from mc_pin.plots import pose_errors_plot, singular_values_plot

    before, after = np.linspace(1e-3, 2e-3, 5), np.linspace(1e-4, 2e-4, 5)
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        errors = pose_errors_plot({"paper": (before, after), "mc-pin": (before, after / 2)}, tmp_path / "e.svg", "t")
        series = {"paper, 30 parameters": [3.0, 1.0], "paper, after reduction": [3.0], "mc-pin, all parameters": [2.0, 1e-9]}
        singular = singular_values_plot(series, tmp_path / "s.svg", "t")
    text = errors.read_text(encoding="utf-8").lower()
    for mode, label in (("uncalibrated", "uncalibrated"), ("paper", "calibrated, paper"), ("mc-pin", "calibrated, mc-pin")):
        assert palette.mode_colour(mode).lower() in text and f">{label}<" in text
    text = singular.read_text(encoding="utf-8").lower()
    for label in series:
        assert f">{label}<" in text and palette.mode_colour(label).lower() in text
    assert palette.BEFORE.lower() not in text  # no mode here is uncalibrated


def test_validation_document_of_a_pose_a_model_cannot_assemble_is_json(multicraft):
    """A held-out pose the models cannot assemble: NaN residuals become null, the RMS figures are over the others."""
    import json

    from mc_pin.diagnostics import validation_document
    from mc_pin.measurements import Measurements
    from mc_pin.registration import register
    from mc_pin.validation import MeasuredValidation

    rng = np.random.default_rng(6)
    readings = multicraft.actuators_from_joints(
        multicraft.arm_ranges().mean(axis=1)[None, :] + 0.1 * rng.standard_normal((5, multicraft.n_arm))
    ).values - multicraft.offsets
    tools = multicraft.tool_pose_from_readings(readings)
    positions = np.array([t.translation for t in tools]) + rng.normal(0, 1e-4, (5, 3))
    readings[2] += 10.0  # legs 10 m longer: no assembly
    data = Measurements(source="d", pose_ids=list("abcde"), readings=readings, positions=positions)
    kept = [0, 1, 3, 4]
    errors = np.full(5, np.nan)
    errors[kept] = np.linalg.norm(positions[kept] - np.array([tools[k].translation for k in kept]), axis=1)
    result = MeasuredValidation(list("abcde"), errors, errors, None, [], register(multicraft, data.subset(kept)))
    document = validation_document(multicraft, multicraft, data, result, "c.urdf")
    # The diagnostics are JSON (what write_json writes); the validation's own summary says how it counts such a pose.
    poses = json.loads(json.dumps(document["diagnostics"], allow_nan=False))["poses"]
    assert poses["after"]["residual"][2] == [None, None, None] and poses["after"]["residual"][0][0] is not None
    assert poses["before"]["residual"][2] == [None, None, None]
    assert document["rms_rotation_before_rad"] is None  # positions only
