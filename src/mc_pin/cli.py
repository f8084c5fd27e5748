"""The ``mc-pin`` command line.

Every command takes MODEL first: a robot file or folder, or a name
(``multicraft``, ``multicraft6``, ``ur5``, ``ur10``, ``panda``...).  Where MODEL
is the only positional argument it may be left out and means the bundled
MultiCraft.  A user's mistake ends as one line on stderr,
``mc-pin: error: <where>: <what> (<hint>)``, and exit status 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from .exceptions import McPinError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Kinematic calibration of parallel, parallel-serial and serial manipulators.",
)
console = Console()


@app.callback()
def _root() -> None:
    """Kinematic calibration of parallel, parallel-serial and serial manipulators."""

ModelArg = typer.Argument("multicraft", help="Robot file or folder, or a name: multicraft, multicraft6, ur5, ur10, panda.")
ToolOpt = typer.Option(None, "--tool", help="Tool frame (default: the robot's tool, 'tool' for files).")
JsonOpt = typer.Option(None, "--json", help="Write the figures to this JSON file.")


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app, turning project errors into one line and exit status 2.

    Usage errors already exit with status 2 (the CLI library's convention).
    """
    try:
        app(args=argv, prog_name="mc-pin")
    except McPinError as error:
        print(f"mc-pin: error: {error}", file=sys.stderr)
        sys.exit(2)


def _load(model: str, tool: str | None):
    from .robots import load_robot

    return load_robot(model, tool)


def _write_json(path: Path | None, data: dict, inputs: list = ()) -> None:
    if path is not None:
        from .outputs import write_json

        write_json(path, data, inputs)
        console.print(f"wrote {path}")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


@app.command()
def info(model: str = ModelArg, tool: Optional[str] = ToolOpt, json: Optional[Path] = JsonOpt) -> None:
    """Joints by class with ranges, closures, mobility and actuator ranges."""
    mech = _load(model, tool)
    summary = mech.describe()
    summary["actuator_ranges_over_arm_limits"] = _actuator_ranges(mech)
    console.print(f"[bold]{summary['source']}[/bold]  tool frame: {summary['tool']}")
    console.print(
        f"mobility {summary['mobility']}, {len(mech.actuated)} actuators, "
        + ("arm joints are independent coordinates" if mech.independent else "arm joints are constrained by the loops")
    )
    for kind in ("arm_joints", "actuated_joints", "passive_joints"):
        table = Table(title=kind.replace("_", " "))
        table.add_column("joint")
        table.add_column("lower")
        table.add_column("upper")
        if kind == "actuated_joints":
            table.add_column("min over arm limits")
            table.add_column("max over arm limits")
        for row in summary[kind]:
            cells = [row["name"], _fmt(row["lower"]), _fmt(row["upper"])]
            if kind == "actuated_joints":
                reach = summary["actuator_ranges_over_arm_limits"].get(row["name"])
                cells += [_fmt(reach[0]), _fmt(reach[1])] if reach else ["-", "-"]
            table.add_row(*cells)
        console.print(table)
    if summary["closures"]:
        table = Table(title="loop closures")
        for column in ("name", "type", "frame1", "frame2"):
            table.add_column(column)
        for row in summary["closures"]:
            table.add_row(row["name"], row["type"], row["frame1"], row["frame2"])
        console.print(table)
    _write_json(json, summary)


def _actuator_ranges(mech, samples: int = 400, seed: int = 0) -> dict[str, list[float]]:
    """Actuator ranges reached by g^-1 at random arm poses within the arm limits."""
    if not mech.independent or not mech.closures:
        return {}
    ranges = mech.arm_ranges()
    if not np.all(np.isfinite(ranges)):
        return {}
    rng = np.random.default_rng(seed)
    poses = rng.uniform(ranges[:, 0], ranges[:, 1], size=(samples, mech.n_arm))
    result = mech.actuators_from_joints(poses, on_error="skip")
    if not len(result.values):
        return {}
    return {
        joint.name: [float(result.values[:, k].min()), float(result.values[:, k].max())]
        for k, joint in enumerate(mech.actuated)
    }


if __name__ == "__main__":  # pragma: no cover
    main()
