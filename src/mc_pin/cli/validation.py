"""``mc-pin validate``, ``mc-pin crossval`` and ``mc-pin report``: a calibration checked on poses it was not fitted to, and its page."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from .app import (
    MAX_COUNT,
    FoldsOpt,
    JsonOpt,
    SdPosOpt,
    SdRotOpt,
    ToolOpt,
    chosen_parameters,
    command,
    console,
    declare,
    joint_ranges,
    load_model,
    model_path,
    parse_ranges,
    save_html,
    save_json,
    show_progress,
)


@command()
def validate(
    model: str = typer.Argument(..., help="Nominal robot file or folder, or a name."),
    calibrated: Path = typer.Argument(..., help="Calibrated URDF."),
    truth: Path | None = typer.Option(None, "--truth", help="TRUTH.json from mc-pin simulate (the paper's test)."),
    data: Path | None = typer.Option(None, "--data", help="Held-out measurement CSV (validation on measured data)."),
    training: Path | None = typer.Option(None, "--training", help="The calibration CSV, to flag held-out poses outside its joint ranges."),
    poses: int = typer.Option(20, "--poses", min=1, max=MAX_COUNT),
    seed: int = typer.Option(1, "--seed", min=0, max=2**63 - 1),
    tool: str | None = ToolOpt,
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing."),
    json: Path | None = JsonOpt,
    html: Path | None = typer.Option(None, "--html", help="With --data: write the validation report as one self-contained HTML page."),
) -> None:
    """Held-out measured data (--data) or the paper's test on fresh simulated poses (--truth)."""
    import numpy as np

    from ..exceptions import ParameterError

    if (truth is None) == (data is None):
        raise ParameterError("validate", "give exactly one of --truth (simulated) and --data (measured held-out poses)")
    if data is not None:
        _validate_data(model, calibrated, data, training, tool, json, html)
        return
    if html is not None:
        raise ParameterError("validate --html", "the page is drawn from measured held-out poses", "use it with --data")
    from ..pipeline import program_draws
    from ..robots import load_calibrated
    from ..simulation import read_truth
    from ..validation import validate as run

    declare([model_path(model), calibrated, truth], ("--json", json, "json"))
    mech = load_model(model, tool)
    # The calibrated and the actual robot assembled on the nominal's branch.
    cal = load_calibrated(calibrated, mech)
    actual, _ = read_truth(truth, mech.tool_name, q_guess=mech.q_home)
    drawn = program_draws(mech, np.random.default_rng(seed), poses, parse_ranges(ranges), actual)
    summary = run(mech, cal, actual, drawn.draws).summary() | {"program": _program_summary(poses, drawn.drawn, drawn.left_out())}
    table = Table(title=f"section 5.2 test on {summary['poses']} fresh poses")
    for column in ("", "mean (mm)", "max (mm)"):
        table.add_column(column)
    table.add_row("uncalibrated", f"{1e3 * summary['mean_error_before_m']:.4f}", f"{1e3 * summary['max_error_before_m']:.4f}")
    table.add_row("calibrated", f"{1e3 * summary['mean_error_after_m']:.6f}", f"{1e3 * summary['max_error_after_m']:.6f}")
    console.print(table)
    console.print(f"reduction {summary['reduction_percent']:.3f} %")
    if summary["program"]["left_out"]:
        console.print(f"{summary['program']['drawn']} poses drawn for {poses}, left out: " + "; ".join(summary["program"]["left_out"]))
    for refused in summary["refused_by_calibrated"]:
        console.print(f"test pose {refused['pose']} left out: the calibrated model cannot command it ({refused['reason']})")
    if "reduction_from_reach_percent" in summary:  # fewer than 6 DOF: the targets can be out of the actual robot's reach
        console.print(
            f"out of the actual robot's reach by {1e3 * summary['mean_out_of_reach_m']:.4f} mm mean "
            f"({1e3 * summary['max_out_of_reach_m']:.4f} max: no controller does better); from its best reach: "
            f"uncalibrated {1e3 * summary['mean_error_before_from_reach_m']:.4f} mm, "
            f"calibrated {1e3 * summary['mean_error_after_from_reach_m']:.6f} mm, "
            f"reduction {summary['reduction_from_reach_percent']:.3f} %"
        )
    save_json(json, summary)


def _program_summary(requested: int, drawn: int, left_out: list[str]) -> dict:
    """The test program's draw for the JSON: poses asked for, draws made, and what each filter left out."""
    return {"requested": requested, "drawn": drawn, "left_out": left_out}


