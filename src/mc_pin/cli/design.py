"""``mc-pin sensitivity`` and ``mc-pin plan``: experiment design, which parameters matter and which poses to measure."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from .app import (
    MAX_COUNT,
    MAX_JOBS,
    JsonOpt,
    ModelArg,
    ToolOpt,
    choice,
    chosen_parameters,
    command,
    console,
    declare,
    joint_ranges,
    load_model,
    model_path,
    parse_ranges,
    pose_space,
    save_json,
    show_progress,
)


@command("sensitivity")
def sensitivity_command(
    model: str = ModelArg,
    tool: str | None = ToolOpt,
    poses: int = typer.Option(50, "--poses", min=1, max=MAX_COUNT, help="Workspace poses to average over."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1),
    top: int = typer.Option(30, "--top", min=1, help="Rows to print."),
    plot: Path | None = typer.Option(None, "--plot", help="Bar plot (PNG)."),
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing."),
    json: Path | None = JsonOpt,
) -> None:
    """Rank every parameter by its effect on the tool position (RMS |J column| x tolerance)."""
    from ..plots import sensitivity_plot
    from ..sensitivity import sensitivity

    declare([model_path(model)], ("--plot", plot, "plot"), ("--json", json, "json"))
    mech = load_model(model, tool)
    ranking = sensitivity(chosen_parameters(mech, None), poses, seed, parse_ranges(ranges))
    table = Table(title=f"sensitivity over {poses} poses (tolerances 0.1 mm, 0.1 deg)")
    for column in ("rank", "parameter", "group", "RMS position error (mm)"):
        table.add_column(column)
    for k, row in enumerate(ranking.rows()[:top], start=1):
        table.add_row(str(k), row["parameter"], row["group"], f"{1e3 * row['rms_position_m']:.4f}")
    console.print(table)
    critical = ranking.top(10, "a_f")
    if critical:
        console.print(f"{len(critical)} critical a_f: " + ", ".join(critical))
    else:
        console.print("no critical a_f: this model has no a_f parameters (the loops' fixed placements)")
    if plot is not None:
        sensitivity_plot(ranking.names, ranking.values, plot)
    save_json(json, {"model": mech.source, "poses": poses, "ranking": ranking.rows(), "critical_a_f": ranking.top(10, "a_f")})


@command("plan")
def plan_command(
    model: str = ModelArg,
    poses: int = typer.Option(..., "--poses", min=1, max=MAX_COUNT, help="Poses to choose."),
    candidates: int = typer.Option(300, "--candidates", min=1, max=MAX_COUNT, help="Random candidate poses."),
    criterion: str = typer.Option("O1", "--criterion", callback=choice("O1", "O3", "D"), help="O1, O3 or D."),
    position_only: bool = typer.Option(False, "--position-only", help="Plan for position-only measurements."),
    out: Path | None = typer.Option(None, "--out", help="POSES.csv: arm joints and commanded actuators."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1),
    tool: str | None = ToolOpt,
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing."),
    jobs: int = typer.Option(1, "--jobs", min=1, max=MAX_JOBS, help="Candidates' Jacobians computed in parallel (joblib)."),
    json: Path | None = JsonOpt,
) -> None:
    """Choose calibration poses: greedy then DETMAX exchange on an observability criterion."""
    import numpy as np

    from ..outputs import write_text
    from ..planning import plan, poses_csv, random_observability

    declare([model_path(model)], ("--out", out, "csv"), ("--json", json, "json"))
    mech = load_model(model, tool)
    params = chosen_parameters(mech, None)
    space = pose_space(mech, ranges)
    rng = np.random.default_rng(seed)
    with show_progress("choosing poses", poses) as bar:
        result = plan(params, space, poses, candidates, criterion, rng, position_only, progress=bar.count, jobs=jobs)
    random = random_observability(result, space, np.random.default_rng(seed + 1))
    table = Table(title=f"{poses} poses of {candidates} candidates, criterion {criterion}")
    for column in ("pose set", *result.observability):
        table.add_column(column)
    table.add_row("planned", *(f"{v:.3g}" for v in result.observability.values()))
    table.add_row("random", *(f"{v:.3g}" for v in random.values()))
    console.print(table)
    if out is not None:
        write_text(out, poses_csv(result, space), [mech.source])
    save_json(json, {"criterion": criterion, "poses": poses, "planned": result.observability, "random": random})
