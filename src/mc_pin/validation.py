"""Validation of a calibrated model: on measured held-out poses, and the paper's test (section 5.2).

Measured held-out poses (:func:`validate_measured`): the calibrated model
predicts the tool point (marker 1) of each pose from its encoder readings, in
the measurement frame its base was calibrated to; the nominal model is
compared after a best-fit base and tool (closed-form registration), what a
user would otherwise get: fitted on the training poses when they are given
(the same data the calibrated model's base and tool came from), else on the
held-out poses themselves, which favours the nominal (its base and tool are
fitted to the very poses it is scored on: with a handful of held-out poses
it can look better than a calibration that is not).  A pose a model
refuses is counted and named, never silently left out.

The paper's test:

At program poses T^N = f_N(j_v) the uncalibrated controller sends the nominal
actuator readings a^N = g_N^-1(j_v) - offsets_N; the calibrated controller
sends a^C = g_C^-1(f_C^-1(T^N)) - offsets_C (:mod:`mc_pin.compensation`).  The
actual robot reaches f_A(g_A(a + offsets_A)).  The position errors
delta^A = |x^A - x^N| and delta^C = |x^C - x^N| are compared.

A mechanism with fewer than 6 degrees of freedom moves its tool on a
manifold of fewer dimensions than a pose: the actual robot's differs from
the nominal's, so a program pose of the nominal can be out of the actual
robot's reach, and no controller brings delta below that distance (a 2-DOF
planar linkage whose perturbed joints tilt its plane: the target sits off
the actual plane).  The test then also measures both controllers from the
actual robot's own best reach x^* = f_A(g_A(a^*)), a^* = g_A^-1(f_A^-1(T^N))
solved by the same least squares as the calibrated controller's: a perfect
calibration sends the robot to x^*, the uncalibrated controller misses it
by the in-reach part of its error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from .compensation import commands_for_poses
from .exceptions import EstimationError, KinematicsError, WorkspaceError
from .measurements import Measurements
from .mechanism import Mechanism
from .registration import Registration, register


@dataclass
class MeasuredValidation:
    """Held-out position (and rotation) errors of the nominal (best-fit base and tool) and calibrated models.

    A pose a model refuses (its readings beyond that model's joint limits,
    past the reading tolerance, or no assembly) has a NaN error, is named in
    ``refused`` / ``nominal_refused`` with the reason, and is left out of the
    RMS and max, which say over how many poses they are.

    Attributes:
        pose_ids: The held-out poses.
        nominal: (K,) nominal position errors after registration (m).
        calibrated: (K,) calibrated position errors (m).
        calibrated_rotation: (K,) calibrated rotation errors (rad), or None.
        outside: Poses with a reading outside the training data's range of that joint.
        registration: The nominal model's best-fit base and tool.
        registered_on: Where that fit was made: "training" poses or the "held-out" poses.
        refused: Pose id -> why the calibrated model cannot predict it.
        nominal_refused: Pose id -> why the nominal model cannot.
    """

    pose_ids: list[str]
    nominal: np.ndarray
    calibrated: np.ndarray
    calibrated_rotation: np.ndarray | None
    outside: list[str]
    registration: Registration | None = None
    registered_on: str = "held-out"
    refused: dict[str, str] = field(default_factory=dict)
    nominal_refused: dict[str, str] = field(default_factory=dict)

    def rows(self) -> list[dict]:
        out = []
        for p, n, c in zip(self.pose_ids, self.nominal, self.calibrated):
            notes = (["outside training ranges"] if p in self.outside else []) + (
                [f"refused by the calibrated model: {self.refused[p]}"] if p in self.refused else []
            ) + ([f"refused by the nominal model: {self.nominal_refused[p]}"] if p in self.nominal_refused else [])
            out.append({"pose": p, "nominal_m": _number(n), "calibrated_m": _number(c), "note": "; ".join(notes)})
        return out

    def summary(self) -> dict:
        return {
            "poses": len(self.pose_ids),
            "calibrated_poses": int(np.sum(np.isfinite(self.calibrated))),
            "nominal_poses": int(np.sum(np.isfinite(self.nominal))),
            "nominal_rms_m": _rms(self.nominal),
            "nominal_max_m": _max(self.nominal),
            "nominal_registered_on": self.registered_on,
            "calibrated_rms_m": _rms(self.calibrated),
            "calibrated_max_m": _max(self.calibrated),
            "calibrated_rms_rotation_rad": None if self.calibrated_rotation is None else _rms(self.calibrated_rotation),
            "outside_training_ranges": self.outside,
            "refused_by_calibrated": [{"pose": p, "reason": r} for p, r in self.refused.items()],
            "refused_by_nominal": [{"pose": p, "reason": r} for p, r in self.nominal_refused.items()],
            "per_pose": self.rows(),
        }


def _rms(errors: np.ndarray) -> float | None:
    """RMS over the finite entries (None when there is none)."""
    finite = errors[np.isfinite(errors)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else None


def _max(errors: np.ndarray) -> float | None:
    finite = errors[np.isfinite(errors)]
    return float(np.max(finite)) if finite.size else None


def _number(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def predicted_poses(mech: Mechanism, data: Measurements, label: str) -> tuple[list[pin.SE3 | None], dict[str, str]]:
    """``tool_to_world`` of ``mech`` at every pose's readings (None where it refuses one), and pose id -> reason."""
    wheres = [f"{data.source}: {label}, pose {pose}" for pose in data.pose_ids]
    solutions, errors = mech.solver.solutions_from_actuators(np.atleast_2d(data.readings) + mech.offsets, None, wheres)
    poses = [None if s is None else mech.tool_pose_at(s.q) for s in solutions]
    return poses, {data.pose_ids[k]: error.what for k, error in sorted(errors.items())}


