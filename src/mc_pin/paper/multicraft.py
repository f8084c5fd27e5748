"""The bundled MultiCraft model (package data ``mc_pin/urdf/multicraft.urdf.xacro``) and the paper's parameter groups."""

from __future__ import annotations

from ..mechanism import Mechanism
from ..robots import bundled

#: The bundled xacro file.
XACRO = bundled("multicraft.urdf.xacro")

#: The paper's workspace (section 5): theta in [-45, 45] deg, l in [0.8, 1.4] m.
THETA_MAX = 0.7853981633974483
L_RANGE = (0.8, 1.4)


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
