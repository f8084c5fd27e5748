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

Targets (the issue, on a 2-core machine): K = 35 at most 0.7 s, K = 2240 at
most 2 s, 100,000 rows under 60 s and 1 GB.

Usage: python scripts/bench_calibrate.py [--poses 35,140,560,2240] [--large 100000] [--json FILE] [--figaroh FILE]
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

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the floor without spinning BLAS threads

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from mc_pin.robots import load_robot  # noqa: E402

TARGETS_S = {35: 0.7, 2240: 2.0, 100000: 60.0}
TARGET_LARGE_MB = 1000.0
NOISE = ["--noise-pos", "1e-4", "--noise-rot", str(np.deg2rad(0.01))]


def floor_us(repeat: int = 5, number: int = 2000) -> float:
    """One forwardKinematics + computeJointJacobians on MultiCraft (us, CPU time), the best of ``repeat`` passes."""
    mech = load_robot("multicraft")
    model, data, q = mech.model, mech.model.createData(), mech.q_home
    best = []
    for _ in range(repeat):
        start = time.process_time()
        for _ in range(number):
            pin.forwardKinematics(model, data, q)
            pin.computeJointJacobians(model, data, q)
        best.append((time.process_time() - start) / number)
    return 1e6 * min(best)


def run(*args: str) -> tuple[float, float, float]:
    """One ``mc-pin`` command in a fresh process: wall time (s), CPU time (s) and peak resident memory (MB)."""
    start = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "mc_pin.cli", *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    error = child.stderr.read().decode() if child.stderr else ""
    if child.returncode:
        sys.exit(f"mc-pin {' '.join(args)} failed ({child.returncode}):\n{error[-2000:]}")
    return seconds, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", default="35,140,560,2240", help="comma-separated pose counts")
    parser.add_argument("--large", type=int, default=0, help="also a data set of this many rows (100000 in the issue)")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--figaroh", help="JSON of scripts/compare_figaroh.py --json: print its speed-ups too")
    args = parser.parse_args(argv)
    counts = [int(k) for k in args.poses.split(",") if k] + ([args.large] if args.large else [])

    floor = floor_us()
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for count in counts:
            data, truth = work / f"d{count}.csv", work / f"t{count}.json"
            subprocess.run(
                [sys.executable, "-m", "mc_pin.cli", "simulate", "multicraft", "--out", str(data), "--truth", str(truth),
                 "--poses", str(count), "--seed", "1", *NOISE],
                check=True, stdout=subprocess.DEVNULL,
            )  # fmt: skip
            seconds, cpu, megabytes = run("calibrate", "multicraft", str(data), "--out", str(work / "c.urdf"), "--report", str(work / "r.json"))
            rows.append(
                {"poses": count, "seconds": seconds, "cpu_seconds": cpu, "peak_mb": megabytes,
                 "floors_per_pose": 1e6 * seconds / (count * floor), "cpu_floors_per_pose": 1e6 * cpu / (count * floor)}
            )  # fmt: skip
    floor_after = floor_us()

    print(f"Pinocchio floor (forwardKinematics + computeJointJacobians, MultiCraft): {floor:.2f} us before, {floor_after:.2f} us after")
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
    figures = {"floor_us": floor, "floor_after_us": floor_after, "calibrate": rows}
    if args.figaroh:
        table = json.loads(Path(args.figaroh).read_text())
        figures["figaroh"] = table
        print(figaroh_rows(table))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2), encoding="utf-8")
    return 0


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