def validate_measured(nominal: Mechanism, calibrated: Mechanism, held_out: Measurements, training: Measurements | None = None) -> MeasuredValidation:
    """Errors at measured held-out poses (marker 1, the tool point; see the module docstring).

    Poses a model refuses are reported in the result (not raised): the
    caller decides (``mc-pin validate`` fails after writing its figures).
    """
    predicted, refused = predicted_poses(calibrated, held_out, "calibrated model")
    reference, nominal_refused = predicted_poses(nominal, held_out, "nominal model")
    reached = [k for k, pose in enumerate(reference) if pose is not None]
    nominal_errors = np.full(len(held_out), np.nan)
    registration = None
    basis = held_out.subset(reached)
    if training is not None and len(training) >= 3:
        try:
            registration, basis = register(nominal, training), training
        except EstimationError:  # a training pose the nominal cannot reach: fitted on the held-out poses
            registration = None
    if registration is None and len(basis) >= 3:  # Kabsch needs three points; with fewer the nominal has no best-fit base
        registration = register(nominal, basis)
    if registration is not None:
        moved = registration.world_to_measurement
        for k in reached:
            pose = reference[k]
            assert pose is not None
            point = moved.act(pose.act(registration.tool_offset.translation))
            nominal_errors[k] = np.linalg.norm(point - held_out.positions[k])
    calibrated_errors, rotations = np.full(len(held_out), np.nan), np.full(len(held_out), np.nan)
    for k, (cal, measured) in enumerate(zip(predicted, held_out.tool_poses())):
        if cal is not None:
            calibrated_errors[k] = np.linalg.norm(cal.translation - measured.translation)
            rotations[k] = np.linalg.norm(pin.log3(cal.rotation @ measured.rotation.T))
    outside = []
    if training is not None:
        low, high = training.readings.min(axis=0), training.readings.max(axis=0)
        outside = [p for p, r in zip(held_out.pose_ids, held_out.readings) if np.any((r < low) | (r > high))]
    return MeasuredValidation(
        pose_ids=list(held_out.pose_ids),
        nominal=nominal_errors,
        calibrated=calibrated_errors,
        calibrated_rotation=None if held_out.position_only else rotations,
        outside=outside,
        registration=registration,
        registered_on="training" if basis is training else "held-out",
        refused=refused,
        nominal_refused=nominal_refused,
    )


def reduction_percent(before: np.ndarray, after: np.ndarray) -> float:
    """The reduction of the mean error, 100 (1 - mean(after) / mean(before)) %.

    With no error before (a nominal already exact at these poses) there is
    nothing to reduce: 0 % when there is none after either, -100 % when there
    is (never 0/0).
    """
    mean_before, mean_after = float(np.mean(before)), float(np.mean(after))
    if mean_before > 0.0:
        return 100.0 * (1.0 - mean_after / mean_before)
    return 0.0 if mean_after == 0.0 else -100.0


