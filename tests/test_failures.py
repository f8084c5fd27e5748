"""Bad input, faults and failure modes: clear errors, no wrong numbers, nothing lost.

1. One error path: every command turns a user-caused failure into one line on
   stderr, ``mc-pin: error: ...``, and exit status 2, no traceback; usage
   errors exit 2 too.  Run as subprocesses, as a user would.
2. Kinematics that never lie: g and g^-1 swept over MultiCraft's workspace
   boundary and beyond (``scripts/workspace_sweep.py``, fewer poses); every
   answer returned passes an independent numpy check of the nominal
   geometry, every other pose is refused with a specific KinematicsError; a
   tiny model with a reachable singular pose gives SingularityError.
3. Estimation that says when it cannot: unidentifiable parameters are dropped
   with a reason; data that cannot identify the reduced set is an error naming
   the rank and what is missing; lm's non-convergence is an error (exit 2, no
   calibrated file) unless ``--force``.
4. Nothing lost: atomic writes; an interrupted ``calibrate`` or ``paper-study``
   leaves no output and its inputs untouched; an output onto an input is refused.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import mc_pin
from mc_pin import outputs
from mc_pin.derivatives import closable
from mc_pin.estimation import estimate, structural_identification
from mc_pin.exceptions import (
    ActuatorLimitError,
    ConvergenceError,
    IdentifiabilityError,
    KinematicsError,
    MeasurementError,
    OutputError,
    SingularityError,
    WorkspaceError,
)
from mc_pin.measurements import read
from mc_pin.mechanism import SINGULARITY_BOUND
from mc_pin.paper.multicraft import load_multicraft
from mc_pin.parameters import ParameterSet

from conftest import REPO, load_script, write

URDF_DIR = REPO / "src" / "mc_pin" / "urdf"
XACRO_FILES = sorted(URDF_DIR.glob("*.xacro"))
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
SPECIFIC = (WorkspaceError, ActuatorLimitError, SingularityError, ConvergenceError)


sweep = load_script("workspace_sweep")


def mc_pin_run(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``mc-pin ARGS`` in a subprocess."""
    return subprocess.run(
        [sys.executable, "-m", "mc_pin.cli", *map(str, args)], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout
    )


def one_error_line(result: subprocess.CompletedProcess) -> str:
    """The single ``mc-pin: error:`` line of a failed run (exit status 2, no traceback)."""
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert "Traceback" not in result.stderr + result.stdout
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("mc-pin: error: ")
    return lines[0]


def snapshot(*paths: Path) -> dict:
    """Bytes and modification time of each file."""
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in paths}


def temporaries(folder: Path) -> list[Path]:
    return sorted(folder.rglob(".*.tmp"))


@pytest.fixture(scope="module")
def data35(tmp_path_factory) -> Path:
    """35 noise-free poses from ``mc-pin simulate`` (with TRUTH.json beside them)."""
    folder = tmp_path_factory.mktemp("data35")
    result = mc_pin_run("simulate", "multicraft", "--out", folder / "d.csv", "--truth", folder / "t.json", "--poses", 35, "--seed", 7)
    assert result.returncode == 0, result.stderr
    return folder / "d.csv"


# --- 1. one error path -------------------------------------------------------------------

TARGETS_BAD = "pose,x,y\nt0,0.1,0.2\n"
DATA_BAD = "pose,leg1_length,leg2_length\np0,abc,1.0\n"

