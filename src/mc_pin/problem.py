"""The calibration problem: the weighted residual of one data set and its Jacobian.

Residual of pose k (world, i.e. measurement, frame; m and rad), in this order:

- marker 1, the tool point: p_k - p_k^M (3 rows);
- the orientation, when measured: log3(R_k (R_k^M)^T) (3 rows);
- markers 2..M, points o_m rigidly on the tool (tool-frame coordinates):
  p_k + R_k o_m - p_km^M (3 rows each).

Each row is divided by its measurement SD.  The unknowns are the errors of a
:class:`~mc_pin.parameters.ParameterSet` (geometry, the mechanism's) followed
by the marker offsets o_2..o_M (``marker2.x`` ...; not part of the robot, so
never exported).  Their columns: the observation Jacobian of
:mod:`mc_pin.derivatives` at the tool point (twist [linear; angular], world
axes), moved to each marker point (v - skew(R o_m) w), and R_k for o_m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .derivatives import Linearization, pose_error
from .exceptions import EstimationError, KinematicsError, RobotFileError
from .measurements import Measurements
from .mechanism import Mechanism
from .parameters import ParameterSet

#: Default measurement standard deviations when neither the file nor the user
#: states them: 0.1 mm and 0.01 deg (the paper's study, row 2).
DEFAULT_SD_POS = 1e-4
DEFAULT_SD_ROT = float(np.deg2rad(0.01))
#: Intermediate models of the fit let arm joints and actuators pass their
#: limits by this fraction of the range (see Mechanism.arm_limit_margin).
ESTIMATION_ARM_MARGIN = 0.05


@dataclass(frozen=True)
class Noise:
    """The measurement standard deviations and whether anyone stated them.

    Attributes:
        sd_pos: Position SD (m) where the file has no ``sd_pos``.
        sd_rot: Rotation SD (rad) where the file has no ``sd_rot``.
        stated: True when the file or the user gave them; False for the
            defaults (the fit test then uses absolute bounds instead).
    """

    sd_pos: float = DEFAULT_SD_POS
    sd_rot: float = DEFAULT_SD_ROT
    stated: bool = False


@dataclass
class Residuals:
    """One evaluation of the problem.

    Attributes:
        mechanism: The mechanism with the errors applied.
        weighted: Weighted residual (rows / SD, rejected poses 0).
        jacobian: Weighted Jacobian (rows x unknowns), or None.
        position_errors: (K, M, 3) model minus measured marker positions (m).
        rotation_errors: (K, 3) log3 of model times measured^T (rad), or None.
    """

    mechanism: Mechanism | None
    weighted: np.ndarray
    jacobian: np.ndarray | None
    position_errors: np.ndarray
    rotation_errors: np.ndarray | None


class Problem:
    """The calibration problem: a mechanism, parameters and one data set."""

    def __init__(self, nominal: Mechanism, params: ParameterSet, data: Measurements, noise: Noise = Noise()) -> None:
        self.nominal, self.params, self.data, self.noise = nominal, params, data, noise
        self.rows = data.rows_per_pose
        self.markers = data.marker_count
        self.marker_names = [f"marker{m}.{a}" for m in range(2, self.markers + 1) for a in "xyz"]
        self.measured = data.tool_poses()
        self.measured_points = data.marker_positions
        pos = data.sd_pos if data.sd_pos is not None else np.full(len(data), noise.sd_pos)
        rot = data.sd_rot if data.sd_rot is not None else np.full(len(data), noise.sd_rot)
        blocks = [pos, pos, pos] + ([] if data.position_only else [rot, rot, rot]) + [pos] * (3 * (self.markers - 1))
        self.row_sd = np.column_stack(blocks).reshape(-1)
        #: 1 for rows in use, 0 for rows of poses rejected as outliers.
        self.row_weight = np.ones(self.row_sd.size)
        self._guesses: list[np.ndarray | None] = [None] * len(data)
        self._memo: dict[tuple, Residuals] = {}

    @property
    def extra(self) -> int:
        """Number of marker-offset unknowns after the geometric ones."""
        return len(self.marker_names)

    def names(self, params: ParameterSet) -> list[str]:
        """Names of the unknowns of ``params``: its names, then the marker offsets."""
        return params.names + self.marker_names

    def rotation_rows(self) -> np.ndarray:
        """Mask of the orientation rows."""
        mask = np.zeros(self.rows, dtype=bool)
        if not self.data.position_only:
            mask[3:6] = True
        return np.tile(mask, len(self.data))

    def used_poses(self) -> np.ndarray:
        """Mask of the poses in use (not rejected)."""
        return self.row_weight.reshape(len(self.data), self.rows)[:, 0] > 0

    def evaluate(self, params: ParameterSet, vector: np.ndarray, jacobian: bool = True, trial: bool = False) -> Residuals:
        """The residual at unknowns ``vector`` = [errors of ``params``; marker offsets] (m, rad).

        A ``trial`` point of the solver that the model cannot assemble (an
        offset step beyond an actuator limit) gives an infinite residual,
        which makes the trust region shrink, instead of an error.
        """
        vector = np.asarray(vector, dtype=float)
        key = (tuple(params.names), vector.tobytes(), self.row_weight.tobytes())
        known = self._memo.get(key)
        if known is not None and (known.jacobian is not None or not jacobian):
            return known  # the solver's last points, the final covariance: each evaluated once
        try:
            result = self._evaluate(params, vector, jacobian)
        except EstimationError:
            if not trial:
                raise
            size, width = len(self.data) * self.rows, len(params) + self.extra
            inf = np.full(size, np.inf)
            return Residuals(None, inf, np.zeros((size, width)), np.full((len(self.data), self.markers, 3), np.inf), None)
        if len(self._memo) >= 4:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = result
        return result

    def _evaluate(self, params: ParameterSet, vector: np.ndarray, jacobian: bool) -> Residuals:
        delta, offsets = vector[: len(params)], vector[len(params) :].reshape(-1, 3)
        try:
            mech = params.apply(delta) if len(params) else self.nominal
        except RobotFileError as error:  # the values tried, not the robot file, are at fault
            raise EstimationError(
                f"{self.data.source}: parameter values tried by the fit",
                f"the model cannot be assembled with them: {error.what}",
                "the estimate left the range the loops can absorb; check the data or the model",
            ) from error
        mech.arm_limit_margin = ESTIMATION_ARM_MARGIN  # measured poses were reached: limits must not veto them
        count = len(self.data)
        residual = np.empty((count, self.rows))
        matrix = np.zeros((count, self.rows, len(params) + self.extra)) if jacobian else None
        positions = np.empty((count, self.markers, 3))
        rotations = None if self.data.position_only else np.empty((count, 3))
        for k, (reading, measured) in enumerate(zip(self.data.readings, self.measured)):
            where = f"{self.data.source}: pose {self.data.pose_ids[k]}"
            try:
                q = mech.configuration_from_actuators(reading + mech.offsets, self._guesses[k], where=where)
            except KinematicsError as error:
                raise EstimationError(where, f"the model cannot reach this pose: {error.what}", "check the data or the model") from error
            self._guesses[k] = q
            tool = mech.tool_pose_at(q)
            error = pose_error(tool, measured)
            points = tool.translation + offsets @ tool.rotation.T
            positions[k, 0] = error[:3]
            positions[k, 1:] = points - self.measured_points[k, 1:]
            row = [error[:3]] + ([] if rotations is None else [error[3:]]) + list(positions[k, 1:])
            residual[k] = np.concatenate(row)
            if rotations is not None:
                rotations[k] = error[3:]
            if jacobian:
                twist = Linearization(mech, params, delta, q).pinocchio()
                if rotations is not None:
                    # The rotation residual is log3(M), M = R R_meas^T: a world rotation
                    # omega changes it by Jlog3(M) M^T omega (the identity only at M = I;
                    # without it the fit converges linearly where the residual is large).
                    rotation_error = tool.rotation @ measured.rotation.T
                    twist = np.vstack([twist[:3], pin.Jlog3(rotation_error) @ rotation_error.T @ twist[3:]])
                matrix[k, :, : len(params)] = _marker_rows(twist, tool.rotation, offsets, rotations is not None)
                start = 6 if rotations is not None else 3
                for m in range(self.markers - 1):
                    matrix[k, start + 3 * m : start + 3 * m + 3, len(params) + 3 * m : len(params) + 3 * m + 3] = tool.rotation
        scale = self.row_weight / self.row_sd
        weighted = residual.reshape(-1) * scale
        weighted_jacobian = None if matrix is None else matrix.reshape(weighted.size, -1) * scale[:, None]
        return Residuals(mech, weighted, weighted_jacobian, positions, rotations)

    def reject(self, poses: np.ndarray) -> None:
        """Leave these poses out of the fit (weight 0)."""
        for k in poses:
            self.row_weight[k * self.rows : (k + 1) * self.rows] = 0.0


def _marker_rows(twist: np.ndarray, rotation: np.ndarray, offsets: np.ndarray, orientation: bool) -> np.ndarray:
    """Rows of one pose from the tool-point twist Jacobian (6 x P): tool point, [rotation], other markers."""
    rows = [twist[:3]] + ([twist[3:]] if orientation else [])
    for offset in offsets:
        rows.append(twist[:3] - pin.skew(rotation @ offset) @ twist[3:])
    return np.vstack(rows)


__all__ = ["Problem", "Noise", "Residuals", "DEFAULT_SD_POS", "DEFAULT_SD_ROT"]
