"""The section 5.2 test program of a constrained mechanism: drawn where the actual robot assembles.

The planar delta of tests/models closes three loops on two actuators; its
nominal geometry lets the loops pass the parallelogram's flat configuration,
a perturbed one does not: in the default window around home, the actual (and
the calibrated) robot's loops do not close at all for a large part of the
nominal's actuator range.  The uncalibrated command reaches nothing there, so
the program is drawn by the rule the calibration poses are simulated by.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares

from mc_pin.pipeline import draw_test_program, draw_truth, parameters, program_draws
from mc_pin.robots import load_robot
from mc_pin.solvers import with_joint_values
from mc_pin.validation import validate

from conftest import REPO, run_cli

DELTA = REPO / "tests" / "models" / "robot_delta"


@pytest.fixture(scope="module")
def delta():
    return load_robot(str(DELTA), "eff")


@pytest.fixture(scope="module")
def actual(delta):
    return draw_truth(parameters(delta), np.random.default_rng(1)).actual


def _closure_floor(actual, nominal, reading: np.ndarray) -> float:
    """Smallest max |closure residual| of ``actual`` at the nominal's readings, by SciPy's least squares from the
    nominal configuration (m, rad): an independent check of whether its loops close there."""
    q_nominal = nominal.configuration_from_actuators(reading + nominal.offsets)
    start = with_joint_values(q_nominal, actual.actuated, reading + actual.offsets)
    free = actual.nonactuated_v

    def closure(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        step = np.zeros(actual.model.nv)
        step[free] = x
        residual, jacobian = actual.system.residual_and_jacobian(pin.integrate(actual.model, start, step))
        return residual, jacobian[:, free]  # revolute joints only: d q / d x is the identity

    fit = least_squares(lambda x: closure(x)[0], np.zeros(free.size), jac=lambda x: closure(x)[1], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return float(np.abs(fit.fun).max())


def test_the_program_is_drawn_where_the_actual_robot_assembles(delta, actual) -> None:
    blind = draw_test_program(delta, np.random.default_rng(1), 20)
    floors = np.array([_closure_floor(actual, delta, reading) for reading in blind])
    unreachable = set(np.flatnonzero(floors > 1e-7).tolist())
    assert unreachable and np.all((floors > 1e-7) | (floors < 1e-12)), floors  # this window crosses the actual's edge
    # Without the rule, exactly those poses are left out of the test (a perfect calibration cannot command them).
    assert set(validate(delta, actual, actual, blind).refused) == unreachable
    drawn = program_draws(delta, np.random.default_rng(1), 20, actual=actual)
    assert drawn.refused["beyond_actual"] > 0 and drawn.drawn == 20 + sum(drawn.refused.values())
    assert max(_closure_floor(actual, delta, reading) for reading in drawn.draws) < 1e-12
    result = validate(delta, actual, actual, drawn.draws)
    assert not result.refused and result.before.size == 20
    assert result.reach is not None and np.max(result.reach["after"]) < 1e-9  # the perfect model sends the robot to its best reach


def test_validate_states_the_poses_used_and_why_others_were_left_out(tmp_path, capsys) -> None:
    data, truth, out = tmp_path / "d.csv", tmp_path / "t.json", tmp_path / "v.json"
    assert run_cli(["simulate", DELTA, "--tool", "eff", "--poses", 8, "--out", data, "--truth", truth, "--seed", 1]) == 0
    perfect = tmp_path / "perfect.urdf"  # the actual robot as the calibrated model: a perfect calibration
    perfect.write_text(json.loads(truth.read_text())["actual_urdf"])
    capsys.readouterr()
    assert run_cli(["validate", DELTA, perfect, "--tool", "eff", "--truth", truth, "--json", out]) == 0
    printed = capsys.readouterr().out
    summary = json.loads(out.read_text())
    program = summary["program"]
    assert summary["poses"] == program["requested"] == 20 and summary["refused_by_calibrated"] == []
    assert "section 5.2 test on 20 fresh poses" in printed
    counts = [int(phrase.split()[0]) for phrase in program["left_out"]]
    assert program["drawn"] == 20 + sum(counts) and any("out of the actual robot's reach" in p for p in program["left_out"])
    assert f"{program['drawn']} poses drawn for 20, left out" in " ".join(printed.split())
