"""The assembly a robot file carries: the configuration its loops are closed from.

A closed loop can be assembled on several branches (a four-bar crossed or
open, a leg's knee bent forwards or backwards) for the same actuator values,
and g, g^-1 and f^-1 stay on the branch of the home configuration they start
from.  A robot file may therefore name the configuration its mechanism is
assembled from, as SRDF names configurations, with a ``<group_state>``
element directly under ``<robot>``::

    <group_state name="assembly" group="all">
      <joint name="knee" value="-0.7312..."/>      <!-- rad or m -->
      <joint name="ankle_ball" value="0 0 0 1"/>   <!-- a spherical joint: quaternion x y z w -->
    </group_state>

Values are Pinocchio's configuration coordinates of each joint (one number
for a revolute or prismatic joint, the angle for a continuous one); joints
not listed take their neutral value.  The element is read with Pinocchio's own
SRDF reader (``pinocchio.loadReferenceConfigurationsFromXML``); URDF parsers
ignore it.  When a file has it, ``mc_pin.load`` assembles the loops from it
(the Newton solve of the closures starts there) instead of from the
mid-range guess.  ``mc-pin calibrate --out`` writes the calibrated
mechanism's assembled home configuration there (:func:`assembly_values`), so
that the calibrated file loads on the branch the fit used, the nominal's: a
calibrated leg loaded from the mid-range guess alone can close on another
branch, with every pose the calibration predicted 0.2-474 mm off.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from lxml import etree

#: The ``<group_state>`` name of the assembly configuration.
ASSEMBLY_STATE = "assembly"

#: Pinocchio joints whose SRDF value is one angle although their configuration is (cos, sin).
_UNBOUNDED = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")


def read_assembly(model: pin.Model, text: str) -> np.ndarray | None:
    """The configuration (nq,) of the file's ``<group_state name="assembly">``, or None when it has none.

    ``model`` is the model built from ``text`` (joints rebuilt); joints the
    element does not list take their neutral value.

    Raises:
        ValueError: Pinocchio cannot read the element (a joint it does not
            have, a value of the wrong size).
    """
    root = etree.fromstring(text.encode("utf-8"))
    states = [e for e in root.findall("group_state") if e.get("name") == ASSEMBLY_STATE]
    if not states:
        return None
    for state in states:  # Pinocchio's reader skips a joint it cannot read with a message on stderr: refused here
        for node in state.findall("joint"):
            _check_joint(model, node.get("name", ""), node.get("value", ""))
    reader = model.copy()
    pin.loadReferenceConfigurationsFromXML(reader, text, False)
    for entry in reader.referenceConfigurations:
        if entry.key() == ASSEMBLY_STATE:
            return np.array(entry.data(), dtype=float)
    raise ValueError(f"Pinocchio did not read the <group_state name=\"{ASSEMBLY_STATE}\"> element")


def _check_joint(model: pin.Model, name: str, value: str) -> None:
    """ValueError unless joint ``name`` exists and ``value`` has as many numbers as its SRDF value takes."""
    if not model.existJointName(name):
        raise ValueError(f"joint '{name}' is not in the model")
    joint = model.joints[model.getJointId(name)]
    expected = 1 if joint.shortname() in _UNBOUNDED else joint.nq
    try:
        numbers = [float(v) for v in value.split()]
    except ValueError:
        raise ValueError(f"joint '{name}': value '{value}' is not numbers") from None
    if len(numbers) != expected or not np.all(np.isfinite(numbers)):
        raise ValueError(f"joint '{name}': value '{value}' must be {expected} finite number(s)")


def assembly_values(model: pin.Model, joint_ids: list[int], q: np.ndarray) -> dict[str, str]:
    """The ``value`` attribute of each joint of ``joint_ids`` in configuration ``q`` (full precision),
    by joint name, joints without configuration (nq = 0) left out: what :func:`read_assembly` reads back."""
    values = {}
    for joint_id in sorted(joint_ids):
        joint = model.joints[joint_id]
        if joint.nq == 0:
            continue
        coordinates = np.asarray(q[joint.idx_q : joint.idx_q + joint.nq], dtype=float)
        if joint.shortname() in _UNBOUNDED:
            coordinates = np.array([math.atan2(coordinates[1], coordinates[0])])
        values[model.names[joint_id]] = " ".join(repr(float(v) + 0.0) for v in coordinates)
    return values


__all__ = ["ASSEMBLY_STATE", "read_assembly", "assembly_values"]
