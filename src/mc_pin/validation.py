"""Validation of a calibrated model: on measured held-out poses, and the paper's test (section 5.2).

Measured held-out poses (:func:`validate_measured`): the calibrated model
predicts the tool point (marker 1) of each pose from its encoder readings, in
the measurement frame its base was calibrated to; the nominal model is
compared after a best-fit base and tool on the held-out poses themselves
(closed-form registration), what a user would otherwise get.

The paper's test:

At program poses T^N = f_N(j_v) the uncalibrated controller sends the nominal
actuator readings a^N = g_N^-1(j_v) - offsets_N; the calibrated controller
sends a^C = g_C^-1(f_C^-1(T^N)) - offsets_C (:mod:`mc_pin.compensation`).  The
actual robot reaches f_A(g_A(a + offsets_A)).  The position errors
delta^A = |x^A - x^N| and delta^C = |x^C - x^N| are compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .compensation import commands_for_poses
from .measurements import Measurements
from .mechanism import Mechanism
from .registration import Registration, register


@dataclass
class MeasuredValidation:
    """Held-out position (and rotation) errors of the nominal (best-fit base and tool) and calibrated models.

    Attributes:
        pose_ids: The held-out poses.
        nominal: (K,) nominal position errors after registration (m).
        calibrated: (K,) calibrated position errors (m).
        calibrated_rotation: (K,) calibrated rotation errors (rad), or None.
        outside: Poses with a reading outside the training data's range of that joint.
        registration: The nominal model's best-fit base and tool on the held-out poses.
    """

    pose_ids: list[str]
    nominal: np.ndarray
    calibrated: np.ndarray
    calibrated_rotation: np.ndarray | None
    outside: list[str]
    registration: Registration | None = None

    def rows(self) -> list[dict]:
        return [
            {"pose": p, "nominal_m": float(n), "calibrated_m": float(c), "note": "outside training ranges" if p in self.outside else ""}
            for p, n, c in zip(self.pose_ids, self.nominal, self.calibrated)
        ]

    def summary(self) -> dict:
        rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
        return {
            "poses": len(self.pose_ids),
            "nominal_rms_m": rms(self.nominal),
            "nominal_max_m": float(np.max(self.nominal)),
            "calibrated_rms_m": rms(self.calibrated),
            "calibrated_max_m": float(np.max(self.calibrated)),
            "calibrated_rms_rotation_rad": None if self.calibrated_rotation is None else rms(self.calibrated_rotation),
            "outside_training_ranges": self.outside,
            "per_pose": self.rows(),
        }


def validate_measured(nominal: Mechanism, calibrated: Mechanism, held_out: Measurements, training: Measurements | None = None) -> MeasuredValidation:
    """Errors at measured held-out poses (marker 1, the tool point; see the module docstring).

    Raises:
        EstimationError / KinematicsError: a pose a model cannot reach, named.
    """
    registration = register(nominal, held_out)
    moved = registration.world_to_measurement
    nominal_errors, calibrated_errors, rotations = [], [], []
    predicted = calibrated.tool_pose_from_readings(held_out.readings, where=f"{held_out.source}: calibrated model")
    reference = nominal.tool_pose_from_readings(held_out.readings, where=f"{held_out.source}: nominal model")
    for cal, nom, measured in zip(predicted, reference, held_out.tool_poses()):
        point = moved.act(nom.act(registration.tool_offset.translation))
        nominal_errors.append(np.linalg.norm(point - measured.translation))
        calibrated_errors.append(np.linalg.norm(cal.translation - measured.translation))
        rotations.append(np.linalg.norm(pin.log3(cal.rotation @ measured.rotation.T)))
    outside = []
    if training is not None:
        low, high = training.readings.min(axis=0), training.readings.max(axis=0)
        outside = [p for p, r in zip(held_out.pose_ids, held_out.readings) if np.any((r < low) | (r > high))]
    return MeasuredValidation(
        list(held_out.pose_ids),
        np.array(nominal_errors),
        np.array(calibrated_errors),
        None if held_out.position_only else np.array(rotations),
        outside,
        registration,
    )


@dataclass
class Validation:
    """Per-pose position errors (m) of the uncalibrated and the calibrated controller."""

    before: np.ndarray
    after: np.ndarray
    residuals: np.ndarray | None = None

    @property
    def reduction_percent(self) -> float:
        return float(100.0 * (1.0 - np.mean(self.after) / np.mean(self.before)))

    def summary(self) -> dict[str, float]:
        return {
            "poses": int(self.before.size),
            "mean_error_before_m": float(np.mean(self.before)),
            "max_error_before_m": float(np.max(self.before)),
            "mean_error_after_m": float(np.mean(self.after)),
            "max_error_after_m": float(np.max(self.after)),
            "reduction_percent": self.reduction_percent,
            # f^-1 residual of the calibrated controller (least squares below 6 DOF: m, with rad at 1e-3 m/rad)
            "max_target_residual": float(np.max(self.residuals)) if self.residuals is not None else 0.0,
        }


def reached_position(actual: Mechanism, readings: np.ndarray, guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Tool position the actual robot reaches for encoder readings, and its configuration."""
    q = actual.configuration_from_actuators(readings + actual.offsets, guess)
    return actual.tool_pose_at(q).translation.copy(), q


def validate(nominal: Mechanism, calibrated: Mechanism, actual: Mechanism, program: np.ndarray) -> Validation:
    """Section 5.2 at program arm poses ``program`` (K x n) of the nominal robot.

    For mechanisms whose arm joints are not independent coordinates, pass
    nominal actuator values instead: the program pose is then f_N(g_N(a)),
    and the calibrated commands solve the target with the closures and the
    actuators free (:func:`mc_pin.compensation.commands_by_actuators`).
    """
    before, after = [], []
    targets, nominal_readings, configurations = [], [], []
    q_n = None
    for row in np.atleast_2d(program):
        if nominal.independent:
            q_n = nominal.configuration_from_joints(row, q_n, where="test pose")
        else:
            # From home, as simulate draws them: a warm start from the previous
            # random pose can flip a four-bar to its other branch.
            q_n = nominal.configuration_from_actuators(row + nominal.offsets, where="test pose")
        targets.append(nominal.tool_pose_at(q_n))
        nominal_readings.append(nominal.actuator_values(q_n) - nominal.offsets)
        configurations.append(q_n)
    # The calibrated arm joints (or configuration, when the loops constrain
    # the arm) are near the nominal program's: start there.
    if calibrated.independent:
        guess = np.array([nominal.arm_values(q) for q in configurations])
    else:
        guess = np.array(configurations)
    commands, residuals = commands_for_poses(calibrated, targets, guess=guess)
    for target, reading, command, q_n in zip(targets, nominal_readings, commands, configurations):
        # The nominal configuration keeps the actual robot on the same assembly branch.
        reached, _ = reached_position(actual, reading, q_n)
        before.append(np.linalg.norm(reached - target.translation))
        reached, _ = reached_position(actual, command, q_n)
        after.append(np.linalg.norm(reached - target.translation))
    return Validation(np.array(before), np.array(after), residuals)
