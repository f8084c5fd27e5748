"""The command line's frame: the Typer app, option ranges and shared options, ``command``, ``declare`` and ``main``.

The command modules (:mod:`mc_pin.cli.model`, ``calibration``, ``validation``,
``compensation``, ``design``, ``paper``) register their commands on
:data:`app` with :func:`command`; they parse, call the library and print.
Everything heavy (numpy, Pinocchio, SciPy) is imported inside the command
that needs it, so ``mc-pin --help`` starts fast.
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

from ..exceptions import McPinError
from ..outputs import Outputs, active

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Kinematic calibration of parallel, parallel-serial and serial manipulators.",
)
console = Console()


def _print_version(value: bool) -> None:
    if value:
        from .. import __version__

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
        parse_ranges(items)
    except McPinError as error:
        raise typer.BadParameter(f"{error.what} (got '{error.where.removeprefix('--range ')}')") from None
    return items


def parse_ranges(items: list[str] | None) -> dict[str, tuple[float, float]]:
    """``--range`` values JOINT=LO:HI as {joint: (LO, HI)} (m or rad); ParameterError naming a malformed one."""
    from ..exceptions import ParameterError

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
        raise RuntimeError("declare() outside a command registered with mc_pin.cli.app.command")
    outputs.add_inputs(*inputs)
    for option, path in folders:
        outputs.folder(option, path)
    for option, path, kind in files:
        outputs.file(option, path, kind)
    if outputs.to_stdout:
        console.file = sys.stderr  # standard output carries the data
    outputs.check()
    return outputs


def model_path(model: str | Path | None) -> Path:
    """The file or folder a model name or path reads."""
    from ..robots import resolve

    return resolve(model).path


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app; a project error or a usage error (an unknown option, a
    bad option value) ends as one line ``mc-pin: error: ...`` and exit status 2."""
    from ..threads import single_blas_thread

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


def load_model(model: str, tool: str | None):
    """The mechanism of a robot name or path, with ``--tool``'s tool frame (:func:`mc_pin.robots.load_robot`)."""
    from ..exceptions import ParameterError
    from ..robots import load_robot

    if tool is not None and not tool.strip():
        raise ParameterError("--tool", "empty tool frame name", "name a frame or link, or leave --tool out for the robot's default tool")
    return load_robot(model, tool)


def save_json(path: Path | None, data: dict) -> None:
    """Write ``data`` to the ``--json`` file when one was given (staged with the command's other outputs)."""
    if path is not None:
        from ..outputs import write_json

        write_json(path, data)


def save_html(path: Path | None, document: dict) -> None:
    """Draw the report page from a REPORT.json document and write it; say its size and drawing time."""
    if path is None:
        return
    import time

    from ..outputs import write_text
    from ..page import page

    start = time.perf_counter()
    text = page(document)
    seconds = time.perf_counter() - start
    write_text(path, text)
    console.print(f"report page {path}: {len(text.encode('utf-8')) / 1024:.0f} kB, drawn in {seconds:.2f} s")


def pose_space(mech, ranges: list[str] | None, **options):
    """The pose distribution (simulation.workspace), saying in one line which joints take the default window."""
    from ..simulation import workspace

    space = workspace(mech, parse_ranges(ranges), **options)
    if space.note() is not None:
        console.print(f"[yellow]{space.note()}[/yellow]", soft_wrap=True)
    return space


def chosen_parameters(mech, patterns: list[str] | None):
    """The requested parameters: globs over all parameters the loops can absorb."""
    from ..pipeline import parameters

    return parameters(mech, patterns)


def show_progress(description: str, total: int | None = None):
    """The progress of a long step on stderr (:mod:`mc_pin.progress`: live on a terminal, lines off one)."""
    from ..progress import progress

    return progress(description, total)
