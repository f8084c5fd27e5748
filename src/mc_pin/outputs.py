"""Writing outputs: atomically, and never onto an input.

Every file mc-pin writes goes to a temporary file in the destination folder,
is flushed and fsync'ed, then renamed over the destination, so an interrupted
run leaves either the old file or the new one, never a partial file.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .exceptions import OutputError

#: A xacro include with a relative file name (``$(find ...)`` names are not followed).
_INCLUDE = re.compile(r"""<xacro:include\s[^>]*filename\s*=\s*["']([^"'$]+)["']""")


def _with_companions(source: Path) -> list[Path]:
    """An input and the files read with it: a robot folder's robot.urdf and robot.yaml,
    a robot.urdf's sibling robot.yaml, the files a xacro file includes."""
    found, pending = [], [source]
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
                text = item.read_text(encoding="utf-8", errors="replace")
            except OSError:
                continue
            pending += [item.parent / name for name in _INCLUDE.findall(text)]
    return found


def check_not_input(path: str | Path, inputs: Iterable[str | Path]) -> Path:
    """Refuse an output path that is one of the inputs (same file after resolving links),
    or a file read with one (a robot's sidecar YAML, a xacro include)."""
    path = Path(path)
    for source in [companion for given in inputs for companion in _with_companions(Path(given))]:
        if path.resolve() == source.resolve() or (path.exists() and source.exists() and path.samefile(source)):
            raise OutputError(str(path), "refusing to overwrite an input file", "choose another output path")
    return path


def write_bytes(path: str | Path, data: bytes, inputs: Iterable[str | Path] = ()) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    path = check_not_input(path, inputs)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(str(path), f"folder '{folder}' does not exist")
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        os.chmod(temporary, _mode(path))  # mkstemp makes 0600; give what open() would
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return path


def _mode(path: Path) -> int:
    """Permissions of the file replaced, else 0666 less the umask."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0o022)
        os.umask(umask)
        return 0o666 & ~umask


def write_text(path: str | Path, text: str, inputs: Iterable[str | Path] = ()) -> Path:
    """Write UTF-8 text atomically."""
    return write_bytes(path, text.encode("utf-8"), inputs)


def write_json(path: str | Path, data: object, inputs: Iterable[str | Path] = ()) -> Path:
    """Write JSON (indented, NaN refused) atomically."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n", inputs)
