"""Writing outputs: declared up front, checked before any work, written whole or not at all.

Every command declares the files and folders it will write before it computes
anything, in one :class:`Outputs` set used as a context manager::

    outputs = Outputs(inputs=[robot_path, data_path])     # files that must survive
    outputs.file("--out", out, kind="urdf")               # None (option not given) is skipped
    outputs.file("--report", report, kind="json")         # kind "json" also takes "-" (stdout)
    outputs.file("--plot", plot, kind="plot")             # .png, .pdf or .svg, else refused
    outputs.folder("--out", folder)                       # made at commit, files inside declared too
    with outputs:                                         # checks everything, raises OutputError
        ...                                               # the work
        write_urdf(mech, out)                             # staged in memory, not yet on disk
    # leaving the block without an exception commits the set; an exception
    # (an error, Ctrl-C) discards it: nothing is written.

Checks (:meth:`Outputs.check`, run on entering the block): every output is
resolved (``~``, symlinks of the path and of its folders); it is refused when
it is an input or a file read with one (a robot folder's ``robot.urdf`` and
``robot.yaml``, a ``robot.urdf``'s sidecar ``robot.yaml``, the files a xacro
file includes), the same file as an input through a hard link (same
``st_dev``/``st_ino``), another output of the same command, an existing folder
or special file (device, FIFO, socket), a file whose suffix does not fit its
kind, or when its folder does not exist (and is not a declared output folder)
or cannot be written (probed by creating a temporary file there).  ``-``
means standard output, for one output of a kind that allows it.

While the block runs, :func:`write_bytes` (and so :func:`write_text`,
:func:`write_json`, ``export.write_urdf``, ``measurements.save``, the plots of
``report``) stages the bytes of a declared output in memory; writing a path
that was not declared raises ``RuntimeError`` (a bug: the command did not
declare it, so it was not checked).  The commit makes the declared folders,
writes every file to a temporary file in its destination folder (fsync'ed),
then renames them all, with SIGINT and SIGTERM held back, so a killed or
interrupted command leaves either the old files or all the new ones.  OS
errors (disk full, read-only file system) become :class:`OutputError` and
remove the temporary files.  Outside an ``Outputs`` block the same functions
write one file atomically at once (library use).

Adding a command or an output option: declare each output on the command's
``Outputs`` with the option's name (the error names it), pass every file the
command reads as an input, and do the work inside the ``with`` block.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import re
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .exceptions import OutputError

#: Standard output as a path.
STDOUT = "-"

#: Output kinds and the suffixes they accept (an empty tuple: any suffix).  A plot's
#: format follows its suffix, so a plot with another suffix is refused.
SUFFIXES: dict[str, tuple[str, ...]] = {
    "any": (),
    "json": (),
    "csv": (),
    "urdf": (),
    "text": (),
    "html": (),
    "plot": (".png", ".pdf", ".svg"),
}

#: Kinds that may go to standard output as ``-`` (text a user pipes on).
STREAMABLE = {"json", "csv", "text"}

#: A xacro include with a relative file name (``$(find ...)`` names are not followed).
_INCLUDE = re.compile(r"""<xacro:include\s[^>]*filename\s*=\s*["']([^"'$]+)["']""")

#: Larger files are not read to look for includes.
_INCLUDE_SCAN_LIMIT = 16 * 2**20

_ACTIVE: contextvars.ContextVar[Outputs | None] = contextvars.ContextVar("mc_pin_outputs", default=None)


def _with_companions(source: Path) -> list[Path]:
    """An input and the files read with it: a robot folder's robot.urdf and robot.yaml,
    a robot.urdf's sibling robot.yaml, the files a xacro file includes."""
    found: list[Path] = []
    pending = [source]
    while pending:
        item = pending.pop()
        if item in found:
            continue
        found.append(item)
        if item.is_dir():
            pending += [item / "robot.urdf", item / "robot.yaml"]
        elif item.name == "robot.urdf":
            pending.append(item.with_name("robot.yaml"))
        elif item.suffix == ".xacro" and item.is_file():
            try:
                if item.stat().st_size > _INCLUDE_SCAN_LIMIT:
                    continue
                text = item.read_text(encoding="utf-8", errors="replace")
            except OSError:
                continue
            pending += [item.parent / name for name in _INCLUDE.findall(text)]
    return found


def _resolved(path: Path) -> Path:
    return Path(os.path.abspath(path.expanduser())).resolve()


