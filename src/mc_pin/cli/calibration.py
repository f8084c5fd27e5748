"""``mc-pin simulate`` and ``mc-pin calibrate``: a simulated data set, and a calibration from measurements."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.table import Table

from .app import (
    MAX_ANGLE,
    MAX_COUNT,
    MAX_LENGTH,
    HtmlOpt,
    ModelArg,
    SdPosOpt,
    SdRotOpt,
    SelectionFoldsOpt,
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
    save_html,
    save_json,
    show_progress,
)


@command()
def simulate(
    model: str = ModelArg,
    out: Path = typer.Option(..., "--out", help="Measurement CSV to write."),
    truth: Path = typer.Option(..., "--truth", help="TRUTH.json to write: true errors and the actual robot."),
    poses: int | None = typer.Option(None, "--poses", min=1, max=MAX_COUNT, help="Poses (default 35, 70 position-only)."),
    noise_pos: float = typer.Option(0.0, "--noise-pos", min=0.0, max=MAX_LENGTH, help="Position noise SD (m)."),
    noise_rot: float = typer.Option(0.0, "--noise-rot", min=0.0, max=MAX_ANGLE, help="Rotation noise SD (rad)."),
    position_only: bool = typer.Option(False, "--position-only", help="Write positions only (laser tracker)."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1),
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing."),
    tool: str | None = ToolOpt,
    sd_length: float = typer.Option(1e-4, "--sd-length", min=0.0, max=MAX_LENGTH, help="Length error SD (m)."),
    sd_angle: float = typer.Option(math.radians(0.1), "--sd-angle", min=0.0, max=MAX_ANGLE, help="Angle error SD (rad)."),
    sd_offset: float = typer.Option(1e-4, "--sd-offset", min=0.0, max=MAX_LENGTH, help="Encoder offset SD (m; revolute actuators use --sd-angle)."),
    exact: list[str] | None = typer.Option(
        None, "--exact", callback=choice("base", "tool", "a_v", "a_f", "j_f"), help="Groups kept exact: base, tool, a_v, a_f, j_f."
    ),
) -> None:
    """Simulate a calibration data set by the paper's protocol (section 5.1)."""
    import numpy as np

    from ..measurements import save
    from ..outputs import write_json
    from ..pipeline import LIMIT_MARGIN, draw_truth, simulate_measurements

    declare([model_path(model)], ("--out", out, "csv"), ("--truth", truth, "json"))
    mech = load_model(model, tool)
    count = poses or (70 if position_only else 35)
    rng = np.random.default_rng(seed)
    drawn = draw_truth(chosen_parameters(mech, None), rng, sd_length, sd_angle, sd_offset, exact or ())
    space = pose_space(mech, ranges, margin=LIMIT_MARGIN)
    with show_progress("simulating poses", count) as bar:
        simulated, data = simulate_measurements(
            mech, drawn, space, count, rng, noise_pos, noise_rot, position_only, progress=bar.count, source=str(out)
        )
    save(out, data, inputs=[mech.source])
    settings = {"seed": seed, "poses": count, "noise_pos_m": noise_pos, "noise_rot_rad": noise_rot, "position_only": position_only}
    write_json(truth, drawn.document(**settings), inputs=[mech.source])
    console.print(f"{count} poses, {simulated.redrawn} redrawn")


