"""mc-pin: kinematic calibration of closed-loop and serial manipulators on Pinocchio.

Importing mc_pin has no process-wide effect: the BLAS thread limit is set where
the command line and the parallel workers start (:mod:`mc_pin.threads`).
"""

from __future__ import annotations

from importlib import metadata as _metadata
from pathlib import Path
from typing import TYPE_CHECKING

from .exceptions import McPinError

if TYPE_CHECKING:
    from .mechanism import Mechanism
    from .pipeline import RoundResult, round_trip

try:
    __version__ = _metadata.version("mc-pin")
except _metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree that is not installed
    __version__ = "0+unknown"


def load(path: str | Path, tool: str | None = None, xacro_args: dict[str, str] | None = None) -> Mechanism:
    """Load a robot: a ``.urdf``, a ``.urdf.xacro``, a folder with robot.urdf + robot.yaml, or a name.

    Args:
        path: The robot file or folder, or one of the names the command line
            takes (``multicraft``, ``multicraft6``, ``hexapod``, ``tricept``,
            ``ur5``, ``ur10``, ``panda``).
        tool: Name of the tool frame (a link or frame of the model); by
            default the named robot's, else the first of ``tool``, ``tool0``,
            ``flange`` the model has.
        xacro_args: xacro arguments (strings), for ``.xacro`` files; they
            complete a named robot's own.

    Raises:
        McPinError: a subclass naming the file and element at fault.
    """
    from .robots import load_robot

    return load_robot(path, tool, xacro_args)


#: Public names imported on first use (module of each): ``import mc_pin`` (the
#: command line's ``--help``) does not load Pinocchio and numpy.
_LAZY = {"Mechanism": "mechanism", "round_trip": "pipeline", "RoundResult": "pipeline"}


def __getattr__(name: str):
    """``mc_pin.Mechanism``, ``mc_pin.round_trip``... imported on first use (:data:`_LAZY`)."""
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'mc_pin' has no attribute {name!r}")


__all__ = ["load", "Mechanism", "McPinError", "round_trip", "RoundResult", "__version__"]
