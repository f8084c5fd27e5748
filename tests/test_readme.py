"""The README runs: every shell and Python block of README.md, executed as a user would.

How a user has the repository, and how this test maps it:

- The user cloned the repository and ran ``make``: the clone holds the
  tracked files and ``.venv`` (mc-pin installed, ``mc-pin`` in ``.venv/bin``).
  The README's commands are written to run from the clone's top folder (paths
  such as ``tests/models/5bar_linkage`` or ``scripts/robot_files.py``).
- The test builds that clone in a temporary folder, not the repository: a copy
  of the files git tracks (``git ls-files``, modification times kept, so
  ``make`` sees the venv as up to date) with ``.venv`` a link to the venv
  running the test, whose ``bin`` is first on ``PATH``.  Whatever a block
  writes stays in the temporary folder; nothing of the repository is reachable
  but through the copy, and ``mc_pin`` is imported from the installed package.
- Blocks run in README order in that one folder (a later block may use what
  an earlier one wrote, as a reader going down the page would): shell blocks
  (`sh`, `bash`, `shell`) with ``bash -e -o pipefail``, Python blocks as a
  script of their own with ``.venv/bin/python``.  Other languages (``xml``,
  ``yaml``, ``text``...) show file contents and are not run.

Markers, an HTML comment on the line before a block's fence (blank lines in
between allowed):

- ``<!-- readme-test: skip (REASON) -->``: never run (the network, a cluster,
  the test suite itself).
- ``<!-- readme-test: slow (REASON) -->``: run only with the environment
  variable ``MC_PIN_README_FULL=1`` (``make readme-test``), not in ``make test``.
- ``<!-- readme-test: reduce --OPTION VALUE ... (REASON) -->``: in ``make test``
  each ``--OPTION N`` of the block is run with VALUE instead (each option must
  occur in the block); with ``MC_PIN_README_FULL=1`` the block runs as written.

The reason is required.  ``make test`` runs the blocks without a marker and
the reduced ones (a block there must not need what a slow block writes);
``make readme-test`` runs every block but the skipped ones, as written.

Every other block must exit with status 0; a marker this test does not know,
a skip without a reason or a stale ``reduce`` option fails the test.  What
cannot run is still checked: every ``mc-pin ...`` of the README, in prose or
in a skipped block, names a command and options the command line has.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
#: Set to 1 to run the blocks marked ``reduce`` at the sizes the README gives.
FULL = os.environ.get("MC_PIN_README_FULL", "") not in ("", "0")
SHELL = ("sh", "bash", "shell")
PYTHON = ("python", "py")
#: Languages shown, not run (file contents).
SHOWN = ("xml", "yaml", "text", "json", "csv", "console-output")
TIMEOUT = 900  # seconds per block

FENCE = re.compile(r"^(?P<indent>\s*)```(?P<lang>[\w-]*)\s*$")
MARKER = re.compile(r"^\s*<!--\s*readme-test:\s*(?P<body>.*?)\s*-->\s*$")
SKIP = re.compile(r"^(?P<kind>skip|slow)\s+\((?P<reason>.+)\)$")
REDUCE = re.compile(r"^reduce\s+(?P<options>(?:--[\w-]+\s+\S+\s+)+)\((?P<reason>.+)\)$")


class ReadmeError(ValueError):
    """A README block or marker the test cannot honour (unknown marker, no reason...)."""


@dataclass(frozen=True)
class Block:
    """One fenced code block of the README."""

    line: int  # 1-based line of the opening fence
    language: str
    code: str
    skip: str | None = None  # the reason, for a skipped block
    slow: str | None = None  # the reason, for a block run by make readme-test only
    reduce: tuple[tuple[str, str], ...] = ()  # (option, value) pairs
    reason: str | None = None

    def runnable(self, full: bool) -> bool:
        """Whether the block runs: a shell or Python block, not skipped, not slow unless ``full``."""
        return self.language in SHELL + PYTHON and self.skip is None and (full or self.slow is None)

    def command(self, full: bool) -> str:
        """The code to run: reduced sizes unless ``full``."""
        code = self.code
        if full:
            return code
        for option, value in self.reduce:
            pattern = re.compile(rf"(?<!\S){re.escape(option)}(\s+|=)\S+")
            if not pattern.search(code):
                raise ReadmeError(f"README.md:{self.line}: the reduce marker names {option}, which the block does not have")
            code = pattern.sub(lambda m, option=option, value=value: f"{option}{m.group(1)}{value}", code)
        return code


def parse(text: str) -> list[Block]:
    """Every fenced block of a Markdown text with its marker.

    Raises:
        ReadmeError: an unclosed fence, a fence without a language, or a marker
            that is not ``skip (reason)`` or ``reduce --OPTION VALUE ... (reason)``.
    """
    lines = text.splitlines()
    blocks: list[Block] = []
    k = 0
    while k < len(lines):
        match = FENCE.match(lines[k])
        if match is None:
            k += 1
            continue
        start, indent, language = k, match["indent"], match["lang"].lower()
        if not language:
            raise ReadmeError(f"README.md:{start + 1}: a code block without a language (sh, python, xml...)")
        end = start + 1
        while end < len(lines) and not re.match(rf"^{re.escape(indent)}```\s*$", lines[end]):
            end += 1
        if end == len(lines):
            raise ReadmeError(f"README.md:{start + 1}: the code block is not closed")
        body = "\n".join(line[len(indent):] if line.startswith(indent) else line.lstrip() for line in lines[start + 1 : end])
        blocks.append(_with_marker(Block(start + 1, language, body + "\n"), lines, start))
        k = end + 1
    return blocks


def _with_marker(block: Block, lines: list[str], fence: int) -> Block:
    """The block with the marker of the nearest non-blank line before its fence, if that is one."""
    k = fence - 1
    while k >= 0 and not lines[k].strip():
        k -= 1
    match = MARKER.match(lines[k]) if k >= 0 else None
    if match is None:
        if k >= 0 and "readme-test" in lines[k]:
            raise ReadmeError(f"README.md:{k + 1}: a readme-test marker not of the form <!-- readme-test: ... -->")
        return block
    body = match["body"]
    skip, reduce = SKIP.match(body), REDUCE.match(body)
    if skip is not None:
        reason = skip["reason"].strip()
        return Block(block.line, block.language, block.code, reason=reason, **{skip["kind"]: reason})
    if reduce is not None:
        words = reduce["options"].split()
        pairs = tuple(zip(words[::2], words[1::2]))
        return Block(block.line, block.language, block.code, reduce=pairs, reason=reduce["reason"].strip())
    raise ReadmeError(
        f"README.md:{k + 1}: unknown marker '{body}' (expected 'skip (REASON)', 'slow (REASON)' or 'reduce --OPTION VALUE ... (REASON)')"
    )


def make_clone(folder: Path, venv: Path) -> Path:
    """The user's clone in ``folder``: the tracked files of the repository (as they are in the
    working tree, times kept) and ``.venv`` linked to ``venv``."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, check=True, capture_output=True,
    ).stdout.decode()
    for name in sorted(set(filter(None, listed.split("\0")))):
        source = REPO / name
        if not (source.exists() or source.is_symlink()):  # deleted in the working tree
            continue
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target, follow_symlinks=False)
    (folder / ".venv").symlink_to(venv, target_is_directory=True)
    return folder


