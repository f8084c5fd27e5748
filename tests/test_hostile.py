"""Hostile inputs at the command line: one class per kind of attack.

Every case asserts the same five things (:func:`refused`): exit status 2, a
single ``mc-pin: error:`` line on stderr naming the option or file, no
traceback, every input byte-for-byte untouched (SHA-256 of every file in the
test folder and of the bundled robot files) and no output or temporary file
left (the folder's listing is unchanged).  Commands run in-process through
``mc_pin.cli.main`` (an exception other than the CLI's exit would fail the
test with its traceback); a few run as subprocesses, as a user would.

The output classes are built from :data:`OUTPUTS`, the output options of
every command; a test checks that the table covers every command and path
option the CLI has, so a new command or option must be added there.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import subprocess
import sys
import typing
from dataclasses import dataclass
from pathlib import Path

import pytest

from mc_pin import cli

from conftest import FIVEBAR, REPO

URDF_DIR = REPO / "src" / "mc_pin" / "urdf"
BUNDLED = sorted(URDF_DIR.glob("*.xacro"))


@dataclass
class Run:
    code: int
    out: str
    err: str


def run(argv: list, capsys) -> Run:
    """``mc-pin ARGV`` in this process; a traceback would escape as an exception."""
    capsys.readouterr()
    try:
        cli.main([str(a) for a in argv])
        code = 0
    except SystemExit as exit:
        code = exit.code if isinstance(exit.code, int) else 1
    captured = capsys.readouterr()
    return Run(code, captured.out, captured.err)


def tree(folder: Path) -> dict:
    """Every entry under ``folder``: a file's SHA-256, a link's target, a folder's mark."""
    state = {}
    for path in sorted(folder.rglob("*")):
        if path.is_symlink():
            state[path] = ("link", os.readlink(path))
        elif path.is_file() and path.stat().st_size > 2**20:  # the sparse huge file: size and time
            state[path] = (path.stat().st_size, path.stat().st_mtime_ns)
        elif path.is_file():
            state[path] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            state[path] = "folder" if path.is_dir() else "special"
    return state


def bundled() -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in BUNDLED}


def one_error_line(result: Run) -> str:
    assert result.code == 2, (result.code, result.err[-2000:])
    assert "Traceback" not in result.err + result.out
    lines = [line for line in result.err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("mc-pin: error: "), lines
    return lines[0]


def refused(argv: list, folder: Path, capsys, *fragments: str) -> str:
    """Run ``argv``; assert the five properties; the error line."""
    before, robots = tree(folder), bundled()
    line = one_error_line(run(argv, capsys))
    for fragment in fragments:
        assert fragment in line, (fragment, line)
    assert tree(folder) == before, "an input changed or an output was left"
    assert bundled() == robots
    return line


# --- the world every case runs in ----------------------------------------------------------


@pytest.fixture()
def world(tmp_path) -> Path:
    """Inputs of every kind: a robot folder (URDF + sidecar YAML), a xacro with includes,
    data, targets, truth and a calibrated file; a symlink and a hard link to the robot,
    a folder symlink, a FIFO; an empty ``out`` folder for the outputs that are fine."""
    fivebar = tmp_path / "fivebar"
    fivebar.mkdir()
    for name in ("robot.urdf", "robot.yaml"):
        (fivebar / name).write_bytes((FIVEBAR / name).read_bytes())
    robot = tmp_path / "robot"
    robot.mkdir()
    for path in BUNDLED:
        (robot / path.name).write_bytes(path.read_bytes())
    (tmp_path / "data.csv").write_text("pose,mot1,mot2,x,y,z\np0,0.1,0.2,0.3,0.1,0.0\n")
    (tmp_path / "targets.csv").write_text("pose,x,y,z\nt0,0.05,-0.02,1.15\n")
    (tmp_path / "truth.json").write_text("{}\n")
    (tmp_path / "report.json").write_text('{"estimates": {}}\n')
    (tmp_path / "calibrated.urdf").write_bytes((FIVEBAR / "robot.urdf").read_bytes())
    os.symlink(fivebar / "robot.urdf", tmp_path / "link.json")
    os.link(fivebar / "robot.urdf", tmp_path / "hard.json")
    os.symlink(fivebar, tmp_path / "alias")
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "out").mkdir()
    return tmp_path


