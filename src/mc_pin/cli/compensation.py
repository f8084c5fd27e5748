"""``mc-pin compensate``: the calibrated controller's actuator commands for target poses (the paper's step 3)."""

from __future__ import annotations

from pathlib import Path

import typer

from .app import JsonOpt, ToolOpt, command, console, declare, load_model, model_path, save_json


@command()
def compensate(
    calibrated: str = typer.Argument(..., help="Calibrated robot file (from mc-pin calibrate), or a name."),
    targets: Path = typer.Argument(..., help="CSV: pose, then x,y,z[,qw,qx,qy,qz] (world, m) or one column per arm joint."),
    out: Path = typer.Option(..., "--out", help="Commands CSV to write: pose, one column per actuator, ik_residual."),
    tool: str | None = ToolOpt,
    data: Path | None = typer.Option(
        None,
        "--data",
        help="The calibration CSV: each target starts from its nearest pose (the data's working mode); commands outside its readings are flagged.",
    ),
    json: Path | None = JsonOpt,
) -> None:
    """Actuator commands of the calibrated controller for target tool poses or arm joints (the paper's step 3)."""
    from ..compensation import compensate_file

    declare([model_path(calibrated), targets, *([data] if data is not None else [])], ("--out", out, "csv"), ("--json", json, "json"))
    mech = load_model(calibrated, tool)
    measurements = None
    if data is not None:
        from ..measurements import read

        measurements = read(data, [j.name for j in mech.actuated], ignored=mech.unread_columns)
    inputs = [model_path(calibrated), mech.source, *([data] if data is not None else [])]
    summary = compensate_file(mech, targets, out, inputs=inputs, data=measurements)
    console.print(
        f"{out}: {summary['poses']} commands for {summary['target_kind']}, "
        f"max f^-1 residual {summary['max_ik_residual']:.3g}"
    )
    if summary["unreached_poses"]:
        shown = ", ".join(summary["unreached_poses"][:5]) + (" ..." if len(summary["unreached_poses"]) > 5 else "")
        console.print(f"[yellow]{len(summary['unreached_poses'])} targets not reached exactly (see ik_residual): {shown}[/yellow]")
    if summary["outside_covered_range"]:
        outside = summary["outside_covered_range"]
        shown = ", ".join(outside[:5]) + (" ..." if len(outside) > 5 else "")
        console.print(
            f"[yellow]warning: {len(outside)} commands leave the range of {summary['covered_range']['source']} "
            f"(another working mode, or beyond what the calibration covered): {shown}"
            + ("" if data is not None else "; --data CALIBRATION.csv starts each target from its nearest calibration pose")
            + "[/yellow]"
        )
    save_json(json, summary)