def _same_file(a: Path, b: Path) -> bool:
    """The same path after resolving links, or the same inode (a hard link)."""
    if _resolved(a) == _resolved(b):
        return True
    try:
        sa, sb = a.stat(), b.stat()
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_not_input(path: str | Path, inputs: Iterable[str | Path]) -> Path:
    """Refuse an output path that is one of the inputs (same file after resolving links,
    or a hard link to it), or a file read with one (a robot's sidecar YAML, a xacro include)."""
    path = Path(path)
    if str(path) == STDOUT:
        return path
    for source in [companion for given in inputs if str(given) != STDOUT for companion in _with_companions(Path(given))]:
        if _same_file(path, source):
            raise OutputError(str(path), "refusing to overwrite an input file", "choose another output path")
    return path


@dataclass
class _Declared:
    option: str
    path: Path
    kind: str
    folder: bool = False
    data: bytes | None = field(default=None, repr=False)


class Outputs:
    """The outputs of one command: declared, checked before the work, committed whole.

    Args:
        inputs: Every file or folder the command reads (robot files, data, truth...).
    """

    def __init__(self, inputs: Iterable[str | Path | None] = ()) -> None:
        self.inputs = [Path(p) for p in inputs if p is not None]
        self.declared: list[_Declared] = []
        self._token: contextvars.Token | None = None
        self._lock = threading.Lock()
        self._checked = False
        #: The files written by the last commit.
        self.written: list[Path] = []

    # --- declaring -------------------------------------------------------------------

    def add_inputs(self, *inputs: str | Path | None) -> None:
        """More files the command reads (before :meth:`check`)."""
        self.inputs += [Path(p) for p in inputs if p is not None]

    def file(self, option: str, path: str | Path | None, kind: str = "any") -> Path | None:
        """Declare the file ``path`` written for ``option`` (nothing when ``path`` is None)."""
        if path is None:
            return None
        if kind not in SUFFIXES:
            raise ValueError(f"unknown output kind {kind!r}")
        self.declared.append(_Declared(option, Path(path), kind))
        return Path(path)

    def folder(self, option: str, path: str | Path | None) -> Path | None:
        """Declare an output folder (made at commit if missing); its files are declared with :meth:`file`."""
        if path is None:
            return None
        self.declared.append(_Declared(option, Path(path), "folder", folder=True))
        return Path(path)

    @property
    def to_stdout(self) -> bool:
        """Whether one output is standard output (the command's own messages then go to stderr)."""
        return any(str(d.path) == STDOUT for d in self.declared)

    # --- checking --------------------------------------------------------------------

    def check(self) -> None:
        """Refuse, before any work, every output that could not be written or would destroy something.

        Raises:
            OutputError: naming the option and the path.
        """
        streams = [d for d in self.declared if str(d.path) == STDOUT]
        if len(streams) > 1:
            raise OutputError(f"{streams[1].option} -", "standard output is already taken by " + streams[0].option)
        folders = [d for d in self.declared if d.folder]
        self._checked = False
        for item in self.declared:
            where = f"{item.option} {item.path}"
            if str(item.path) == STDOUT:
                if item.kind not in STREAMABLE:
                    raise OutputError(f"{item.option} -", f"a {item.kind} output cannot go to standard output", "give a file name")
                continue
            if not str(item.path).strip():
                raise OutputError(item.option, "empty output path")
            try:
                check_not_input(item.path, self.inputs)
            except OutputError as error:
                raise OutputError(where, error.what, error.hint) from None
            self._check_others(item, where)
            self._check_destination(item, where, folders)
            self._check_kind(item, where)
        self._checked = True

    def _check_kind(self, item: _Declared, where: str) -> None:
        allowed = SUFFIXES.get(item.kind, ())
        if allowed and item.path.suffix.lower() not in allowed:
            shown = item.path.suffix or "no suffix"
            raise OutputError(where, f"a {item.kind} output must end in {', '.join(allowed)} (got {shown})", "rename the output")

    def _check_others(self, item: _Declared, where: str) -> None:
        for other in self.declared:
            if other is item or str(other.path) == STDOUT or (item.folder and other.folder):
                continue
            if _same_file(item.path, other.path):
                if item.folder or other.folder:
                    raise OutputError(where, f"a file and an output folder at once ({other.option} {other.path})", "give a file name")
                raise OutputError(where, f"the same file as {other.option} {other.path}", "give each output its own path")

    def _check_destination(self, item: _Declared, where: str, folders: list[_Declared]) -> None:
        path = item.path.expanduser()
        try:
            mode = path.stat().st_mode if path.exists() else None  # a dangling symlink is replaced, not followed
        except OSError as error:
            raise OutputError(where, f"cannot be examined: {error.strerror or error}") from None
        if item.folder:
            if mode is not None and not stat.S_ISDIR(mode):
                raise OutputError(where, "exists and is not a folder", "choose another output folder")
            _probe(_existing_ancestor(path), where)
            return
        if mode is not None and stat.S_ISDIR(mode):
            raise OutputError(where, "is a folder", "give a file name")
        if mode is not None and not stat.S_ISREG(mode):
            raise OutputError(where, "is not a regular file (a device, FIFO or socket)", "give a regular file name")
        parent = path.parent
        made = any(_resolved(parent).is_relative_to(_resolved(f.path)) for f in folders)
        if not made and not parent.is_dir():
            raise OutputError(where, f"folder '{parent}' does not exist", "create it first")
        _probe(_existing_ancestor(parent), where)

    # --- staging and committing ------------------------------------------------------

    def __enter__(self) -> Outputs:
        """Check the declared outputs, then collect what is written until the block ends."""
        self.check()
        self._token = _ACTIVE.set(self)
        return self

    def __exit__(self, kind, error, trace) -> None:
        """Commit without an exception, discard with one (an error, Ctrl-C)."""
        if self._token is not None:
            _ACTIVE.reset(self._token)
            self._token = None
        if kind is None:
            self.written = self.commit()
        else:
            self.discard()

    @contextlib.contextmanager
    def collecting(self) -> Iterator[Outputs]:
        """Like ``with outputs:`` but the outputs are declared and :meth:`check` ed inside
        the block (the command line declares them from a command's options)."""
        self._token = _ACTIVE.set(self)
        try:
            yield self
        except BaseException:
            self.__exit__(BaseException, None, None)
            raise
        self.__exit__(None, None, None)

    def stage(self, path: str | Path, data: bytes) -> Path:
        """Keep ``data`` for the declared output ``path`` until the commit."""
        path = Path(path)
        if not self._checked:
            raise RuntimeError(f"output {path} written before the command's outputs were checked")
        with self._lock:
            for item in self.declared:
                same = item.path == path or (str(path) != STDOUT and str(item.path) != STDOUT and _resolved(item.path) == _resolved(path))
                if not item.folder and same:
                    item.data = bytes(data)
                    return path
        raise RuntimeError(f"output {path} was not declared on the command's Outputs (so it was not checked)")

    def discard(self) -> None:
        for item in self.declared:
            item.data = None

    def commit(self) -> list[Path]:
        """Make the declared folders, then write every staged file: temporary files first, renames last.

        Raises:
            OutputError: an OS error, naming the output; the temporary files and the
                folders made are removed.
        """
        staged = [item for item in self.declared if item.data is not None]
        files = [item for item in staged if str(item.path) != STDOUT]
        temporaries: list[str] = []
        made: list[Path] = []
        try:
            for item in [item for item in self.declared if item.folder] + files:
                with _naming(item):
                    made += _make_folders(item.path if item.folder else item.path.parent, f"{item.option} {item.path}")
            for item in files:
                with _naming(item):
                    temporaries.append(_temporary(item.path, item.data))
            with _signals_held():
                for item, temporary in zip(files, temporaries):
                    with _naming(item):
                        os.replace(temporary, item.path)
                temporaries.clear()
        except BaseException:
            _roll_back(temporaries, made)
            self.discard()
            raise
        for item in staged:
            if str(item.path) == STDOUT:
                _to_stdout(item.data or b"")
        self.discard()
        return [item.path for item in files]


