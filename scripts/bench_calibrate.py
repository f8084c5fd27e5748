#!/usr/bin/env python
"""Benchmark of ``mc-pin calibrate`` on MultiCraft: whole-command times, peak memory, Pinocchio floor.

For each pose count K (default 35, 140, 560, 2240; ``--large`` adds one big
data set, 100,000 rows) this simulates a data set (0.1 mm, 0.01 deg noise,
not timed), then runs, as a user would,

    mc-pin calibrate multicraft data.csv --out calibrated.urdf --report report.json

in a fresh Python process and reports its wall time and CPU time (user +
system; start-up and imports included) and its peak resident memory (the
child's ``ru_maxrss``).  The machine may be shared: the CPU time is what the
command costs, the wall time what other processes leave of it; both are also
printed as ratios to Pinocchio's floor measured in the same run (one
``forwardKinematics`` + ``computeJointJacobians`` call on the same model, CPU
time), as "floors per pose" (time / (K x floor)).  ``--figaroh FILE`` adds the speed-up rows of a JSON
written by ``scripts/compare_figaroh.py --json FILE``.

The start, apart: ``mc-pin --help`` and ``mc-pin info multicraft`` (wall and
CPU), the import floor of any calibration (a fresh ``python -c "import numpy,
pinocchio, scipy.optimize"``: what the fit cannot start without), and the
packages the K = 35 command's imports spend their time in (``python -X
importtime``, self times summed by top-level package).

Every command runs with Python's bytecode cache on (``PYTHONDONTWRITEBYTECODE``
removed from the children's environment, a first run writing it), as after
any first run of an installed mc-pin: without it each run compiles mc-pin's
sources again (0.1-0.2 s of CPU that no user pays).  ``--repeat N`` runs each
command N times and keeps the run of least CPU time (a shared machine's other
jobs only ever add to it).

Targets (the issue, on a 2-core machine): K = 35 at most 0.7 s, K = 2240 at
most 2 s, 100,000 rows under 60 s and 1 GB; ``--help`` and ``info`` well under
half a second of imports.

Usage: python scripts/bench_calibrate.py [--poses 35,140,560,2240] [--large 100000] [--repeat N] [--no-start] [--json FILE] [--figaroh FILE]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the floor without spinning BLAS threads

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from mc_pin.robots import load_robot  # noqa: E402

TARGETS_S = {35: 0.7, 2240: 2.0, 100000: 60.0}
TARGET_LARGE_MB = 1000.0
NOISE = ["--noise-pos", "1e-4", "--noise-rot", str(np.deg2rad(0.01))]
#: The children's environment: bytecode cached, as an installed mc-pin runs after its first start.
CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
#: What a calibration cannot start without (its fit is scipy.optimize.least_squares on Pinocchio).
IMPORT_FLOOR = "import numpy, pinocchio, scipy.optimize"


def floor_us(repeat: int = 5, number: int = 2000, model: pin.Model | None = None) -> float:
    """One forwardKinematics + computeJointJacobians on MultiCraft at home, or on ``model`` at its neutral
    configuration (us, CPU time), the best of ``repeat`` passes."""
    if model is None:
        mech = load_robot("multicraft")
        model, q = mech.model, mech.q_home
    else:
        q = pin.neutral(model)
    data = model.createData()
    best = []
    for _ in range(repeat):
        start = time.process_time()
        for _ in range(number):
            pin.forwardKinematics(model, data, q)
            pin.computeJointJacobians(model, data, q)
        best.append((time.process_time() - start) / number)
    return 1e6 * min(best)


def run(*args: str, repeat: int = 1, python: tuple[str, ...] = ("-m", "mc_pin.cli")) -> tuple[float, float, float]:
    """One ``mc-pin`` command (or, with ``python``, any Python arguments) in a fresh process, ``repeat`` times:
    wall time (s), CPU time (s) and peak resident memory (MB) of the run of least CPU time."""
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        child = subprocess.Popen([sys.executable, *python, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=CHILD_ENV)
        _, status, usage = os.wait4(child.pid, 0)
        seconds = time.perf_counter() - start
        child.returncode = os.waitstatus_to_exitcode(status)
        error = child.stderr.read().decode() if child.stderr else ""
        if child.returncode:
            sys.exit(f"{' '.join([*python, *args])} failed ({child.returncode}):\n{error[-2000:]}")
        runs.append((seconds, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0))
    return min(runs, key=lambda r: r[1])


def import_profile(args: list[str], top: int = 8) -> list[tuple[str, float]]:
    """``python -X importtime -m mc_pin.cli ARGS``: (top-level package, ms of import self time) for the ``top`` largest."""
    child = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "mc_pin.cli", *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=CHILD_ENV
    )
    spent: collections.Counter = collections.Counter()
    for line in child.stderr.splitlines():
        found = re.match(r"import time:\s+(\d+) \|\s+\d+ \|\s*([\w.]+)", line)
        if found:
            spent[found[2].split(".")[0]] += int(found[1]) / 1000.0
    return [("(all imports)", sum(spent.values())), *spent.most_common(top)]


def start_rows(repeat: int) -> list[dict]:
    """``mc-pin --help``, ``mc-pin info multicraft`` and the import floor: wall and CPU seconds."""
    rows = []
    for label, args, python in (
        ("mc-pin --help", ["--help"], ("-m", "mc_pin.cli")),
        ("mc-pin info multicraft", ["info", "multicraft"], ("-m", "mc_pin.cli")),
        (f'python -c "{IMPORT_FLOOR}"', [], ("-c", IMPORT_FLOOR)),
    ):
        seconds, cpu, _ = run(*args, repeat=repeat, python=python)
        rows.append({"command": label, "seconds": seconds, "cpu_seconds": cpu})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", default="35,140,560,2240", help="comma-separated pose counts")
    parser.add_argument("--large", type=int, default=0, help="also a data set of this many rows (100000 in the issue)")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each command; the one of least CPU time is kept")
    parser.add_argument("--no-start", action="store_true", help="leave out the --help / info / import-floor rows and the import profile")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--figaroh", help="JSON of scripts/compare_figaroh.py --json: print its speed-ups too")
    args = parser.parse_args(argv)
    counts = [int(k) for k in args.poses.split(",") if k] + ([args.large] if args.large else [])
    if args.repeat < 1 or not counts:
        parser.error("--repeat must be at least 1 and --poses name a pose count")

    floor = floor_us()
    rows, profile = calibrate_rows(counts, floor, args.repeat, profile=not args.no_start)
    starts = [] if args.no_start else start_rows(args.repeat)
    floor_after = floor_us()
    print(f"Pinocchio floor (forwardKinematics + computeJointJacobians, MultiCraft): {floor:.2f} us before, {floor_after:.2f} us after")
    print_rows(rows, starts, profile, args.repeat)
    figures = {"floor_us": floor, "floor_after_us": floor_after, "calibrate": rows, "start": starts, "import_profile_ms": dict(profile)}
    if args.figaroh:
        table = json.loads(Path(args.figaroh).read_text())
        figures["figaroh"] = table
        print(figaroh_rows(table))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2), encoding="utf-8")
    return 0


def calibrate_rows(counts: list[int], floor: float, repeat: int, profile: bool) -> tuple[list[dict], list[tuple[str, float]]]:
    """Per pose count, a simulated data set (not timed) and the calibrate command's figures; the smallest
    count's import profile (when ``profile``)."""
    rows, imports = [], []
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for count in counts:
            data, truth = work / f"d{count}.csv", work / f"t{count}.json"
            subprocess.run(
                [sys.executable, "-m", "mc_pin.cli", "simulate", "multicraft", "--out", str(data), "--truth", str(truth),
                 "--poses", str(count), "--seed", "1", *NOISE],
                check=True, stdout=subprocess.DEVNULL, env=CHILD_ENV,
            )  # fmt: skip
            command = ["calibrate", "multicraft", str(data), "--out", str(work / "c.urdf"), "--report", str(work / "r.json")]
            seconds, cpu, megabytes = run(*command, repeat=repeat)
            if count == min(counts) and profile:
                imports = import_profile(command)
            rows.append(
                {"poses": count, "seconds": seconds, "cpu_seconds": cpu, "peak_mb": megabytes,
                 "floors_per_pose": 1e6 * seconds / (count * floor), "cpu_floors_per_pose": 1e6 * cpu / (count * floor)}
            )  # fmt: skip
    return rows, imports


