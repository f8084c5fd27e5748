"""Closed-form registration of the measurement frame, the tool point and the markers.

Measured points are in an unknown measurement frame; the model's in its world.
With X = ``world_to_measurement`` (the base error of
:mod:`mc_pin.parameters`: exp6(base) = X), tool poses T_k = (R_k, t_k) of the
nominal model and marker offsets o_m in the tool frame (o_1 the tool point),
the measured marker m of pose k is p_km = X (t_k + R_k o_m).

Alternating closed forms, each the exact minimiser of the position residual
in its unknowns (a few rounds, the lm fit refines):

- X by Kabsch / Umeyama without scaling (``Rotation.align_vectors`` on the
  centred point sets, the translation from the centroids);
- o_m given X: the mean of R_k^T (X^-1 p_km - t_k).

With measured orientations R_k^M the tool frame's rotation error follows as
the chordal mean (``Rotation.mean``) of R_k^T R_X^T R_k^M.

The data must determine these unknowns: :func:`check_registrable` refuses,
before any fit, too few poses (one marker: the frame's 6 unknowns and the
tool point's 3 need 3 poses; several markers: 2 tool orientations) and
measured points on one line (the rotation about it is free).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from .exceptions import EstimationError, KinematicsError, MeasurementError
from .measurements import Measurements
from .mechanism import Mechanism
from .parameters import ParameterSet

#: Alternating rounds of the registration.
ROUNDS = 20
#: Measured points whose second principal extent is below this fraction of the
#: first lie on one line: the frame's rotation about it is not determined.
COLLINEAR = 1e-6


@dataclass(frozen=True)
class Registration:
    """Best-fit measurement frame and tool of the nominal model (no other parameter).

    Attributes:
        world_to_measurement: X, the model's world in the measurement frame.
        tool_offset: The measured tool frame in the model's tool frame
            (translation: marker 1; rotation: from orientations, else identity).
        marker_offsets: (M - 1, 3) markers 2..M in the registered tool frame
            (origin marker 1, rotation ``tool_offset``'s) (m).
        rms_position: RMS of the registered marker position errors (m).
    """

    world_to_measurement: pin.SE3
    tool_offset: pin.SE3
    marker_offsets: np.ndarray
    rms_position: float

    def start(self, params: ParameterSet) -> np.ndarray:
        """Errors of ``params`` that put the nominal model at this registration (base.*, tool.*; 0 elsewhere)."""
        values = np.zeros(len(params))
        base, tool = pin.log6(self.world_to_measurement).vector, pin.log6(self.tool_offset).vector
        for k, p in enumerate(params.parameters):
            if p.kind == "base":
                values[k] = base[p.axis]
            elif p.kind == "tool":
                values[k] = tool[p.axis]
        return values


def tool_poses(mech: Mechanism, data: Measurements, configurations: list[np.ndarray] | None = None) -> list[pin.SE3]:
    """``tool_to_world`` of the model at every pose's readings (offsets applied), each pose on home's branch
    (``configurations``: those, already solved)."""
    if configurations is None:
        wheres = [f"{data.source}: pose {pose}" for pose in data.pose_ids]
        try:
            configurations = mech.configurations_from_readings(data.readings, wheres)
        except KinematicsError as error:
            raise EstimationError(error.where, f"the model cannot reach this pose: {error.what}", "check the data or the model") from error
    return [mech.tool_pose_at(q) for q in configurations]


def register(mech: Mechanism, data: Measurements, configurations: list[np.ndarray] | None = None) -> Registration:
    """Closed-form best-fit measurement frame and marker offsets of ``mech`` on ``data``.

    ``configurations``: the model's configuration at each pose, solved from
    home (:meth:`~mc_pin.mechanism.Mechanism.configurations_from_readings`), when already known.

    Raises:
        MeasurementError: too few poses, or measured points on one line (:func:`check_registrable`).
        EstimationError: a pose the model cannot reach.
    """
    check_registrable(data)
    poses = tool_poses(mech, data, configurations)
    rotations = np.array([p.rotation for p in poses])
    origins = np.array([p.translation for p in poses])
    measured = data.marker_positions  # (K, M, 3)
    offsets = np.zeros((data.marker_count, 3))
    frame = pin.SE3.Identity()
    for _ in range(ROUNDS):
        model_points = origins[:, None, :] + np.einsum("kij,mj->kmi", rotations, offsets)
        frame = kabsch(model_points.reshape(-1, 3), measured.reshape(-1, 3))
        local = np.einsum("kji,kmj->kmi", rotations, (measured - frame.translation) @ frame.rotation - origins[:, None, :])
        offsets = local.mean(axis=0)
    model_points = origins[:, None, :] + np.einsum("kij,mj->kmi", rotations, offsets)
    errors = model_points @ frame.rotation.T + frame.translation - measured
    tool_rotation = np.eye(3)
    if not data.position_only:
        measured_rotations = np.array([p.rotation for p in data.tool_poses()])
        relative = np.einsum("kji,jl,klm->kim", rotations, frame.rotation.T, measured_rotations)
        tool_rotation = Rotation.from_matrix(relative).mean().as_matrix()
    return Registration(
        frame,
        pin.SE3(tool_rotation, offsets[0].copy()),
        (offsets[1:] - offsets[0]) @ tool_rotation,
        float(np.sqrt(np.mean(np.sum(errors**2, axis=2)))),
    )


def minimum_poses(data: Measurements) -> int:
    """Poses the registration needs: 3 with one marker (the frame's 6 unknowns and the tool point's 3,
    3 equations a pose, and 3 tool points not on one line), 2 with several (their offsets need 2 tool orientations)."""
    return 3 if data.marker_count == 1 else 2


def check_registrable(data: Measurements) -> None:
    """Refuse data that cannot determine the measurement frame and the tool, before any fit.

    Raises:
        MeasurementError: fewer poses than :func:`minimum_poses`, or every
            measured point on one line (the frame's rotation about it is free).
    """
    needed = minimum_poses(data)
    markers = f"{data.marker_count} marker{'s' if data.marker_count > 1 else ''}"
    if len(data) < needed:
        why = (
            "one marker gives 3 equations a pose, and the measurement frame (6 unknowns) and the tool point (3) need 9, "
            "from 3 tool points not on one line"
            if data.marker_count == 1
            else "the markers' offsets on the tool need at least 2 tool orientations"
        )
        raise MeasurementError(
            data.source,
            f"{len(data)} pose{'s' if len(data) > 1 else ''} of {markers}: too few for any calibration: {why}",
            f"measure at least {needed} poses; several times more for a good estimate",
        )
    points = data.marker_positions.reshape(-1, 3)
    extent = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if not extent[1] > COLLINEAR * extent[0]:
        raise MeasurementError(
            data.source,
            f"the measured points of its {len(data)} poses lie on one line: the measurement frame's rotation about it is not determined",
            "measure poses spread over the workspace",
        )


def align(measured: np.ndarray, model: np.ndarray) -> tuple[Rotation, float, bool]:
    """``Rotation.align_vectors(measured, model)`` (N x 3 each): the rotation, its RSSD, and whether the rotation is unique.

    SciPy warns when the vectors do not determine the rotation (all on one
    line); that is returned as ``unique=False`` instead (the RSSD stays the
    minimum residual either way).
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rotation, rssd = Rotation.align_vectors(measured, model)
    unique = not any("not uniquely or poorly defined" in str(w.message) for w in caught)
    return rotation, float(rssd), unique


def kabsch(model: np.ndarray, measured: np.ndarray) -> pin.SE3:
    """The rigid X minimising sum |X model_i - measured_i|^2 (N x 3 each; no scaling).

    Raises:
        EstimationError: the points do not determine the rotation (fewer than 3, or on one line).
    """
    model_centre, measured_centre = model.mean(axis=0), measured.mean(axis=0)
    if len(model) < 3:
        raise EstimationError("registration", f"{len(model)} points cannot determine a rigid frame", "measure at least 3 points not on one line")
    rotation, _, unique = align(measured - measured_centre, model - model_centre)
    if not unique:
        raise EstimationError(
            "registration", "the points lie on one line: the frame's rotation about it is not determined", "measure poses spread over the workspace"
        )
    matrix = rotation.as_matrix()
    return pin.SE3(matrix, measured_centre - matrix @ model_centre)


__all__ = ["Registration", "register", "kabsch", "align", "check_registrable", "minimum_poses", "tool_poses"]
