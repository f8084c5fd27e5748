"""Loop robots written by others through the whole command line, one table row per model.

    python scripts/loop_robots.py                       # the folders of tests/models and the 5-bar MJCF
    python scripts/loop_robots.py path/to/folder:TOOL[:planar] ...

For each model, with ``--tool`` only (plus ``--exact base --exact tool`` on a
planar one, whose tool cannot leave its plane): ``mc-pin info``,
``mc-pin jacobians`` (max relative difference of autodiff to pinocchio),
``mc-pin simulate`` (35 full poses, noise-free), ``mc-pin calibrate`` (lm) and
``mc-pin validate`` (the section 5.2 test on 20 fresh poses).  A model that a
step refuses gets that step's one-line error in the table.  Prints a Markdown
table: loads, closures, mobility, actuators, independent or constrained,
Jacobian agreement, reduction %, seconds; below 6 degrees of freedom also how
far the program poses are out of the actual robot's reach and the reduction
measured from its best reach (``mc-pin validate``'s second line).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MC_PIN = [str(Path(sys.executable).parent / "mc-pin")]

#: The tool frames of the loop robots in tests/models (Gepetto's folders, their README; MuJoCo files), and which are planar.
DEFAULT = [
    "tests/models/5bar_linkage:effector:planar",
    "tests/models/5bar_linkage.xml:effector:planar",
    "tests/models/robot_delta:eff:planar",
    "tests/models/cassie_like:foot",
    "tests/models/digit_like_2legs_6D:foot",
    "tests/models/disney_robot:right_foot",
    "tests/models/wl16_like:foot",
    "tests/models/kangaroo_like_2legs:foot_right",
    "tests/models/robot_simple:effecteur:planar",
    "tests/models/custom_1:bout_pied",
    "tests/models/cassie_menagerie.xml:left-foot",
]


def run(*args: str) -> tuple[bool, str]:
    """Run mc-pin; (succeeded, the last error line or stdout)."""
    done = subprocess.run([*MC_PIN, *args], capture_output=True, text=True, cwd=REPO)
    if done.returncode == 0:
        return True, done.stdout
    lines = [line for line in done.stderr.splitlines() if line.startswith("mc-pin: error:")]
    return False, (lines[-1] if lines else done.stderr.strip().splitlines()[-1])[len("mc-pin: error: ") :]


def row(spec: str, work: Path) -> dict:
    folder, tool, *flags = spec.split(":")
    name = Path(folder).name
    out = {"model": name, "tool": tool}
    start = time.perf_counter()
    steps = Path(tempfile.mkdtemp(prefix=f"{name}_", dir=work))  # one folder per row: a model may be run twice
    ok, text = run("info", folder, "--tool", tool, "--json", str(steps / "info.json"))
    if not ok:
        return out | {"loads": f"no: {text}", "seconds": time.perf_counter() - start}
    info = json.loads((steps / "info.json").read_text())
    out |= {
        "loads": "yes",
        "closures": len(info["closures"]),
        "mobility": info["mobility"],
        "actuators": len(info["actuated_joints"]),
        "arm": "independent" if info["independent_arm_joints"] else "constrained",
    }
    ok, text = run("jacobians", folder, "--tool", tool, "--poses", "2", "--json", str(steps / "jac.json"))
    if ok:
        jac = json.loads((steps / "jac.json").read_text())
        out["jacobian"] = jac["max_rel_diff"]["autodiff"]
    else:
        out["jacobian"] = f"refused: {text}"
    exact = ["--exact", "base", "--exact", "tool"] if "planar" in flags else []
    data, truth, cal = steps / "data.csv", steps / "truth.json", steps / "cal.urdf"
    for command in (
        ["simulate", folder, "--tool", tool, "--out", str(data), "--truth", str(truth), "--poses", "35", *exact],
        ["calibrate", folder, str(data), "--tool", tool, "--out", str(cal)],
        ["validate", folder, str(cal), "--tool", tool, "--truth", str(truth), "--json", str(steps / "validation.json")],
    ):
        ok, text = run(*command)
        if not ok:
            out["reduction"] = f"{command[0]} refused: {text}"
            break
    else:
        figures = json.loads((steps / "validation.json").read_text())
        left_out = len(figures.get("refused_by_calibrated", []))
        out["reduction"] = figures["reduction_percent"]
        if left_out:
            out["reduction"] = f"{figures['reduction_percent']:.3f} ({left_out} of {left_out + figures['poses']} test poses left out)"
        out["from_reach"] = figures.get("reduction_from_reach_percent")
        out["out_of_reach"] = None if "mean_out_of_reach_m" not in figures else 1e3 * figures["mean_out_of_reach_m"]
    return out | {"seconds": time.perf_counter() - start}


def cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e-2 else f"{value:.3f}"
    return str(value).replace("|", "/")


def main(specs: list[str]) -> None:
    columns = ["model", "tool", "loads", "closures", "mobility", "actuators", "arm", "jacobian", "reduction", "out_of_reach", "from_reach", "seconds"]
    print(
        "| model | tool | loads | closures | mobility | actuators | arm joints | Jacobian: autodiff vs pinocchio | reduction % "
        "| out of reach (mm, mean) | reduction from the best reach % | seconds |"
    )
    print("|" + "---|" * len(columns))
    with tempfile.TemporaryDirectory() as folder:
        for spec in specs:
            result = row(spec, Path(folder))
            print("| " + " | ".join(cell(result.get(c)) for c in columns) + " |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or DEFAULT)