#: (id, arguments with {tmp} for the test folder, a fragment the error line must hold).
BAD_INPUTS = [
    ("info-missing-model", ["info", "{tmp}/nothing.urdf"], "nothing.urdf"),
    ("info-unknown-tool", ["info", "multicraft", "--tool", "no_such_frame"], "no_such_frame"),
    ("jacobians-bad-range", ["jacobians", "multicraft", "--poses", "2", "--range", "arm_theta1=1"], "arm_theta1=1"),
    ("jacobians-unknown-glob", ["jacobians", "multicraft", "--poses", "2", "--params", "nothing*"], "nothing*"),
    ("simulate-missing-model", ["simulate", "{tmp}/nothing.urdf", "--out", "{tmp}/d.csv", "--truth", "{tmp}/t.json"], "nothing.urdf"),
    ("simulate-malformed-model", ["simulate", "{tmp}/garbage.urdf", "--out", "{tmp}/d.csv", "--truth", "{tmp}/t.json"], "garbage.urdf"),
    ("calibrate-malformed-csv", ["calibrate", "multicraft", "{tmp}/bad.csv", "--out", "{tmp}/c.urdf"], "bad.csv"),
    ("calibrate-unknown-glob", ["calibrate", "multicraft", "{tmp}/bad.csv", "--out", "{tmp}/c.urdf", "--params", "zzz*"], "zzz*"),
    ("validate-missing-truth", ["validate", "multicraft", str(URDF_DIR / "multicraft.urdf.xacro"), "--truth", "{tmp}/t.json"], "t.json"),
    ("compensate-malformed-targets", ["compensate", "multicraft", "{tmp}/targets.csv", "--out", "{tmp}/o.csv"], "targets.csv"),
    ("sensitivity-bad-range", ["sensitivity", "multicraft", "--poses", "2", "--range", "arm_l=0.9"], "arm_l=0.9"),
    ("plan-unknown-criterion", ["plan", "multicraft", "--poses", "3", "--criterion", "E7"], "E7"),
    ("paper-study-out-is-a-file", ["paper-study", "--seeds", "1", "--no-plan", "--out", "{tmp}/garbage.urdf"], "garbage.urdf"),
]


@pytest.mark.parametrize("args, fragment", [case[1:] for case in BAD_INPUTS], ids=[case[0] for case in BAD_INPUTS])
def test_every_command_reports_a_user_error_in_one_line(tmp_path, args, fragment) -> None:
    write(tmp_path, "this is not XML\n", "garbage.urdf")
    write(tmp_path, DATA_BAD, "bad.csv")
    write(tmp_path, TARGETS_BAD, "targets.csv")
    before = set(tmp_path.iterdir())
    line = one_error_line(mc_pin_run(*[a.format(tmp=tmp_path) for a in args]))
    assert fragment in line
    assert set(tmp_path.iterdir()) == before  # nothing written


USAGE_ERRORS = [
    ("unknown-option", ["info", "multicraft", "--bogus"]),
    ("missing-argument", ["calibrate", "multicraft"]),
    ("missing-option", ["simulate", "multicraft", "--out", "d.csv"]),
    ("bad-value", ["paper-study", "--seeds", "0"]),
    ("unknown-command", ["frobnicate"]),
]


@pytest.mark.parametrize("args", [case[1] for case in USAGE_ERRORS], ids=[case[0] for case in USAGE_ERRORS])
def test_usage_errors_exit_2(tmp_path, args) -> None:
    line = one_error_line(mc_pin_run(*args, cwd=tmp_path))
    assert "--help" in line
    assert list(tmp_path.iterdir()) == []


# --- 2. kinematics that never lie --------------------------------------------------------


@pytest.fixture(scope="module")
def mech():
    """A MultiCraft of this module's own (the sweep's batches move its caches)."""
    return load_multicraft()


@pytest.fixture(scope="module")
def checker(mech):
    return sweep.Checker(mech)