@dataclass(frozen=True)
class Outcome:
    block: Block
    status: int | None  # None: timed out
    seconds: float
    output: str

    def describe(self) -> str:
        status = "timed out" if self.status is None else f"exit {self.status}"
        tail = "\n".join(self.output.splitlines()[-40:])
        return f"README.md:{self.block.line} ({self.block.language}) {status} after {self.seconds:.1f} s:\n{self.block.code}--- output ---\n{tail}"


def run_block(block: Block, clone: Path, full: bool, timeout: float = TIMEOUT) -> Outcome:
    """Run one block in the clone with the venv's bin first on PATH."""
    venv_bin = clone / ".venv" / "bin"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "MC_PIN_README_FULL")}
    env.update(PATH=f"{venv_bin}{os.pathsep}{env.get('PATH', '')}", VIRTUAL_ENV=str(clone / ".venv"), HOME=env.get("HOME", str(clone)))
    code = block.command(full)
    if block.language in PYTHON:
        script = clone / f".readme_block_{block.line}.py"
        script.write_text(code, encoding="utf-8")
        argv = [str(venv_bin / "python"), str(script)]
    else:
        argv = ["bash", "-e", "-o", "pipefail", "-c", code]
    start = time.perf_counter()
    try:
        done = subprocess.run(argv, cwd=clone, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as expired:
        output = (expired.stdout or b"").decode(errors="replace") if isinstance(expired.stdout, bytes) else (expired.stdout or "")
        return Outcome(block, None, time.perf_counter() - start, output)
    return Outcome(block, done.returncode, time.perf_counter() - start, done.stdout + done.stderr)


def run_readme(text: str, clone: Path, full: bool = FULL) -> tuple[list[Outcome], list[Block]]:
    """Run every runnable block of ``text`` in order; returns the outcomes and the blocks not run."""
    blocks = parse(text)
    for block in blocks:
        if block.language not in SHELL + PYTHON + SHOWN:
            raise ReadmeError(f"README.md:{block.line}: language '{block.language}' is neither run ({', '.join(SHELL + PYTHON)}) nor shown")
    outcomes = [run_block(block, clone, full) for block in blocks if block.runnable(full)]
    return outcomes, [block for block in blocks if block.language in SHELL + PYTHON and not block.runnable(full)]


def _venv() -> Path:
    return Path(sys.prefix)


def test_readme_runs(tmp_path, capsys):
    """Every unmarked shell and Python block of README.md exits with status 0 in a user's clone."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout: the README test needs the repository's tracked files")
    clone = make_clone(tmp_path / "clone", _venv())
    outcomes, skipped = run_readme(README.read_text(encoding="utf-8"), clone)
    with capsys.disabled():
        for outcome in outcomes:
            reduced = "" if FULL or not outcome.block.reduce else " (reduced: " + " ".join(f"{o} {v}" for o, v in outcome.block.reduce) + ")"
            print(f"\nREADME.md:{outcome.block.line}: exit {outcome.status}, {outcome.seconds:.1f} s{reduced}", end="")
        for block in skipped:
            why = f"skipped ({block.skip})" if block.skip else f"slow, run by make readme-test ({block.slow})"
            print(f"\nREADME.md:{block.line}: {why}", end="")
    assert outcomes, "no runnable block found in README.md"
    failed = [outcome for outcome in outcomes if outcome.status != 0]
    assert not failed, "\n\n".join(outcome.describe() for outcome in failed)


# --- the test itself: it can fail, and it honours its markers --------------------------------


def _clone(tmp_path: Path) -> Path:
    folder = tmp_path / "clone"
    folder.mkdir(parents=True)
    (folder / ".venv").symlink_to(_venv(), target_is_directory=True)
    return folder


def test_a_failing_command_fails(tmp_path):
    """A broken command (a misspelt option) is reported with its line, status and output."""
    text = "# t\n\n```sh\nmc-pin --version\n```\n\ntext\n\n```sh\nmc-pin info multicraft --no-such-option\n```\n"
    outcomes, _ = run_readme(text, _clone(tmp_path))
    assert [o.status for o in outcomes] == [0, 2]
    assert outcomes[1].block.line == 9 and "mc-pin: error:" in outcomes[1].output
    assert "README.md:9 (sh) exit 2" in outcomes[1].describe()


def test_a_middle_command_failing_fails_its_block(tmp_path):
    """bash -e: a failing command before the last one of a block fails the block; so does a failing pipe."""
    text = "```sh\nfalse\ntrue\n```\n\n```sh\nfalse | cat\n```\n\n```python\nraise SystemExit(3)\n```\n"
    outcomes, _ = run_readme(text, _clone(tmp_path))
    assert [o.status for o in outcomes] == [1, 1, 3]


def test_blocks_share_the_clone_and_see_the_venv(tmp_path):
    """A later block reads what an earlier one wrote; mc_pin is the installed package, not the repository's src."""
    text = (
        "```sh\necho 1 > written.txt\n```\n\n"
        "```python\nimport pathlib, mc_pin\nassert pathlib.Path('written.txt').read_text() == '1\\n'\n"
        "assert not pathlib.Path(mc_pin.__file__).is_relative_to(pathlib.Path.cwd())\n```\n"
    )
    outcomes, _ = run_readme(text, _clone(tmp_path))
    assert [o.status for o in outcomes] == [0, 0], [o.output for o in outcomes]


def test_markers(tmp_path):
    """skip needs a reason; reduce replaces its options' values unless full, and refuses an option the block lacks."""
    text = (
        "<!-- readme-test: skip (needs the network) -->\n```sh\nfalse\n```\n\n"
        "<!-- readme-test: reduce --seeds 1 --poses 3 (minutes) -->\n\n```sh\necho --seeds 20 --poses=70\n```\n"
    )
    blocks = parse(text)
    assert blocks[0].skip == "needs the network" and not blocks[0].runnable(full=True)
    assert blocks[1].command(full=False) == "echo --seeds 1 --poses=3\n"
    assert blocks[1].command(full=True) == "echo --seeds 20 --poses=70\n"
    outcomes, skipped = run_readme(text, _clone(tmp_path), full=False)
    assert [o.output for o in outcomes] == ["--seeds 1 --poses=3\n"] and [b.line for b in skipped] == [2]
    (slow,) = parse("<!-- readme-test: slow (minutes) -->\n```python\nprint(1)\n```\n")
    assert slow.slow == "minutes" and slow.runnable(full=True) and not slow.runnable(full=False)
    outcomes, not_run = run_readme("<!-- readme-test: slow (x) -->\n```sh\nfalse\n```\n", _clone(tmp_path / "slow"), full=False)
    assert outcomes == [] and len(not_run) == 1
    stale = parse("<!-- readme-test: reduce --jobs 1 (x) -->\n```sh\necho\n```\n")[0]
    with pytest.raises(ReadmeError, match="--jobs"):
        stale.command(full=False)
    for bad in ("<!-- readme-test: skip -->", "<!-- readme-test: later (x) -->", "<!-- readme-test skip (x) -->"):
        with pytest.raises(ReadmeError):
            parse(bad + "\n```sh\ntrue\n```\n")
    with pytest.raises(ReadmeError, match="without a language"):
        parse("```\ntrue\n```\n")
    with pytest.raises(ReadmeError, match="not closed"):
        parse("```sh\ntrue\n")


def test_indented_blocks_are_dedented():
    """A block inside a list item (indented fence) runs without its indentation."""
    (block,) = parse("- item:\n\n  ```sh\n  mc-pin info\n    continued\n  ```\n")
    assert block.code == "mc-pin info\n  continued\n"


# --- what the README and the repository point to ---------------------------------------------

#: Project notes that live outside the repository: nothing in it may cite them.
OUTSIDE = ("DESIGN" + ".md", "PINOCCHIO" + "_NOTES", "../" + "shared", "/work/" + "shared")


def _tracked() -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, check=True, capture_output=True).stdout.decode()
    return [REPO / name for name in listed.split("\0") if name and (REPO / name).is_file()]


