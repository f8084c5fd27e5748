"""Poses near a singularity of the closures: measured, left out of simulated calibration data and test programs.

The planar delta of tests/models keeps its effector's orientation with a
parallelogram whose base (8 mm) is short against its rods (40 mm); within the
default window around home the rods turn parallel to the base, a flat
parallelogram.  Near it tolerance-sized errors fold the loops by radians:
``closure_motion`` measures that, ``simulate`` and the test programs of
``validate`` leave such poses out, and the delta then calibrates on seeds
whose fit stopped in a local minimum before (seed 3).
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from mc_pin.closure import RCOND
from mc_pin.derivatives import Linearization, closable
from mc_pin.parameters import ParameterSet
from mc_pin.pipeline import draw_test_program, draw_truth, simulate_measurements
from mc_pin.robots import load_robot
from mc_pin.simulation import SINGULAR_MOTION, closure_motion, workspace

from conftest import REPO, run_cli

DELTA = REPO / "tests" / "models" / "robot_delta"


@pytest.fixture(scope="module")
def delta():
    return load_robot(str(DELTA), "eff")


def _finite_difference_motion(params: ParameterSet, q: np.ndarray, step: float = 1e-7) -> float:
    """|dq_free / dp diag(SD)|_F by central differences: each parameter moved, the closures solved with the actuators held."""
    mech = params.mech
    reading = mech.actuator_values(q) - mech.offsets
    columns = []
    for k in range(len(params)):
        moved = []
        for sign in (1.0, -1.0):
            delta = np.zeros(len(params))
            delta[k] = sign * step
            perturbed = params.apply(delta)
            q_perturbed = perturbed.configuration_from_actuators(reading + perturbed.offsets, q)
            moved.append(pin.difference(mech.model, q, q_perturbed)[mech.nonactuated_v])
        columns.append((moved[0] - moved[1]) / (2 * step) * params.tolerances[k])
    return float(np.linalg.norm(np.array(columns)))


def test_closure_motion_is_the_first_order_motion_of_the_solved_closures(delta) -> None:
    params = closable(ParameterSet(delta))[0]
    motion = closure_motion(params, delta.q_home)
    assert motion == pytest.approx(_finite_difference_motion(params, delta.q_home), rel=1e-4)
    # With the errors the planar loops cannot absorb (out of their plane): the least-squares motion, only
    # their part in the closure Jacobian's range moves the joints (the out-of-plane rows are redundant).
    everything = ParameterSet(delta)
    linearization = Linearization(delta, everything, np.zeros(len(everything)), delta.q_home)
    free = linearization.closure_jacobian[:, delta.nonactuated_v]
    least_squares = np.linalg.lstsq(free, linearization.closure_effect * everything.tolerances, rcond=RCOND)[0]
    assert np.linalg.matrix_rank(free) < free.shape[0]
    assert closure_motion(everything, delta.q_home) == pytest.approx(np.linalg.norm(least_squares), rel=1e-9)


def test_the_delta_workspace_reaches_its_parallelogram_singularity(delta) -> None:
    params = ParameterSet(delta)
    space = workspace(delta)
    configurations = delta.joints_from_actuators(space.sample(np.random.default_rng(0), 200) + delta.offsets, on_error="skip").configurations
    motions = np.array([closure_motion(params, q) for q in configurations])
    assert np.mean(motions > SINGULAR_MOTION) > 0.05, np.quantile(motions, [0.5, 0.9, 1.0])
    # ... which the simulated calibration poses and the test programs stay away from.
    truth = draw_truth(closable(params)[0], np.random.default_rng(3), exact=("base", "tool"))
    simulated, _ = simulate_measurements(delta, truth, workspace(delta), 35, np.random.default_rng(4))
    for readings in (simulated.readings, draw_test_program(delta, np.random.default_rng(5), 20)):
        nominal = [delta.configuration_from_actuators(reading + delta.offsets) for reading in readings]
        assert max(closure_motion(params, q) for q in nominal) <= SINGULAR_MOTION


def test_a_tree_has_no_closure_motion() -> None:
    arm = load_robot("ur10")
    assert closure_motion(ParameterSet(arm), arm.q_home) == 0.0


def test_delta_seed_that_stalled_calibrates(tmp_path) -> None:
    """Seed 3 stopped at 2.4 mm RMS before (three training poses next to the flat parallelogram)."""
    data, truth, calibrated, validation = tmp_path / "s.csv", tmp_path / "t.json", tmp_path / "c.urdf", tmp_path / "v.json"
    simulate = ["simulate", DELTA, "--tool", "eff", "--out", data, "--truth", truth, "--poses", "35", "--seed", "3"]
    assert run_cli([*simulate, "--exact", "base", "--exact", "tool"]) == 0
    assert run_cli(["calibrate", DELTA, data, "--tool", "eff", "--out", calibrated]) == 0
    assert run_cli(["validate", DELTA, calibrated, "--tool", "eff", "--truth", truth, "--json", validation]) == 0
    figures = json.loads(validation.read_text())
    # A 2-DOF tool cannot reach every 6D program pose: judged from the actual robot's best reach.
    assert figures["reduction_from_reach_percent"] > 99.9, figures


def test_a_poor_fit_names_the_poses_near_a_singularity(tmp_path, monkeypatch, capsys) -> None:
    """Data measured next to the flat parallelogram (the check of simulate switched off): the refusal says so."""
    import mc_pin.simulation

    monkeypatch.setattr(mc_pin.simulation, "near_singularity", lambda params, q: False)
    data, truth = tmp_path / "s.csv", tmp_path / "t.json"
    simulate = ["simulate", DELTA, "--tool", "eff", "--out", data, "--truth", truth, "--poses", "35", "--seed", "3"]
    assert run_cli([*simulate, "--exact", "base", "--exact", "tool"]) == 0
    capsys.readouterr()
    assert run_cli(["calibrate", DELTA, data, "--tool", "eff", "--out", tmp_path / "c.urdf"]) == 2
    error = capsys.readouterr().err
    assert "poor fit" in error and "poses near a singularity of the loops" in error, error
    assert "p007 (" in error  # the pose next to the flat parallelogram


def test_simulate_says_when_its_poses_are_all_near_a_singularity(tmp_path, capsys) -> None:
    # mot1_rod2 near +0.25 rad: the orientation parallelogram's rods parallel to its base
    window = ["--range", "mot1_rod2=0.24:0.26", "--range", "mot1_rod1=-0.05:0.05"]
    command = ["simulate", DELTA, "--tool", "eff", "--out", tmp_path / "s.csv", "--truth", tmp_path / "t.json", "--poses", "5", *window]
    assert run_cli([*command, "--exact", "base", "--exact", "tool"]) == 2
    error = capsys.readouterr().err
    assert "only 0 of 5 poses could be reached" in error and "near a singularity of the closures" in error, error
    assert not (tmp_path / "s.csv").exists()