@dataclass
class Validation:
    """Per-pose position errors (m) of the uncalibrated and the calibrated controller.

    Attributes:
        before, after: delta^A and delta^C, from the program pose (m).
        residuals: The calibrated controller's f^-1 residuals, or None.
        reach: For a mechanism with fewer than 6 degrees of freedom, per pose:
            the distance from the program pose to the actual robot's best
            reach x^* (no controller does better, m) and both controllers'
            distances to x^* (``floor``, ``before``, ``after``); else None.
        refused: Test pose index -> why the calibrated model cannot command
            it (left out of every figure, see :func:`_calibrated_commands`).
    """

    before: np.ndarray
    after: np.ndarray
    residuals: np.ndarray | None = None
    reach: dict[str, np.ndarray] | None = None
    refused: dict[int, str] = field(default_factory=dict)

    @property
    def reduction_percent(self) -> float:
        return reduction_percent(self.before, self.after)

    @property
    def reach_reduction_percent(self) -> float | None:
        """The reduction of the errors measured from the actual robot's best reach (None with 6 DOF)."""
        return None if self.reach is None else self._reach_summary()["reduction_from_reach_percent"]

    def summary(self) -> dict[str, Any]:
        return {
            "poses": int(self.before.size),
            "mean_error_before_m": float(np.mean(self.before)),
            "max_error_before_m": float(np.max(self.before)),
            "mean_error_after_m": float(np.mean(self.after)),
            "max_error_after_m": float(np.max(self.after)),
            "reduction_percent": self.reduction_percent,
            # f^-1 residual of the calibrated controller (least squares below 6 DOF: m, with rad at 1e-3 m/rad)
            "max_target_residual": float(np.max(self.residuals)) if self.residuals is not None else 0.0,
            "refused_by_calibrated": [{"pose": k, "reason": r} for k, r in self.refused.items()],
        } | self._reach_summary()

    def _reach_summary(self) -> dict[str, float]:
        if self.reach is None:
            return {}
        return {
            "mean_out_of_reach_m": float(np.mean(self.reach["floor"])),
            "max_out_of_reach_m": float(np.max(self.reach["floor"])),
            "mean_error_before_from_reach_m": float(np.mean(self.reach["before"])),
            "mean_error_after_from_reach_m": float(np.mean(self.reach["after"])),
            "reduction_from_reach_percent": reduction_percent(self.reach["before"], self.reach["after"]),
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
    for row in np.atleast_2d(program):
        # Each pose from home, as the program was drawn: a warm start from the
        # previous random pose can flip a four-bar to its other branch (and a
        # chain of them drift from branch to branch: the Disney leg's passive
        # joints several radians from home's branch after a dozen poses).
        if nominal.independent:
            q_n = nominal.configuration_from_joints(row, where="test pose")
        else:
            q_n = nominal.configuration_from_actuators(row + nominal.offsets, where="test pose")
        targets.append(nominal.tool_pose_at(q_n))
        nominal_readings.append(nominal.actuator_values(q_n) - nominal.offsets)
        configurations.append(q_n)
    # The calibrated controller solves each target on the nominal command's
    # assembly branch: from the nominal's configuration for the same target.
    kept, commands, residuals, refused = _calibrated_commands(calibrated, targets, np.array(configurations))
    targets = [targets[k] for k in kept]
    nominal_readings = [nominal_readings[k] for k in kept]
    configurations = [configurations[k] for k in kept]
    reached_before, reached_after = [], []
    for target, reading, command, q_n in zip(targets, nominal_readings, commands, configurations):
        # The nominal configuration keeps the actual robot on the same assembly branch.
        reached_before.append(reached_position(actual, reading, q_n)[0])
        reached_after.append(reached_position(actual, command, q_n)[0])
        before.append(np.linalg.norm(reached_before[-1] - target.translation))
        after.append(np.linalg.norm(reached_after[-1] - target.translation))
    reach = None
    if actual.mobility < 6:
        reach = _from_best_reach(actual, targets, configurations, np.array(reached_before), np.array(reached_after))
    return Validation(np.array(before), np.array(after), residuals, reach, refused)


def _calibrated_commands(
    calibrated: Mechanism, targets: list[pin.SE3], branch: np.ndarray
) -> tuple[list[int], np.ndarray, np.ndarray, dict[int, str]]:
    """The calibrated controller's commands, pose by pose: the poses kept, their commands and f^-1 residuals, and
    test pose index -> why the calibrated model cannot command the others.

    Each pose is solved on the assembly branch of its configuration in
    ``branch`` (K x nq, the nominal's: see ``commands_for_poses``).

    A program pose of the nominal can sit where the calibrated model's loops no
    longer close (a transmission near its dead point: parameters the tool pose
    does not identify move it); that pose is named and left out, not the whole
    test.  WorkspaceError when the calibrated model commands none.
    """
    kept, commands, residuals, refused = [], [], [], {}
    for k, target in enumerate(targets):
        try:
            command, residual = commands_for_poses(calibrated, [target], labels=[f"test pose {k}"], branch=branch[k : k + 1])
        except KinematicsError as error:
            refused[k] = error.what
            continue
        kept.append(k)
        commands.append(command[0])
        residuals.append(residual[0])
    if not kept:
        raise WorkspaceError("validate", f"the calibrated model commands none of the {len(targets)} test poses: {refused[0]}")
    return kept, np.array(commands), np.array(residuals), refused


def _from_best_reach(
    actual: Mechanism, targets: list[pin.SE3], configurations: list[np.ndarray], before: np.ndarray, after: np.ndarray
) -> dict[str, np.ndarray]:
    """The actual robot's best reach x^* of each target (its own least squares, see the module docstring) and
    the distances of the program poses (``floor``) and of the reached points ``before`` / ``after`` (K x 3) to it (m).

    The nearest reach on the nominal command's assembly branch (solved from
    the nominal's ``configurations``), as the calibrated controller's.
    """
    commands, _ = commands_for_poses(actual, targets, branch=np.array(configurations))
    best = np.array([reached_position(actual, c, q)[0] for c, q in zip(commands, configurations)])
    points = np.array([t.translation for t in targets])
    return {
        "floor": np.linalg.norm(best - points, axis=1),
        "before": np.linalg.norm(before - best, axis=1),
        "after": np.linalg.norm(after - best, axis=1),
    }
