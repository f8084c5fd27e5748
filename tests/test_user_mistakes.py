"""A user's mistakes found by a new-user trial: each ends as one ``mc-pin: error:`` line, exit 2, or works.

Real data: FIGAROH's UR10e set (23 poses, positions and RPY orientations)
and its robot; simulated: the 5-bar (planar: every relative rotation about one
axis).  Commands run in-process with every warning turned into an exception,
so a stray SciPy warning (a second and third line on stderr) fails the test.
"""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest

from mc_pin.cli import main
from mc_pin.estimation import estimate
from mc_pin.exceptions import MeasurementError
from mc_pin.measurements import read, save
from mc_pin.pipeline import parameters
from mc_pin.registration import register
from mc_pin.robots import load_robot

from conftest import FIVEBAR, REPO, UR10E, UR10E_DATA


def run(args: list, capsys) -> tuple[int, str, str]:
    """``mc-pin ARGS`` in this process, warnings as errors: (exit status, stdout, stderr without progress lines)."""
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            main([str(a) for a in args])
            code = 0
        except SystemExit as stop:
            code = int(stop.code or 0)
    captured = capsys.readouterr()
    errors = [line for line in captured.err.splitlines() if not _progress(line)]
    return code, captured.out, "\n".join(errors)


def _progress(line: str) -> bool:
    """A progress line off a terminal (``mc-pin: <stage>: ... <seconds> s``)."""
    return line.startswith("mc-pin: ") and not line.startswith("mc-pin: error:") and line.rstrip().endswith(" s")


def refused(args: list, capsys, *words: str) -> str:
    code, _, err = run(args, capsys)
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("mc-pin: error:"), err
    for word in words:
        assert word in err, err
    return err


@pytest.fixture(scope="module")
def ur10e():
    mech = load_robot(str(UR10E))
    return mech, read(UR10E_DATA, [j.name for j in mech.actuated], ignored=mech.unread_columns)


@pytest.mark.parametrize("poses", [1, 2])
def test_too_few_poses_are_refused_up_front_naming_the_file(tmp_path, capsys, ur10e, poses):
    _, data = ur10e
    csv = save(tmp_path / "few.csv", data.subset(np.arange(poses)))
    out = tmp_path / "cal.urdf"
    refused(["calibrate", UR10E, csv, "--out", out], capsys, str(csv), f"{poses} pose", "at least 3 poses")
    assert not out.exists()


def test_registration_refuses_points_on_one_line(ur10e):
    mech, data = ur10e
    line = data.subset(np.arange(5))
    line.positions = np.outer(np.arange(5.0), [0.1, 0.2, 0.3])  # five measured points on one line
    with pytest.raises(MeasurementError, match="on one line"):
        register(mech, line)


@pytest.mark.parametrize("loss", ["soft_l1", "huber"])
def test_robust_loss_on_real_data_with_defaults(tmp_path, capsys, loss):
    """No noise stated: the robust loss's scale comes from the residuals, not the 0.1 mm default under 3.5 mm of residual."""
    out, report = tmp_path / "cal.urdf", tmp_path / "report.json"
    code, stdout, err = run(["calibrate", UR10E, UR10E_DATA, "--loss", loss, "--out", out, "--report", report], capsys)
    assert code == 0, err
    assert "nan" not in stdout and out.exists()
    document = json.loads(report.read_text())
    assert len(document["outliers"]) < 23 / 2
    after = document["after"]
    assert after["poses"] + len(document["outliers"]) == 23
    assert 1e-3 < after["rms_position_m"] < 1e-2  # millimetres, as the linear fit's


def test_robust_loss_against_a_noise_stated_far_too_small_is_a_poor_fit_not_nan(tmp_path, capsys):
    """Every pose beyond 5 stated SDs is the bulk above the noise, not outliers: the fit test says so."""
    out = tmp_path / "cal.urdf"
    args = ["calibrate", UR10E, UR10E_DATA, "--loss", "soft_l1", "--sd-pos", "1e-4", "--sd-rot", "1e-4", "--out", out]
    err = refused(args, capsys, "poor fit", "times the stated noise")
    assert "nan" not in err and not out.exists()


def test_robust_outlier_stage_keeps_every_pose_of_a_clean_fit(ur10e):
    mech, data = ur10e
    result = estimate(mech, parameters(mech, None), data, loss="soft_l1", structural=None)
    assert len(result.after.pose_ids) + len(result.outliers) == len(data)
    assert result.noise.estimated and not result.noise.stated
    assert result.noise.sd_pos > 1e-3  # the residuals' own SD: millimetres


def test_calibrated_figure_is_the_weighted_optimum_and_the_line_says_so(capsys, tmp_path, ur10e):
    """The best-fit base and tool fits positions only; the calibration (the same base and tool level)
    positions and orientations: a lower weighted RSS, whatever the position figure alone does."""
    mech, data = ur10e
    result = estimate(mech, parameters(mech, None), data, structural=None)
    assert result.after.weighted_rss <= result.before.weighted_rss
    assert result.after.rms_rotation < result.before.rms_rotation
    code, stdout, err = run(["calibrate", UR10E, UR10E_DATA, "--out", tmp_path / "cal.urdf"], capsys)
    assert code == 0, err
    line = " ".join(stdout.split())
    assert "closed form on the positions only" in line and "orientations weighted by their SDs" in line
    assert f"{1e3 * result.before.rms_rotation:.3f} mrad" in line


