#!/usr/bin/env python
"""Benchmark of ``mc-pin jacobians`` on large robots: time and peak memory as ratios to Pinocchio's floor.

For each robot (default: example-robot-data's TIAGo++, ``tiago_dual``, a
mobile manipulator of 101 velocity coordinates, tool ``arm_right_tool_link``;
and the WL16-like legs of tests/models, closed by 6d loops) this runs, as a
user would,

    mc-pin jacobians ROBOT --tool TOOL --poses K --json jacobians.json

in a fresh Python process: its wall and CPU time (start-up and imports
included), its peak resident memory (the child's ``ru_maxrss``) and each
method's time per pose from its JSON.  In the same run it measures
Pinocchio's floor on the same model: the time of one ``forwardKinematics`` +
``computeJointJacobians`` call (CPU, best of 5 passes), and the peak memory of
a fresh process that only imports Pinocchio, builds the model and one data
and runs that call.  Every figure is printed next to its ratio to that floor.
The machine may be shared: CPU time is what a command costs, wall time what
other processes leave of it.

Usage: python scripts/bench_jacobians.py [--poses 3] [--json FILE] [ROBOT=TOOL ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the floor without spinning BLAS threads

from mc_pin.description import read  # noqa: E402
from mc_pin.robots import example_robot_data_dir  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_calibrate import floor_us, run  # noqa: E402  (Pinocchio's call; a fresh process: wall, CPU, peak memory)

REPO = Path(__file__).resolve().parents[1]

#: The floor process: the robot file read into a Pinocchio model (mc-pin's reader: URDF, xacro,
#: robot.yaml folders), one data and one call (argv: path).
FLOOR_CHILD = """
import sys, pinocchio as pin
from mc_pin.description import read
model = read(sys.argv[1]).model
data = model.createData()
q = pin.neutral(model)
pin.forwardKinematics(model, data, q)
pin.computeJointJacobians(model, data, q)
"""


def default_robots() -> list[tuple[str, str]]:
    """TIAGo++ (example-robot-data) and the WL16-like legs (tests/models)."""
    tiago = example_robot_data_dir() / "tiago_description" / "robots" / "tiago_dual.urdf"
    return [(str(tiago), "arm_right_tool_link"), (str(REPO / "tests" / "models" / "wl16_like"), "foot")]


def bench(path: str, tool: str, poses: int) -> dict:
    """The command's figures and the floor's, for one robot."""
    floor = floor_us(number=200, model=read(path).model)
    floor_wall, floor_cpu, floor_mb = run(path, python=("-c", FLOOR_CHILD))
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "jacobians.json"
        wall, cpu, peak = run("jacobians", path, "--tool", tool, "--poses", str(poses), "--json", str(out))
        report = json.loads(out.read_text())
    return {
        "robot": path, "tool": tool, "poses": poses, "parameters": report["parameters"],
        "floor_us": floor, "floor_process": {"seconds": floor_wall, "cpu_seconds": floor_cpu, "peak_mb": floor_mb},
        "command": {"seconds": wall, "cpu_seconds": cpu, "peak_mb": peak},
        "seconds_per_pose": report["seconds_per_pose"], "max_rel_diff": report["max_rel_diff"],
    }  # fmt: skip


def print_report(figures: dict) -> None:
    floor, process, command = figures["floor_us"], figures["floor_process"], figures["command"]
    print(f"{figures['robot']} (tool {figures['tool']}): {figures['parameters']} parameters, {figures['poses']} poses")
    print(f"  Pinocchio floor: forwardKinematics + computeJointJacobians {floor:.1f} us; its process {process['cpu_seconds']:.2f} s CPU, "
          f"{process['peak_mb']:.0f} MB peak")  # fmt: skip
    print(f"  whole command: {command['seconds']:.2f} s wall, {command['cpu_seconds']:.2f} s CPU "
          f"({command['cpu_seconds'] / process['cpu_seconds']:.1f} x the floor process), "
          f"{command['peak_mb']:.0f} MB peak ({command['peak_mb'] / process['peak_mb']:.2f} x the floor process)")  # fmt: skip
    print("  | method | ms per pose | floors per pose | max rel. diff. vs pinocchio |")
    print("  |---|---|---|---|")
    for method, seconds in figures["seconds_per_pose"].items():
        diff = figures["max_rel_diff"].get(method)
        cells = ["n/a", "n/a"] if seconds is None else [f"{1e3 * seconds:.3f}", f"{1e6 * seconds / floor:.0f}"]
        rel = "reference" if method == "pinocchio" else ("n/a" if diff is None else f"{diff:.1e}")
        print(f"  | {method} | {cells[0]} | {cells[1]} | {rel} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("robots", nargs="*", metavar="ROBOT=TOOL", help="robot file or folder and its tool frame (default: tiago_dual, wl16_like)")
    parser.add_argument("--poses", type=int, default=3)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args(argv)
    if args.poses < 1:
        parser.error("--poses must be at least 1")
    robots = [tuple(spec.rsplit("=", 1)) for spec in args.robots] or default_robots()
    if any(len(robot) != 2 for robot in robots):
        parser.error("give each robot as PATH=TOOL")
    figures = []
    for path, tool in robots:
        figures.append(bench(path, tool, args.poses))
        print_report(figures[-1])
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
