"""mc-pin: kinematic calibration of closed-loop and serial manipulators on Pinocchio."""

from __future__ import annotations

from pathlib import Path

from .description import read
from .exceptions import McPinError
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
    return Mechanism(read(path, xacro_args), tool=tool)


__all__ = ["load", "Mechanism", "McPinError", "__version__"]