def test_scalar_last_quaternions_on_a_planar_mechanism_give_one_line(tmp_path, capsys):
    """The 5-bar's relative rotations all turn about one axis: the quaternion-order check must not warn."""
    data, truth = tmp_path / "d.csv", tmp_path / "t.json"
    code, _, err = run(["simulate", FIVEBAR, "--tool", "effector", "--out", data, "--truth", truth, "--seed", "1"], capsys)
    assert code == 0, err
    measured = read(data, ["mot1", "mot2"])
    measured.quaternions = np.roll(measured.quaternions, -1, axis=1)  # qx, qy, qz, qw under qw, qx, qy, qz
    rolled = save(tmp_path / "rolled.csv", measured)
    refused(["calibrate", FIVEBAR, rolled, "--tool", "effector", "--out", tmp_path / "cal.urdf"], capsys, str(rolled))


def test_two_poses_of_the_planar_mechanism_give_one_line(tmp_path, capsys):
    data, truth = tmp_path / "d.csv", tmp_path / "t.json"
    code, _, err = run(["simulate", FIVEBAR, "--tool", "effector", "--out", data, "--truth", truth, "--poses", "2"], capsys)
    assert code == 0, err
    refused(["calibrate", FIVEBAR, data, "--tool", "effector", "--out", tmp_path / "cal.urdf"], capsys, "2 poses", "at least 3 poses")


def _fivebar_folder(tmp_path, yaml_text: str | None):
    folder = tmp_path / "robot"
    folder.mkdir()
    shutil.copy(FIVEBAR / "robot.urdf", folder / "robot.urdf")
    if yaml_text is not None:
        (folder / "robot.yaml").write_text(yaml_text, encoding="utf-8")
    return folder


@pytest.mark.parametrize(
    ("yaml_text", "key", "meant"),
    [
        ("closed_loops: [['closedloop1_A', 'closedloop1_B']]\ntype: ['6d']\nname_mot: ['mot1', 'mot2']\n", "closed_loops", "closed_loop"),
        ("closed_loop: [['closedloop1_A', 'closedloop1_B']]\ntyp: ['6d']\nname_mot: ['mot1', 'mot2']\n", "typ", "type"),
    ],
)
def test_a_misspelt_robot_yaml_key_is_named_with_the_keys_read(tmp_path, capsys, yaml_text, key, meant):
    folder = _fivebar_folder(tmp_path, yaml_text)
    refused(["info", folder, "--tool", "effector"], capsys, f"unknown key '{key}'", f"did you mean '{meant}'", "name_mot")


def test_the_older_robot_yaml_keys_still_load(tmp_path, capsys):
    folder = _fivebar_folder(tmp_path, "name_mot: mot\nrotule_name: to_rotule\nLidmot: [0, 3]\nclosed_loop: [['closedloop1_A', 'closedloop1_B']]\n")
    code, _, err = run(["info", folder, "--tool", "effector"], capsys)
    assert code == 0, err


def test_a_folder_without_yaml_says_what_to_add(tmp_path, capsys):
    folder = _fivebar_folder(tmp_path, None)
    err = refused(["info", folder, "--tool", "effector"], capsys, "no robot.yaml", "add robot.yaml")
    assert "name the one to use" not in err


def test_a_misspelt_loop_closure_element_is_refused_not_a_tree(tmp_path, capsys, multicraft_urdf):
    text = multicraft_urdf.replace("<loop_closure ", "<loop_closure_ ").replace("</loop_closure>", "</loop_closure_>")
    assert text != multicraft_urdf
    path = tmp_path / "robot.urdf"
    path.write_text(text, encoding="utf-8")
    refused(["info", path], capsys, "<loop_closure_>", "<loop_closure>")


def test_a_json_file_given_as_the_csv_is_named_not_a_csv(tmp_path, capsys):
    data = tmp_path / "data.json"
    data.write_text('{"poses": []}\n', encoding="utf-8")
    refused(["calibrate", "ur5", data, "--out", tmp_path / "c.urdf"], capsys, str(data), "not a CSV file")


def test_an_empty_tool_name_is_refused(capsys):
    refused(["info", "ur5", "--tool", ""], capsys, "--tool", "empty tool frame name")


def test_sensitivity_without_a_f_parameters_says_so(capsys):
    code, stdout, err = run(["sensitivity", "ur5", "--poses", "3"], capsys)
    assert code == 0, err
    assert "no critical a_f" in stdout and "critical a_f: \n" not in stdout + "\n"


def test_jacobians_of_a_constrained_mechanism_say_why_the_paper_does_not_apply(capsys):
    code, stdout, err = run(["jacobians", REPO / "tests" / "models" / "robot_delta", "--tool", "eff", "--poses", "1"], capsys)
    assert code == 0, err
    assert "nan" not in stdout and "paper: n/a" in stdout
