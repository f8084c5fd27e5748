"""One robot through simulate -> calibrate -> validate on several seeds, one table row per seed.

    python scripts/seed_sweep.py                                    # the planar delta, seeds 0-5
    python scripts/seed_sweep.py tests/models/robot_delta:eff:planar --seeds 0-11
    python scripts/seed_sweep.py tests/models/cassie_like:foot --seeds 0-3

Noise-free, 35 full poses, ``--tool`` only (plus ``--exact base --exact
tool`` on a planar model, whose tool cannot leave its plane).  Prints a
Markdown table: seed, poses redrawn by ``simulate`` (unreachable, another
branch, near a singularity of the closures), the calibration's RMS fit or the
one-line refusal, ``validate``'s reduction % on 20 fresh poses and, below 6
degrees of freedom, the reduction measured from the actual robot's best reach.
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
from pathlib import Path

from loop_robots import run  # the same mc-pin runner: (succeeded, stdout or the error line)


def seed_row(folder: str, tool: str, planar: bool, seed: int, work: Path) -> dict:
    """One seed through the pipeline: its table cells."""
    data, truth, calibrated, figures = (
        work / f"{name}{seed}{suffix}" for name, suffix in [("s", ".csv"), ("t", ".json"), ("c", ".urdf"), ("v", ".json")]
    )
    exact = ["--exact", "base", "--exact", "tool"] if planar else []
    ok, text = run("simulate", folder, "--tool", tool, "--out", str(data), "--truth", str(truth), "--poses", "35", "--seed", str(seed), *exact)
    if not ok:
        return {"seed": seed, "fit": f"simulate: {text}"}
    redrawn = re.search(r"(\d+) redrawn", text)
    out = {"seed": seed, "redrawn": redrawn.group(1) if redrawn else "-"}
    ok, text = run("calibrate", folder, str(data), "--tool", tool, "--out", str(calibrated))
    if not ok:
        return out | {"fit": f"refused: {text[:90]}"}
    fit = re.search(r"calibrated ([\d.e+-]+) mm", " ".join(text.split()))
    out["fit"] = f"{fit.group(1)} mm RMS" if fit else "converged"
    ok, text = run("validate", folder, str(calibrated), "--tool", tool, "--truth", str(truth), "--json", str(figures))
    if not ok:
        return out | {"reduction": f"validate: {text}"}
    result = json.loads(figures.read_text())
    reach = result.get("reduction_from_reach_percent")
    return out | {"reduction": f"{result['reduction_percent']:.3f}", "from_reach": "-" if reach is None else f"{reach:.3f}"}


def seeds(text: str) -> list[int]:
    """``0-5`` or ``1,3,7``."""
    if "-" in text:
        low, high = text.split("-")
        return list(range(int(low), int(high) + 1))
    return [int(part) for part in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default="tests/models/robot_delta:eff:planar", help="FOLDER:TOOL[:planar]")
    parser.add_argument("--seeds", type=seeds, default=seeds("0-5"), help="0-5 or 1,3,7")
    options = parser.parse_args()
    folder, tool, *flags = options.model.split(":")
    print(f"{Path(folder).name}, tool {tool}: 35 noise-free poses per seed")
    print("| seed | redrawn | calibrated fit | reduction % | reduction from the best reach % |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work:
        for seed in options.seeds:
            row = seed_row(folder, tool, "planar" in flags, seed, Path(work))
            cells = [row["seed"], row.get("redrawn", "-"), row.get("fit", "-"), row.get("reduction", "-"), row.get("from_reach", "-")]
            print("| " + " | ".join(map(str, cells)) + " |", flush=True)


if __name__ == "__main__":
    main()