def test_the_independent_check_accepts_good_answers_and_catches_bad_ones(mech, checker) -> None:
    """The numpy check is not vacuous: a right answer passes, each kind of lie is caught."""
    j_v = np.array([0.3, -0.4, 1.2, 0.5, -0.2])
    q = mech.configuration_from_joints(j_v)
    a_v = mech.actuator_values(q)
    assert checker.configuration(q, j_v, a_v) == []
    # the other universal-joint branch: same leg direction, loops still closed
    flipped = q.copy()
    u1, u2 = checker.u_q[0]
    flipped[u1], flipped[u2] = q[u1] + np.pi, np.pi - q[u2]
    assert np.abs(mech.system.residual(flipped)).max() < 1e-12
    assert any("universal" in p for p in checker.configuration(flipped, j_v, a_v))
    # arm joints off by 1e-7, actuators off by 1e-8, an open loop
    assert checker.configuration(q, j_v + [1e-7, 0, 0, 0, 0], a_v)
    assert checker.configuration(q, j_v, a_v + [0, 0, 1e-8, 0, 0])
    opened = q.copy()
    opened[checker.length_q[2]] += 1e-6
    assert checker.configuration(opened, j_v, mech.actuator_values(opened))
    # a pose beyond the arm limits, even if assembled, is not an answer
    beyond = np.array([0.95, 0.0, 1.1, 0.0, 0.0])
    q_beyond = q.copy()
    q_beyond[checker.arm_q] = beyond
    assert any("arm limits" in p for p in checker.configuration(q_beyond, beyond, a_v))


def _assert_sweep(counts, kind: str) -> None:
    assert counts.wrong == 0, counts.wrong_examples[:5]
    assert counts.bookkeeping == []
    assert counts.solved > 0 and counts.refused > 0, counts.row()
    assert counts.solved + counts.refused == counts.tried
    assert counts.refused_although_reachable == 0
    assert set(counts.refusals) <= {cls.__name__ for cls in SPECIFIC}, counts.refusals
    print(f"{kind}: {counts.row()} {dict(counts.refusals)}")


def test_g_inverse_on_and_beyond_the_workspace_boundary(mech, checker) -> None:
    poses = sweep.inverse_inputs(300, seed=11, grid_step=9)
    assert len(poses) > 600
    assert np.degrees(poses[:, [0, 1, 3, 4]]).min() <= -79 and np.degrees(poses[:, [0, 1, 3, 4]]).max() >= 79
    assert poses[:, 2].min() <= 0.41 and poses[:, 2].max() >= 1.89
    counts = sweep.sweep_inverse(mech, poses, checker)
    _assert_sweep(counts, "g^-1")
    assert counts.solved >= 100


def test_g_on_and_beyond_the_actuator_limits(mech, checker) -> None:
    actuators, sources = sweep.forward_inputs(400, seed=12)
    assert (actuators < sweep.LEG_LOWER).any() and (actuators > sweep.LEG_UPPER).any()
    counts = sweep.sweep_forward(mech, actuators, sources, checker)
    _assert_sweep(counts, "g")
    assert counts.solved >= 50
    assert counts.other_assembly_from_within == 0
    assert {"ActuatorLimitError", "ConvergenceError", "WorkspaceError"} <= set(counts.refusals)


def test_single_solves_check_their_answer_too(mech, checker) -> None:
    """The 1-D calls: an answer that passes the numpy check, or a specific error that says why."""
    poses = sweep.inverse_inputs(60, seed=13, grid_step=200)
    solved = refused = 0
    for j_v in poses:
        try:
            a_v = mech.actuators_from_joints(j_v)
        except KinematicsError as error:
            assert isinstance(error, SPECIFIC)
            assert re.search(r"outside|condition number|did not converge", str(error))
            refused += 1
            continue
        q = mech.configuration_from_joints(j_v)
        assert checker.configuration(q, j_v, a_v) == []
        solved += 1
    actuators, _ = sweep.forward_inputs(60, seed=14)
    for a_v in actuators:
        try:
            q = mech.configuration_from_actuators(a_v)
        except KinematicsError as error:
            assert isinstance(error, SPECIFIC)
            refused += 1
            continue
        assert checker.configuration(q, mech.arm_values(q), a_v) == []
        solved += 1
    assert solved > 10 and refused > 10