#: Per command: its arguments ({w} the world folder, the model a copy of the 5-bar folder,
#: or of the bundled xacro for paper-study), its output options (option -> kind) and the
#: inputs it reads among the world's files.
@dataclass(frozen=True)
class Command:
    args: tuple[str, ...]
    outputs: dict[str, str]
    inputs: tuple[str, ...] = ("fivebar/robot.urdf",)
    folders: tuple[str, ...] = ()


OUTPUTS: dict[str, Command] = {
    "info": Command(("info", "{w}/fivebar", "--tool", "effector"), {"--json": "json"}),
    "jacobians": Command(("jacobians", "{w}/fivebar", "--tool", "effector", "--poses", "1"), {"--json": "json"}),
    "simulate": Command(("simulate", "{w}/fivebar", "--tool", "effector", "--poses", "3"), {"--out": "csv", "--truth": "json"}),
    "calibrate": Command(
        ("calibrate", "{w}/fivebar", "{w}/data.csv", "--tool", "effector"), {"--out": "urdf", "--report": "json", "--html": "html"},
        ("fivebar/robot.urdf", "data.csv"),
    ),
    "validate": Command(
        ("validate", "{w}/fivebar", "{w}/calibrated.urdf", "--truth", "{w}/truth.json", "--tool", "effector"), {"--json": "json"},
        ("fivebar/robot.urdf", "calibrated.urdf", "truth.json"),
    ),
    "validate --data": Command(
        ("validate", "{w}/fivebar", "{w}/calibrated.urdf", "--data", "{w}/data.csv", "--tool", "effector"), {"--json": "json", "--html": "html"},
        ("fivebar/robot.urdf", "calibrated.urdf", "data.csv"),
    ),
    "crossval": Command(
        ("crossval", "{w}/fivebar", "{w}/data.csv", "--tool", "effector"), {"--json": "json"}, ("fivebar/robot.urdf", "data.csv")
    ),
    "compensate": Command(
        ("compensate", "{w}/fivebar", "{w}/targets.csv", "--tool", "effector"), {"--out": "csv", "--json": "json"},
        ("fivebar/robot.urdf", "targets.csv"),
    ),
    "sensitivity": Command(("sensitivity", "{w}/fivebar", "--tool", "effector", "--poses", "2"), {"--plot": "plot", "--json": "json"}),
    "plan": Command(("plan", "{w}/fivebar", "--tool", "effector", "--poses", "2"), {"--out": "csv", "--json": "json"}),
    "report": Command(("report", "{w}/report.json"), {"--html": "html"}, ("report.json",)),
    "paper-study": Command(("paper-study", "--seeds", "1", "--no-plan"), {"--json": "json"}, (), ("--out", "--plots")),
}

#: Path options that name inputs, not outputs.
INPUT_OPTIONS = {("validate", "--truth"), ("validate", "--data"), ("validate", "--training"), ("compensate", "--data")}

SUFFIX = {"json": ".json", "csv": ".csv", "urdf": ".urdf", "plot": ".png", "html": ".html"}
#: Commands that read no robot (their outputs cannot be aimed at one of its files).
ROBOTLESS = ("paper-study", "report")


def good(command: Command, world: Path, skip: str) -> list[str]:
    """Fine paths in ``out/`` for every output option but ``skip``."""
    args = []
    for option, kind in command.outputs.items():
        if option != skip:
            args += [option, str(world / "out" / f"{option.strip('-')}{SUFFIX[kind]}")]
    for option in command.folders:
        if option != skip:
            args += [option, str(world / "out" / option.strip("-"))]
    return args


def argv(name: str, world: Path, option: str, value) -> list[str]:
    command = OUTPUTS[name]
    return [a.format(w=world) for a in command.args] + good(command, world, option) + [option, str(value)]


FILE_OPTIONS = [(name, option) for name, command in OUTPUTS.items() for option in command.outputs]
FOLDER_OPTIONS = [(name, option) for name, command in OUTPUTS.items() for option in command.folders]
ALL_OPTIONS = FILE_OPTIONS + FOLDER_OPTIONS


