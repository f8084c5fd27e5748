"""Robot files written by others, unchanged: simulate -> calibrate -> validate with ``--tool`` only.

One row per robot of example-robot-data (the installed files, not copies),
FIGAROH's UR10e (tests/models/ur10e_on_support.urdf, tools tool0 and
wrist_3_link) and tests/models/mimic_arm.urdf (a ``<mimic>`` joint on the
tool's path; it counts among the joints that matter): does it load, how many joints matter and how many are ignored,
how many parameters calibrate identifies, the reduction of the section 5.2
test (noise-free simulation), and the seconds each command takes (in-process,
after imports).

    python scripts/robot_files.py [--poses 35] [--only NAME]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

from mc_pin.cli import main
from mc_pin.robots import example_robot_data_dir

#: (label, file under example-robot-data's robots folder, tool frame).
ROBOTS = [
    ("tiago", "tiago_description/robots/tiago.urdf", "wrist_ft_tool_link"),
    ("tiago_pro", "tiago_pro_description/robots/tiago_pro.urdf", "arm_right_tool_link"),
    ("pr2", "pr2_description/urdf/pr2.urdf", "r_gripper_palm_link"),
    ("kinova", "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    ("talos", "talos_data/robots/talos_full_v2.urdf", "wrist_left_ft_tool_link"),
    ("so101", "so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
    ("z1", "z1_description/urdf/z1.urdf", "gripperStator"),
    ("baxter", "baxter_description/urdf/baxter.urdf", "right_gripper"),
    ("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0"),
    ("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0"),
    ("panda", "panda_description/urdf/panda.urdf", "panda_link8"),
    ("xarm7", "xarm_description/urdf/xarm7.urdf", "link_eef"),
]


def command(argv: list[str]) -> tuple[float, str | None]:
    """Run ``mc-pin argv`` in-process: (seconds, the error line or None)."""
    err = io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            main(argv)
            code = 0
        except SystemExit as exit_info:
            code = 0 if exit_info.code is None else int(exit_info.code)
    seconds = time.perf_counter() - start
    return seconds, (err.getvalue().strip().splitlines() or [f"exit status {code}"])[-1] if code else None


def row(label: str, path: Path, tool: str, poses: int, folder: Path) -> dict:
    """Load, simulate, calibrate and validate one robot file."""
    names = ("info.json", "data.csv", "truth.json", "cal.urdf", "report.json", "v.json")
    files = {name: folder / f"{label.split()[0]}_{tool}_{name}" for name in names}
    result: dict = {"robot": label, "tool": tool}
    steps = [
        ("info", ["info", str(path), "--tool", tool, "--json", str(files["info.json"])]),
        (
            "simulate",
            ["simulate", str(path), "--tool", tool, "--out", str(files["data.csv"]), "--truth", str(files["truth.json"]), "--poses", str(poses)],
        ),
        (
            "calibrate",
            ["calibrate", str(path), str(files["data.csv"]), "--tool", tool, "--out", str(files["cal.urdf"]), "--report", str(files["report.json"])],
        ),
        (
            "validate",
            ["validate", str(path), str(files["cal.urdf"]), "--tool", tool, "--truth", str(files["truth.json"]), "--json", str(files["v.json"])],
        ),
    ]
    for name, argv in steps:
        seconds, error = command(argv)
        result[f"{name}_s"] = seconds
        if error:
            result["error"] = f"{name}: {error}"
            break
    if files["info.json"].is_file():
        info = json.loads(files["info.json"].read_text())
        arm = {a["name"] for a in info["arm_joints"]}
        actuated_only = [j for j in info["actuated_joints"] if j["name"] not in arm]
        # Mimic joints that matter follow their leaders: they count as joints that matter.
        result["matter"] = len(arm) + len(info["passive_joints"]) + len(actuated_only) + len(info.get("mimic_joints", []))
        result["ignored"] = len(info["ignored_joints"])
    if files["report.json"].is_file():
        result["identified"] = len(json.loads(files["report.json"].read_text())["estimates"])
    if files["v.json"].is_file():
        result["reduction"] = json.loads(files["v.json"].read_text())["reduction_percent"]
    return result


def markdown(rows: list[dict]) -> str:
    header = "| robot (tool) | loads | joints that matter / ignored | identified | reduction % | info s | simulate s | calibrate s | validate s |"
    lines = [header, "|" + "---|" * 9]
    for r in rows:
        cells = [
            f"{r['robot']} ({r['tool']})",
            "yes" if "matter" in r else "no",
            f"{r['matter']} / {r['ignored']}" if "matter" in r else "-",
            str(r.get("identified", "-")),
            f"{r['reduction']:.4f}" if "reduction" in r else "-",
            *(f"{r[k]:.2f}" if k in r else "-" for k in ("info_s", "simulate_s", "calibrate_s", "validate_s")),
        ]
        lines.append("| " + " | ".join(cells) + " |")
        if "error" in r:
            lines.append(f"|  | {r['error']} |" + " |" * 7)
    return "\n".join(lines)


def main_script() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=35)
    parser.add_argument("--only", action="append", help="Run only these robots (labels).")
    args = parser.parse_args()
    robots = [(label, example_robot_data_dir() / relative, tool) for label, relative, tool in ROBOTS]
    ur10e = Path(__file__).resolve().parents[1] / "tests" / "models" / "ur10e_on_support.urdf"
    robots += [("ur10e (FIGAROH)", ur10e, "tool0"), ("ur10e (FIGAROH)", ur10e, "wrist_3_link")]
    robots += [("mimic_arm (tests/models)", ur10e.parent / "mimic_arm.urdf", "tool")]
    if args.only:
        robots = [r for r in robots if r[0] in args.only]
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for label, path, tool in robots:
            rows.append(row(label, path, tool, args.poses, Path(folder)))
            print(f"{label}: done", file=sys.stderr)
    print(markdown(rows))


if __name__ == "__main__":
    main_script()