def print_rows(rows: list[dict], starts: list[dict], profile: list[tuple[str, float]], repeat: int) -> None:
    """The calibrate table with its targets, the start rows and the import profile."""
    print("| K | calibrate wall s | CPU s | wall floors per pose | CPU floors per pose | peak MB | target (wall) |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        target = TARGETS_S.get(row["poses"])
        verdict = ""
        if target is not None:
            ok = row["seconds"] <= target and (row["poses"] < 100000 or row["peak_mb"] < TARGET_LARGE_MB)
            verdict = f"<= {target:g} s{' and < 1 GB' if row['poses'] >= 100000 else ''}: {'ok' if ok else 'MISSED'}"
        print(
            f"| {row['poses']} | {row['seconds']:.2f} | {row['cpu_seconds']:.2f} | {row['floors_per_pose']:.0f} | "
            f"{row['cpu_floors_per_pose']:.0f} | {row['peak_mb']:.0f} | {verdict} |"
        )
    if starts:
        print(f"| start (best of {repeat}) | wall s | CPU s |\n|---|---|---|")
        for row in starts:
            print(f"| {row['command']} | {row['seconds']:.2f} | {row['cpu_seconds']:.2f} |")
    if profile:
        print(
            "imports of the first calibrate (python -X importtime, self ms by top-level package): " + ", ".join(f"{n} {ms:.0f}" for n, ms in profile)
        )


def figaroh_rows(table: dict) -> str:
    """The accuracy and speed-up lines of a compare_figaroh.py JSON (its ``targets``)."""
    lines = ["FIGAROH comparison (scripts/compare_figaroh.py, one run): mc-pin's solve against FIGAROH's better method"]
    for row in table.get("targets", []):
        lines.append(
            f"  {row['row']:16s} vs {row['figaroh_best']:10s}: validation RMS x{row['accuracy_ratio']:.4f}, "
            f"solve {row['speedup_vs_best']:.2f}x as fast"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
