"""Worker processes (joblib's loky backend) that die with the process that started them.

loky keeps idle workers for minutes, and a worker whose parent was killed
(``kill -9``, an out-of-memory kill) lives on, holding the caller's stdout and
stderr pipes open: a shell pipeline or a test runner waiting on them hangs.
Every worker started through :func:`parallel` runs :func:`watch_parent` first:
a daemon thread that ends the worker as soon as its parent is gone (it is
re-parented), checked every :data:`POLL_SECONDS`.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Iterator

#: How often a worker checks that its parent is alive (s).
POLL_SECONDS = 0.2


def watch_parent(parent: int) -> None:
    """In a worker: exit at once when the process ``parent`` is no longer its parent."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL_SECONDS)
        os._exit(1)  # no clean-up to run: the parent, which owns every output, is gone

    threading.Thread(target=watch, name="mc-pin-parent-watch", daemon=True).start()


@contextlib.contextmanager
def parallel() -> Iterator[None]:
    """joblib's loky backend, with workers that die with this process (see the module)."""
    from joblib import parallel_config

    with parallel_config(backend="loky", initializer=watch_parent, initargs=(os.getpid(),)):
        yield
