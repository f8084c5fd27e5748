"""The bundled MultiCraft model (urdf/multicraft.urdf.xacro) and the paper's parameter groups."""

from __future__ import annotations

from pathlib import Path

from .mechanism import Mechanism

#: The bundled xacro file.
XACRO = Path(__file__).resolve().parents[2] / "urdf" / "multicraft.urdf.xacro"

#: The paper's workspace (section 5): theta in [-45, 45] deg, l in [0.8, 1.4] m.
THETA_MAX = 0.7853981633974483
L_RANGE = (0.8, 1.4)


def load_multicraft(wrist_rotation: bool = False) -> Mechanism:
    """MultiCraft with n = 5 (the paper's simulation) or n = 6 (``wrist_rotation``)."""
    from . import load

    return load(XACRO, tool="tool", xacro_args={"wrist_rotation": "true" if wrist_rotation else "false"})