#: A planar 2R arm (j1 at the origin, j2 0.5 m out, tool 0.4 m further) driven by two
#: pivoting linear legs: leg A from (1, 0) to the end of link 1, leg B from (0.9, -0.6)
#: to the tool point.  At j1 = 0 leg A is aligned with link 1, so its length is
#: stationary in j1: dg^-1/dj_v = [[0, 0], [*, 0.4]] is singular there, a reachable
#: pose inside every limit (home is at j1 = 0.5).
SINGULAR_PAIR = """<robot name="singular_pair">
  <link name="base"/><link name="link1"/><link name="link2"/><link name="tool"/>
  <link name="legA_cylinder"/><link name="legA_rod"/><link name="legB_cylinder"/><link name="legB_rod"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/><limit lower="-0.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="tool_mount" type="fixed"><parent link="link2"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
  <joint name="legA_pivot" type="revolute"><parent link="base"/><child link="legA_cylinder"/>
    <origin xyz="1.0 0 0" rpy="0 0 3.141592653589793"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="legA_length" type="prismatic"><parent link="legA_cylinder"/><child link="legA_rod"/>
    <axis xyz="1 0 0"/><limit lower="0.2" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="legB_pivot" type="revolute"><parent link="base"/><child link="legB_cylinder"/>
    <origin xyz="0.9 -0.6 0" rpy="0 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="legB_length" type="prismatic"><parent link="legB_cylinder"/><child link="legB_rod"/>
    <axis xyz="1 0 0"/><limit lower="0.2" upper="1.5" effort="1" velocity="1"/></joint>
  <transmission name="legA_drive"><joint name="legA_length"/></transmission>
  <transmission name="legB_drive"><joint name="legB_length"/></transmission>
  <loop_closure name="legA" type="3d"><frame1 link="legA_rod"/><frame2 link="link1" xyz="0.5 0 0"/></loop_closure>
  <loop_closure name="legB" type="3d"><frame1 link="legB_rod"/><frame2 link="link2" xyz="0.4 0 0"/></loop_closure>
</robot>"""


def _pair_legs(j_v: np.ndarray) -> np.ndarray:
    """Leg lengths of the singular pair in numpy."""
    elbow = 0.5 * np.array([np.cos(j_v[0]), np.sin(j_v[0])])
    tool = elbow + 0.4 * np.array([np.cos(j_v[0] + j_v[1]), np.sin(j_v[0] + j_v[1])])
    return np.array([np.linalg.norm(elbow - [1.0, 0.0]), np.linalg.norm(tool - [0.9, -0.6])])


def _pair_condition(j_v: np.ndarray, h: float = 1e-7) -> float:
    columns = [(_pair_legs(j_v + h * e) - _pair_legs(j_v - h * e)) / (2 * h) for e in np.eye(2)]
    return float(np.linalg.cond(np.column_stack(columns)))


def test_near_singular_poses_raise_singularity_error(tmp_path) -> None:
    pair = mc_pin.load(write(tmp_path, SINGULAR_PAIR))
    assert pair.independent and pair.mobility == 2
    regular = np.array([0.5, 0.3])
    np.testing.assert_allclose(pair.actuators_from_joints(regular), _pair_legs(regular), atol=1e-12)
    for j1 in (1e-4, 1e-5, 0.0):
        j_v = np.array([j1, 0.3])
        for call, argument in ((pair.actuators_from_joints, j_v), (pair.joints_from_actuators, _pair_legs(j_v))):
            with pytest.raises(SingularityError) as caught:
                call(argument)
            cond = float(re.search(r"condition number (\S+) \(bound", str(caught.value)).group(1))
            assert cond > SINGULARITY_BOUND
            if j1 > 0:  # the model's figure is the numpy one
                assert cond == pytest.approx(_pair_condition(j_v), rel=0.05)
    # a batch keeps the regular poses and names the singular one
    batch = pair.actuators_from_joints(np.array([[0.5, 0.3], [0.0, 0.3], [-0.3, 0.2]]), on_error="skip")
    np.testing.assert_array_equal(batch.index, [0, 2])
    assert list(batch.errors) == [1] and isinstance(batch.errors[1], SingularityError)
    assert "pose 1" in str(batch.errors[1]) and "condition number" in str(batch.errors[1])
    assert np.isfinite(batch.values).all()