@command()
def calibrate(
    model: str = typer.Argument(..., help="Robot file or folder, or a name."),
    data: Path = typer.Argument(..., help="Measurement CSV."),
    out: Path = typer.Option(..., "--out", help="Calibrated URDF to write."),
    params: list[str] | None = typer.Option(None, "--params", help="Parameter globs (default: the level cross-validation chooses)."),
    method: str = typer.Option("lm", "--method", callback=choice("lm", "linear"), help="lm (iterated) or linear (the paper's one-shot)."),
    loss: str = typer.Option("linear", "--loss", callback=choice("linear", "soft_l1", "huber"), help="linear, soft_l1 or huber."),
    report: Path | None = typer.Option(None, "--report", help="REPORT.json to write."),
    tool: str | None = ToolOpt,
    sd_pos: float | None = SdPosOpt,
    sd_rot: float | None = SdRotOpt,
    folds: int | None = SelectionFoldsOpt,
    force: bool = typer.Option(False, "--force", help="Write the calibrated file even after no convergence or a poor fit."),
    max_evaluations: int = typer.Option(100, "--max-evaluations", min=1, max=MAX_COUNT, help=(
            "lm residual evaluations each fit may take before giving up "
            "(each level of the selection, each refit; the total over them all is reported)."
        ),),
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing (structural check)."),
    html: Path | None = HtmlOpt,
) -> None:
    """Calibrate from measurements and write a calibrated URDF."""
    from ..diagnostics import calibration_diagnostics
    from ..estimation import estimate
    from ..export import check_tool_exportable, exported_tool_name, write_urdf

    declare([model_path(model), data], ("--out", out, "urdf"), ("--report", report, "json"), ("--html", html, "html"))
    mech = load_model(model, tool)
    check_tool_exportable(mech)  # before the fit, not after it
    chosen = chosen_parameters(mech, params)
    measurements = _read_checked(mech, data)
    structural = _structural(mech, chosen, measurements, ranges)
    with show_progress("calibrating") as bar:
        result = estimate(
            mech, chosen, measurements, method, loss, sd_pos, sd_rot, max_evaluations,
            structural=structural, select="all" if params else "crossval", folds=folds,
            progress=lambda text: bar.describe(f"calibrating: {text}"),
        )
    _print_estimate(result)
    document = result.report()
    if report is not None or html is not None:
        with show_progress("report: per-pose diagnostics"):
            document["diagnostics"] = calibration_diagnostics(mech, result, measurements, chosen, sd_pos, sd_rot)
    save_json(report, document)
    save_html(html, document)
    if not force:
        _refuse_unfit(result, data, max_evaluations)
    write_urdf(result.mechanism, out, inputs=[mech.source, data])
    tool = exported_tool_name(result.mechanism)
    if tool != mech.tool_name:
        console.print(f"the calibrated tool is the new link '{tool}' of {out}: load it with --tool {tool}")


def _read_checked(mech, data: Path):
    """The measurements of ``data``, warning about poses read a little beyond a joint limit (within tolerance)."""
    from ..measurements import read

    with show_progress(f"reading {data}"):
        measurements = read(data, [j.name for j in mech.actuated], ignored=mech.unread_columns)
        beyond = mech.check_readings(measurements.readings, measurements.pose_ids, str(data))
    if beyond:
        shown = ", ".join(beyond[:8]) + (" ..." if len(beyond) > 8 else "")
        console.print(
            f"[yellow]warning: {len(beyond)} poses read a little beyond a joint limit (within tolerance, kept): {shown}[/yellow]", soft_wrap=True
        )
    return measurements


def _structural(mech, chosen, measurements, ranges: list[str] | None):
    """What the model identifies on random workspace poses (None, said in one line, without joint limits to draw from)."""
    from ..estimation import structural_identification

    pose_space(mech, ranges)  # says which joints take the default window
    with show_progress("structural identifiability check on random poses"):
        structural = structural_identification(mech, chosen, measurements.position_only, parse_ranges(ranges))
    if structural is None:
        console.print("[yellow]no joint limits to draw poses from: the structural identifiability check is skipped (--range)[/yellow]")
    return structural


