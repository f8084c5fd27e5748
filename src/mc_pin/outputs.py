"""Writing outputs: atomically, and never onto an input.

Every file mc-pin writes goes to a temporary file in the destination folder,
is flushed and fsync'ed, then renamed over the destination, so an interrupted
run leaves either the old file or the new one, never a partial file.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .exceptions import OutputError


def check_not_input(path: str | Path, inputs: Iterable[str | Path]) -> Path:
    """Refuse an output path that is one of the inputs (same file after resolving links)."""
    path = Path(path)
    for source in inputs:
        source = Path(source)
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


def write_text(path: str | Path, text: str, inputs: Iterable[str | Path] = ()) -> Path:
    """Write UTF-8 text atomically."""
    return write_bytes(path, text.encode("utf-8"), inputs)


def write_json(path: str | Path, data: object, inputs: Iterable[str | Path] = ()) -> Path:
    """Write JSON (indented, NaN refused) atomically."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n", inputs)