# --- 3. estimation that says when it cannot ----------------------------------------------


def test_unidentifiable_parameters_are_dropped_with_reasons(data35, tmp_path) -> None:
    report = tmp_path / "r.json"
    globs = ["leg1_u1.r*", "arm_theta1.*", "leg1_length.offset", "leg1_length.z"]
    args = ["calibrate", "multicraft", data35, "--out", tmp_path / "c.urdf", "--report", report]
    result = mc_pin_run(*args, *[item for glob in globs for item in ("--params", glob)])
    assert result.returncode == 0, result.stderr
    content = json.loads(report.read_text())
    dropped, identified = content["dropped"], content["identified"]
    for name in ("leg1_u1.rx", "leg1_u1.ry", "leg1_u1.rz", "arm_theta1.theta"):
        assert dropped[name] == "no effect on the measured tool pose"
    # the offset and the leg's own placement along the leg are one parameter
    assert ("leg1_length.offset" in dropped) != ("leg1_length.z" in dropped)
    twin = "leg1_length.z" if "leg1_length.offset" in dropped else "leg1_length.offset"
    assert twin in dropped.get("leg1_length.offset", dropped.get("leg1_length.z"))
    assert set(identified) == {"arm_theta1.alpha", "arm_theta1.a", "arm_theta1.d", twin}
    assert "not identifiable from these data" in result.stdout


@pytest.fixture(scope="module")
def nominal():
    return load_multicraft()


def _subset(data35: Path, folder: Path, name: str, rows: list[int]) -> Path:
    lines = data35.read_text().splitlines()
    body = [lines[1 + r] for r in rows]
    body = [f"x{k:03d}," + line.split(",", 1)[1] for k, line in enumerate(body)]  # distinct pose ids
    return write(folder, "\n".join([lines[0], *body]) + "\n", name)


def test_data_that_cannot_identify_the_reduced_set_is_an_error(nominal, data35, tmp_path) -> None:
    params = closable(ParameterSet(nominal))[0]
    identifiable = len(structural_identification(nominal, params, False).kept)
    actuated = [j.name for j in nominal.actuated]
    # 3 poses: 18 equations for more parameters than that
    few = read(_subset(data35, tmp_path, "three.csv", [0, 1, 2]), actuated)
    with pytest.raises((MeasurementError, IdentifiabilityError)) as caught:
        estimate(nominal, params, few, "linear")
    message = str(caught.value)
    assert str(identifiable) in message
    assert re.search(r"\b18 equations|rank 18\b", message), message
    assert "three.csv" in message or "3 poses" in message
    # 35 identical poses: plenty of equations, rank 6
    same = read(_subset(data35, tmp_path, "same.csv", [0] * 35), actuated)
    with pytest.raises(IdentifiabilityError) as caught:
        estimate(nominal, params, same, "linear")
    message = str(caught.value)
    assert "rank 6" in message and f"identifies {identifiable} parameters" in message
    assert "not identifiable from these poses: " in message and "more" in message


def test_lm_non_convergence_exits_2_unless_forced(data35, tmp_path) -> None:
    out = tmp_path / "c.urdf"
    line = one_error_line(mc_pin_run("calibrate", "multicraft", data35, "--out", out, "--max-evaluations", 2))
    found = re.search(r"did not converge within --max-evaluations (\d+) \(evaluations of one fit; (\d+) over every level", line)
    assert found is not None, line
    assert int(found.group(1)) == 2 and int(found.group(2)) >= 2  # the budget of one fit, the total done over every level
    step = float(re.search(r"last step ([-+0-9.e]+)", line).group(1))
    assert step > 0.0
    assert "--force" in line
    assert not out.exists() and temporaries(tmp_path) == []
    forced = mc_pin_run("calibrate", "multicraft", data35, "--out", out, "--max-evaluations", 2, "--force")
    assert forced.returncode == 0, forced.stderr
    assert "NOT converged" in forced.stdout
    assert out.exists() and mc_pin.load(out).n_actuated == 5
    assert temporaries(tmp_path) == []


