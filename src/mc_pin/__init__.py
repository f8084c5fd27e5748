"""mc-pin: kinematic calibration of closed-loop and serial manipulators on Pinocchio."""

from __future__ import annotations

import os

# mc-pin's matrices are small (at most a few hundred rows): a multi-threaded
# BLAS only adds overhead, and on a loaded machine its spinning threads make
# one SVD a hundred times slower (2.6 s instead of 7 ms measured here).  This
# takes effect when mc_pin is imported before numpy (the command line, joblib
# workers); users may still set the variables themselves.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from pathlib import Path  # noqa: E402
from typing import TYPE_CHECKING  # noqa: E402

from .exceptions import McPinError  # noqa: E402

if TYPE_CHECKING:
    from .mechanism import Mechanism

__version__ = "0.1.0"


def load(path: str | Path, tool: str = "tool", xacro_args: dict[str, str] | None = None) -> Mechanism:
    """Load a robot: a ``.urdf``, a ``.urdf.xacro``, or a folder with robot.urdf + robot.yaml.

    Args:
        path: The robot file or folder.
        tool: Name of the tool frame (a link or frame of the model).
        xacro_args: xacro arguments (strings), for ``.xacro`` files.

    Raises:
        McPinError: a subclass naming the file and element at fault.
    """
    from .description import read
    from .mechanism import Mechanism

    return Mechanism(read(path, xacro_args), tool=tool)


def __getattr__(name: str):
    """``mc_pin.Mechanism`` imported on first use: ``import mc_pin`` (the command line's
    ``--help``) does not load Pinocchio and numpy."""
    if name == "Mechanism":
        from .mechanism import Mechanism

        return Mechanism
    raise AttributeError(f"module 'mc_pin' has no attribute {name!r}")


__all__ = ["load", "Mechanism", "McPinError", "__version__"]
