"""The bundled MultiCraft model (package data ``mc_pin/urdf/multicraft.urdf.xacro``) and the paper's parameter groups."""

from __future__ import annotations

import math

from ..mechanism import Mechanism
from ..robots import bundled
from ..simulation import Workspace, workspace

#: The bundled xacro file.
XACRO = bundled("multicraft.urdf.xacro")

#: The paper's workspace (section 5): theta in [-45, 45] deg (rad), l in [0.8, 1.4] m.
THETA_MAX = 0.7853981633974483
L_RANGE = (0.8, 1.4)
#: The paper's calibration poses exclude |theta| < 25 deg (rad): "extreme poses".
THETA_INNER = math.radians(25.0)
#: The wrist rotation of the n = 6 model, drawn within +-90 deg (rad).
WRIST_MAX = math.pi / 2


def paper_ranges(mech: Mechanism) -> dict[str, tuple[float, float]]:
    """The paper's arm ranges (section 5, m or rad): the revolute arm joints within +-THETA_MAX,
    ``arm_l`` within L_RANGE, the wrist rotation (n = 6) within +-WRIST_MAX."""
    ranges = {f"arm_theta{k}": (-THETA_MAX, THETA_MAX) for k in (1, 2, 4, 5)} | {"arm_l": L_RANGE}
    if any(j.name == "arm_theta6" for j in mech.arm):
        ranges["arm_theta6"] = (-WRIST_MAX, WRIST_MAX)
    return ranges


def paper_workspace(mech: Mechanism, calibration: bool = True, ranges: dict[str, tuple[float, float]] | None = None) -> Workspace:
    """The paper's pose distribution on MultiCraft (section 5), as a generic :class:`~mc_pin.simulation.Workspace`.

    :func:`paper_ranges`; ``calibration``: the calibration poses (the
    revolute joints at |theta| >= THETA_INNER, section 5.1) rather than the
    test poses (section 5.2).  ``ranges`` (per joint, m or rad) override.
    """
    ranges = dict(ranges or {})
    paper = paper_ranges(mech)
    banded = [name for name, bounds in paper.items() if bounds == (-THETA_MAX, THETA_MAX) and name not in ranges]
    return workspace(mech, paper | ranges, bands={name: THETA_INNER for name in banded} if calibration else None)


def load_multicraft(wrist_rotation: bool = False) -> Mechanism:
    """MultiCraft with n = 5 (the paper's simulation) or n = 6 (``wrist_rotation``)."""
    from .. import load

    return load(XACRO, tool="tool", xacro_args={"wrist_rotation": "true" if wrist_rotation else "false"})


def paper_parameters(mech: Mechanism | None = None) -> dict:
    """The paper's parameter groups on MultiCraft (section 2, eq. 34), as ParameterSets.

    - ``j_f``: the 3 fixed modified-DH values of each arm link (alpha_{i-1},
      a_{i-1} and d_i or theta_i: the joint variable's own DH value excluded),
      15 for n = 5;
    - ``a_f``: every leg parameter (leg joint placements, distal attachments);
    - ``a_v``: the encoder offsets of the actuators.
    """
    from ..parameters import ParameterSet

    mech = mech or load_multicraft()
    full = ParameterSet(mech)
    prismatic = {j.name for j in mech.arm if mech.model.joints[j.id].shortname().startswith("JointModelP")}
    j_f = [
        p
        for p in full.parameters
        if p.group == "j_f" and p.kind == "dh" and p.name.rsplit(".", 1)[1] != ("d" if p.name.rsplit(".", 1)[0] in prismatic else "theta")
    ]
    return {
        "j_f": ParameterSet(mech, j_f),
        "a_f": ParameterSet(mech, [p for p in full.parameters if p.group == "a_f"]),
        "a_v": ParameterSet(mech, [p for p in full.parameters if p.group == "a_v"]),
    }