def _refuse_unfit(result, data: Path, max_evaluations: int) -> None:
    """EstimationError when lm did not converge or the fit is poor: no calibrated file without --force.

    ``max_evaluations`` bounds each fit; the total (``result.iterations``) is over every level and refit."""
    from ..exceptions import EstimationError

    hint = "no calibrated file written; use --force to write it anyway"
    if not result.converged:
        raise EstimationError(
            str(data),
            f"lm did not converge within --max-evaluations {max_evaluations} (evaluations of one fit; {result.iterations} over every "
            f"level and refit) (last step {result.last_step:.3g}): {result.message}; {result.diagnosis()}",
            hint,
        )
    test = result.test
    if test is not None and test.poor:
        raise EstimationError(str(data), test.verdict() + "; likely causes: " + " | ".join(test.causes or ["none found by the tests"]), hint)


def _print_estimate(result) -> None:
    ident = result.identification
    table = Table(title=f"{len(result.params)} identified parameters ({result.method}, loss {result.loss})")
    for column in ("parameter", "estimate", "sd"):
        table.add_column(column)
    for name, value, sd in zip(result.params.names, result.values, result.sd):
        table.add_row(name, f"{value:+.4e}", f"{sd:.2e}")
    console.print(table)
    if ident.dropped:
        dropped = Table(title=f"{len(ident.dropped)} parameters not identifiable from these data")
        dropped.add_column("parameter")
        dropped.add_column("reason")
        for name, reason in ident.dropped.items():
            dropped.add_row(name, reason)
        console.print(dropped)
    _print_levels(result)
    if result.outliers:
        console.print(f"{len(result.outliers)} outlier poses left out after the robust fit: " + ", ".join(result.outliers), soft_wrap=True)
    test = result.test
    noise = test.verdict() if test.noise_stated else f"variance factor {test.variance_factor:.3g}; {test.verdict()}"
    console.print(
        f"{_error_figures(result)}; {noise}; condition number {ident.condition_number:.3g}; {result.iterations} evaluations (all levels), "
        + ("converged" if result.converged else "NOT converged")
    )


def _print_levels(result) -> None:
    """The model selection's levels with their held-out errors (none when the set was forced)."""
    if not result.levels:
        return
    levels = Table(title="model selection: held-out error over poses (each level kept only if significantly better)")
    for column in ("level", "parameters", "held-out RMS (mm)", "held-out max (mm)", "train RMS (mm)", ""):
        levels.add_column(column)
    for level in result.levels:
        v = level.validation
        marks = ["chosen"] if level.name == result.chosen_level else []
        if level.fit is not None and not level.fit.converged:
            marks.append("not converged")
        mark = ", ".join(marks)
        if v.unreached:  # counted, never silently dropped: such a level is not chosen
            mark += f" ({v.unreached} held-out poses not predicted, left out of its figures)"
        levels.add_row(level.name, str(len(v.parameters)), f"{1e3 * v.rms:.4f}", f"{1e3 * v.max:.4f}", f"{1e3 * v.train_rms:.4f}", mark)
    console.print(levels)


def _error_figures(result) -> str:
    """RMS errors of the nominal, of the nominal after the closed-form base and tool, and of the calibration.

    With orientations measured the closed form fits the positions only, while
    the calibration fits positions and orientations weighted by their SDs: its
    position figure can be higher at a lower rotation figure, so both are shown.
    """

    def figure(evaluation, digits: int = 4) -> str:
        text = f"{1e3 * evaluation.rms_position:.{digits}f} mm"
        return text if evaluation.rms_rotation is None else f"{text} / {1e3 * evaluation.rms_rotation:.3f} mrad"

    rotations = result.after.rms_rotation is not None
    label = "RMS position / rotation error" if rotations else "RMS position error"
    text = f"{label}: nominal {figure(result.before_raw)}"
    if result.registration is not None:
        text += f", after best-fit base and tool {figure(result.before)}" + (" (closed form on the positions only)" if rotations else "")
    text += f", calibrated {figure(result.after, 6)}"
    if result.outliers:
        text += f" (on the {len(result.after.pose_ids)} poses in use, the outliers left out)"
    return text + (" (positions and orientations weighted by their SDs)" if rotations else "")
