"""The report pages of a real calibration and of its held-out validation (FIGAROH's UR10e set).

The real set (tests/data/figaroh_ur10e, 23 measured poses, unknown
measurement frame, noise not stated) is calibrated on two thirds of its
poses and validated on the rest through the command line (conftest's
``ur10e_pages``).  Checked: the calibration page shows the fit-versus-noise
verdict and the variance factor of the report, every cross-validation level
with its held-out RMS and max and the chosen one marked, every requested
parameter left out with its reason, the correlation heatmap, the residuals
against each joint and the 3D view; the validation page's numbers equal its
JSON, its per-pose diagnostics agree with the validation's own errors, and
it is redrawn identically from the JSON by ``mc-pin report``.
"""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from test_page import Numbers, assert_self_contained, page_numbers

from mc_pin.page.render import not_estimated

from conftest import run_cli


class Element(HTMLParser):
    """The text (tags stripped) of the element with id ``target``; of each of its table rows too."""

    def __init__(self, target: str) -> None:
        super().__init__()
        self.target, self.depth, self.text, self.rows = target, 0, "", []
        self._classes: list[str] = []

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        if self.depth == 0 and attributes.get("id") == self.target:
            self.depth = 1
            return
        if self.depth:
            self.depth += tag not in ("br", "input", "img", "meta")
            if tag == "tr":
                self.rows.append([])
                self._classes.append(attributes.get("class") or "")
            elif tag in ("td", "th") and self.rows:
                self.rows[-1].append("")

    def handle_endtag(self, tag):
        if self.depth:
            self.depth -= 1

    def handle_data(self, data):
        if self.depth:
            self.text += data
            if self.rows and self.rows[-1]:
                self.rows[-1][-1] += data

    @property
    def row_classes(self) -> list[str]:
        return self._classes


def element(text: str, target: str) -> Element:
    parser = Element(target)
    parser.feed(text)
    assert parser.text, f"no element with id {target}"
    return parser


def test_calibration_page_numbers_equal_the_report(ur10e_pages):
    report = ur10e_pages["r.report"]
    keys = page_numbers(report, ur10e_pages["r.text"])
    assert ("fit_test", "variance_factor") in keys
    assert_self_contained(ur10e_pages["r.text"])


def test_calibration_page_shows_the_fit_test(ur10e_pages):
    report, text = ur10e_pages["r.report"], ur10e_pages["r.text"]
    test = report["fit_test"]
    verdict = " ".join(element(text, "card-fit-versus-noise").text.split())
    if test["poor"]:
        assert "poor fit" in verdict and all(cause[:40] in verdict for cause in test["causes"])
    else:
        assert "poor" not in verdict
    assert ("no noise stated" in verdict) == (not test["noise_stated"])
    factor = " ".join(element(text, "card-variance-factor-s").text.split())
    shown = float(factor.split()[0])
    assert shown == pytest.approx(test["variance_factor"], rel=5e-3)
    assert f"{np.sqrt(test['variance_factor']):.3g} ×" in factor


def test_calibration_page_lists_every_level_and_marks_the_chosen_one(ur10e_pages):
    report, text = ur10e_pages["r.report"], ur10e_pages["r.text"]
    table = element(text, "levels")
    body = table.rows[1:]
    assert [row[0].replace(" (chosen)", "") for row in body] == [level["level"] for level in report["levels"]]
    for row, level in zip(body, report["levels"]):
        assert float(row[2]) == pytest.approx(1e3 * level["held_out_rms_position_m"], rel=5e-4)
        assert float(row[3]) == pytest.approx(1e3 * level["held_out_max_position_m"], rel=5e-4)
    chosen = [row[0] for row, css in zip(body, table.row_classes[1:]) if "chosen" in css]
    assert chosen == [f"{report['chosen_level']} (chosen)"]
    assert report["chosen_level"] in element(text, "summary-line").text


def test_calibration_page_names_every_parameter_left_out_with_its_reason(ur10e_pages):
    report, text = ur10e_pages["r.report"], ur10e_pages["r.text"]
    requested = set(report["diagnostics"]["parameters"])
    left_out = requested - set(report["estimates"])
    rows = {row[0]: row[1] for row in element(text, "dropped").rows[1:]}
    assert set(rows) == left_out == set(not_estimated(report))
    for name, reason in report["dropped"].items():
        assert rows[name] == reason
    in_levels = {name for level in report["levels"] for name in level["parameters"]}
    for name in left_out - set(report["dropped"]):
        assert ("chosen by cross-validation" in rows[name]) == (name in in_levels), (name, rows[name])