# --- 4. nothing lost ---------------------------------------------------------------------


def test_atomic_write_goes_through_a_synced_temporary_in_the_same_folder(tmp_path, monkeypatch) -> None:
    target = tmp_path / "out.json"
    target.write_text("old\n")
    os.chmod(target, 0o640)
    calls = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        calls.append(("fsync", Path(os.readlink(f"/proc/self/fd/{fd}")) if Path("/proc/self/fd").exists() else None))
        real_fsync(fd)

    def replace(source, destination):
        calls.append(("replace", Path(source), Path(destination)))
        real_replace(source, destination)

    monkeypatch.setattr(outputs.os, "fsync", fsync)
    monkeypatch.setattr(outputs.os, "replace", replace)
    outputs.write_json(target, {"a": 1})
    assert [c[0] for c in calls] == ["fsync", "replace"]
    temporary = calls[1][1]
    assert temporary.parent == tmp_path and temporary.name.startswith(".out.json.") and temporary.name.endswith(".tmp")
    if calls[0][1] is not None:
        assert calls[0][1] == temporary  # the temporary file is synced before the rename
    assert calls[1][2] == target
    assert target.read_text() == '{\n  "a": 1\n}\n'
    assert target.stat().st_mode & 0o777 == 0o640  # the replaced file's permissions are kept
    assert temporaries(tmp_path) == []
    fresh = outputs.write_text(tmp_path / "new.txt", "x")
    umask = os.umask(0o022)
    os.umask(umask)
    assert fresh.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would make it, not mkstemp's 0600


def test_json_beyond_the_indented_size_is_written_compact_and_reads_back_the_same(tmp_path, monkeypatch) -> None:
    """A document above outputs.INDENTED_JSON characters is written compact (one line), one below indented; both load equal."""
    monkeypatch.setattr(outputs, "INDENTED_JSON", 200)
    small, large = {"a": [1.5, 2.5]}, {"poses": [{"pose": f"p{k}", "error_m": k * 1e-4} for k in range(20)]}
    outputs.write_json(tmp_path / "small.json", small)
    outputs.write_json(tmp_path / "large.json", large)
    assert (tmp_path / "small.json").read_text() == json.dumps(small, indent=2) + "\n"
    assert (tmp_path / "large.json").read_text().count("\n") == 1
    assert json.loads((tmp_path / "large.json").read_text()) == large

@pytest.mark.parametrize("fault", ["replace", "fsync"])
def test_a_failed_or_interrupted_write_leaves_the_old_file(tmp_path, monkeypatch, fault) -> None:
    target = tmp_path / "table.md"
    target.write_text("old\n")

    def broken(*args):
        raise OSError(28, "No space left on device") if fault == "replace" else KeyboardInterrupt()

    monkeypatch.setattr(outputs.os, fault, broken)
    with pytest.raises(OutputError if fault == "replace" else KeyboardInterrupt):
        outputs.write_text(target, "new\n" * 1000)
    assert target.read_text() == "old\n"
    assert temporaries(tmp_path) == []
    with pytest.raises(OutputError, match="does not exist"):
        outputs.write_text(tmp_path / "missing" / "x.txt", "x")


def _cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _interrupt(args: list, cwd: Path, cpu: float) -> subprocess.Popen:
    """Start ``mc-pin ARGS``, send SIGINT once it has used ``cpu`` seconds of CPU
    (imports and set-up done: it computes), and wait for it."""
    process = subprocess.Popen(
        [sys.executable, "-m", "mc_pin.cli", *map(str, args)],
        cwd=cwd,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and process.poll() is None:
        used = _cpu_seconds(process.pid)
        if used is None:  # no /proc: go by the clock
            time.sleep(1.5)
            break
        if used >= cpu:
            break
        time.sleep(0.05)
    assert process.poll() is None, "finished before it could be interrupted"
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=60)
    return process


