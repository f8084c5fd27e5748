"""Shared fixtures and helpers of the kinematics-core tests.

Robots are loaded once per test session (per xdist worker): a Mechanism keeps
a ``pin.Data`` and caches, so tests must not change a shared one (build a new
one with ``mc_pin.load`` for that).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import mc_pin
from mc_pin.description import expand_xacro
from mc_pin.mechanism import Mechanism
from mc_pin.paper.multicraft import XACRO, load_multicraft

REPO = Path(__file__).resolve().parents[1]

# Progress lines off a terminal (mc_pin.progress) are tested in test_progress.py; elsewhere a
# slow, busy machine must not add them to the standard error the tests read (one error line).
os.environ.setdefault("MC_PIN_PROGRESS_INTERVAL", "3600")
FIVEBAR = REPO / "tests" / "models" / "5bar_linkage"

#: The paper's workspace (section 5): theta1,2,4,5 in [-45, 45] deg, l in [0.8, 1.4] m.
THETA_MAX = np.radians(45.0)
L_MIN, L_MAX = 0.8, 1.4


def paper_poses(count: int, seed: int, wrist_rotation: bool = False) -> np.ndarray:
    """Arm joints j_v uniform in the paper's workspace; theta6 uniform in [-pi, pi] when present."""
    rng = np.random.default_rng(seed)
    columns = [
        rng.uniform(-THETA_MAX, THETA_MAX, count),
        rng.uniform(-THETA_MAX, THETA_MAX, count),
        rng.uniform(L_MIN, L_MAX, count),
        rng.uniform(-THETA_MAX, THETA_MAX, count),
        rng.uniform(-THETA_MAX, THETA_MAX, count),
    ]
    if wrist_rotation:
        columns.append(rng.uniform(-np.pi, np.pi, count))
    return np.column_stack(columns)