def test_calibration_page_draws_the_correlation_residuals_per_joint_and_3d_view(ur10e_pages):
    report, text = ur10e_pages["r.report"], ur10e_pages["r.text"]
    heatmap = element(text, "correlation").text
    for name in report["diagnostics"]["correlation"]["names"]:
        assert name in heatmap  # the heatmap's axes (text, not paths) name every estimate
    readings = re.search(r'<svg[^>]*aria-label="residuals against readings".*?</svg>', text, re.S)
    assert readings is not None
    for actuator, unit in zip(report["diagnostics"]["poses"]["actuators"], report["diagnostics"]["poses"]["reading_units"]):
        assert f"{actuator} ({unit})" in readings.group(0)
    parser = Numbers()
    parser.feed(text)
    scene = json.loads(parser.island)
    assert scene["measured"] == report["diagnostics"]["poses"]["measured_m"] and scene["magnify"] > 1


def test_validation_page_numbers_equal_its_json(ur10e_pages):
    document, text = ur10e_pages["v.report"], ur10e_pages["v.text"]
    keys = page_numbers(document, text)
    assert {("rms_position_before_m",), ("rms_position_after_m",)} <= keys
    assert "mc-pin validation report" in text and 'id="estimates"' not in text
    assert_self_contained(text)


def test_validation_diagnostics_agree_with_the_validation(ur10e_pages):
    """The per-pose residuals (models re-assembled from the readings) give the validation's own errors."""
    document = ur10e_pages["v.report"]
    poses = document["diagnostics"]["poses"]
    assert document["poses"] == len(poses["ids"]) == 7 and not any(poses["outlier"])
    per_pose = {row["pose"]: row for row in document["per_pose"]}
    for which, key in (("before", "nominal_m"), ("after", "calibrated_m")):
        norms = np.linalg.norm(np.array(poses[which]["residual"])[:, :3], axis=1)
        np.testing.assert_allclose(norms, [per_pose[p][key] for p in poses["ids"]], rtol=1e-9, atol=1e-12)
    assert document["rms_position_after_m"] == document["calibrated_rms_m"]
    assert poses["before"]["model"] == "nominal, best-fit base and tool on the training poses"  # validated with --training


def test_validation_page_flags_the_poses_outside_the_training_ranges(ur10e_pages):
    """Held-out readings outside the training readings' range of a joint, recomputed from the two CSVs."""
    from mc_pin.measurements import read

    document, text = ur10e_pages["v.report"], ur10e_pages["v.text"]
    names = document["diagnostics"]["poses"]["actuators"]
    train, held = read(ur10e_pages["train.csv"], names), read(ur10e_pages["held.csv"], names)
    low, high = train.readings.min(axis=0), train.readings.max(axis=0)
    expected = [p for p, r in zip(held.pose_ids, held.readings) if np.any((r < low) | (r > high))]
    assert expected and document["outside_training_ranges"] == expected
    poses = document["diagnostics"]["poses"]
    assert [p for p, flag in zip(poses["ids"], poses["outside_training"]) if flag] == expected
    card = " ".join(element(text, "card-outside-the-training-ranges").text.split())
    assert card.startswith(f"{len(expected)} poses") and all(p in card for p in expected)
    assert "after, outside the training data&#x27;s joint ranges" in text or "after, outside the training data's joint ranges" in text


def test_report_redraws_the_validation_page(ur10e_pages, tmp_path):
    again = tmp_path / "again.html"
    assert run_cli(["report", ur10e_pages["v.json"], "--html", again]) == 0
    assert again.read_text(encoding="utf-8") == ur10e_pages["v.text"]


def test_validation_page_needs_measured_data(tmp_path, capsys):
    argv = ["validate", "multicraft", tmp_path / "c.urdf", "--truth", tmp_path / "t.json", "--html", tmp_path / "v.html"]
    assert run_cli(argv) == 2
    error = capsys.readouterr().err
    assert error.startswith("mc-pin: error: validate --html") and "--data" in error
    assert not (tmp_path / "v.html").exists()
