"""Reading the files users give: regular files only, of a bounded size, checked before reading.

A device, FIFO or socket given as a robot or data file (``/dev/zero``, a
named pipe) would be read until memory runs out or block for ever; a file of
gigabytes is not a robot or a measurement file.  :func:`read_bytes` refuses
both from ``stat`` alone, before any byte is read.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from .exceptions import McPinError, MissingFileError

#: Largest input file read (bytes): far above any robot file or measurement CSV.
MAX_INPUT_BYTES = 256 * 2**20


def check_readable(path: str | Path, error: type[McPinError] = MissingFileError, limit: int = MAX_INPUT_BYTES) -> Path:
    """Refuse a path that is not a regular file, or is larger than ``limit`` bytes.

    Raises:
        ``error`` (a McPinError subclass) naming the file.
    """
    path = Path(path)
    try:
        info = os.stat(path)
    except OSError as failure:
        raise error(str(path), f"cannot read: {failure.strerror or failure}") from None
    if stat.S_ISDIR(info.st_mode):
        raise error(str(path), "is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise error(str(path), "not a regular file (a device, FIFO or socket)", "give a file")
    if info.st_size > limit:
        raise error(str(path), f"too large: {info.st_size} bytes (at most {limit})", "is this the right file?")
    return path


def read_bytes(path: str | Path, error: type[McPinError] = MissingFileError, limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`check_readable`)."""
    path = check_readable(path, error, limit)
    try:
        with open(path, "rb") as stream:
            data = stream.read(limit + 1)
    except OSError as failure:
        raise error(str(path), f"cannot read: {failure.strerror or failure}") from None
    if len(data) > limit:  # grew since the check
        raise error(str(path), f"too large: more than {limit} bytes")
    return data