def load_script(name: str):
    """The module of ``scripts/<name>.py`` (the scripts are no package)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def write(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    """Write a robot file into tmp_path and return its path."""
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def multicraft() -> Mechanism:
    """MultiCraft with n = 5 (the paper's simulation). Do not modify."""
    return load_multicraft(wrist_rotation=False)


@pytest.fixture(scope="session")
def multicraft6() -> Mechanism:
    """MultiCraft with the wrist rotation theta6 (n = 6, actuated directly). Do not modify."""
    return load_multicraft(wrist_rotation=True)


@pytest.fixture(scope="session")
def fivebar() -> Mechanism:
    """The 5-bar linkage of Gepetto's example-parallel-robots (URDF + YAML folder). Do not modify."""
    return mc_pin.load(FIVEBAR, tool="effector")


@pytest.fixture(scope="session")
def multicraft_urdf() -> str:
    """The expanded URDF text of MultiCraft with n = 5, to edit into bad files."""
    return expand_xacro(XACRO, {"wrist_rotation": "false"})


def run_cli(argv: list) -> int:
    """Run ``mc-pin argv`` in-process; the exit status (0 when the command returns normally)."""
    from mc_pin.cli import main

    try:
        main([str(a) for a in argv])
    except SystemExit as exit_info:
        return int(exit_info.code or 0)
    return 0


def noisy_multicraft(poses: int, seed: int, noise_pos: float = 1e-4, noise_rot: float = float(np.deg2rad(0.01))):
    """MultiCraft, every closable parameter, ``poses`` full poses of the paper's workspace with
    simulated errors and noise: (nominal, parameters, measurements)."""
    from mc_pin.derivatives import closable
    from mc_pin.paper.multicraft import paper_workspace
    from mc_pin.parameters import ParameterSet
    from mc_pin.simulation import parameter_errors, simulate

    nominal = load_multicraft()
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(seed)
    actual = params.apply(parameter_errors(params, rng))
    sim = simulate(nominal, actual, paper_workspace(nominal), poses, rng, noise_pos, noise_rot)
    return nominal, params, sim.measurements([j.name for j in nominal.actuated], False)


def simulate_paper(data: Path, truth: Path, seed: int, poses: int = 35, noise_pos: float = 0.0, noise_rot: float = 0.0) -> None:
    """``mc-pin simulate multicraft`` on the paper's calibration poses (extreme angles, section 5.1): the data set and TRUTH.json.

    The command line draws within the model's joint limits; the paper's window
    and its |theta| >= 25 deg bands are :func:`mc_pin.paper.multicraft.paper_workspace`.
    """
    from mc_pin.measurements import save
    from mc_pin.outputs import write_json
    from mc_pin.paper.multicraft import paper_workspace
    from mc_pin.pipeline import draw_truth, parameters, simulate_measurements

    nominal = load_multicraft()
    rng = np.random.default_rng(seed)
    drawn = draw_truth(parameters(nominal), rng)
    _, measurements = simulate_measurements(nominal, drawn, paper_workspace(nominal), poses, rng, noise_pos, noise_rot, source=str(data))
    save(data, measurements, inputs=[nominal.source])
    settings = {"seed": seed, "poses": poses, "noise_pos_m": noise_pos, "noise_rot_rad": noise_rot, "position_only": False}
    write_json(truth, drawn.document(**settings), inputs=[nominal.source])


@pytest.fixture(scope="session")
def calibration(tmp_path_factory) -> dict:
    """A noisy MultiCraft calibration through the command line, with its REPORT.json and HTML page."""
    import json

    folder = tmp_path_factory.mktemp("page")
    files = {name: folder / name for name in ("d.csv", "t.json", "cal.urdf", "r.json", "r.html", "again.html")}
    simulate_paper(files["d.csv"], files["t.json"], 2, noise_pos=1e-4, noise_rot=1.7e-4)
    assert (
        run_cli(["calibrate", "multicraft", files["d.csv"], "--out", files["cal.urdf"], "--report", files["r.json"], "--html", files["r.html"]]) == 0
    )
    files["report"] = json.loads(files["r.json"].read_text(encoding="utf-8"))
    files["text"] = files["r.html"].read_text(encoding="utf-8")
    return files


UR10E = REPO / "tests" / "models" / "ur10e_on_support.urdf"
UR10E_DATA = REPO / "tests" / "data" / "figaroh_ur10e" / "calibration.csv"


@pytest.fixture(scope="session")
def ur10e_pages(tmp_path_factory) -> dict:
    """The real UR10e set through the command line: calibrated (report and page) on two thirds of its
    23 poses, validated (``validate --data --json --html``) on every third pose, held out."""
    import json

    from mc_pin.measurements import read, save
    from mc_pin.robots import load_robot

    folder = tmp_path_factory.mktemp("ur10e_pages")
    files = {name: folder / name for name in ("train.csv", "held.csv", "cal.urdf", "r.json", "r.html", "v.json", "v.html")}
    mech = load_robot(str(UR10E), "tool0")
    data = read(UR10E_DATA, [j.name for j in mech.actuated])
    held = np.arange(len(data)) % 3 == 2
    save(files["train.csv"], data.subset(~held))
    save(files["held.csv"], data.subset(held))
    calibrate = ["calibrate", UR10E, files["train.csv"], "--tool", "tool0", "--out", files["cal.urdf"]]
    assert run_cli(calibrate + ["--report", files["r.json"], "--html", files["r.html"]]) == 0
    validate = ["validate", UR10E, files["cal.urdf"], "--data", files["held.csv"], "--training", files["train.csv"], "--tool", "tool0"]
    assert run_cli(validate + ["--json", files["v.json"], "--html", files["v.html"]]) == 0
    for name in ("r", "v"):
        files[f"{name}.report"] = json.loads(files[f"{name}.json"].read_text(encoding="utf-8"))
        files[f"{name}.text"] = files[f"{name}.html"].read_text(encoding="utf-8")
    return files


def along_straight_path(mech: Mechanism, a_v: np.ndarray, steps: int = 64) -> np.ndarray:
    """The configuration a robot at home reaches when its actuators move straight to ``a_v`` (true values), computed
    independently of mc_pin.branch: ``steps`` equal steps, each a plain Newton solve from the last answer (no
    first-order move), revolute actuators the shorter way round."""
    from mc_pin.closure import solve
    from mc_pin.solvers import periodic, with_joint_values

    home = mech.actuator_values(mech.q_home)
    delta = np.asarray(a_v, dtype=float) - home
    revolute = periodic(mech.model, mech.actuated)
    delta[revolute] -= 2.0 * np.pi * np.round(delta[revolute] / (2.0 * np.pi))
    q = mech.q_home
    for step in range(1, steps + 1):
        q = solve(mech.system, with_joint_values(q, mech.actuated, home + delta * step / steps), mech.nonactuated_v).q
    return q
