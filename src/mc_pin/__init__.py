"""mc-pin: kinematic calibration of closed-loop and serial manipulators on Pinocchio.

Importing mc_pin has no process-wide effect: the BLAS thread limit is set where
the command line and the parallel workers start (:mod:`mc_pin.threads`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .exceptions import McPinError

if TYPE_CHECKING:
    from .mechanism import Mechanism
    from .pipeline import RoundResult, round_trip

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
#: command line's ``--help``) loads neither Pinocchio and numpy nor ``importlib.metadata`` (70 ms).
_LAZY = {"Mechanism": "mechanism", "round_trip": "pipeline", "RoundResult": "pipeline"}


def __getattr__(name: str):
    """``mc_pin.Mechanism``, ``mc_pin.round_trip``... (:data:`_LAZY`) and ``__version__`` on first use."""
    if name == "__version__":
        from importlib import metadata

        try:
            version = metadata.version("mc-pin")
        except metadata.PackageNotFoundError:  # pragma: no cover - a source tree that is not installed
            version = "0+unknown"
        globals()["__version__"] = version
        return version
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'mc_pin' has no attribute {name!r}")


__all__ = ["load", "Mechanism", "McPinError", "round_trip", "RoundResult", "__version__"]
