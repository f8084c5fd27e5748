"""The ``mc-pin`` command line.

Every command takes MODEL first: a robot file or folder, or a name
(``multicraft``, ``multicraft6``, ``ur5``, ``ur10``, ``panda``...).  Where MODEL
is the only positional argument it may be left out and means the bundled
MultiCraft.  A user's mistake ends as one line on stderr,
``mc-pin: error: <where>: <what> (<hint>)``, and exit status 2.

Outputs: every command is registered with :func:`command` (not ``app.command``),
which runs it inside an :class:`mc_pin.outputs.Outputs` set, and starts by
declaring what it reads and writes with :func:`declare`, before any work::

    declare([model_path, data], ("--out", out, "urdf"), ("--json", json, "json"))

Declared outputs are checked at once (not an input, not each other, folder
writable...), staged while the command runs, and written together when it
returns; an error or Ctrl-C writes nothing.  ``--json -`` is standard output
(the command's messages then go to stderr).
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from .exceptions import McPinError
from .outputs import Outputs, active

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Kinematic calibration of parallel, parallel-serial and serial manipulators.",
)
console = Console()


def _print_version(value: bool) -> None:
    if value:
        from . import __version__

        print(f"mc-pin {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """Kinematic calibration of parallel, parallel-serial and serial manipulators."""

#: Option ranges: counts (poses, seeds, evaluations), parallel jobs, lengths (m), angles
#: (rad) and the smallest measurement SD; numbers are also checked finite (``command``).
MAX_COUNT = 100_000
MAX_JOBS = 1024
MAX_LENGTH = 1.0
MAX_ANGLE = math.pi
MIN_SD = 1e-9
#: Largest joint window bound of --range (m or rad).
MAX_RANGE = 1e3


def choice(*names: str) -> Callable:
    """An option callback refusing a value (or a repeated option's values) not in ``names``."""

    def check(value):
        for item in value if isinstance(value, (list, tuple)) else [value]:
            if item is not None and item not in names:
                raise typer.BadParameter(f"'{item}' is not one of {', '.join(names)}")
        return value

    return check


def joint_ranges(items: list[str] | None) -> list[str] | None:
    """``--range`` callback: every JOINT=LO:HI well formed (a usage error otherwise)."""
    try:
        _parse_ranges(items)
    except McPinError as error:
        raise typer.BadParameter(f"{error.what} (got '{error.where.removeprefix('--range ')}')") from None
    return items


def _parse_ranges(items: list[str] | None) -> dict[str, tuple[float, float]]:
    from .exceptions import ParameterError

    ranges = {}
    for item in items or []:
        try:
            name, bounds = item.split("=", 1)
            lower, upper = (float(v) for v in bounds.split(":"))
        except ValueError as error:
            raise ParameterError(f"--range {item}", "expected JOINT=LO:HI (m or rad)") from error
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise ParameterError(f"--range {item}", "expected finite LO < HI (m or rad)")
        if max(abs(lower), abs(upper)) > MAX_RANGE:
            raise ParameterError(f"--range {item}", f"expected LO and HI within +-{MAX_RANGE:g} (m or rad)")
        if not name.strip():
            raise ParameterError(f"--range {item}", "no joint name before '='")
        ranges[name.strip()] = (lower, upper)
    return ranges


ModelArg = typer.Argument("multicraft", help="Robot file or folder, or a name: multicraft, multicraft6, ur5, ur10, panda.")
ToolOpt = typer.Option(None, "--tool", help="Tool frame (default: the robot's tool, 'tool' for files).")
JsonOpt = typer.Option(None, "--json", help="Write the figures to this JSON file ('-': standard output).")
HtmlOpt = typer.Option(None, "--html", help="Write the report as one self-contained HTML page.")


def command(name: str | None = None, **kwargs) -> Callable:
    """``app.command`` whose function runs inside an :class:`Outputs` set: what it
    writes appears when it returns, all of it, and nothing when it fails."""

    def register(function: Callable) -> Callable:
        @functools.wraps(function)
        def run(*args, **options):
            _check_numbers(function, options)
            outputs = Outputs()
            console.file = sys.stdout
            with outputs.collecting():
                function(*args, **options)
            for path in outputs.written:
                console.print(f"wrote {path}")

        return app.command(name, **kwargs)(run)

    return register


def declare(inputs: Iterable, *files: tuple[str, Path | None, str], folders: Iterable[tuple[str, Path | None]] = ()) -> Outputs:
    """Declare and check the running command's inputs and outputs, before any work.

    Args:
        inputs: Every file or folder the command reads (None entries skipped).
        files: (option, path or None, kind) per output file; kinds in ``outputs.SUFFIXES``.
        folders: (option, path or None) per output folder.

    Raises:
        OutputError: an output that would overwrite an input, clash with another
            output or could not be written.
    """
    outputs = active()
    if outputs is None:
        raise RuntimeError("declare() outside a command registered with cli.command")
    outputs.add_inputs(*inputs)
    for option, path in folders:
        outputs.folder(option, path)
    for option, path, kind in files:
        outputs.file(option, path, kind)
    if outputs.to_stdout:
        console.file = sys.stderr  # standard output carries the data
    outputs.check()
    return outputs


def _model_path(model: str | Path | None) -> Path:
    """The file or folder a model name or path reads."""
    from .robots import resolve

    return resolve(model).path


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app; a project error or a usage error (an unknown option, a
    bad option value) ends as one line ``mc-pin: error: ...`` and exit status 2."""
    from .threads import single_blas_thread

    single_blas_thread()
    try:
        code = app(args=argv, prog_name="mc-pin", standalone_mode=False)
    except McPinError as error:
        _fail(str(error))
    except Exception as caught:
        # The CLI library's exceptions, known by name (their module differs between versions).
        failure: Any = caught
        kinds = {cls.__name__ for cls in type(failure).__mro__}
        if "NoArgsIsHelpError" in kinds:
            print(failure.ctx.get_help() if getattr(failure, "ctx", None) else "", file=sys.stderr)
            sys.exit(2)
        if "UsageError" in kinds:
            path = failure.ctx.command_path if getattr(failure, "ctx", None) else "mc-pin"
            _fail(f"{failure.format_message()} (usage: see '{path} --help')")
        if "ClickException" in kinds:
            _fail(failure.format_message())
        if "Abort" in kinds:
            print("mc-pin: interrupted", file=sys.stderr)
            sys.exit(130)
        raise
    sys.exit(code if isinstance(code, int) else 0)


def _fail(message: str) -> None:
    print("mc-pin: error: " + " ".join(message.split()), file=sys.stderr)
    sys.exit(2)


def _check_numbers(function: Callable, options: dict) -> None:
    """Every number option finite (the CLI library's ranges let NaN or infinity through)."""
    import inspect

    for name, parameter in inspect.signature(function).parameters.items():
        values = options.get(name)
        for value in values if isinstance(values, (list, tuple)) else [values]:
            if isinstance(value, float) and not math.isfinite(value):
                declared = getattr(parameter.default, "param_decls", None) or [name]
                raise typer.BadParameter(f"{value} is not a finite number", param_hint=f"'{max(declared, key=len)}'")


def _load(model: str, tool: str | None):
    from .robots import load_robot

    return load_robot(model, tool)


def _write_json(path: Path | None, data: dict) -> None:
    if path is not None:
        from .outputs import write_json

        write_json(path, data)


def _write_html(path: Path | None, document: dict) -> None:
    """Draw the report page from a REPORT.json document and write it; say its size and drawing time."""
    if path is None:
        return
    import time

    from .outputs import write_text
    from .page import page

    start = time.perf_counter()
    text = page(document)
    seconds = time.perf_counter() - start
    write_text(path, text)
    console.print(f"report page {path}: {len(text.encode('utf-8')) / 1024:.0f} kB, drawn in {seconds:.2f} s")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


@command()
def info(model: str = ModelArg, tool: str | None = ToolOpt, json: Path | None = JsonOpt) -> None:
    """Joints by class with ranges, closures, mobility and actuator ranges."""
    declare([_model_path(model)], ("--json", json, "json"))
    mech = _load(model, tool)
    summary = mech.describe()
    summary["actuator_ranges_over_arm_limits"] = _actuator_ranges(mech)
    console.print(f"[bold]{summary['source']}[/bold]  tool frame: {summary['tool']}")
    if summary["tree"]:
        console.print(f"a tree (no loops): {mech.n_arm} arm joints, each read by its encoder")
    else:
        console.print(
            f"mobility {summary['mobility']}, {len(mech.actuated)} actuators, "
            + ("arm joints are independent coordinates" if mech.independent else "arm joints are constrained by the loops")
        )
    for kind in ("arm_joints",) if summary["tree"] else ("arm_joints", "actuated_joints", "passive_joints"):
        console.print(_joint_table(kind, summary[kind], summary["actuator_ranges_over_arm_limits"]))
    _print_info_notes(summary)
    _write_json(json, summary)


def _joint_table(kind: str, rows: list[dict], reached: dict[str, list[float]]) -> Table:
    """One joint class with its limits; actuators also with the range g^-1 reaches over the arm limits."""
    table = Table(title=kind.replace("_", " "))
    table.add_column("joint")
    table.add_column("lower")
    table.add_column("upper")
    if kind == "actuated_joints":
        table.add_column("min over arm limits")
        table.add_column("max over arm limits")
    for row in rows:
        cells = [row["name"], _fmt(row["lower"]), _fmt(row["upper"])]
        if kind == "actuated_joints":
            reach = reached.get(row["name"])
            cells += [_fmt(reach[0]), _fmt(reach[1])] if reach else ["-", "-"]
        table.add_row(*cells)
    return table


def _print_info_notes(summary: dict) -> None:
    """Ignored and rebuilt joints, ignored closures, notes and the loop closures of ``info``."""
    if summary["ignored_joints"]:
        table = Table(title="ignored joints (they cannot move the tool)")
        table.add_column("joint")
        table.add_column("why")
        for row in summary["ignored_joints"]:
            table.add_row(row["name"], row["reason"])
        console.print(table)
    for row in summary.get("mimic_joints", []):
        console.print(
            f"mimic joint {row['name']} = {row['multiplier']:g} * {row['leader']} {row['offset']:+g}: "
            "follows its leader (no column or encoder offset of its own, its own limits not checked)"
        )
    if summary["ignored_closures"]:
        console.print("ignored loop closures (not coupled to the tool's path): " + ", ".join(summary["ignored_closures"]))
    for note in summary["notes"]:
        console.print(f"note: {note}")
    if summary["rebuilt_joints"]:
        console.print("rebuilt joints: " + ", ".join(f"{n} ({k})" for n, k in summary["rebuilt_joints"].items()))
    if summary["closures"]:
        table = Table(title="loop closures")
        for column in ("name", "type", "frame1", "frame2"):
            table.add_column(column)
        for row in summary["closures"]:
            table.add_row(row["name"], row["type"], row["frame1"], row["frame2"])
        console.print(table)


def _actuator_ranges(mech, samples: int = 400, seed: int = 0) -> dict[str, list[float]]:
    """Actuator ranges reached by g^-1 at random arm poses within the arm limits."""
    import numpy as np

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



def _workspace(mech, ranges: list[str] | None, **options):
    """The pose distribution (simulation.workspace), saying in one line which joints take the default window."""
    from .simulation import workspace

    space = workspace(mech, _parse_ranges(ranges), **options)
    if space.note() is not None:
        console.print(f"[yellow]{space.note()}[/yellow]", soft_wrap=True)
    return space


def _parameters(mech, patterns: list[str] | None):
    """The requested parameters: globs over all parameters the loops can absorb."""
    from .pipeline import parameters

    return parameters(mech, patterns)


def _progress(description: str, total: int | None = None):
    """The progress of a long step on stderr (:mod:`mc_pin.progress`: live on a terminal, lines off one)."""
    from .progress import progress

    return progress(description, total)


@command()
def jacobians(
    model: str = ModelArg,
    tool: str | None = ToolOpt,
    params: list[str] | None = typer.Option(None, "--params", help="Parameter globs (default: all)."),
    poses: int = typer.Option(10, "--poses", min=1, max=MAX_COUNT, help="Random poses."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1),
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing."),
    json: Path | None = JsonOpt,
) -> None:
    """Observation Jacobians four ways: paper (eqs. 8-10, 31-33), pinocchio, autodiff, finite differences."""
    import time

    import numpy as np

    from .derivatives import METHODS, observation_jacobian
    from .exceptions import NotIndependentError
    from .simulation import reachable_poses

    declare([_model_path(model)], ("--json", json, "json"))
    mech = _load(model, tool)
    chosen = _parameters(mech, params)
    rng = np.random.default_rng(seed)
    space = _workspace(mech, ranges)
    results: dict[str, np.ndarray | None] = {}
    seconds: dict[str, float] = {}
    with _progress("Jacobians: drawing poses", len(METHODS) * poses) as bar:
        _, readings = reachable_poses(mech, space, rng, poses)
        for done, method in enumerate(METHODS):
            bar.describe(f"Jacobians: {method}")
            blocks, times = [], []
            try:
                for reading in readings:  # one call per pose: the median leaves out one-time set-up (CasADi build)
                    start = time.perf_counter()
                    blocks.append(observation_jacobian(mech, chosen, reading, method))
                    times.append(time.perf_counter() - start)
                    bar.advance()
            except NotIndependentError:
                results[method], seconds[method] = None, float("nan")
                bar.count((done + 1) * poses)
                continue
            results[method], seconds[method] = np.vstack(blocks), float(np.median(times))
    reference = results["pinocchio"]
    assert reference is not None  # the pinocchio method works on every mechanism
    diff: dict[str, float | None] = {}
    for method in ("paper", "autodiff", "finite_diff"):
        result = results[method]
        if result is None:
            diff[method] = None
            continue
        pairs = zip(np.split(result, poses), np.split(reference, poses))
        diff[method] = float(max(np.abs(a - b).max() / np.abs(b).max() for a, b in pairs))
    table = Table(title=f"{mech.source}: {len(chosen)} parameters, {poses} poses")
    for column in ("method", "max rel. diff. vs pinocchio", "median time per pose (ms)", "time / pinocchio"):
        table.add_column(column)
    for method in METHODS:
        rel = "reference" if method == "pinocchio" else ("n/a" if diff[method] is None else f"{diff[method]:.2e}")
        ratio = seconds[method] / seconds["pinocchio"]
        table.add_row(method, rel, f"{1e3 * seconds[method]:.3f}" if results[method] is not None else "n/a", f"{ratio:.1f}")
    console.print(table)
    _write_json(
        json,
        {
            "model": mech.source,
            "poses": poses,
            "parameters": len(chosen),
            "max_rel_diff": diff,
            "seconds_per_pose": {m: (seconds[m] if results[m] is not None else None) for m in METHODS},
        },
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

    from .measurements import save
    from .outputs import write_json
    from .pipeline import LIMIT_MARGIN, draw_truth, simulate_measurements

    declare([_model_path(model)], ("--out", out, "csv"), ("--truth", truth, "json"))
    mech = _load(model, tool)
    count = poses or (70 if position_only else 35)
    rng = np.random.default_rng(seed)
    drawn = draw_truth(_parameters(mech, None), rng, sd_length, sd_angle, sd_offset, exact or ())
    space = _workspace(mech, ranges, margin=LIMIT_MARGIN)
    with _progress("simulating poses", count) as bar:
        simulated, data = simulate_measurements(
            mech, drawn, space, count, rng, noise_pos, noise_rot, position_only, progress=bar.count, source=str(out)
        )
    save(out, data, inputs=[mech.source])
    settings = {"seed": seed, "poses": count, "noise_pos_m": noise_pos, "noise_rot_rad": noise_rot, "position_only": position_only}
    write_json(truth, drawn.document(**settings), inputs=[mech.source])
    console.print(f"{count} poses, {simulated.redrawn} redrawn")


SdPosOpt = typer.Option(
    None, "--sd-pos", min=MIN_SD, max=MAX_LENGTH, help="Position SD (m) where the file has no sd_pos (default 0.1 mm, not stated)."
)
SdRotOpt = typer.Option(
    None, "--sd-rot", min=MIN_SD, max=MAX_ANGLE, help="Rotation SD (rad) where the file has no sd_rot (default 0.01 deg, not stated)."
)
FoldsOpt = typer.Option(5, "--folds", min=2, max=MAX_COUNT, help="Folds of the cross-validation over poses.")
SelectionFoldsOpt = typer.Option(
    None, "--folds", min=2, max=MAX_COUNT, help="Folds of the cross-validation that chooses the level (default: leave-one-pose-out)."
)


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
    max_evaluations: int = typer.Option(100, "--max-evaluations", min=1, max=MAX_COUNT, help="lm evaluations before giving up."),
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing (structural check)."),
    html: Path | None = HtmlOpt,
) -> None:
    """Calibrate from measurements and write a calibrated URDF."""
    from .diagnostics import diagnostics
    from .estimation import estimate, structural_identification
    from .exceptions import EstimationError
    from .export import check_tool_exportable, exported_tool_name, write_urdf
    from .measurements import read

    declare([_model_path(model), data], ("--out", out, "urdf"), ("--report", report, "json"), ("--html", html, "html"))
    mech = _load(model, tool)
    check_tool_exportable(mech)  # before the fit, not after it
    chosen = _parameters(mech, params)
    with _progress(f"reading {data}"):
        measurements = read(data, [j.name for j in mech.actuated], ignored=mech.unread_columns)
        beyond = mech.check_readings(measurements.readings, measurements.pose_ids, str(data))
    if beyond:
        shown = ", ".join(beyond[:8]) + (" ..." if len(beyond) > 8 else "")
        console.print(
            f"[yellow]warning: {len(beyond)} poses read a little beyond a joint limit (within tolerance, kept): {shown}[/yellow]", soft_wrap=True
        )
    _workspace(mech, ranges)  # says which joints take the default window
    with _progress("structural identifiability check on random poses"):
        structural = structural_identification(mech, chosen, measurements.position_only, _parse_ranges(ranges))
    if structural is None:
        console.print("[yellow]no joint limits to draw poses from: the structural identifiability check is skipped (--range)[/yellow]")
    select = "all" if params else "crossval"
    with _progress("calibrating") as bar:
        result = estimate(
            mech, chosen, measurements, method, loss, sd_pos, sd_rot, max_evaluations,
            structural=structural, select=select, folds=folds,
            progress=lambda text: bar.describe(f"calibrating: {text}"),
        )
    _print_estimate(result)
    document = result.report()
    if report is not None or html is not None:
        with _progress("report: per-pose diagnostics"):
            document["diagnostics"] = diagnostics(
                mech, result.mechanism, measurements, chosen, result.covariance[: len(result.params), : len(result.params)],
                result.params.names, result.outliers, sd_pos, sd_rot, _placement(result),
            )
    _write_json(report, document)
    _write_html(html, document)
    if not result.converged and not force:
        raise EstimationError(
            str(data),
            f"lm did not converge after {result.iterations} evaluations (last step {result.last_step:.3g}): {result.message}; {result.diagnosis()}",
            "no calibrated file written; use --force to write it anyway",
        )
    if result.test is not None and result.test.poor and not force:
        raise EstimationError(str(data), _poor_fit_line(result), "no calibrated file written; use --force to write it anyway")
    write_urdf(result.mechanism, out, inputs=[mech.source, data])
    tool = exported_tool_name(result.mechanism)
    if tool != mech.tool_name:
        console.print(f"the calibrated tool is the new link '{tool}' of {out}: load it with --tool {tool}")


def _poor_fit_line(result) -> str:
    test = result.test
    return test.verdict() + "; likely causes: " + " | ".join(test.causes or ["none found by the tests"])


def _placement(result):
    """The nominal model's best-fit base and tool of an estimate that has one (its "before"), else None."""
    from .diagnostics import Placement

    registration = getattr(result, "registration", None)
    if registration is None:
        return None
    return Placement(registration.world_to_measurement, registration.tool_offset)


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
    if result.levels:
        levels = Table(title="model selection: held-out error over poses (each level kept only if significantly better)")
        for column in ("level", "parameters", "held-out RMS (mm)", "held-out max (mm)", "train RMS (mm)", ""):
            levels.add_column(column)
        for level in result.levels:
            v = level.validation
            mark = "chosen" if level.name == result.chosen_level else ""
            if v.unreached:  # counted, never silently dropped: such a level is not chosen
                mark += f" ({v.unreached} held-out poses not predicted, left out of its figures)"
            levels.add_row(level.name, str(len(v.parameters)), f"{1e3 * v.rms:.4f}", f"{1e3 * v.max:.4f}", f"{1e3 * v.train_rms:.4f}", mark)
        console.print(levels)
    test = result.test
    noise = test.verdict() if test.noise_stated else f"variance factor {test.variance_factor:.3g}; {test.verdict()}"
    console.print(
        f"RMS position error: nominal {1e3 * result.before_raw.rms_position:.4f} mm, after best-fit base and tool "
        f"{1e3 * result.rms_position_before:.4f} mm, calibrated {1e3 * result.rms_position_after:.6f} mm; {noise}; "
        f"condition number {ident.condition_number:.3g}; {result.iterations} evaluations, "
        + ("converged" if result.converged else "NOT converged")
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

    from .exceptions import ParameterError
    from .export import calibrated_tool_name

    if (truth is None) == (data is None):
        raise ParameterError("validate", "give exactly one of --truth (simulated) and --data (measured held-out poses)")
    if data is not None:
        _validate_data(model, calibrated, data, training, tool, json, html)
        return
    if html is not None:
        raise ParameterError("validate --html", "the page is drawn from measured held-out poses", "use it with --data")
    from .mechanism import Mechanism
    from .pipeline import draw_test_program
    from .simulation import read_truth
    from .validation import validate as run

    declare([_model_path(model), calibrated, truth], ("--json", json, "json"))
    mech = _load(model, tool)
    # Assemble the calibrated and the actual robot on the nominal's branch.
    description = _load(str(calibrated), tool or mech.tool_name).description
    # A tool on a moving link is written as <tool>_calibrated (export.TOOL_SUFFIX).
    cal = Mechanism(description, calibrated_tool_name(description.model, mech.tool_name), q_guess=mech.q_home)
    actual, _ = read_truth(truth, mech.tool_name, q_guess=mech.q_home)
    program = draw_test_program(mech, np.random.default_rng(seed), poses, _parse_ranges(ranges))
    summary = run(mech, cal, actual, program).summary()
    table = Table(title=f"section 5.2 test on {poses} fresh poses")
    for column in ("", "mean (mm)", "max (mm)"):
        table.add_column(column)
    table.add_row("uncalibrated", f"{1e3 * summary['mean_error_before_m']:.4f}", f"{1e3 * summary['max_error_before_m']:.4f}")
    table.add_row("calibrated", f"{1e3 * summary['mean_error_after_m']:.6f}", f"{1e3 * summary['max_error_after_m']:.6f}")
    console.print(table)
    console.print(f"reduction {summary['reduction_percent']:.3f} %")
    _write_json(json, summary)


def _validate_data(
    model: str, calibrated: Path, data: Path, training: Path | None, tool: str | None, json: Path | None, html: Path | None
) -> None:
    from .diagnostics import validation_document
    from .export import calibrated_tool_name
    from .measurements import read
    from .mechanism import Mechanism
    from .validation import validate_measured

    declare([_model_path(model), calibrated, data, training], ("--json", json, "json"), ("--html", html, "html"))
    mech = _load(model, tool)
    description = _load(str(calibrated), tool or mech.tool_name).description
    cal = Mechanism(description, calibrated_tool_name(description.model, mech.tool_name), q_guess=mech.q_home)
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
        _write_json(json, document)
        _write_html(html, document)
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

    return f"held-out RMS / max position error: nominal after best-fit base and tool {part('nominal')}, calibrated {part('calibrated')}"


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

    from .estimation import estimate
    from .measurements import read
    from .selection import cross_validate

    declare([_model_path(model), data], ("--json", json, "json"))
    mech = _load(model, tool)
    chosen = _parameters(mech, params)
    measurements = read(data, [j.name for j in mech.actuated], ignored=mech.unread_columns)
    with _progress("cross-validating") as bar:
        select = "all" if params else "crossval"
        result = estimate(
            mech, chosen, measurements, sd_pos=sd_pos, sd_rot=sd_rot, select=select, folds=folds,
            progress=lambda text: bar.describe(f"cross-validating: {text}"),
        )
        if params:
            from .problem import Problem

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
    _write_json(json, {"folds": folds, "chosen_level": result.chosen_level, "levels": [{"level": n, **v.summary()} for n, v in levels]})


@command("report")
def report_command(
    report: Path = typer.Argument(..., help="REPORT.json of mc-pin calibrate --report, or the --json of mc-pin validate --data."),
    html: Path = typer.Option(..., "--html", help="HTML page to write."),
) -> None:
    """Redraw the HTML report page from a saved REPORT.json."""
    from .page.render import read_report

    declare([report], ("--html", html, "html"))
    _write_html(html, read_report(report))


@command()
def compensate(
    calibrated: str = typer.Argument(..., help="Calibrated robot file (from mc-pin calibrate), or a name."),
    targets: Path = typer.Argument(..., help="CSV: pose, then x,y,z[,qw,qx,qy,qz] (world, m) or one column per arm joint."),
    out: Path = typer.Option(..., "--out", help="Commands CSV to write: pose, one column per actuator, ik_residual."),
    tool: str | None = ToolOpt,
    json: Path | None = JsonOpt,
) -> None:
    """Actuator commands of the calibrated controller for target tool poses or arm joints (the paper's step 3)."""
    from .compensation import compensate_file

    declare([_model_path(calibrated), targets], ("--out", out, "csv"), ("--json", json, "json"))
    mech = _load(calibrated, tool)
    summary = compensate_file(mech, targets, out, inputs=[_model_path(calibrated), mech.source])
    console.print(
        f"{out}: {summary['poses']} commands for {summary['target_kind']}, "
        f"max f^-1 residual {summary['max_ik_residual']:.3g}"
    )
    if summary["unreached_poses"]:
        shown = ", ".join(summary["unreached_poses"][:5]) + (" ..." if len(summary["unreached_poses"]) > 5 else "")
        console.print(f"[yellow]{len(summary['unreached_poses'])} targets not reached exactly (see ik_residual): {shown}[/yellow]")
    _write_json(json, summary)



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
    from .plots import sensitivity_plot
    from .sensitivity import sensitivity

    declare([_model_path(model)], ("--plot", plot, "plot"), ("--json", json, "json"))
    mech = _load(model, tool)
    ranking = sensitivity(_parameters(mech, None), poses, seed, _parse_ranges(ranges))
    table = Table(title=f"sensitivity over {poses} poses (tolerances 0.1 mm, 0.1 deg)")
    for column in ("rank", "parameter", "group", "RMS position error (mm)"):
        table.add_column(column)
    for k, row in enumerate(ranking.rows()[:top], start=1):
        table.add_row(str(k), row["parameter"], row["group"], f"{1e3 * row['rms_position_m']:.4f}")
    console.print(table)
    console.print("10 critical a_f: " + ", ".join(ranking.top(10, "a_f")))
    if plot is not None:
        sensitivity_plot(ranking.names, ranking.values, plot)
    _write_json(json, {"model": mech.source, "poses": poses, "ranking": ranking.rows(), "critical_a_f": ranking.top(10, "a_f")})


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

    from .outputs import write_text
    from .planning import plan
    from .simulation import reachable_poses

    declare([_model_path(model)], ("--out", out, "csv"), ("--json", json, "json"))
    mech = _load(model, tool)
    params = _parameters(mech, None)
    space = _workspace(mech, ranges)
    rng = np.random.default_rng(seed)
    with _progress("choosing poses", poses) as bar:
        result = plan(params, space, poses, candidates, criterion, rng, position_only, progress=bar.count, jobs=jobs)
    _, random_readings = reachable_poses(mech, space, np.random.default_rng(seed + 1), poses)
    random_observability = result.measure.observability(random_readings)
    table = Table(title=f"{poses} poses of {candidates} candidates, criterion {criterion}")
    for column in ("pose set", *result.observability):
        table.add_column(column)
    table.add_row("planned", *(f"{v:.3g}" for v in result.observability.values()))
    table.add_row("random", *(f"{v:.3g}" for v in random_observability.values()))
    console.print(table)
    if out is not None:
        names = [j.name for j in (mech.arm if space.space == "arm" else mech.actuated)]
        header = ["pose"] + ([f"{n}" for n in names] if space.space == "arm" else []) + [j.name for j in mech.actuated]
        lines = [",".join(header)]
        for k, (draw, reading) in enumerate(zip(result.draws, result.readings)):
            values = (list(draw) if space.space == "arm" else []) + list(reading)
            lines.append(",".join([f"p{k:03d}"] + [f"{v:.17g}" for v in values]))
        write_text(out, "\n".join(lines) + "\n", [mech.source])
    _write_json(json, {"criterion": criterion, "poses": poses, "planned": result.observability, "random": random_observability})


@command("paper-study")
def paper_study(
    seeds: int = typer.Option(20, "--seeds", min=1, max=MAX_COUNT, help="Seeds (actual robots) to average over."),
    json: Path | None = JsonOpt,
    plots: Path | None = typer.Option(None, "--plots", help="Folder for the PNG plots."),
    out: Path | None = typer.Option(None, "--out", help="Folder for everything: table.md, table.json, plots, a calibrated URDF and its report."),
    jobs: int = typer.Option(1, "--jobs", min=1, max=MAX_JOBS, help="Seeds run in parallel (joblib)."),
    dask_scheduler: str | None = typer.Option(None, "--dask-scheduler", help="Run the seeds on this Dask cluster."),
    plan_poses: bool = typer.Option(True, "--plan/--no-plan", help="Add row 3 with planned poses versus random ones."),
) -> None:
    """Reproduce the paper's section 5 on MultiCraft (Table II), paper mode against mc-pin mode."""
    import time

    from .outputs import write_json, write_text
    from .paper.multicraft import XACRO
    from .paper.study import ROWS, aggregate, markdown, paper_set, planned_poses, run_seeds
    from .plots import pose_errors_plot, reduction_plot, singular_values_plot

    start = time.perf_counter()
    if out is not None:
        plots = plots or out / "plots"
        json = json or out / "table.json"
    labels = ("row1_no_noise", "row2_noise", "row3_position_only")
    plot_files = [] if plots is None else [plots / "reduction.png"] + [
        plots / f"{kind}_{label}.png" for label in labels for kind in ("errors", "singular_values")
    ]
    out_files = [] if out is None else [out / name for name in ("table.md", "calibrated_row2_seed0.urdf", "calibrated_row2_seed0_report.json")]
    declare(
        [XACRO],
        ("--json", json, "json"),
        *[("--plots", path, "plot") for path in plot_files],
        *[("--out", path, "any") for path in out_files],
        folders=[("--out", out), ("--plots", plots)],
    )
    paper = paper_set()
    console.print("paper mode: 5 offsets + 10 critical a_f (" + ", ".join(paper.critical_a_f) + ") + 15 j_f")
    planned = None
    if plan_poses:
        with _progress("paper study: planning row 3's poses", ROWS[2][2]) as bar:
            planned = planned_poses(progress=bar.count)
    with _progress("paper study: seeds", seeds) as bar:
        results = run_seeds(seeds, paper, planned, jobs, dask_scheduler, progress=bar.advance)
    rows = [row for result in results for row in result["rows"]]
    table = aggregate(rows)
    elapsed = time.perf_counter() - start
    print(markdown(table), file=console.file)  # plain: the Markdown table must not be wrapped
    for row in table:
        if row["mode"] == "paper":
            console.print(
                f"paper mode, {row['poses']} poses: pinv norm {row['pinv_norm_before']:.3g} -> {row['pinv_norm_after']:.3g}; "
                "dropped most often: " + ", ".join(row["dropped_most_often"])
            )
    console.print(f"{seeds} seeds in {elapsed:.1f} s")
    document = {"rows": table, "per_seed": rows, "seeds": seeds, "seconds": elapsed, "critical_a_f": paper.critical_a_f}
    _write_json(json, document)
    first = results[0]["details"]
    if plots is not None:
        reduction_plot(table, plots / "reduction.png")
        for index, detail in first.items():
            label = labels[index]
            errors = {"paper": detail["paper_errors"], "mc-pin": detail["mcpin_errors"]}
            pose_errors_plot(errors, plots / f"errors_{label}.png", f"seed 0, {label.replace('_', ' ')}")
            singular_values_plot(
                {
                    "paper, 30 parameters": detail["paper_singular_values"][0],
                    "paper, after reduction": detail["paper_singular_values"][1],
                    "mc-pin, all parameters": detail["mcpin_singular_values"][0],
                    "mc-pin, identifiable": detail["mcpin_singular_values"][1],
                },
                plots / f"singular_values_{label}.png",
                f"seed 0, {label.replace('_', ' ')}",
            )
    if out is not None:
        write_text(out / "table.md", markdown(table))
        detail = first[1]
        write_text(out / "calibrated_row2_seed0.urdf", detail["calibrated_urdf"])
        write_json(out / "calibrated_row2_seed0_report.json", detail["report"])


if __name__ == "__main__":  # pragma: no cover
    main()