def test_the_repository_stands_on_its_own():
    """No tracked file (README, docstrings, comments, robot files) cites notes that are not in the repository."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    cited = []
    for path in _tracked():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:  # images
            continue
        for number, line in enumerate(text.splitlines(), start=1):
            cited += [f"{path.relative_to(REPO)}:{number}: {name}" for name in OUTSIDE if name in line]
    assert not cited, "\n".join(cited)


def test_readme_links_exist():
    """Every relative link and image of README.md, and every path of the repository it names
    (``scripts/...``, ``tests/...``, ``docs/...``, ``src/...``), is a file or folder of the repository."""
    text = README.read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    local = [t.split("#")[0] for t in targets if not re.match(r"^(\w+:|#)", t)]
    assert local, "no relative link found"
    named = [m.rstrip(".,;:") for m in re.findall(r"(?<![\w/.])(?:scripts|tests|docs|src)/[\w./-]+", text)]
    missing = [t for t in local + [n for n in named if "*" not in n] if not (REPO / t).exists()]
    assert not missing, missing


def test_the_readme_runs_what_make_demo_runs():
    """The paper-study block the README says make demo runs is the Makefile's demo recipe."""
    recipe = re.search(r"^demo:.*\n\t(?P<command>.+)$", (REPO / "Makefile").read_text(encoding="utf-8"), re.MULTILINE)
    assert recipe is not None, "no demo target in the Makefile"
    command = recipe["command"].replace("$(VENV)/bin/", "").strip()
    quoted = [
        line.split("#")[0].strip()
        for block in parse(README.read_text(encoding="utf-8"))
        for line in block.code.splitlines()
        if "what make demo runs" in line
    ]
    assert quoted == [command]