@contextlib.contextmanager
def _naming(item: _Declared) -> Iterator[None]:
    """An OS error while writing ``item`` becomes an OutputError naming its option and path."""
    try:
        yield
    except OSError as error:
        raise OutputError(f"{item.option} {item.path}", f"cannot write: {error.strerror or error}") from None


def _roll_back(temporaries: list[str], made: list[Path]) -> None:
    """Remove the temporary files written and the folders made (innermost first) of a failed commit."""
    for temporary in temporaries:
        _unlink(temporary)
    for folder in reversed(made):
        try:
            folder.rmdir()
        except OSError:
            pass


def _existing_ancestor(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _probe(folder: Path, where: str) -> None:
    """Create and remove a temporary file in ``folder``: the folder is writable."""
    if not folder.is_dir():
        raise OutputError(where, f"'{folder}' is not a folder", "choose another output path")
    try:
        handle, name = tempfile.mkstemp(prefix=".mc-pin-probe.", suffix=".tmp", dir=folder)
    except OSError as error:
        raise OutputError(where, f"folder '{folder}' is not writable: {error.strerror or error}", "choose another output path") from None
    os.close(handle)
    _unlink(name)


def _make_folders(folder: Path, where: str) -> list[Path]:
    """Make ``folder`` and its missing parents; the folders made, outermost first."""
    missing = []
    folder = Path(os.path.abspath(folder.expanduser()))
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    made = []
    try:
        for item in reversed(missing):
            item.mkdir()
            made.append(item)
    except OSError as error:
        for item in reversed(made):
            item.rmdir()
        raise OutputError(where, f"cannot create folder '{error.filename}': {error.strerror or error}") from None
    return made


def _temporary(path: Path, data: bytes | None) -> str:
    """``data`` in a synced temporary file beside ``path``; its name."""
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(temporary, _mode(path))  # mkstemp makes 0600; give what open() would
        with os.fdopen(handle, "wb") as stream:
            stream.write(data or b"")
            stream.flush()
            os.fsync(stream.fileno())
    except BaseException:
        _unlink(temporary)
        raise
    return temporary


class _signals_held:
    """Hold SIGINT and SIGTERM back (main thread only) while the renames run."""

    def __enter__(self) -> None:
        self.blocked = threading.current_thread() is threading.main_thread() and hasattr(signal, "pthread_sigmask")
        if self.blocked:
            self.previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})

    def __exit__(self, *exc) -> None:
        if self.blocked:
            signal.pthread_sigmask(signal.SIG_SETMASK, self.previous)


