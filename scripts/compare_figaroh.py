#!/usr/bin/env python
"""Side by side against FIGAROH: one simulated UR10 data set, both tools, validation against the truth.

FIGAROH (https://github.com/thanhndv212/figaroh-plus, ``pip install figaroh``)
is not a dependency of mc-pin.  This script installs it, once, into its own
virtual environment ``.bench/figaroh-venv`` (and says so), and runs its side
through ``scripts/figaroh_driver.py`` with that venv's python; the two sides
exchange the data and the results through files in a temporary folder.

The data (seeded; identical for both tools):

- the actual robot: example-robot-data's UR10 with every joint placement
  perturbed, P <- P [exp3(r), t], t ~ N(0, 1 mm) and r ~ N(0, 1 mrad) per
  axis; an unknown base frame 0.8 m and 0.3 rad away from the nominal (random
  directions); a tool 0.12 m long, off the flange axis and tilted
  (:data:`TOOL_OFFSET`) on ``tool0``;
- poses: joints uniform in [-pi, pi] (elbow in [-0.95 pi, 0.95 pi]: the real
  elbow cannot fold onto itself); N = 200 calibration poses, the N = 50 rows
  using the first 50 of them; tool pose measured with noise N(0, 0.05 mm) per
  position axis at the tool point and N(0, 0.1 mrad) per rotation axis;
  position-only rows use only the positions of the same measurements;
- validation: 200 fresh poses; RMS over them of |p_calibrated(q) - p_true(q)|,
  the noise-free tool position of the actual robot (m).

The tools:

- FIGAROH: ``BaseCalibration`` subclassed with a ``cost_function`` of SE3
  log-map residuals weighted by the measurement SDs, ``full_params``, unknown
  base and tip frames (``known_baseframe`` / ``known_tipframe`` = False set on
  ``calib_config``), once with its default ``structural`` parameter selection
  and once with ``estimation.method: excitation``; ``solve()`` (scipy ``lm``,
  finite-difference Jacobian).
- mc-pin, defaults: ``load_robot("ur10")``, ``mc_pin.pipeline.parameters(mech)``
  (what ``mc-pin calibrate`` uses), ``estimate(mech, params, data, "lm")``
  with sd_pos = 5e-5, sd_rot = 1e-4, from the nominal (mc-pin's base.* are
  right-multiplied exp6 errors of a nominally known base).  If lm fails or
  does not converge from the nominal on a row, that is reported as such, and a
  second, labelled row runs mc-pin on measurements pre-registered to the
  nominal model by a closed-form rigid registration (Kabsch on the measured vs
  nominal tool positions); ``--prealign`` adds that row everywhere.
- mc-pin, FIGAROH's task: the same, with ``select="all"`` (``mc-pin
  calibrate --params '*'``): one fit of every identifiable parameter, as
  FIGAROH fits its one selected set, where the defaults fit and score the
  nested levels of the model selection (about 20 fits).  The parameter sets
  differ in name (the two tools parameterise joint errors differently) but
  span the same model: the identifiable rank of the data.

Times: "solve" is the fit alone (FIGAROH: ``solve_optimisation``, its
least-squares loop, without its parameter selection; mc-pin: the whole
``estimate`` call, identification and covariance included), "total" is model
loading + configuration + data + parameter selection + the whole solve call
(FIGAROH's ``initialize()`` + ``solve()``, whose report it prints is kept out
of sight in the work folder).  Import times are reported apart.  Both sides
run with single-threaded BLAS; "CPU" is the solve's process CPU time, what
the speed-ups are computed from (on a shared machine other jobs add wall
time unevenly; the wall-time ratio is printed alongside).

Usage:
    /tmp/venv/bin/python scripts/compare_figaroh.py [--seed 0] [--json FILE]
        [--prealign] [--keep] [--figaroh-version 1.0.2]

Targets (the issue): on every row, mc-pin on FIGAROH's task (one fit of the
fixed set) with a validation error at most that of FIGAROH's better method,
and its solve at least 5 times faster; the defaults' figures are printed
alongside (the same task plus the model selection).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Both sides single-threaded BLAS (set before numpy loads; FIGAROH's process inherits it): on a
# shared 2-core machine spinning BLAS threads make small fits several times slower, unevenly.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".bench" / "figaroh-venv"
DRIVER = Path(__file__).resolve().with_name("figaroh_driver.py")
FIGAROH_VERSION = "1.0.2"

SD_JOINT_POS, SD_JOINT_ROT = 1e-3, 1e-3  # joint placement errors: 1 mm, 1 mrad per axis
BASE_DISTANCE, BASE_ANGLE = 0.8, 0.3  # unknown base frame: m, rad away from the nominal
TOOL_OFFSET = (np.array([0.03, -0.02, 0.12]), np.array([0.02, -0.04, 0.08]))  # on tool0: m, rotation vector (rad)
NOISE_POS, NOISE_ROT = 5e-5, 1e-4  # measurement noise: m per axis, rad per axis
POSES, VALIDATION = (50, 200), 200
ELBOW_RANGE = 0.95 * np.pi
TARGET_SPEEDUP = 5.0
TOOL_FRAME = "tool0"


# ---------------------------------------------------------------- FIGAROH venv


def venv_python() -> Path:
    return VENV / "bin" / "python"


def figaroh_installed(python: Path) -> str | None:
    """The figaroh version importable by ``python``, or None."""
    if not python.exists():
        return None
    probe = "import figaroh.calibration.base_calibration, importlib.metadata as m; print(m.version('figaroh'))"
    done = subprocess.run([str(python), "-c", probe], capture_output=True, text=True)
    return done.stdout.strip() if done.returncode == 0 else None


def ensure_figaroh(version: str) -> str:
    """Install figaroh into .bench/figaroh-venv if it is missing; its version."""
    python = venv_python()
    found = figaroh_installed(python)
    if found is not None:
        if found != version:
            print(f"note: {VENV} has figaroh {found}, not {version}: using it (delete the folder to reinstall)")
        return found
    print(f"FIGAROH is not a dependency of mc-pin: installing figaroh=={version} into {VENV.relative_to(ROOT)} (once, about a minute)")
    VENV.parent.mkdir(parents=True, exist_ok=True)
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    done = subprocess.run([str(python), "-m", "pip", "install", "-q", f"figaroh=={version}"], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"error: pip could not install figaroh=={version} into {VENV}:\n{done.stderr[-3000:]}")
    found = figaroh_installed(python)
    if found is None:
        sys.exit(f"error: figaroh was installed into {VENV} but does not import")
    print(f"installed figaroh {found}")
    return found


# ------------------------------------------------------------------ simulation


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def simulate(seed: int, urdf: Path) -> dict:
    """Actual robot, calibration and validation poses, measurements (plain Pinocchio, no mc-pin)."""
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    nominal = pin.buildModelFromUrdf(str(urdf))
    actual = pin.Model(nominal)
    joint_errors = []
    for j in range(1, actual.njoints):
        t, r = rng.normal(0.0, SD_JOINT_POS, 3), rng.normal(0.0, SD_JOINT_ROT, 3)
        joint_errors.append(np.concatenate([t, r]))
        actual.jointPlacements[j] = actual.jointPlacements[j] * pin.SE3(pin.exp3(r), t)
    base = pin.SE3(pin.exp3(BASE_ANGLE * unit(rng.normal(size=3))), BASE_DISTANCE * unit(rng.normal(size=3)))
    for j in range(1, actual.njoints):
        if actual.parents[j] == 0:
            actual.jointPlacements[j] = base * actual.jointPlacements[j]
    tool_id = actual.getFrameId(TOOL_FRAME)
    frame = actual.frames[tool_id]
    frame.placement = frame.placement * pin.SE3(pin.exp3(TOOL_OFFSET[1]), TOOL_OFFSET[0])
    actual.frames[tool_id] = frame
    data = actual.createData()

    lower = np.array([-np.pi] * nominal.nq)
    elbow = nominal.joints[nominal.getJointId("elbow_joint")].idx_q
    lower[elbow] = -ELBOW_RANGE

    def draw(count: int) -> np.ndarray:
        return rng.uniform(lower, -lower, size=(count, nominal.nq))

    def truth(q: np.ndarray) -> list:
        poses = []
        for row in q:
            pin.framesForwardKinematics(actual, data, row)
            poses.append(data.oMf[tool_id].copy())
        return poses

    q = draw(max(POSES))
    true = truth(q)
    ranks = {count: true_ranks(actual, tool_id, q[:count]) for count in POSES}
    positions = np.array([p.translation + rng.normal(0.0, NOISE_POS, 3) for p in true])
    rotations = [pin.exp3(rng.normal(0.0, NOISE_ROT, 3)) @ p.rotation for p in true]
    q_val = draw(VALIDATION)
    return {
        "q": q,
        "positions": positions,
        "quaternions": np.array([np.roll(pin.Quaternion(r).normalized().coeffs(), 1) for r in rotations]),  # w, x, y, z
        "rpy": np.array([pin.rpy.matrixToRpy(r) for r in rotations]),
        "q_val": q_val,
        "p_val": np.array([p.translation for p in truth(q_val)]),
        "joints": [nominal.names[j] for j in range(1, nominal.njoints)],
        "ranks": ranks,
        "truth": {
            "joint_errors": {nominal.names[j + 1]: e.tolist() for j, e in enumerate(joint_errors)},
            "base_translation_m": base.translation.tolist(),
            "base_rotation_vector_rad": pin.log3(base.rotation).tolist(),
            "tool_translation_m": TOOL_OFFSET[0].tolist(),
            "tool_rotation_vector_rad": TOOL_OFFSET[1].tolist(),
        },
    }


def true_ranks(actual, tool_id: int, q: np.ndarray, step: float = 1e-6, tolerance: float = 1e-7) -> dict:
    """Rank of the identification Jacobian at the actual robot, position-only and full pose.

    Parameters: a 6D error [v; w] of every joint placement (P exp6), of the
    base (exp6 on the world side) and of the tool frame; central differences;
    columns scaled to unit norm, rank = singular values above ``tolerance``
    times the largest.  A tool-independent count of what the data can identify.
    """
    reference = _observe(actual, tool_id, q)
    columns = []
    for owner in range(actual.njoints + 1):
        for axis in range(6):
            ahead, behind = (_observe(_perturbed(actual, tool_id, owner, axis, h), tool_id, q) for h in (step, -step))
            diff = (ahead - behind) / (2 * step)
            # dR R^T = skew(dtheta): the rotation error in world axes
            spin = np.einsum("kij,klj->kil", diff[:, 3:].reshape(-1, 3, 3), reference[:, 3:].reshape(-1, 3, 3))
            angular = np.stack([spin[:, 2, 1], spin[:, 0, 2], spin[:, 1, 0]], axis=1)
            columns.append(np.concatenate([diff[:, :3], angular], axis=1))
    jacobian = np.stack(columns, axis=-1)  # poses x 6 x parameters
    return {
        "position_only": _rank(jacobian[:, :3].reshape(-1, jacobian.shape[-1]), tolerance),
        "full_pose": _rank(jacobian.reshape(-1, jacobian.shape[-1]), tolerance),
    }


def _observe(model, tool_id: int, q: np.ndarray) -> np.ndarray:
    """Per pose of ``q``, the tool position and rotation matrix (row-major), 12 values."""
    import pinocchio as pin

    data, rows = model.createData(), []
    for row in q:
        pin.framesForwardKinematics(model, data, row)
        pose = data.oMf[tool_id]
        rows.append(np.concatenate([pose.translation, pose.rotation.reshape(-1)]))
    return np.array(rows)


def _perturbed(actual, tool_id: int, owner: int, axis: int, h: float):
    """A copy of ``actual`` with exp6(h e_axis) on ``owner``: 0 the base (world side), a joint, njoints the tool frame."""
    import pinocchio as pin

    model = pin.Model(actual)
    twist = pin.exp6(np.eye(6)[axis] * h)
    if owner == 0:  # base: the world side of the root joints
        for j in range(1, model.njoints):
            if model.parents[j] == 0:
                model.jointPlacements[j] = twist * model.jointPlacements[j]
    elif owner < model.njoints:
        model.jointPlacements[owner] = model.jointPlacements[owner] * twist
    else:  # the tool frame
        frame = model.frames[tool_id]
        frame.placement = frame.placement * twist
        model.frames[tool_id] = frame
    return model


def _rank(matrix: np.ndarray, tolerance: float) -> int:
    """Rank of the non-zero columns scaled to unit norm: singular values above ``tolerance`` times the largest."""
    norms = np.linalg.norm(matrix, axis=0)
    kept = norms > 1e-9 * norms.max()
    singular = np.linalg.svd(matrix[:, kept] / norms[kept], compute_uv=False)
    return int(np.sum(singular > tolerance * singular[0]))


def rms(predicted: np.ndarray, true: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(predicted) - true) ** 2, axis=1))))


# ---------------------------------------------------------------------- mc-pin


def kabsch(source: np.ndarray, target: np.ndarray):
    """Rotation R and translation t minimising sum |R s + t - t_target|^2 (closed form)."""
    from scipy.spatial.transform import Rotation

    cs, ct = source.mean(axis=0), target.mean(axis=0)
    rotation = Rotation.align_vectors(target - ct, source - cs)[0].as_matrix()
    return rotation, ct - rotation @ cs


def run_mcpin(sim: dict, count: int, position_only: bool, prealign: bool, fixed: bool = False) -> dict:
    """mc-pin with its defaults on one row; optionally on measurements registered to the nominal model.

    ``fixed``: FIGAROH's task, one fit of a fixed set: every identifiable
    parameter, no level selection (``select="all"``, what ``mc-pin calibrate
    --params '*'`` runs), instead of the default cross-validated levels.
    """
    import pinocchio as pin

    from mc_pin.estimation import estimate
    from mc_pin.exceptions import McPinError
    from mc_pin.measurements import Measurements
    from mc_pin.pipeline import parameters
    from mc_pin.robots import load_robot

    q, positions, quaternions = sim["q"][:count], sim["positions"][:count], sim["quaternions"][:count]
    start = time.perf_counter()
    mech = load_robot("ur10")
    params = parameters(mech)
    registration = None
    if prealign:
        nominal = np.array([mech.tool_pose_at(mech.configuration_from_actuators(row)).translation for row in q])
        rotation, translation = kabsch(nominal, positions)
        registration = pin.SE3(rotation, translation)  # nominal frame -> measurement frame
        positions = (positions - translation) @ rotation  # R^T (p - t)
        if quaternions is not None:
            quaternions = np.array(
                [np.roll(pin.Quaternion(rotation.T @ pin.Quaternion(*w).toRotationMatrix()).coeffs(), 1) for w in quaternions]
            )
    data = Measurements(
        "simulated UR10",
        [f"p{k:03d}" for k in range(count)],
        q.copy(),
        positions.copy(),
        None if position_only else quaternions.copy(),
        actuated=[j.name for j in mech.actuated],
    )
    ready, ready_cpu = time.perf_counter(), time.process_time()
    method = "lm, base pre-aligned (Kabsch)" if prealign else "lm, fixed set (--params '*')" if fixed else "lm (defaults)"
    out = {"tool": "mc-pin", "method": method, "prealigned": prealign, "fixed": fixed}
    try:
        result = estimate(mech, params, data, "lm", sd_pos=NOISE_POS, sd_rot=NOISE_ROT, select="all" if fixed else "crossval")
    except McPinError as error:
        out.update(error=f"{type(error).__name__}: {error}", solve_s=time.perf_counter() - ready, total_s=time.perf_counter() - start)
        return out
    done, done_cpu = time.perf_counter(), time.process_time()
    calibrated = result.mechanism
    predicted, guess = [], None
    try:
        for row in sim["q_val"]:
            guess = calibrated.configuration_from_actuators(row + calibrated.offsets, guess)
            predicted.append(calibrated.tool_pose_at(guess).translation)
    except McPinError as error:
        out.update(error=f"validation: {type(error).__name__}: {error}")
        predicted = None
    if predicted is not None:
        predicted = np.array(predicted)
        if registration is not None:
            predicted = predicted @ registration.rotation.T + registration.translation
        out["validation_rms_m"] = rms(predicted, sim["p_val"])
    out.update(
        parameters=len(result.params),
        parameter_names=result.params.names,
        converged=bool(result.converged),
        evaluations=int(result.iterations),
        message=result.message,
        training_rms_m=float(result.rms_position_after),
        solve_s=done - ready,
        solve_cpu_s=done_cpu - ready_cpu,
        total_s=done - start,
    )
    return out


# --------------------------------------------------------------------- FIGAROH


def run_mcpin_timed(sim: dict, count: int, position_only: bool, prealign: bool, repeat: int, fixed: bool = False) -> dict:
    """:func:`run_mcpin`, timings the best of ``repeat`` identical runs (results of the first)."""
    out = run_mcpin(sim, count, position_only, prealign, fixed)
    for _ in range(repeat - 1):
        again = run_mcpin(sim, count, position_only, prealign, fixed)
        for key in ("solve_s", "solve_cpu_s", "total_s"):
            if key in out and key in again:
                out[key] = min(out[key], again[key])
    return out


def run_figaroh(sim: dict, urdf: Path, folder: Path, repeat: int) -> dict:
    runs, arrays = [], {"val_q": sim["q_val"]}
    for count in POSES:
        arrays[f"N{count}_q"] = sim["q"][:count]
        arrays[f"N{count}_pos"] = sim["positions"][:count]
        arrays[f"N{count}_rpy"] = sim["rpy"][:count]
        for position_only in (True, False):
            for method in ("structural", "excitation"):
                label = f"N{count}-{'pos' if position_only else 'pose'}-{method}"
                runs.append({"name": label, "data": f"N{count}", "position_only": position_only, "method": method})
    np.savez(folder / "data.npz", **arrays)
    spec = {
        "urdf": str(urdf), "tool_frame": TOOL_FRAME, "joints": sim["joints"],
        "sd_pos": NOISE_POS, "sd_rot": NOISE_ROT, "repeat": repeat, "runs": runs,
    }
    (folder / "spec.json").write_text(json.dumps(spec, indent=1), encoding="utf-8")
    out = folder / "figaroh_results.json"
    start = time.perf_counter()
    done = subprocess.run([str(venv_python()), str(DRIVER), str(folder), str(out)], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0 or not out.exists():
        sys.exit(f"error: the FIGAROH driver failed (exit {done.returncode}):\n{done.stderr[-4000:]}")
    document = json.loads(out.read_text(encoding="utf-8"))
    document["process_wall_s"] = wall
    results = {}
    for run in document["runs"]:
        row = {"tool": "FIGAROH", "method": run["method"]}
        if "error" in run:
            row["error"] = run["error"]
            print(f"FIGAROH {run['name']} failed: {run['error']}\n{run.get('traceback', '')}", file=sys.stderr)
        else:
            row.update(
                validation_rms_m=rms(run["validation_positions"], sim["p_val"]),
                parameters=len(run["parameters"]),
                parameter_names=run["parameters"],
                absorbed=run["absorbed"],
                converged=run["success"],
                evaluations=run["nfev"],
                cost_calls=run["cost_calls_in_fit"],
                message=run["message"],
                training_rms_m=run["training_rmse_m"],
                solve_s=run["timings"]["fit_s"],
                solve_cpu_s=run["timings"]["fit_cpu_s"],
                solve_call_s=run["timings"]["solve_call_s"],
                initialize_s=run["timings"]["initialize_s"],
                total_s=run["timings"]["total_s"],
            )
        results[run["name"]] = row
    meta = {k: document[k] for k in ("figaroh_version", "pinocchio_version", "import_s", "process_wall_s")}
    return {"runs": results, "meta": meta}


# ----------------------------------------------------------------------- table


def _m(value) -> str:
    return "-" if value is None else f"{value:.3e}"


def _s(value) -> str:
    return "-" if value is None else f"{value:.3f}"


#: Equal validation errors within this relative margin are the same least-squares fit (a tie meets "at most").
TIE = 1e-3


def verdicts(rows: list[dict]) -> list[dict]:
    """Per row: mc-pin on FIGAROH's task (one fit of a fixed set) against FIGAROH's better method; the
    defaults' speed (with the level selection, about 20 fits) alongside."""
    out = []
    for row in rows:
        figaroh = [e for e in row["entries"] if e["tool"] == "FIGAROH" and "validation_rms_m" in e]
        mine = next(e for e in row["entries"] if e["tool"] == "mc-pin" and e.get("fixed"))
        default = next(e for e in row["entries"] if e["tool"] == "mc-pin" and not e["prealigned"] and not e.get("fixed"))
        best = None
        if figaroh:  # the more accurate method; of two tied ones, the faster
            floor = min(e["validation_rms_m"] for e in figaroh)
            best = min((e for e in figaroh if e["validation_rms_m"] <= floor * (1.0 + TIE)), key=lambda e: e["solve_s"])
        verdict = {"row": row["row"], "figaroh_best": best["method"] if best else None}
        if best and "validation_rms_m" in mine:
            verdict["accuracy_ratio"] = mine["validation_rms_m"] / best["validation_rms_m"]
            verdict["accuracy_ok"] = verdict["accuracy_ratio"] <= 1.0 + TIE
            # CPU time: what each solve costs (a shared machine's other jobs add wall time unevenly)
            verdict["speedup_vs_best"] = best["solve_cpu_s"] / mine["solve_cpu_s"]
            verdict["speedup_wall_vs_best"] = best["solve_s"] / mine["solve_s"]
            verdict["speedup_ok"] = verdict["speedup_vs_best"] >= TARGET_SPEEDUP
            verdict["mcpin_converged"] = mine["converged"]
            verdict["speedup_defaults_vs_best"] = best["solve_cpu_s"] / default["solve_cpu_s"]
            if "validation_rms_m" in default:
                verdict["accuracy_ratio_defaults"] = default["validation_rms_m"] / best["validation_rms_m"]
        out.append(verdict)
    return out