@dataclass(frozen=True)
class Option:
    """One option of one command, read from the command's signature."""

    command: str
    name: str
    type: object
    low: float | None
    high: float | None
    checked: bool  # a callback validates its value (a choice of names)


def cli_options() -> list[Option]:
    """Every option of every command the CLI has now."""
    found = []
    for registered in cli.app.registered_commands:
        function = registered.callback.__wrapped__
        name = registered.name or function.__name__.replace("_", "-")
        hints = typing.get_type_hints(function)
        for parameter, spec in inspect.signature(function).parameters.items():
            declared = getattr(spec.default, "param_decls", None)
            if not declared or type(spec.default).__name__ != "OptionInfo":
                continue
            kind = hints[parameter]
            inner = [a for a in typing.get_args(kind) if a is not type(None)]
            kind = inner[0] if inner else kind
            found.append(
                Option(name, max(declared, key=len).split("/")[0], kind, spec.default.min, spec.default.max, spec.default.callback is not None)
            )
    return found


OPTIONS = cli_options()


def test_the_table_covers_every_command_and_path_option() -> None:
    """A command or path option the table does not know fails here: add it to OUTPUTS."""
    assert {o.command for o in OPTIONS} == {name.split()[0] for name in OUTPUTS}, "add the new command to OUTPUTS (its output options) in this file"
    for option in OPTIONS:
        if option.type is Path:
            modes = [spec for name, spec in OUTPUTS.items() if name.split()[0] == option.command]  # a command's modes: "validate --data"
            known = any(option.name in spec.outputs or option.name in spec.folders for spec in modes)
            assert known or (option.command, option.name) in INPUT_OPTIONS, f"{option.command} {option.name}: add it to OUTPUTS or INPUT_OPTIONS"


# --- 1. outputs onto inputs --------------------------------------------------------------


ONTO_INPUT = {
    "the robot file": "fivebar/robot.urdf",
    "a symlink to it": "link.json",
    "a hard link to it": "hard.json",
    "it through a folder symlink": "alias/robot.urdf",
    "the sidecar YAML": "fivebar/robot.yaml",
}


class TestOutputsOntoInputs:
    """Every output option of every command, onto an input in each disguise."""

    @pytest.mark.parametrize("disguise", list(ONTO_INPUT))
    @pytest.mark.parametrize("name, option", [case for case in FILE_OPTIONS if case[0] not in ROBOTLESS])
    def test_robot(self, world, capsys, name, option, disguise) -> None:
        target = world / ONTO_INPUT[disguise]
        kind = OUTPUTS[name].outputs[option]
        if kind == "plot":  # a plot with another suffix is refused for that first
            target = world / "link.png"
            os.symlink(world / "fivebar" / "robot.urdf", target)
        refused(argv(name, world, option, target), world, capsys, option, "refusing to overwrite an input file")

    @pytest.mark.parametrize("name, option", [case for case in FILE_OPTIONS if len(OUTPUTS[case[0]].inputs) > 1])
    def test_data(self, world, capsys, name, option) -> None:
        for source in OUTPUTS[name].inputs[1:]:
            refused(argv(name, world, option, world / source), world, capsys, option, "refusing to overwrite an input file")

    @pytest.mark.parametrize("name, option", [case for case in FILE_OPTIONS if case[0] not in ROBOTLESS])
    def test_xacro_include(self, world, capsys, name, option) -> None:
        args = argv(name, world, option, world / "robot" / "mdh_link.xacro")
        args[1] = str(world / "robot" / "multicraft.urdf.xacro")
        refused(args, world, capsys, option, "refusing to overwrite an input file")

    @pytest.mark.parametrize("option", ["--json", "--out", "--plots"])
    def test_paper_study_onto_the_bundled_robot(self, world, capsys, option) -> None:
        for name in ("multicraft.urdf.xacro", "mdh_link.xacro"):  # the robot and an include
            refused(argv("paper-study", world, option, URDF_DIR / name), world, capsys, option, "refusing to overwrite an input file")


# --- 2. outputs that cannot be written ---------------------------------------------------


BAD_PLACES = {
    "missing folder": ("nowhere/x{suffix}", "does not exist"),
    "under a file": ("data.csv/x{suffix}", "does not exist"),
    "a folder": ("out", "is a folder"),
    "a FIFO": ("fifo", "not a regular file"),
    "a special file system": ("/proc/mc-pin{suffix}", "not writable"),
}


