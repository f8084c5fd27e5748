"""One BLAS thread per process, set where the command line and the workers start (never on import).

mc-pin's matrices are small (at most a few hundred rows): a multi-threaded
BLAS only adds overhead, and on a loaded machine its spinning threads made one
SVD a hundred times slower (2.6 s instead of 7 ms measured).  Importing
mc_pin changes nothing; ``mc-pin`` (:func:`mc_pin.cli.main`) and the parallel
workers (:func:`single_threaded`) limit their own process.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

Result = TypeVar("Result")


#: The variables the BLAS and OpenMP runtimes read when they load.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_blas_thread() -> None:
    """Limit this process's BLAS and OpenMP thread pools to one thread.

    Before numpy is loaded (the command line's start) the runtimes' own
    variables do it, for this process and the workers it starts, and a command
    that never loads numpy (``--help``) pays nothing; once loaded,
    threadpoolctl resizes the pools in place.  A limit the user set is kept.
    """
    if "numpy" not in sys.modules:
        for name in THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        return
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def single_threaded(function: Callable[..., Result], *args: Any, **kwargs: Any) -> Result:
    """``function(*args, **kwargs)`` in a worker process limited to one BLAS thread (picklable: pass it to joblib)."""
    single_blas_thread()
    return function(*args, **kwargs)
