"""Real measurements: unknown frame, markers, honest fits, model selection, held-out validation.

Simulated stand-ins of real data sets, generated here: a mobile manipulator
(example-robot-data's TIAGo: a prismatic torso and a 7-joint arm) with every
placement and offset perturbed, measured by motion capture in a frame 0.4 m /
90 deg away from the model's world, 4 markers of one rigid body on the tool
(none at the tool frame), a torso reading just past its upper limit; held-out
postures outside the training ranges.  UR5 (faster) for the refusals.  The
defaults must recover the truth (held-out error at the noise level), refuse
what cannot fit (quaternion order, a frame that cannot be registered,
another robot) naming the cause, and not over-fit.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mc_pin.cli import main
from mc_pin.estimation import estimate
from mc_pin.measurements import Measurements, read, save
from mc_pin.mocap import inner_ranges, observe, outside
from mc_pin.parameters import ParameterSet
from mc_pin.robots import example_robot_data_dir, load_robot
from mc_pin.simulation import TEST_CONDITION, parameter_errors, reachable_poses, workspace

#: The measurement frame: 0.4 m and 90 deg about z from the model's world.
FRAME = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, np.pi / 2), np.array([0.4, 0.0, 0.0]))
#: Markers 2-4 on the tool, in the tool frame (m); marker 1 is the tool point.
MARKERS = np.array([[0.08, 0.0, 0.02], [0.0, 0.07, 0.03], [-0.05, -0.05, 0.04]])
#: TIAGo's 4 markers of one rigid body on the tool, none at the tool frame (m).
BODY = np.array([[0.03, 0.0, 0.05], [0.0, 0.06, 0.04], [-0.05, -0.02, 0.06], [0.02, -0.05, 0.08]])
NOISE = 5e-4


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def tiago():
    return load_robot(example_robot_data_dir() / "tiago_description" / "robots" / "tiago.urdf", "arm_tool_link")


def poses(nominal, count: int, rng: np.random.Generator, ranges=None) -> np.ndarray:
    """Encoder readings of ``count`` random well-conditioned poses (within ``ranges`` where given)."""
    _, readings = reachable_poses(nominal, workspace(nominal, ranges, margin=0.05), rng, count, TEST_CONDITION)
    return readings - nominal.offsets


def measure(nominal, actual, count: int, seed: int, markers: np.ndarray = MARKERS, orientation: bool = False, noise: float = NOISE) -> Measurements:
    """Readings of random well-conditioned poses and what motion capture sees in FRAME (noise SD ``noise``)."""
    rng = np.random.default_rng(seed)
    readings = poses(nominal, count, rng)
    actual.arm_limit_margin = 0.05  # a reading at +-2 pi plus an offset error: the actual robot still gets there
    return observe(actual, readings, FRAME, np.vstack([np.zeros(3), markers]), noise, rng, orientation)


@pytest.fixture(scope="module")
def perturbed(ur5):
    params = ParameterSet(ur5)
    delta = parameter_errors(params, np.random.default_rng(4), 1e-3, 1e-3, 1e-3, exact=("base", "tool"))
    return params, params.apply(delta)


def test_mobile_manipulator_stand_in_defaults_recover_the_truth(tiago):
    """TIAGo: frame 0.4 m / 90 deg away, 4 markers, torso read past its limit; held-out poses outside the training ranges."""
    params = ParameterSet(tiago)
    delta = parameter_errors(params, np.random.default_rng(4), 1e-3, 1e-3, 1e-3, exact=("base", "tool"))
    actual = params.apply(delta)
    rng = np.random.default_rng(1)
    training = inner_ranges(tiago, 0.15)
    readings = poses(tiago, 24, rng, training)
    torso = next(k for k, j in enumerate(tiago.actuated) if j.unit == "m")
    upper = tiago.actuated[torso].upper
    readings[0, torso] = upper + 2e-4  # a real torso reads a little above its upper limit
    actual.arm_limit_margin = 0.05
    data = observe(actual, readings, FRAME, BODY, NOISE, rng)
    result = estimate(tiago, params, data, sd_pos=NOISE)
    assert result.converged and not result.test.poor
    assert result.before_raw.rms_position > 0.3  # the frame is 0.4 m away ...
    assert result.before.rms_position < 0.02  # ... and registration finds it in closed form
    # every placement was perturbed, by 10 times its tolerance: the whole identifiable set may be the level kept
    assert result.chosen_level in ("+geometry", "+re-identified", "+all identifiable")
    # the rigid body's markers, relative to marker 1, to a fraction of a millimetre
    np.testing.assert_allclose(result.fit.marker_offsets, BODY[1:] - BODY[0], atol=5e-4)
    # held-out measured poses (leave-one-out): at the noise level of a marker (3 coordinates)
    chosen = next(level for level in result.levels if level.name == result.chosen_level)
    assert 0.8 * np.sqrt(3.0) * NOISE < chosen.validation.rms < 1.5 * np.sqrt(3.0) * NOISE
    # fresh postures outside the training ranges, noise-free truth: predicted within the noise
    wide = poses(tiago, 60, rng)
    held = wide[outside(wide, training, [j.name for j in tiago.actuated])][:15]
    assert len(held) >= 10
    truth = observe(actual, held, FRAME, BODY, 0.0, rng)
    predicted = np.array([p.translation for p in result.mechanism.tool_pose_from_readings(held)])
    errors = np.linalg.norm(predicted - truth.positions, axis=1)
    assert np.sqrt(np.mean(errors**2)) < np.sqrt(3.0) * NOISE


def test_leave_one_out_by_the_hat_matrix_agrees_with_refits(ur5, perturbed):
    """One SVD against 14 refits without each pose: the held-out errors agree to micrometres."""
    from mc_pin.problem import Noise, Problem
    from mc_pin.selection import cross_validate, leave_one_out

    params, actual = perturbed
    data = measure(ur5, actual, 14, seed=12)
    result = estimate(ur5, params, data, sd_pos=NOISE, select="all")
    problem = Problem(ur5, params, data, Noise(NOISE, 1.0, True))
    fit = result.fit
    by_hat = np.concatenate([f.position_errors for f in leave_one_out(problem, fit).folds])
    refits = np.concatenate([f.position_errors for f in cross_validate(problem, params, fit, len(data)).folds])
    assert np.all(by_hat > 0.1 * NOISE)
    np.testing.assert_allclose(by_hat, refits, atol=2e-5)


def test_orientation_weight_comes_from_the_data(ur5):
    """Noise not stated, orientations 3 times noisier than the default ratio: the data's variance components find the ratio.

    The robot is the nominal in an unknown frame: the base and tool model is
    the truth, its residual the noise.
    """
    rng = np.random.default_rng(13)
    data = observe(ur5, poses(ur5, 40, rng), FRAME, np.zeros((1, 3)), 1e-3, rng, orientation=True, noise_rot=5e-3)
    result = estimate(ur5, ParameterSet(ur5), data)
    assert result.noise.estimated and not result.noise.stated
    ratio = result.noise.sd_rot / result.noise.sd_pos  # rad per m; the truth is 5 (5 mrad / 1 mm)
    assert 4.0 < ratio < 6.0, ratio
    stated = estimate(ur5, ParameterSet(ur5), data, sd_pos=1e-3, sd_rot=5e-3)
    assert not stated.noise.estimated and stated.noise.sd_rot == 5e-3


def test_over_fitting_is_caught_by_cross_validation(ur5):
    """Only the base and the tool are off; 15 noisy poses: the geometry level only fits noise."""
    params = ParameterSet(ur5)
    delta = parameter_errors(params, np.random.default_rng(5), 1e-3, 1e-3, 1e-3)
    keep = np.array([g in ("base", "tool") for g in params.groups])
    actual = params.apply(np.where(keep, delta, 0.0))
    data = measure(ur5, actual, 15, seed=3, markers=np.zeros((0, 3)), noise=2e-3)
    result = estimate(ur5, params, data, sd_pos=2e-3)
    by_name = {level.name: level.validation for level in result.levels}
    assert result.chosen_level == "base+tool"
    assert by_name["base+tool"].rms < by_name["+geometry"].rms
    # and on fresh poses against the truth the smaller model is the better one
    truth = measure(ur5, actual, 30, seed=6, markers=np.zeros((0, 3)), noise=0.0)
    predicted = np.array([p.translation for p in result.mechanism.tool_pose_from_readings(truth.readings)])
    larger = estimate(ur5, params, data, sd_pos=2e-3, select="all").mechanism
    larger.arm_limit_margin = 0.05  # its offsets fitted noise: let it reach the poses to be compared
    wider = np.array([p.translation for p in larger.tool_pose_from_readings(truth.readings)])
    assert np.linalg.norm(predicted - truth.positions) < np.linalg.norm(wider - truth.positions)


def test_a_lower_held_out_rms_by_chance_is_not_taken(ur5):
    """Only the base and the tool are off; on these 20 poses the encoder offsets' leave-one-out RMS is lower by chance.

    The offsets fit noise (their error at fresh poses against the truth is
    higher): a rule that takes the lowest held-out RMS takes them, the
    signed-rank test over the poses does not.
    """
    params = ParameterSet(ur5)
    delta = parameter_errors(params, np.random.default_rng(5), 1e-3, 1e-3, 1e-3)
    actual = params.apply(np.where([g in ("base", "tool") for g in params.groups], delta, 0.0))
    data = measure(ur5, actual, 20, seed=12, noise=5e-4)
    result = estimate(ur5, params, data, sd_pos=5e-4)
    by_name = {level.name: level for level in result.levels}
    assert by_name["+offsets"].validation.rms < by_name["base+tool"].validation.rms  # the premise of the case
    assert result.chosen_level == "base+tool"
    truth = measure(ur5, actual, 30, seed=6, noise=0.0)
    errors = {}
    for name in ("base+tool", "+offsets"):
        by_name[name].fit.mechanism.arm_limit_margin = 0.05
        predicted = np.array([p.translation for p in by_name[name].fit.mechanism.tool_pose_from_readings(truth.readings)])
        errors[name] = np.linalg.norm(predicted - truth.positions)
    assert errors["base+tool"] < errors["+offsets"]


def test_real_geometry_errors_are_taken_by_cross_validation(ur5):
    """Joint placements off by 0.2 mm / 0.2 mrad, 15 poses, noise 0.3 mm: the geometry level is kept, and predicts fresh poses best.

    The converse of the over-fitting case: a rule that keeps the smaller set
    on evidence this clear (base and tool, or the encoder offsets) fails here.
    """
    params = ParameterSet(ur5)
    actual = params.apply(parameter_errors(params, np.random.default_rng(22), 2e-4, 2e-4, 2e-4, exact=("base", "tool")))
    data = measure(ur5, actual, 15, seed=32, noise=3e-4)
    result = estimate(ur5, params, data, sd_pos=3e-4)
    assert result.converged and result.chosen_level == "+geometry"
    truth = measure(ur5, actual, 30, seed=62, noise=0.0)
    errors = {}
    for level in result.levels:
        level.fit.mechanism.arm_limit_margin = 0.05
        predicted = np.array([p.translation for p in level.fit.mechanism.tool_pose_from_readings(truth.readings)])
        errors[level.name] = np.sqrt(np.mean(np.sum((predicted - truth.positions) ** 2, axis=1)))
    # the best at fresh poses, or within 1 % of it (+re-identified: the geometry with one weak parameter back)
    assert errors["+geometry"] <= 1.01 * min(errors.values()), errors
    assert errors["+geometry"] < 0.7 * errors["base+tool"]


def test_tool_pose_from_readings_applies_the_offsets(ur5, perturbed):
    _, actual = perturbed
    reading = np.full(6, 0.3)
    q = actual.configuration_from_actuators(reading + actual.offsets)
    assert np.allclose(actual.offsets, actual.offsets) and np.any(actual.offsets != 0)
    expected = actual.tool_pose_at(q)
    assert np.allclose(actual.tool_pose_from_readings(reading).homogeneous, expected.homogeneous)
    both = actual.tool_pose_from_readings(np.vstack([reading, reading]))
    assert len(both) == 2 and np.allclose(both[1].homogeneous, expected.homogeneous)


def run(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as stop:
        return int(stop.code or 0)
    return 0


def refused(tmp_path: Path, capsys, data: Measurements, *words: str, extra: tuple = ()) -> None:
    csv = save(tmp_path / "data.csv", data)
    out = tmp_path / "cal.urdf"
    assert run(["calibrate", "ur5", str(csv), "--out", str(out), "--sd-pos", str(NOISE), *extra]) == 2
    assert not out.exists()
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("mc-pin: error:") and "poor fit" in line
    for word in words:
        assert word in line, line


def test_swapped_quaternion_order_is_refused_naming_it(tmp_path, capsys, ur5, perturbed):
    _, actual = perturbed
    data = measure(ur5, actual, 25, seed=7, markers=np.zeros((0, 3)), orientation=True)
    data.quaternions = np.roll(data.quaternions, -1, axis=1)  # (qx, qy, qz, qw) under the headers qw, qx, qy, qz
    refused(tmp_path, capsys, data, "quaternion columns", "(qx, qy, qz, qw)", extra=("--sd-rot", "0.001"))


def test_unregistrable_frame_is_refused_naming_it(tmp_path, capsys, ur5, perturbed):
    """Positions 180 deg away and the base not estimated: no registration possible."""
    _, actual = perturbed
    data = measure(ur5, actual, 25, seed=8, markers=np.zeros((0, 3)))
    data.positions = data.positions @ pin.rpy.rpyToMatrix(0, 0, np.pi).T
    refused(tmp_path, capsys, data, "measurement frame", extra=("--params", "*.offset", "--params", "tool.[xyz]"))


def test_data_of_another_robot_is_refused_naming_it(tmp_path, capsys, ur5):
    ur10 = load_robot("ur10")
    data = measure(ur5, ur10, 25, seed=9, markers=np.zeros((0, 3)))
    refused(tmp_path, capsys, data, "does not match the robot")


@pytest.mark.parametrize("stated", [("--sd-pos", "5e-4"), ("--sd-rot", "0.001")])
def test_one_noise_stated_of_two_needed_is_refused_naming_the_other(tmp_path, capsys, ur5, perturbed, stated):
    """Orientations measured and only sd_pos stated (or sd_rot alone): refused up front, not ignored."""
    _, actual = perturbed
    csv = save(tmp_path / "data.csv", measure(ur5, actual, 12, seed=11, markers=np.zeros((0, 3)), orientation=True))
    out = tmp_path / "cal.urdf"
    assert run(["calibrate", "ur5", str(csv), "--out", str(out), *stated]) == 2
    assert not out.exists()
    line = capsys.readouterr().err.strip().splitlines()[-1]
    missing = "sd_rot" if stated[0] == "--sd-pos" else "sd_pos"
    assert line.startswith("mc-pin: error:") and f"without {missing}" in line, line


def test_a_marker_away_from_the_tool_frame_does_not_name_the_robot_file(tmp_path, capsys, ur5, perturbed):
    """Noise stated far too small for good data whose marker is 12 cm off the tool frame: the noise is named, not the file."""
    _, actual = perturbed
    rng = np.random.default_rng(12)
    actual.arm_limit_margin = 0.05
    data = observe(actual, poses(ur5, 25, rng), FRAME, np.array([[0.1, 0.05, 0.06]]), NOISE, rng, False)
    csv = save(tmp_path / "data.csv", data)
    assert run(["calibrate", "ur5", str(csv), "--out", str(tmp_path / "cal.urdf"), "--sd-pos", str(NOISE / 100)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "poor fit" in line and "noise" in line and "distances between poses" not in line and "does not match" not in line, line


def test_data_of_another_robot_is_refused_without_stated_noise(tmp_path, capsys, ur5):
    """Same structure, other lengths: the fit bends links by decimetres to within the absolute bound; no file."""
    data = measure(ur5, load_robot("ur10"), 25, seed=9, markers=np.zeros((0, 3)))
    csv = save(tmp_path / "data.csv", data)
    out = tmp_path / "cal.urdf"
    assert run(["calibrate", "ur5", str(csv), "--out", str(out)]) == 2
    assert not out.exists()
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("mc-pin: error:") and "implausible estimates" in line and "data of another robot" in line, line
    # the verdict names each estimate with its value, the cause its SD
    assert re.search(r"poor fit: implausible estimates: \w+\.\w+ \([-+][0-9.]+ m", line), line
    assert re.search(r"data of another robot|a robot file that does not match", line) and "+-" in line, line


def test_validate_and_crossval_on_measured_data(tmp_path, capsys, ur5, perturbed):
    _, actual = perturbed
    train = save(tmp_path / "train.csv", measure(ur5, actual, 30, seed=10))
    held = save(tmp_path / "held.csv", measure(ur5, actual, 10, seed=11))
    cal = tmp_path / "cal.urdf"
    assert run(["calibrate", "ur5", str(train), "--out", str(cal), "--sd-pos", str(NOISE)]) == 0
    report = tmp_path / "v.json"
    assert run(["validate", "ur5", str(cal), "--data", str(held), "--training", str(train), "--json", str(report)]) == 0
    import json

    summary = json.loads(report.read_text())
    assert summary["poses"] == 10
    assert summary["calibrated_rms_m"] < 2.0 * np.sqrt(3.0) * NOISE < summary["nominal_rms_m"]
    # "before": the nominal's base and tool fitted on the training poses (where the calibration's were), not on the scored ones
    assert summary["nominal_registered_on"] == "training"
    from mc_pin.registration import register

    names = [j.name for j in ur5.actuated]
    fitted = register(ur5, read(train, names))
    held_data = read(held, names)
    tool_point = fitted.tool_offset.translation
    expected = [
        np.linalg.norm(fitted.world_to_measurement.act(ur5.tool_pose_from_readings(r).act(tool_point)) - p)
        for r, p in zip(held_data.readings, held_data.positions)
    ]
    assert np.allclose([row["nominal_m"] for row in summary["per_pose"]], expected, atol=1e-9)
    without = tmp_path / "v_alone.json"
    assert run(["validate", "ur5", str(cal), "--data", str(held), "--json", str(without)]) == 0
    alone = json.loads(without.read_text())
    assert alone["nominal_registered_on"] == "held-out" and alone["nominal_rms_m"] < summary["nominal_rms_m"]  # fitted to what it is scored on
    # a held-out pose the calibrated model refuses (a reading far past a joint limit): counted and named, line and JSON
    bad = measure(ur5, actual, 10, seed=11)
    bad.readings[3, 0] = ur5.actuated[0].upper + 0.5
    refused_json = tmp_path / "refused.json"
    capsys.readouterr()
    assert run(["validate", "ur5", str(cal), "--data", str(save(tmp_path / "bad.csv", bad)), "--json", str(refused_json)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "calibrated" in out and "over 9 of 10 poses (1 refused)" in out
    assert f"the calibrated model refuses 1 of 10 held-out poses: {bad.pose_ids[3]}" in out
    written = json.loads(refused_json.read_text())
    assert [r["pose"] for r in written["refused_by_calibrated"]] == [bad.pose_ids[3]]
    assert written["calibrated_poses"] == 9 and written["poses"] == 10
    good = [k for k in range(10) if k != 3]
    assert np.isclose(written["calibrated_rms_m"], np.sqrt(np.mean(np.square([summary["per_pose"][k]["calibrated_m"] for k in good]))))
    folds = tmp_path / "cv.json"
    assert run(["crossval", "ur5", str(train), "--folds", "3", "--sd-pos", str(NOISE), "--json", str(folds)]) == 0
    levels = json.loads(folds.read_text())["levels"]
    assert [len(level["folds"]) for level in levels] == [3] * len(levels)
    pooled = np.concatenate([[p for f in level["folds"] for p in f["poses"]] for level in levels[:1]])
    assert sorted(pooled) == sorted(read(train, [j.name for j in ur5.actuated]).pose_ids)


def test_fold_summary_of_a_fold_whose_poses_were_all_refused_is_null_not_nan():
    """A fold whose held-out poses its model could not assemble has no RMS: the report's JSON says
    null (NaN is not JSON), and no RuntimeWarning reaches the user."""
    import json
    import warnings

    from mc_pin.selection import Fold

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        refused = Fold(0, ["p7"], np.array([np.nan]), None).summary()
        mixed = Fold(1, ["p1", "p2"], np.array([np.nan, 3e-3]), None).summary()
    assert refused["rms_position_m"] is None and refused["max_position_m"] is None
    assert mixed["rms_position_m"] == pytest.approx(3e-3) and mixed["max_position_m"] == pytest.approx(3e-3)
    json.dumps([refused, mixed], allow_nan=False)