class TestUnwritableOutputs:
    """Every output file option at a place that cannot take a file: refused before any work."""

    @pytest.mark.parametrize("place", list(BAD_PLACES))
    @pytest.mark.parametrize("name, option", FILE_OPTIONS)
    def test_file(self, world, capsys, name, option, place) -> None:
        pattern, fragment = BAD_PLACES[place]
        kind = OUTPUTS[name].outputs[option]
        target = pattern.format(suffix=SUFFIX[kind])
        if kind == "plot" and place in ("a FIFO",):
            os.mkfifo(world / "fifo.png")
            target = "fifo.png"
        refused(argv(name, world, option, target if target.startswith("/") else world / target), world, capsys, option, fragment)

    @pytest.mark.parametrize("name, option", FOLDER_OPTIONS)
    def test_folder(self, world, capsys, name, option) -> None:
        refused(argv(name, world, option, world / "data.csv"), world, capsys, option, "not a folder")
        refused(argv(name, world, option, world / "data.csv" / "sub"), world, capsys, option, "not a folder")
        refused(argv(name, world, option, "/proc/mc-pin-study"), world, capsys, option, "not writable")


# --- 3. outputs onto each other, '-' and formats -----------------------------------------


class TestOutputClashes:
    """Two outputs of one command onto one file; '-' twice or for a file kind; plot formats."""

    @pytest.mark.parametrize("name", [n for n, c in OUTPUTS.items() if len(c.outputs) > 1])
    def test_same_file(self, world, capsys, name) -> None:
        options = list(OUTPUTS[name].outputs)
        for first, second in [(a, b) for a in options for b in options if a != b]:
            args = argv(name, world, first, world / "out" / "same.json")
            args += [second, str(world / "out" / "same.json")]
            refused(args, world, capsys, "the same file as")

    def test_paper_study_files_inside_its_folders(self, world, capsys) -> None:
        study = world / "out" / "study"
        for option, path in (("--json", study / "table.md"), ("--json", study / "plots" / "reduction.png")):
            refused(["paper-study", "--seeds", "1", "--no-plan", "--out", study, option, path], world, capsys, "the same file as")
        refused(["paper-study", "--seeds", "1", "--no-plan", "--out", study, "--json", study / "plots"], world, capsys, "folder")

    @pytest.mark.parametrize("name", [n for n, c in OUTPUTS.items() if sum(k in ("json", "csv") for k in c.outputs.values()) > 1])
    def test_stdout_twice(self, world, capsys, name) -> None:
        streamable = [o for o, k in OUTPUTS[name].outputs.items() if k in ("json", "csv")]
        args = [a.format(w=world) for a in OUTPUTS[name].args] + [x for o in streamable for x in (o, "-")]
        refused(args, world, capsys, "standard output is already taken")

    @pytest.mark.parametrize("name, option", [case for case in FILE_OPTIONS if OUTPUTS[case[0]].outputs[case[1]] in ("plot", "urdf", "html")])
    def test_stdout_for_a_file_kind(self, world, capsys, name, option) -> None:
        refused(argv(name, world, option, "-"), world, capsys, option, "cannot go to standard output")

    @pytest.mark.parametrize("suffix", [".jpg", ".PNG.txt", ""])
    def test_plot_suffix(self, world, capsys, suffix) -> None:
        for name, option in [case for case in FILE_OPTIONS if OUTPUTS[case[0]].outputs[case[1]] == "plot"]:
            refused(argv(name, world, option, world / "out" / f"plot{suffix}"), world, capsys, option, ".png, .pdf, .svg")


def test_json_to_stdout_and_plots_in_their_format(tmp_path, capsys) -> None:
    """'-' gives the JSON alone on stdout (messages on stderr); a .pdf plot is a PDF, a .svg an SVG."""
    import json

    result = run(["sensitivity", "ur5", "--poses", "2", "--json", "-", "--plot", tmp_path / "s.pdf"], capsys)
    assert result.code == 0, result.err
    document = json.loads(result.out)
    assert document["poses"] == 2 and len(document["ranking"]) > 10
    assert (tmp_path / "s.pdf").read_bytes().startswith(b"%PDF-")
    assert run(["sensitivity", "ur5", "--poses", "2", "--plot", tmp_path / "s.svg"], capsys).code == 0
    assert b"<svg" in (tmp_path / "s.svg").read_bytes()[:500]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.pdf", "s.svg"]


