"""Robots known by name: the bundled MultiCraft and serial arms of example-robot-data.

``mc-pin COMMAND MODEL`` takes a file or folder, or one of these names.
example-robot-data ships data only (no Python module): its URDFs are found in
the ``share/example-robot-data`` folder of the installed package.  Mesh URIs
are ignored: mc-pin builds kinematic models only.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from .exceptions import MissingFileError
from .multicraft import XACRO


@dataclass(frozen=True)
class NamedRobot:
    """Where a named robot's file is and which tool frame it uses by default."""

    path: Path
    tool: str
    xacro_args: dict[str, str] = field(default_factory=dict)


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data package."""
    for prefix in [Path(p) for p in sys.path] + [Path(sys.prefix) / "lib"]:
        candidate = prefix / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    candidate = Path(sys.prefix) / "share" / "example-robot-data" / "robots"
    if candidate.is_dir():
        return candidate
    raise MissingFileError("example-robot-data", "the package's robots folder was not found", "pip install example-robot-data")


def _erd(relative: str, tool: str) -> NamedRobot:
    return NamedRobot(example_robot_data_dir() / relative, tool)


NAMES = {
    "multicraft": lambda: NamedRobot(XACRO, "tool", {"wrist_rotation": "false"}),
    "multicraft6": lambda: NamedRobot(XACRO, "tool", {"wrist_rotation": "true"}),
    "hexapod": lambda: NamedRobot(XACRO.parent / "hexapod.urdf.xacro", "tool"),
    "tricept": lambda: NamedRobot(XACRO.parent / "tricept.urdf.xacro", "tool"),
    "ur5": lambda: _erd("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "ur10": lambda: _erd("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "panda": lambda: _erd("panda_description/urdf/panda.urdf", "panda_link8"),
}


def resolve(spec: str | Path | None) -> NamedRobot:
    """A named robot, or a file or folder (default tool ``tool``)."""
    if spec is None:
        spec = "multicraft"
    text = str(spec)
    if text.lower() in NAMES and not Path(text).exists():
        return NAMES[text.lower()]()
    return NamedRobot(Path(text), "tool")


#: Tool frames tried, in order, for a file when no ``--tool`` is given.
DEFAULT_TOOLS = ("tool", "tool0", "flange")


def load_robot(spec: str | Path | None, tool: str | None = None):
    """Load a robot given by name or path; ``tool`` overrides the default tool frame.

    A file without ``--tool`` gets the first of DEFAULT_TOOLS it has (a
    calibrated UR file has ``tool0``).
    """
    from . import Mechanism, load
    from .description import read
    from .exceptions import UnknownFrameError

    robot = resolve(spec)
    if tool is not None or robot.tool != "tool":
        return load(robot.path, tool=tool or robot.tool, xacro_args=robot.xacro_args or None)
    description = read(robot.path, robot.xacro_args or None)
    for candidate in DEFAULT_TOOLS:
        if description.model.existFrame(candidate):
            return Mechanism(description, tool=candidate)
    import pinocchio as pin

    links = [f.name for f in description.model.frames if f.type == pin.BODY][-5:]
    raise UnknownFrameError(
        str(robot.path),
        f"no tool frame ({', '.join(DEFAULT_TOOLS)}) in the model",
        "name one with --tool, for example " + ", ".join(links),
    )
