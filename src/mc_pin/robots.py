"""Robots known by name: the bundled models and serial arms of example-robot-data.

``mc-pin COMMAND MODEL`` takes a file or folder, or one of these names.  The
bundled xacro files are package data (``mc_pin/urdf``), found through
:mod:`importlib.resources` in an editable install and in a wheel alike; xacro
needs them as files on disk (its includes are relative paths), so mc-pin does
not run from a zip.  example-robot-data ships data only (no Python module):
its URDFs are found in the ``share/example-robot-data`` folder of the installed
package.  Mesh URIs are ignored: mc-pin builds kinematic models only.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from .exceptions import MissingFileError

if TYPE_CHECKING:
    from .mechanism import Mechanism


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


def bundled(name: str) -> Path:
    """The path of a robot file shipped with mc-pin (``mc_pin/urdf/NAME``)."""
    resource = resources.files("mc_pin") / "urdf" / name
    if not isinstance(resource, Path) or not resource.is_file():
        raise MissingFileError(str(resource), "bundled robot file not found", "reinstall mc-pin (pip install mc-pin)")
    return resource


def _erd(relative: str, tool: str) -> NamedRobot:
    return NamedRobot(example_robot_data_dir() / relative, tool)


NAMES = {
    "multicraft": lambda: NamedRobot(bundled("multicraft.urdf.xacro"), "tool", {"wrist_rotation": "false"}),
    "multicraft6": lambda: NamedRobot(bundled("multicraft.urdf.xacro"), "tool", {"wrist_rotation": "true"}),
    "hexapod": lambda: NamedRobot(bundled("hexapod.urdf.xacro"), "tool"),
    "tricept": lambda: NamedRobot(bundled("tricept.urdf.xacro"), "tool"),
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


def load_robot(spec: str | Path | None, tool: str | None = None, xacro_args: dict[str, str] | None = None):
    """Load a robot given by name or path; ``tool`` overrides the default tool frame.

    A file without ``--tool`` gets the first of DEFAULT_TOOLS it has (a
    calibrated UR file has ``tool0``).  ``xacro_args`` complete a named
    robot's own.
    """
    import pinocchio as pin

    from .description import read
    from .exceptions import UnknownFrameError
    from .mechanism import Mechanism

    robot = resolve(spec)
    description = read(robot.path, {**robot.xacro_args, **(xacro_args or {})} or None)
    if tool is not None or robot.tool != "tool":
        return Mechanism(description, tool=tool or robot.tool)
    for candidate in DEFAULT_TOOLS:
        if description.model.existFrame(candidate):
            return Mechanism(description, tool=candidate)
    links = [f.name for f in description.model.frames if f.type == pin.BODY][-5:]
    raise UnknownFrameError(
        str(robot.path),
        f"no tool frame ({', '.join(DEFAULT_TOOLS)}) in the model",
        "name one with --tool, for example " + ", ".join(links),
    )


def load_calibrated(path: str | Path, nominal: Mechanism) -> Mechanism:
    """A calibrated robot file (``mc-pin calibrate --out``) as a Mechanism assembled on the nominal's branch.

    The closures are solved from ``nominal.q_home``, so that the calibrated
    robot takes the nominal's assembly branch; its tool is the nominal's
    tool frame, or ``<tool>_calibrated`` where the export added a link for a
    tool on a moving link (:func:`~mc_pin.export.calibrated_tool_name`).
    """
    from .description import read
    from .export import calibrated_tool_name
    from .mechanism import Mechanism

    description = read(resolve(path).path)
    return Mechanism(description, calibrated_tool_name(description.model, nominal.tool_name), q_guess=nominal.q_home)

