"""The paper's three noise rows through the command line: simulate, calibrate, validate.

For each row (no noise, K = 35; 0.1 mm and 0.01 deg, K = 35; 0.1 mm position
only, K = 70) and each seed this runs, in a temporary folder,

    mc-pin simulate MODEL --out data.csv --truth truth.json ...
    mc-pin calibrate MODEL data.csv --out calibrated.urdf --report report.json
    mc-pin validate MODEL calibrated.urdf --truth truth.json --json validation.json

and prints the validation figures (mean and max position error before and
after, reduction, identified count) and the wall time of ``mc-pin calibrate``.

    python scripts/calibration_rows.py [--model multicraft] [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROWS = (
    ("no noise", ["--noise-pos", "0", "--noise-rot", "0", "--poses", "35"]),
    ("0.1 mm, 0.01 deg", ["--noise-pos", "1e-4", "--noise-rot", str(np.deg2rad(0.01)), "--poses", "35"]),
    ("0.1 mm, position only", ["--noise-pos", "1e-4", "--position-only", "--poses", "70"]),
)


def mc_pin(*args: str) -> float:
    """Run one mc-pin command; its wall time (s)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mc_pin.cli", *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="multicraft")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    print("| row | K | AV(dA) mm | max(dA) mm | AV(dC) mm | max(dC) mm | reduction % | identified | calibrate wall time s |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for label, options in ROWS:
            figures = []
            for seed in range(args.seeds):
                data, truth, cal, report, check = (work / f"{n}{seed}" for n in ("d.csv", "t.json", "c.urdf", "r.json", "v.json"))
                mc_pin("simulate", args.model, "--out", str(data), "--truth", str(truth), "--seed", str(seed), *options)
                seconds = mc_pin("calibrate", args.model, str(data), "--out", str(cal), "--report", str(report))
                mc_pin("validate", args.model, str(cal), "--truth", str(truth), "--seed", str(100 + seed), "--json", str(check))
                result = json.loads(check.read_text())
                identified = len(json.loads(report.read_text())["identified"])
                errors = ("mean_error_before_m", "max_error_before_m", "mean_error_after_m", "max_error_after_m")
                figures.append([*(1e3 * result[k] for k in errors), result["reduction_percent"], identified, seconds])
            mean = np.mean(figures, axis=0)
            poses = options[options.index("--poses") + 1]
            print(
                f"| {label} | {poses} | {mean[0]:.4f} | {mean[1]:.4f} | {mean[2]:.6f} | {mean[3]:.6f} "
                f"| {mean[4]:.3f} | {mean[5]:.0f} | {mean[6]:.2f} |"
            )
    print(f"means over {args.seeds} seeds; the calibrate time includes Python start-up and imports")


if __name__ == "__main__":
    main()