def _validate_data(
    model: str, calibrated: Path, data: Path, training: Path | None, tool: str | None, json: Path | None, html: Path | None
) -> None:
    """``validate --data``: both models on measured held-out poses, per pose and in one line."""
    from ..diagnostics import validation_document
    from ..measurements import read
    from ..robots import load_calibrated
    from ..validation import validate_measured

    declare([model_path(model), calibrated, data, training], ("--json", json, "json"), ("--html", html, "html"))
    mech = load_model(model, tool)
    cal = load_calibrated(calibrated, mech)
    actuated = [j.name for j in mech.actuated]
    held_out = read(data, actuated, ignored=mech.unread_columns)
    train = read(training, actuated, ignored=mech.unread_columns) if training is not None else None
    result = validate_measured(mech, cal, held_out, train)
    table = Table(title=f"{len(held_out)} held-out poses of {data}")
    for column in ("pose", "nominal, best-fit base and tool (mm)", "calibrated (mm)", ""):
        table.add_column(column)
    shown = lambda value: "refused" if value is None else f"{1e3 * value:.4f}"  # noqa: E731
    for row in result.rows():
        table.add_row(row["pose"], shown(row["nominal_m"]), shown(row["calibrated_m"]), row["note"])
    console.print(table)
    summary = result.summary()
    console.print(_validation_line(summary))
    if result.outside:
        console.print(f"[yellow]{len(result.outside)} poses outside the training data's joint ranges: {', '.join(result.outside[:8])}[/yellow]")
    if json is not None or html is not None:
        # The diagnostics (per-pose residuals, plots) over the poses both models reach; the summary names the others.
        reached = [k for k, p in enumerate(held_out.pose_ids) if p not in result.refused and p not in result.nominal_refused]
        trained = None if training is None else str(training)
        document = validation_document(mech, cal, held_out.subset(reached), result, str(calibrated), trained) if reached else summary
        save_json(json, document)
        save_html(html, document)
    if result.refused:  # counted and named, not fatal: the figures over the other poses stand, and say over how many
        named = "; ".join(f"{pose} ({reason})" for pose, reason in list(result.refused.items())[:3])
        more = " ..." if len(result.refused) > 3 else ""
        console.print(f"[yellow]the calibrated model refuses {len(result.refused)} of {len(held_out)} held-out poses: {named}{more}[/yellow]")


def _validation_line(summary: dict) -> str:
    """The held-out figures in one line, saying over how many poses each model's are."""
    def part(prefix: str) -> str:
        count, rms, worst = summary[f"{prefix}_poses"], summary[f"{prefix}_rms_m"], summary[f"{prefix}_max_m"]
        if rms is None:
            return "no pose reached"
        over = "" if count == summary["poses"] else f" over {count} of {summary['poses']} poses ({summary['poses'] - count} refused)"
        return f"{1e3 * rms:.4f} / {1e3 * worst:.4f} mm{over}"

    on = "on the training poses"
    if summary["nominal_registered_on"] != "training":
        on = "on these held-out poses (optimistic: --training fits it where the calibration did)"
    return f"held-out RMS / max position error: nominal after best-fit base and tool {on} {part('nominal')}, calibrated {part('calibrated')}"


@command()
def crossval(
    model: str = typer.Argument(..., help="Robot file or folder, or a name."),
    data: Path = typer.Argument(..., help="Measurement CSV."),
    folds: int = FoldsOpt,
    params: list[str] | None = typer.Option(None, "--params", help="Parameter globs (default: the level cross-validation chooses)."),
    tool: str | None = ToolOpt,
    sd_pos: float | None = SdPosOpt,
    sd_rot: float | None = SdRotOpt,
    json: Path | None = JsonOpt,
) -> None:
    """k-fold held-out error over poses: per fold and pooled (of every level, or of --params)."""
    import numpy as np

    from ..estimation import estimate
    from ..measurements import read
    from ..selection import cross_validate

    declare([model_path(model), data], ("--json", json, "json"))
    mech = load_model(model, tool)
    chosen = chosen_parameters(mech, params)
    measurements = read(data, [j.name for j in mech.actuated], ignored=mech.unread_columns)
    with show_progress("cross-validating") as bar:
        select = "all" if params else "crossval"
        result = estimate(
            mech, chosen, measurements, sd_pos=sd_pos, sd_rot=sd_rot, select=select, folds=folds,
            progress=lambda text: bar.describe(f"cross-validating: {text}"),
        )
        if params:
            from ..problem import Problem

            problem = Problem(mech, chosen, measurements, result.noise)
            levels = [("--params", cross_validate(problem, chosen, result.fit, folds))]
        else:
            levels = [(level.name, level.validation) for level in result.levels]
    table = Table(title=f"{folds}-fold held-out position error over {len(measurements)} poses")
    fold_columns = [f"fold {k + 1} RMS (mm)" for k in range(min(folds, len(measurements)))]
    for column in ("level", "parameters", *fold_columns, "pooled RMS (mm)", "pooled max (mm)"):
        table.add_column(column)
    for name, validation in levels:
        per_fold = [f"{1e3 * np.sqrt(np.nanmean(f.position_errors**2)):.4f}" for f in validation.folds]
        table.add_row(name, str(len(validation.parameters)), *per_fold, f"{1e3 * validation.rms:.4f}", f"{1e3 * validation.max:.4f}")
    console.print(table)
    for name, validation in levels:
        if validation.unreached:
            shown = ", ".join(validation.unreached_poses[:5]) + (" ..." if validation.unreached > 5 else "")
            console.print(f"[yellow]{name}: {validation.unreached} held-out poses not predicted (left out of its figures): {shown}[/yellow]")
    if result.chosen_level:
        console.print(f"chosen level: {result.chosen_level}")
    save_json(json, {"folds": folds, "chosen_level": result.chosen_level, "levels": [{"level": n, **v.summary()} for n, v in levels]})


@command("report")
def report_command(
    report: Path = typer.Argument(..., help="REPORT.json of mc-pin calibrate --report, or the --json of mc-pin validate --data."),
    html: Path = typer.Option(..., "--html", help="HTML page to write."),
) -> None:
    """Redraw the HTML report page from a saved REPORT.json."""
    from ..page.render import read_report

    declare([report], ("--html", html, "html"))
    save_html(html, read_report(report))