def _unlink(name: str | Path) -> None:
    try:
        os.unlink(name)
    except FileNotFoundError:
        pass


def _to_stdout(data: bytes) -> None:
    sys.stdout.flush()
    stream = getattr(sys.stdout, "buffer", None)
    if stream is None:
        sys.stdout.write(data.decode("utf-8"))
    else:
        stream.write(data)
    sys.stdout.flush()


def _mode(path: Path) -> int:
    """Permissions of the file replaced, else 0666 less the umask."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0o022)
        os.umask(umask)
        return 0o666 & ~umask


def active() -> Outputs | None:
    """The :class:`Outputs` of the running command, or None (library use)."""
    return _ACTIVE.get()


def write_bytes(path: str | Path, data: bytes, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``data`` to ``path``: staged on the running command's :class:`Outputs`, or
    at once atomically (temporary file, fsync, rename); ``-`` is standard output."""
    path = check_not_input(path, inputs)
    outputs = active()
    if outputs is not None:
        return outputs.stage(path, data)
    if str(path) == STDOUT:
        _to_stdout(data)
        return path
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(str(path), f"folder '{folder}' does not exist")
    if path.is_dir():
        raise OutputError(str(path), "is a folder", "give a file name")
    temporary = None
    try:
        temporary = _temporary(path, data)
        os.replace(temporary, path)
    except BaseException as error:
        if temporary is not None:
            _unlink(temporary)
        if isinstance(error, OSError):
            raise OutputError(str(path), f"cannot write: {error.strerror or error}") from None
        raise
    return path


def write_text(path: str | Path, text: str, inputs: Iterable[str | Path] = ()) -> Path:
    """Write UTF-8 text (see :func:`write_bytes`)."""
    return write_bytes(path, text.encode("utf-8"), inputs)


#: JSON up to this size (characters, compact) is written indented; larger documents (the per-pose
#: figures of many thousand poses) compact.  Python's indenting encoder is pure Python and holds
#: every token as a string before joining them: a 100,000-pose REPORT.json (176 MB indented)
#: took 690 MB beyond the document itself and 8 s, the compact (C) encoder 23 MB and 4 s.
INDENTED_JSON = 2**22


def write_json(path: str | Path, data: object, inputs: Iterable[str | Path] = ()) -> Path:
    """Write JSON (NaN refused; indented up to INDENTED_JSON characters, else compact; see :func:`write_bytes`)."""
    text = json.dumps(data, allow_nan=False, separators=(",", ":"))
    if len(text) <= INDENTED_JSON:
        text = json.dumps(data, indent=2, allow_nan=False)
    return write_text(path, text + "\n", inputs)


def plot_format(path: str | Path) -> str:
    """The matplotlib format of a plot path: its suffix, png, pdf or svg.

    Raises:
        OutputError: another suffix.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES["plot"]:
        raise OutputError(str(path), f"a plot must end in .png, .pdf or .svg (got {suffix or 'no suffix'})", "rename the output")
    return suffix[1:]
