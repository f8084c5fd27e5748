"""Simulated motion capture: points rigidly on the tool, seen from a measurement frame.

What a motion-capture or laser-tracker system records of a robot: marker
points o_m (tool-frame coordinates, m) rigidly on the tool, measured in the
system's own frame, X = ``world_to_measurement`` away from the model's world:
p_km = X (t_k + R_k o_m) + noise, with (R_k, t_k) the actual ``tool_to_world``
at the readings of pose k (the same model as :mod:`mc_pin.problem`'s
residual).  Marker 1 is written as the tool point; markers 2..M as the other
markers.  A stand-in for real data in tests and benchmarks.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .exceptions import MeasurementError
from .measurements import Measurements
from .mechanism import Mechanism


def observe(
    actual: Mechanism,
    readings: np.ndarray,
    world_to_measurement: pin.SE3,
    markers: np.ndarray,
    noise: float,
    rng: np.random.Generator,
    orientation: bool = False,
    prefix: str = "p",
    noise_rot: float = 0.0,
) -> Measurements:
    """Measured marker points of ``actual`` at encoder ``readings`` (K x m).

    Args:
        markers: (M, 3) marker points in the tool frame (m), M >= 1.
        noise: SD of each measured coordinate (m), isotropic Gaussian.
        orientation: Also record the measured tool frame's orientation
            (quaternions w, x, y, z), turned by exp3 of a Gaussian rotation
            vector of SD ``noise_rot`` (rad) per axis.
        prefix: Pose ids are ``prefix`` + row number.

    Raises:
        MeasurementError: no marker, or a negative noise.
        KinematicsError: readings the actual robot cannot assemble.
    """
    points_in_tool = np.atleast_2d(np.asarray(markers, dtype=float))
    if points_in_tool.shape[0] < 1 or points_in_tool.shape[1] != 3:
        raise MeasurementError("markers", f"shape {points_in_tool.shape}: need (M, 3) marker points, M >= 1")
    if not (noise >= 0.0 and noise_rot >= 0.0):
        raise MeasurementError("noise", f"{noise}, {noise_rot}: a standard deviation is >= 0")
    readings = np.atleast_2d(np.asarray(readings, dtype=float))
    poses = actual.tool_pose_from_readings(readings, where="simulated pose")
    points, quaternions = [], []
    for pose in poses:
        tool_in_measurement = world_to_measurement * pose
        measured = np.array([tool_in_measurement.act(o) for o in points_in_tool])
        points.append(measured + rng.normal(0.0, noise, measured.shape))
        turned = pin.exp3(rng.normal(0.0, noise_rot, 3)) @ tool_in_measurement.rotation if noise_rot else tool_in_measurement.rotation
        x, y, z, w = pin.Quaternion(turned).coeffs()
        quaternions.append([w, x, y, z])
    points_array = np.array(points)
    return Measurements(
        "simulated",
        [f"{prefix}{k}" for k in range(len(readings))],
        readings,
        points_array[:, 0],
        np.array(quaternions) if orientation else None,
        actuated=[j.name for j in actual.actuated],
        other_markers=points_array[:, 1:] if len(points_in_tool) > 1 else None,
    )



def inner_ranges(mech: Mechanism, fraction: float) -> dict[str, tuple[float, float]]:
    """Each limited arm joint's range with ``fraction`` of it left out at both ends (m or rad), by joint name.

    Poses drawn inside these and held-out poses drawn outside them make the
    held-out postures "outside the training ranges" of a real data set.
    """
    if not 0.0 <= fraction < 0.5:
        raise MeasurementError("fraction", f"{fraction}: need 0 <= fraction < 0.5")
    return {
        j.name: (j.lower + fraction * (j.upper - j.lower), j.upper - fraction * (j.upper - j.lower)) for j in mech.arm if j.has_range
    }


def outside(readings: np.ndarray, ranges: dict[str, tuple[float, float]], actuated: list[str]) -> np.ndarray:
    """Mask of the rows of ``readings`` (columns ``actuated``) with a value outside ``ranges`` of that joint."""
    readings = np.atleast_2d(readings)
    mask = np.zeros(len(readings), dtype=bool)
    for column, name in enumerate(actuated):
        if name in ranges:
            low, high = ranges[name]
            mask |= (readings[:, column] < low) | (readings[:, column] > high)
    return mask


__all__ = ["observe", "inner_ranges", "outside"]
