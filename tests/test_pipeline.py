"""The library pipeline (simulate -> calibrate -> validate) and the line between generic and paper code.

- a noise-free round on a serial arm recovers the truth it was given: the
  calibrated controller's test error is far below the uncalibrated one, and the
  round's parts are the stages run one by one (same seed, same numbers);
- the generic pose distribution is the joint limits; the paper's windows and
  its extreme-pose bands come from :mod:`mc_pin.paper` as parameters;
- no generic module imports :mod:`mc_pin.paper` (import inspection), the
  command line only inside its ``paper-study`` command.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import mc_pin
from mc_pin.estimation import estimate
from mc_pin.paper.multicraft import L_RANGE, THETA_INNER, THETA_MAX, load_multicraft, paper_workspace
from mc_pin.pipeline import RoundResult, draw_test_program, draw_truth, parameters, round_trip, simulate_measurements
from mc_pin.robots import load_robot
from mc_pin.simulation import workspace
from mc_pin.validation import validate

PACKAGE = Path(mc_pin.__file__).resolve().parent


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def ur5_round(ur5) -> RoundResult:
    return round_trip(ur5, np.random.default_rng(4), poses=25, select="all")


def test_a_noise_free_round_recovers_the_truth(ur5, ur5_round) -> None:
    result = ur5_round
    assert isinstance(result, RoundResult) and mc_pin.round_trip is round_trip
    summary = result.summary()
    assert summary["identified"] == len(result.estimate.params) > 0
    assert summary["poses"] == len(result.program) == 20
    assert summary["mean_error_before_m"] > 1e-4  # 0.1 mm / 0.1 deg errors move the tool by about a millimetre
    assert summary["mean_error_after_m"] < 1e-3 * summary["mean_error_before_m"]
    assert len(result.data) == 25 and result.data.readings.shape == (25, len(ur5.actuated))
    assert set(result.seconds) == {"simulate", "calibrate", "validate"}
    # The truth is the parameter set moved by its errors.
    moved = result.truth.params.apply(result.truth.delta)
    np.testing.assert_allclose(moved.q_home, result.truth.actual.q_home, atol=1e-12)


def test_the_round_is_its_stages_run_one_by_one(ur5, ur5_round) -> None:
    rng = np.random.default_rng(4)
    truth = draw_truth(parameters(ur5), rng)
    np.testing.assert_array_equal(truth.delta, ur5_round.truth.delta)
    _, data = simulate_measurements(ur5, truth, workspace(ur5, margin=0.05), 25, rng)
    np.testing.assert_array_equal(data.readings, ur5_round.data.readings)
    np.testing.assert_array_equal(data.positions, ur5_round.data.positions)
    fitted = estimate(ur5, parameters(ur5), data, select="all")
    np.testing.assert_allclose(fitted.values, ur5_round.estimate.values, rtol=0, atol=1e-12)
    program = draw_test_program(ur5, rng)
    np.testing.assert_array_equal(program, ur5_round.program)
    check = validate(ur5, fitted.mechanism, truth.actual, program)
    np.testing.assert_allclose(check.after, ur5_round.validation.after, atol=1e-12)


def test_test_poses_stay_inside_the_limits_with_the_margin(ur5) -> None:
    program = draw_test_program(ur5, np.random.default_rng(0), 30)
    lower = np.array([j.lower for j in ur5.arm])
    upper = np.array([j.upper for j in ur5.arm])
    assert np.all(program >= lower + 0.049 * (upper - lower)) and np.all(program <= upper - 0.049 * (upper - lower))


def test_the_generic_distribution_is_the_joint_limits_and_the_paper_passes_its_own() -> None:
    mech = load_multicraft()
    generic = workspace(mech)
    np.testing.assert_array_equal(generic.lower, [j.lower for j in mech.arm])
    np.testing.assert_array_equal(generic.upper, [j.upper for j in mech.arm])
    assert not np.any(generic.inner)
    names = [j.name for j in mech.arm]
    revolute = [k for k, name in enumerate(names) if name != "arm_l"]
    calibration = paper_workspace(mech).sample(np.random.default_rng(0), 400)
    assert np.all(np.abs(calibration[:, revolute]) >= THETA_INNER) and np.all(np.abs(calibration[:, revolute]) <= THETA_MAX)
    length = calibration[:, names.index("arm_l")]
    assert np.all((length >= L_RANGE[0]) & (length <= L_RANGE[1]))
    test = paper_workspace(mech, calibration=False).sample(np.random.default_rng(0), 400)
    assert np.any(np.abs(test[:, revolute]) < THETA_INNER)  # the test poses are not banded
    overridden = paper_workspace(mech, ranges={"arm_theta1": (0.1, 0.2)}).sample(np.random.default_rng(0), 50)
    assert np.all((overridden[:, 0] >= 0.1) & (overridden[:, 0] <= 0.2))


def _paper_imports(path: Path, root: Path = PACKAGE) -> list[tuple[str | None, int]]:
    """(enclosing top-level function or None, line) of each import of mc_pin.paper in a module of the package at ``root``."""
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(root.parent).with_suffix("").parts[:-1])
    found = []
    scopes = [(None, tree)] + [(n.name, n) for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    seen: set[int] = set()
    for scope, root in reversed(scopes):  # functions first: what is left is module level
        for node in ast.walk(root):
            if id(node) in seen or not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            seen.add(id(node))
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                module = ".".join([*base, *(node.module.split(".") if node.module else [])])
                targets = [module] + [f"{module}.{alias.name}" for alias in node.names]
            if any(t == "mc_pin.paper" or t.startswith("mc_pin.paper.") for t in targets):
                found.append((scope, node.lineno))
    return found


def test_no_generic_module_imports_the_paper_subpackage() -> None:
    modules = [p for p in PACKAGE.rglob("*.py") if "paper" not in p.relative_to(PACKAGE).parts]
    assert len(modules) > 20
    offending = {str(p.relative_to(PACKAGE)): _paper_imports(p) for p in modules}
    cli = offending.pop("cli/paper.py")
    assert cli and {scope for scope, _ in cli} == {"paper_study"}, cli  # the command that runs the study, and only it
    assert {name: found for name, found in offending.items() if found} == {}


def test_the_inspection_sees_a_paper_import(tmp_path) -> None:
    probe = PACKAGE / "page" / "__init__.py"
    assert _paper_imports(probe) == []
    fake = tmp_path / "mc_pin" / "fake.py"
    fake.parent.mkdir()
    fake.write_text("from .paper.multicraft import THETA_MAX\nimport mc_pin.paper\n\n\ndef f():\n    from . import paper\n")
    assert _paper_imports(fake, fake.parent) == [("f", 6), (None, 1), (None, 2)]