def _calls(entry: dict) -> str:
    if entry["tool"] == "FIGAROH":
        return str(entry.get("cost_calls", "-"))  # residual only; its Jacobian is finite differences of these
    return f"{entry['evaluations']}+J" if "evaluations" in entry else "-"  # residual and analytic Jacobian


def print_table(rows: list[dict], checks: list[dict]) -> None:
    header = (
        f"{'row':<15} {'tool':<7} {'method':<30} {'params':>6} {'val RMS (m)':>11} {'evals':>6} {'solve (s)':>9} "
        f"{'CPU (s)':>8} {'total (s)':>9}  note"
    )
    print(header)
    print("-" * len(header))
    for row in rows:
        for entry in row["entries"]:
            note = []
            if "error" in entry:
                note.append(f"FAILED: {entry['error']}")
            elif not entry.get("converged", True):
                note.append(f"NOT CONVERGED: {entry.get('message')}")
            print(
                f"{row['row']:<15} {entry['tool']:<7} {entry['method']:<30} {entry.get('parameters', '-'):>6} "
                f"{_m(entry.get('validation_rms_m')):>11} {_calls(entry):>6} {_s(entry.get('solve_s')):>9} {_s(entry.get('solve_cpu_s')):>8} "
                f"{_s(entry.get('total_s')):>9}  {'; '.join(note)}"
            )
        print()
    print(
        "evals: FIGAROH cost-function calls in its fit (finite-difference Jacobian included); "
        "mc-pin residual + analytic Jacobian evaluations"
    )
    print(
        f"targets: mc-pin on FIGAROH's task (one fit of every identifiable parameter, --params '*') validation RMS "
        f"<= FIGAROH's better method (ties within {TIE:.1%} count), solve >= {TARGET_SPEEDUP:g}x faster than it; "
        "the defaults (level selection by leave-one-out, about 20 fits) alongside"
    )
    for check in checks:
        if "accuracy_ok" not in check:
            print(f"  {check['row']:<15} no comparison (a run failed)")
            continue
        print(
            f"  {check['row']:<15} vs FIGAROH {check['figaroh_best']:<10}: accuracy x{check['accuracy_ratio']:.3f} "
            f"{'met' if check['accuracy_ok'] else 'MISSED'}; solve {check['speedup_vs_best']:.2f}x as fast "
            f"(CPU; wall {check['speedup_wall_vs_best']:.2f}x) "
            f"{'met' if check['speedup_ok'] else 'MISSED'}" + ("" if check["mcpin_converged"] else "  (mc-pin lm did not converge)")
            + f"; defaults: solve {check['speedup_defaults_vs_best']:.2f}x as fast (CPU)"
            + (f", accuracy x{check['accuracy_ratio_defaults']:.3f}" if "accuracy_ratio_defaults" in check else "")
        )