def _mc_pin_options() -> dict[str, set[str]]:
    """Every command of the command line with its options (and the root's, under '')."""
    import typer.main

    from mc_pin.cli import app

    group = typer.main.get_command(app)
    options = {name: {o for p in command.params for o in (*p.opts, *p.secondary_opts)} | {"--help"} for name, command in group.commands.items()}
    options[""] = {o for p in group.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}
    return options


def test_every_mc_pin_command_the_readme_names_exists_with_its_options():
    """In prose (`mc-pin ...` spans) and in every block, skipped ones included: known commands and options only."""
    import shlex

    text = README.read_text(encoding="utf-8")
    commands = re.findall(r"`(mc-pin [^`]+)`", text)
    for block in parse(text):
        if block.language in SHELL:
            commands += [line.split(" #")[0] for line in block.code.splitlines() if line.startswith("mc-pin ")]
    known, wrong = _mc_pin_options(), []
    assert len(commands) > 20, commands
    for line in commands:
        words = shlex.split(line)[1:]
        name = "" if not words or words[0].startswith("-") else words[0]
        if name in ("...", "COMMAND"):  # prose about commands in general ("mc-pin ...")
            continue
        if name not in known:
            wrong.append(f"{line}: no command '{name}'")
            continue
        wrong += [f"{line}: '{name}' has no option {w}" for w in words if w.startswith("--") and w.split("=")[0] not in known[name]]
    assert not wrong, "\n".join(wrong)