def test_a_failed_commit_leaves_nothing(tmp_path, capsys, monkeypatch) -> None:
    """A disk that fills up while the set is written: one error line, no file of the set, no temporary."""
    from mc_pin import outputs

    real = outputs._temporary
    calls = []

    def full(path, data):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(outputs, "_temporary", full)
    line = refused(["simulate", "ur5", "--poses", "3", "--out", tmp_path / "d.csv", "--truth", tmp_path / "t.json"], tmp_path, capsys)
    assert "--truth" in line and "No space left on device" in line and len(calls) == 2
    assert list(tmp_path.iterdir()) == []
    study = tmp_path / "study"
    calls.clear()
    line = refused(["plan", "ur5", "--poses", "2", "--candidates", "4", "--out", tmp_path / "p.csv", "--json", tmp_path / "p.json"], tmp_path, capsys)
    assert "No space left on device" in line
    assert list(tmp_path.iterdir()) == [] and not study.exists()


def test_a_user_overwriting_the_robot_gets_one_line_in_a_subprocess(tmp_path) -> None:
    """As a user would: ``mc-pin info ROBOT --json ROBOT`` in a shell."""
    robot = tmp_path / "robot.urdf"
    robot.write_bytes((FIVEBAR / "robot.urdf").read_bytes())
    before = tree(tmp_path)
    result = subprocess.run(
        [sys.executable, "-m", "mc_pin.cli", "info", robot, "--tool", "effector", "--json", robot], capture_output=True, text=True
    )
    line = one_error_line(Run(result.returncode, result.stdout, result.stderr))
    assert "--json" in line and "refusing to overwrite an input file" in line
    assert tree(tmp_path) == before


# --- 4. option values --------------------------------------------------------------------


def bad_values(option: Option) -> list[str]:
    """Values a number or name option must refuse: not numbers, not finite, out of range."""
    if option.type is float:
        values = ["nan", "inf", "-inf", "1e999", "abc", ""]
        if option.low is not None:
            values.append(repr(option.low - max(1.0, abs(option.low))))
        if option.high is not None:
            values.append(repr(option.high * 10 + 1))
        return values
    if option.type is int:
        values = ["abc", "1.5", "nan", ""]
        values += [str(int(option.low) - 1)] if option.low is not None else []
        values += [str(int(option.high) + 1)] if option.high is not None else []
        return values
    if option.checked:
        return ["zzz", "", "LM "]
    return []


VALUE_CASES = [(o, v) for o in OPTIONS for v in bad_values(o)]


class TestOptionValues:
    """Every number and name option of every command with values of the wrong type, not
    finite or out of range: a usage error on one line naming the option."""

    def test_every_number_option_has_a_range(self) -> None:
        for option in OPTIONS:
            if option.type in (int, float):
                assert option.low is not None, f"{option.command} {option.name}: give it min= (and max=)"

    @pytest.mark.parametrize("option, value", VALUE_CASES, ids=[f"{o.command} {o.name}={v}" for o, v in VALUE_CASES])
    def test_bad_value(self, world, capsys, option, value) -> None:
        args = [a.format(w=world) for a in OUTPUTS[option.command].args] + good(OUTPUTS[option.command], world, option.name)
        refused(args + [option.name, value], world, capsys, option.name)

    RANGES = ["j=nan:1", "j=1:0", "j=0:inf", "=0:1", "j", "j=a:b", "j=1:1", "j=0:1e308"]

    @pytest.mark.parametrize("value", RANGES)
    @pytest.mark.parametrize("name", sorted({o.command for o in OPTIONS if o.name == "--range"}))
    def test_bad_range(self, world, capsys, name, value) -> None:
        args = [a.format(w=world) for a in OUTPUTS[name].args] + good(OUTPUTS[name], world, "--range")
        refused(args + ["--range", value], world, capsys, "--range")


# --- 5. degenerate robots and special input files ----------------------------------------