def mcpin_revision() -> str:
    """The git commit of the tree, and whether src/ has uncommitted changes (read-only git)."""
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "src"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown revision"
    return f"commit {head.stdout.strip()}" + (" + uncommitted changes in src/" if dirty.stdout.strip() else "")


# ------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="Seed of the simulated robot, poses and noise.")
    parser.add_argument("--json", type=Path, help="Also write the table (and details) as JSON to FILE.")
    parser.add_argument("--prealign", action="store_true", help="Add mc-pin rows on Kabsch-pre-aligned measurements everywhere.")
    parser.add_argument("--repeat", type=int, default=3, help="Time each fit this many times and keep the best (default 3).")
    parser.add_argument("--keep", action="store_true", help="Keep the exchange folder (CSV, YAML, FIGAROH's logs).")
    parser.add_argument("--figaroh-version", default=FIGAROH_VERSION, help="figaroh version to install if missing.")
    args = parser.parse_args(argv)
    overall = time.perf_counter()

    from mc_pin.robots import example_robot_data_dir

    urdf = example_robot_data_dir() / "ur_description" / "urdf" / "ur10_robot.urdf"
    version = ensure_figaroh(args.figaroh_version)
    sim = simulate(args.seed, urdf)

    folder = Path(tempfile.mkdtemp(prefix="compare_figaroh_", dir=ROOT / ".bench"))
    print(f"running FIGAROH {version} ({2 * len(POSES) * 2} fits) in {VENV.relative_to(ROOT)} ...", flush=True)
    figaroh = run_figaroh(sim, urdf, folder, max(1, args.repeat))

    print("running mc-pin ...", flush=True)
    t_import = time.perf_counter()
    import mc_pin.estimation  # noqa: F401

    mcpin_import_s = time.perf_counter() - t_import
    rows = []
    for count in POSES:
        for position_only in (True, False):
            label = f"N={count} {'pos-only' if position_only else 'full pose'}"
            key = f"N{count}-{'pos' if position_only else 'pose'}"
            entries = [figaroh["runs"][f"{key}-structural"], figaroh["runs"][f"{key}-excitation"]]
            default = run_mcpin_timed(sim, count, position_only, False, max(1, args.repeat))
            entries.append(run_mcpin_timed(sim, count, position_only, False, max(1, args.repeat), fixed=True))
            entries.append(default)
            if args.prealign or "error" in default or not default.get("converged", False):
                entries.append(run_mcpin_timed(sim, count, position_only, True, max(1, args.repeat)))
            rows.append({"row": label, "poses": count, "position_only": position_only, "entries": entries})

    print()
    print(
        f"UR10, seed {args.seed}: joint placements N(0, 1 mm / 1 mrad), base {BASE_DISTANCE} m / {BASE_ANGLE} rad off, "
        f"tool offset, noise {NOISE_POS * 1e3} mm / {NOISE_ROT * 1e3} mrad; validation: RMS tool position error vs the "
        f"noise-free truth on {VALIDATION} fresh poses"
    )
    print(
        "rank of the identification Jacobian at the actual robot (all 6D joint, base and tool errors): "
        + ", ".join(f"N={n}: {r['position_only']} position-only, {r['full_pose']} full pose" for n, r in sim["ranks"].items())
    )
    checks = verdicts(rows)
    print_table(rows, checks)
    defaults = [e for row in rows for e in row["entries"] if e["tool"] == "mc-pin" and not e["prealigned"] and not e["fixed"]]
    failed = [row["row"] for row, e in zip(rows, defaults) if "error" in e or not e.get("converged", False)]
    print(
        f"mc-pin lm from the nominal model (base {BASE_DISTANCE} m / {BASE_ANGLE} rad away): "
        + (f"converged on all {len(defaults)} rows" if not failed else f"FAILED or did not converge on {', '.join(failed)}")
        + (" (Kabsch pre-aligned rows added: labelled)" if failed and not args.prealign else "")
    )
    print(f"mc-pin: {mcpin_revision()}")
    meta = figaroh["meta"]
    print(
        f"\nimports (not in the times): figaroh {meta['import_s']:.2f} s, mc-pin {mcpin_import_s:.2f} s; "
        f"FIGAROH process {meta['process_wall_s']:.1f} s; whole script {time.perf_counter() - overall:.1f} s"
    )
    if args.keep:
        print(f"exchange folder kept: {folder}")
    else:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)

    if args.json is not None:
        from mc_pin.outputs import write_json

        document = {
            "robot": "ur10 (example-robot-data)",
            "seed": args.seed,
            "settings": {
                "joint_placement_sd_m_rad": [SD_JOINT_POS, SD_JOINT_ROT],
                "base_offset_m_rad": [BASE_DISTANCE, BASE_ANGLE],
                "noise_pos_m": NOISE_POS,
                "noise_rot_rad": NOISE_ROT,
                "validation_poses": VALIDATION,
            },
            "truth": sim["truth"],
            "true_jacobian_rank": {str(n): r for n, r in sim["ranks"].items()},
            "figaroh": {**meta, "venv": str(VENV)},
            "mcpin_import_s": mcpin_import_s,
            "mcpin_revision": mcpin_revision(),
            "rows": rows,
            "targets": checks,
        }
        write_json(args.json, document)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