@pytest.fixture(scope="module")
def data140(tmp_path_factory) -> Path:
    """140 noisy poses: long enough a calibration to interrupt."""
    folder = tmp_path_factory.mktemp("data140")
    args = ["simulate", "multicraft", "--out", folder / "d.csv", "--truth", folder / "t.json", "--poses", 140, "--seed", 5]
    result = mc_pin_run(*args, "--noise-pos", "1e-4", "--noise-rot", "1e-4")
    assert result.returncode == 0, result.stderr
    return folder / "d.csv"


def test_interrupted_calibrate_leaves_nothing(data140, tmp_path) -> None:
    inputs = snapshot(data140, *XACRO_FILES)
    out = tmp_path / "out"
    out.mkdir()
    # --folds 10: ten refits a level, about 2.5 s of CPU (the default leave-one-out finishes 140 poses in 1.4 s)
    command = ["calibrate", "multicraft", data140, "--out", out / "c.urdf", "--report", out / "r.json", "--folds", 10]
    process = _interrupt(command, tmp_path, 1.3)
    assert process.returncode != 0
    assert list(out.iterdir()) == []  # no output, no temporary file
    assert temporaries(data140.parent) == []
    assert snapshot(data140, *XACRO_FILES) == inputs


def test_interrupted_paper_study_leaves_nothing(tmp_path) -> None:
    inputs = snapshot(*XACRO_FILES)
    process = _interrupt(["paper-study", "--seeds", 1, "--no-plan", "--out", tmp_path / "study", "--json", tmp_path / "t.json"], tmp_path, 2.0)
    assert process.returncode != 0
    assert list(tmp_path.iterdir()) == []  # not even the output folders
    assert snapshot(*XACRO_FILES) == inputs


@pytest.fixture()
def robot_copy(tmp_path) -> Path:
    """The bundled MultiCraft xacro files, copied (the include files beside it)."""
    folder = tmp_path / "robot"
    folder.mkdir()
    for path in XACRO_FILES:
        (folder / path.name).write_bytes(path.read_bytes())
    return folder


def test_outputs_onto_inputs_are_refused(data35, robot_copy, tmp_path) -> None:
    model = robot_copy / "multicraft.urdf.xacro"
    data = tmp_path / "d.csv"
    data.write_bytes(data35.read_bytes())
    targets = write(tmp_path, "pose,x,y,z\nt0,0.05,-0.02,1.15\n", "targets.csv")
    fivebar = tmp_path / "fivebar"
    fivebar.mkdir()
    for name in ("robot.urdf", "robot.yaml"):
        (fivebar / name).write_bytes((REPO / "tests" / "models" / "5bar_linkage" / name).read_bytes())
    inputs = [data, targets, *robot_copy.iterdir(), *fivebar.iterdir()]
    before = snapshot(*inputs)
    cases = [
        ["calibrate", model, data, "--out", data, "--method", "linear"],
        ["calibrate", model, data, "--out", robot_copy / "mdh_link.xacro", "--method", "linear"],  # an include
        ["calibrate", model, data, "--out", tmp_path / "c.urdf", "--report", data],
        ["simulate", model, "--out", model, "--truth", tmp_path / "t.json", "--poses", 3],
        ["simulate", fivebar, "--tool", "effector", "--range", "mot2=-0.5:0.5", "--range", "free2=0:1",
         "--out", fivebar / "robot.yaml", "--truth", tmp_path / "t.json", "--poses", 3],  # the sidecar
        ["compensate", "multicraft", targets, "--out", targets],
    ]
    for args in cases:
        line = one_error_line(mc_pin_run(*args))
        assert "refusing to overwrite an input file" in line, line
    assert snapshot(*inputs) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "fivebar", "robot", "targets.csv"]
    assert temporaries(tmp_path) == []