FIXED_ONLY = """<robot name="r"><link name="base"/><link name="tool"/>
<joint name="j" type="fixed"><parent link="base"/><child link="tool"/></joint></robot>"""
TOOL_ON_BASE = """<robot name="r"><link name="base"/><link name="tool"/><link name="arm"/>
<joint name="j" type="fixed"><parent link="base"/><child link="tool"/></joint>
<joint name="k" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
MODEL_COMMANDS = [name for name, spec in OUTPUTS.items() if "{w}/fivebar" in spec.args]


class TestDegenerateRobots:
    """A robot with no movable joint, or with none moving the tool, through every command
    that takes a robot: a project error at load, not a crash in Pinocchio."""

    @pytest.mark.parametrize("robot, fragment", [(FIXED_ONLY, "no movable joint"), (TOOL_ON_BASE, "no joint moves the tool")])
    @pytest.mark.parametrize("name", MODEL_COMMANDS)
    def test_command(self, world, capsys, name, robot, fragment) -> None:
        (world / "degenerate.urdf").write_text(robot)
        args = [a.format(w=world) for a in OUTPUTS[name].args] + good(OUTPUTS[name], world, "")
        args[1] = str(world / "degenerate.urdf")
        args = [a for a in args if a not in ("--tool", "effector")]
        refused(args, world, capsys, "degenerate.urdf", fragment)


SPECIAL = {
    "a character device": ("/dev/zero", "not a regular file"),
    "a FIFO": ("{w}/fifo", "not a regular file"),
    "a huge file": ("{w}/huge.urdf", "too large"),
    "a folder without robot files": ("{w}/out", "robot.urdf"),
}


class TestSpecialInputFiles:
    """Devices, FIFOs, huge files and folders given as robot, data, targets or truth file:
    refused from ``stat`` before a byte is read (no hang, no memory exhaustion)."""

    @pytest.mark.parametrize("kind", list(SPECIAL))
    @pytest.mark.parametrize("name", MODEL_COMMANDS)
    def test_robot(self, world, capsys, name, kind) -> None:
        path, fragment = SPECIAL[kind]
        if kind == "a huge file":
            with open(world / "huge.urdf", "wb") as stream:
                stream.truncate(300 * 2**20)  # sparse: no disk used
        args = [a.format(w=world) for a in OUTPUTS[name].args] + good(OUTPUTS[name], world, "")
        args[1] = path.format(w=world)
        refused(args, world, capsys, fragment)

    @pytest.mark.parametrize("kind", ["a character device", "a FIFO", "a huge file"])
    @pytest.mark.parametrize("name, index", [("calibrate", 2), ("compensate", 2)])
    def test_data(self, world, capsys, name, index, kind) -> None:
        path, fragment = SPECIAL[kind]
        if kind == "a huge file":
            with open(world / "huge.urdf", "wb") as stream:
                stream.truncate(300 * 2**20)
        args = [a.format(w=world) for a in OUTPUTS[name].args] + good(OUTPUTS[name], world, "")
        args[1], args[index] = "ur5", path.format(w=world)
        args = [a for a in args if a not in ("--tool", "effector")]
        refused(args, world, capsys, fragment)


# --- 6. a killed parallel study ------------------------------------------------------------


def _children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
class TestKilledParallelStudy:
    """``kill -9`` of a ``paper-study --jobs 2`` while its workers compute: no worker
    outlives it, nothing holds its stdout/stderr pipes, no file is left."""

    def test_kill(self, tmp_path) -> None:
        import signal
        import time

        before = bundled()
        process = subprocess.Popen(
            [sys.executable, "-m", "mc_pin.cli", "paper-study", "--seeds", "6", "--jobs", "2", "--no-plan", "--out", tmp_path / "study"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
        )
        workers: list[int] = []
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and process.poll() is None:
                workers = [p for p in _children(process.pid) if "loky" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
                if len(workers) >= 2:
                    break
                time.sleep(0.1)
            assert len(workers) >= 2, "the study's workers never started"
            time.sleep(1.0)  # they compute
            process.kill()
            process.wait(timeout=30)
            closed = threading_read(process)  # EOF only once no process holds the pipes
            assert closed, "a process still holds the study's stdout/stderr"
            deadline = time.monotonic() + 30  # loky's resource tracker cleans up, then ends
            while time.monotonic() < deadline and any(_alive(p) for p in workers):
                time.sleep(0.1)
            assert [p for p in workers if _alive(p)] == []
        finally:
            for pid in workers:
                if _alive(pid):
                    os.kill(pid, signal.SIGKILL)
        assert list(tmp_path.iterdir()) == []
        assert bundled() == before


def threading_read(process: subprocess.Popen, timeout: float = 60.0) -> bool:
    """Read stdout and stderr to EOF on threads; whether both closed within ``timeout`` s
    (loky's idle workers would keep them open for 300 s)."""
    import threading

    done = []
    threads = [threading.Thread(target=lambda s=s: (s.read(), done.append(s)), daemon=True) for s in (process.stdout, process.stderr)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout)
    return len(done) == 2


# --- 7. no silent bad result ---------------------------------------------------------------


@pytest.fixture(scope="module")
def ur5_data(tmp_path_factory) -> Path:
    """30 position-only UR5 poses from ``mc-pin simulate`` (the tool point on the last axis:
    the last joint's offset has no effect on positions)."""
    folder = tmp_path_factory.mktemp("ur5_data")
    with pytest.raises(SystemExit) as exit:
        cli.main(["simulate", "ur5", "--poses", "30", "--position-only", "--seed", "1",
                  "--out", str(folder / "d.csv"), "--truth", str(folder / "t.json")])
    assert exit.value.code == 0
    return folder / "d.csv"


def _copy_with(data: Path, folder: Path, edit) -> Path:
    """A copy of ``data`` with ``edit(header, rows)`` applied to its cells."""
    lines = [line.split(",") for line in data.read_text().splitlines()]
    edit(lines[0], lines[1:])
    path = folder / "edited.csv"
    path.write_text("\n".join(",".join(cells) for cells in lines) + "\n")
    return path


class TestSilentBadResults:
    """What used to give a number without a word: a parameter with no effect estimated from
    round-off, a sub-normal SD, an outlier ending in a bare 'did not converge'."""

    def test_a_parameter_with_no_effect_alone_is_refused(self, ur5_data, tmp_path, capsys) -> None:
        (tmp_path / "d.csv").write_bytes(ur5_data.read_bytes())
        args = ["calibrate", "ur5", tmp_path / "d.csv", "--out", tmp_path / "c.urdf", "--params", "wrist_3_joint.offset"]
        refused(args, tmp_path, capsys, "wrist_3_joint.offset", "no requested parameter has any effect")

    def test_a_parameter_with_no_effect_mixed_is_dropped(self, ur5_data, tmp_path, capsys) -> None:
        import json

        args = ["calibrate", "ur5", ur5_data, "--out", tmp_path / "c.urdf", "--report", tmp_path / "r.json",
                "--params", "wrist_3_joint.offset", "--params", "elbow_joint.offset"]
        assert run(args, capsys).code == 0
        report = json.loads((tmp_path / "r.json").read_text())
        assert list(report["estimates"]) == ["elbow_joint.offset"]
        assert "no effect" in json.dumps(report)

    @pytest.mark.parametrize("column, value", [("sd_pos", "1e-310"), ("sd_pos", "5.0"), ("sd_pos", "0")])
    def test_standard_deviations_of_no_sane_size_are_refused(self, ur5_data, tmp_path, capsys, column, value) -> None:
        def edit(header, rows):
            header.append(column)
            for row in rows:
                row.append("1e-4")
            rows[3][-1] = value

        data = _copy_with(ur5_data, tmp_path, edit)
        refused(["calibrate", "ur5", data, "--out", tmp_path / "c.urdf"], tmp_path, capsys, "edited.csv:row 5", column)

    def test_non_convergence_names_the_outlier(self, ur5_data, tmp_path, capsys) -> None:
        def edit(header, rows):
            x = header.index("x")
            rows[7][x] = repr(float(rows[7][x]) + 1.0)  # one reading 1 m off

        data = _copy_with(ur5_data, tmp_path, edit)
        pose = data.read_text().splitlines()[8].split(",")[0]
        line = refused(["calibrate", "ur5", data, "--out", tmp_path / "c.urdf", "--max-evaluations", "2"], tmp_path, capsys, "did not converge")
        assert f"worst poses {pose} (" in line and "outlier" in line
