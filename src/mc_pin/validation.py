"""The paper's test of a calibrated controller (section 5.2).

At program poses T^N = f_N(j_v) the uncalibrated controller sends the nominal
actuator readings a^N = g_N^-1(j_v) - offsets_N; the calibrated controller
sends a^C = g_C^-1(f_C^-1(T^N)) - offsets_C (:mod:`mc_pin.compensation`).  The
actual robot reaches f_A(g_A(a + offsets_A)).  The position errors
delta^A = |x^A - x^N| and delta^C = |x^C - x^N| are compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .compensation import commands_for_poses
from .mechanism import Mechanism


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
