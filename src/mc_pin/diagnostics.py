"""Per-pose diagnostics of a calibration: what the HTML report draws, stored in REPORT.json.

For every measured pose the nominal ("before") and the calibrated ("after")
model are assembled from the encoder readings, a = reading + offsets, and
their tool poses compared with the measurement: residual = [p_pred - p_meas;
log3(R_pred R_meas^T)] at the tool point (marker 1; other markers are not
drawn) in world axes (m, rad), the convention of :mod:`mc_pin.estimation`.  Added: the correlation matrix of the
estimates, units and kinds of the parameters, and the kinematic skeleton
(Pinocchio's joint placements oMi, the tool point and the loop-closure frames
in world coordinates, m) of both models at a few poses.

Everything is plain JSON (lists of floats, None for a pose a model cannot
assemble), so a saved report redraws the page on its own.  A validation on
held-out data (:func:`validation_document`) is such a document too, with
``"kind": "validation"`` and no estimates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .derivatives import pose_error
from .measurements import Measurements
from .mechanism import Mechanism
from .parameters import ParameterSet
from .problem import SOLVE_BLOCK
from .validation import MeasuredValidation

if TYPE_CHECKING:
    from .estimation import Estimate
    from .registration import Registration

PRISMATIC_JOINTS = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
#: Skeletons drawn in the 3D view: poses of largest, median and smallest error after calibration.
SKELETON_POSES = 3


@dataclass(frozen=True)
class Placement:
    """A best-fit base and tool for a model: measured tool pose = world_to_measurement * f * tool_offset.

    Attributes:
        world_to_measurement: The model's world frame in the measurement frame.
        tool_offset: The measured point's frame in the model's tool frame.
    """

    world_to_measurement: pin.SE3
    tool_offset: pin.SE3

    @classmethod
    def of(cls, registration: Registration | None) -> Placement | None:
        """The placement a closed-form registration found (None for None)."""
        return None if registration is None else cls(registration.world_to_measurement, registration.tool_offset)

    def tool_pose(self, tool_to_world: pin.SE3) -> pin.SE3:
        return self.world_to_measurement * tool_to_world * self.tool_offset

    def point(self, world_point) -> list[float]:
        return list(self.world_to_measurement.act(np.asarray(world_point, dtype=float)))


@dataclass
class Predictions:
    """One model's tool poses at the measured poses.

    Attributes:
        positions: Predicted tool points (K x 3, m, world); NaN rows where the model fails.
        residuals: Predicted minus measured (K x rows: position m, then rotation rad).
        configurations: Pinocchio configurations (None where the model fails).
    """

    positions: np.ndarray
    residuals: np.ndarray
    configurations: list[np.ndarray | None]

    def document(self) -> dict:
        return {"predicted_m": _rows(self.positions), "residual": _rows(self.residuals)}


def predict(mech: Mechanism, data: Measurements, placement: Placement | None = None, starts: Sequence | None = None) -> Predictions:
    """Tool poses of ``mech`` at the encoder readings of ``data`` and their residuals (module docstring);
    with ``placement``, of the model moved into the measurement frame by it.  g is solved from ``starts``
    (a configuration a pose, or None), else from home, as the fit starts it."""
    rows = tool_rows(data)
    positions = np.full((len(data), 3), np.nan)
    residuals = np.full((len(data), rows), np.nan)
    configurations: list[np.ndarray | None] = []
    measured = data.tool_poses()
    for begin in range(0, len(data), SOLVE_BLOCK):  # g solved for a block of poses at once
        block = slice(begin, begin + SOLVE_BLOCK)
        wheres = [f"pose {pose}" for pose in data.pose_ids[block]]
        guesses = None if starts is None else list(starts[block])
        solutions, _ = mech.solver.solutions_from_actuators(data.readings[block] + mech.offsets, guesses, wheres)
        for k, solution in enumerate(solutions, begin):
            configurations.append(None if solution is None else solution.q)
            if solution is None:
                continue
            tool = mech.tool_pose_at(solution.q) if placement is None else placement.tool_pose(mech.tool_pose_at(solution.q))
            positions[k] = tool.translation
            residuals[k] = pose_error(tool, measured[k])[:rows]
    return Predictions(positions, residuals, configurations)


def tool_rows(data: Measurements) -> int:
    """Residual rows per pose at the tool point (marker 1): 3, or 6 with orientations; other markers are not drawn."""
    return 3 if data.position_only else 6


def skeleton_points(mech: Mechanism, q: np.ndarray, placement: Placement | None = None) -> dict:
    """World positions (m) of every joint origin (oMi, universe first), the tool point and
    the closure frames [frame1, frame2] at configuration ``q`` (moved by ``placement``)."""
    model = mech.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    closures = [
        [list((data.oMi[c.joint1] * c.frame1_to_joint1).translation), list((data.oMi[c.joint2] * c.frame2_to_joint2).translation)]
        for c in mech.closures
    ]
    document = {
        "joints": [list(oMi.translation) for oMi in data.oMi],
        "tool": list(mech.tool_pose_at(q).translation),
        "closures": closures,
    }
    if placement is None:
        return document
    return {
        "joints": [placement.point(p) for p in document["joints"]],
        "tool": list(placement.tool_pose(mech.tool_pose_at(q)).translation),
        "closures": [[placement.point(a), placement.point(b)] for a, b in closures],
    }


def skeleton_structure(mech: Mechanism) -> dict:
    """Joint names, parents (index into joints, -1 for the universe), the tool's joint and the closures' joints."""
    model = mech.model
    return {
        "joints": list(model.names),
        "parents": [-1] + [int(model.parents[i]) for i in range(1, model.njoints)],
        "tool_joint": int(model.frames[mech.tool_frame].parentJoint),
        "closures": [{"name": c.name, "type": c.kind, "joint1": int(c.joint1), "joint2": int(c.joint2)} for c in mech.closures],
    }


def correlation(covariance: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance (symmetrised: a pseudo-inverse is so only to round-off);
    rows of zero variance are 0 (their diagonal too)."""
    covariance = 0.5 * (covariance + covariance.T)
    sd = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    scale = np.where(sd > 0, sd, np.inf)
    return covariance / np.outer(scale, scale)


def diagnostics(
    nominal: Mechanism,
    calibrated: Mechanism,
    data: Measurements,
    params: ParameterSet | None = None,
    covariance: np.ndarray | None = None,
    estimated: Sequence[str] = (),
    outliers: Sequence[str] = (),
    sd_pos: float | None = None,
    sd_rot: float | None = None,
    placement: Placement | None = None,
    starts: tuple[Sequence | None, Sequence | None] = (None, None),
) -> dict:
    """The ``diagnostics`` section of REPORT.json (module docstring).

    Args:
        nominal, calibrated: The models before and after calibration.
        data: The measurements (calibration or held-out data).
        params: Every requested parameter (units and kinds are listed for all; None for held-out data).
        covariance: Covariance of the estimates ``estimated`` (None: no correlation section).
        outliers: Pose ids left out of the fit.
        sd_pos, sd_rot: The stated measurement SDs used where the file has none (m, rad).
        placement: The nominal model's best-fit base and tool: "before" is then the
            nominal model so placed (else the nominal model as it is).
        starts: Where g starts at each pose for the nominal and the calibrated
            model (None: from home; see :func:`predict`).
    """
    before, after = predict(nominal, data, placement, starts[0]), predict(calibrated, data, starts=starts[1])
    pos_sd = data.sd_pos if data.sd_pos is not None else np.full(len(data), sd_pos if sd_pos is not None else np.nan)
    rot_sd = data.sd_rot if data.sd_rot is not None else np.full(len(data), sd_rot if sd_rot is not None else np.nan)
    document = {
        "robot": {"source": nominal.source, "tool": nominal.tool_name},
        "data": {
            "source": data.source,
            "poses": len(data),
            "measured_dof": tool_rows(data),
            "markers": data.marker_count,
            "sd_pos_m": _rows(pos_sd),
            "sd_rot_rad": None if data.position_only else _rows(rot_sd),
        },
        "poses": {
            "ids": list(data.pose_ids),
            "actuators": [j.name for j in nominal.actuated],
            "reading_units": [_unit(nominal, j.id) for j in nominal.actuated],
            "readings": _rows(data.readings),
            "measured_m": _rows(data.positions),
            "outlier": [pose in set(outliers) for pose in data.pose_ids],
            "before": {**before.document(), "model": "nominal" if placement is None else "nominal, best-fit base and tool"},
            "after": after.document(),
        },
        "parameters": {p.name: {"unit": p.unit, "kind": p.kind, "group": p.group} for p in (params.parameters if params else [])},
        "skeleton": {**skeleton_structure(calibrated), "poses": _skeletons(nominal, calibrated, data, before, after, placement)},
    }
    if covariance is not None:
        document["correlation"] = {"names": list(estimated), "matrix": _rows(correlation(covariance))}
    return document


def calibration_diagnostics(
    nominal: Mechanism, result: Estimate, data: Measurements, params: ParameterSet, sd_pos: float | None = None, sd_rot: float | None = None
) -> dict:
    """The ``diagnostics`` of a calibration's REPORT.json: :func:`diagnostics` on its data, "before" the nominal
    model after the estimate's best-fit base and tool (when it has one), with the estimates' covariance.

    g starts where the fit had each pose: the nominal at its solutions from home
    (the same answers, not solved again), the calibrated model at the estimate's
    configurations (on the branch the fit followed; every check of g on).
    """
    size = len(result.params)
    return diagnostics(
        nominal, result.mechanism, data, params, result.covariance[:size, :size], result.params.names, result.outliers,
        sd_pos, sd_rot, Placement.of(result.registration), (result.nominal_configurations, result.configurations),
    )


def validation_document(
    nominal: Mechanism, calibrated: Mechanism, held_out: Measurements, result: MeasuredValidation, model: str, training: str | None = None
) -> dict:
    """The document of ``mc-pin validate --data`` (JSON and page): ``result``'s summary and the held-out diagnostics.

    "Before" is the nominal model after the best-fit base and tool on the training
    poses, or the held-out poses themselves without them (``result.registration``), "after" the calibrated model
    ``model`` as it is.  With per-pose SDs in the file, ``after.variance_factor`` is
    the held-out residuals' mean square in units of the stated variance (1: at the noise).
    ``training`` names the calibration data the poses outside its joint ranges refer to.
    """
    placement = Placement.of(result.registration)
    diag = diagnostics(nominal, calibrated, held_out, placement=placement)
    if placement is not None:
        on = "the training poses" if result.registered_on == "training" else "these poses"
        diag["poses"]["before"]["model"] = f"nominal, best-fit base and tool on {on}"
    diag["poses"]["outside_training"] = [pose in set(result.outside) for pose in held_out.pose_ids]
    summary = result.summary()
    document = {
        "kind": "validation",
        "calibrated_model": model,
        "training": training,
        **summary,
        "rms_position_before_m": summary["nominal_rms_m"],
        "rms_position_after_m": summary["calibrated_rms_m"],
        "rms_rotation_before_rad": None,
        "rms_rotation_after_rad": summary["calibrated_rms_rotation_rad"],
        "after": {"variance_factor": _held_out_variance_factor(held_out, np.array(diag["poses"]["after"]["residual"], dtype=float))},
        "diagnostics": diag,
    }
    if not held_out.position_only:
        rotation = np.linalg.norm(np.array(diag["poses"]["before"]["residual"], dtype=float)[:, 3:], axis=1)
        document["rms_rotation_before_rad"] = _finite_rms(rotation)
    return document


def _finite_rms(values: np.ndarray) -> float | None:
    """RMS over the finite entries (a pose a model cannot assemble is NaN); None when there is none."""
    finite = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else None


def _held_out_variance_factor(data: Measurements, residuals: np.ndarray) -> float | None:
    """Mean of (residual / stated SD)^2 over every measured row (None without SDs in the file)."""
    if data.sd_pos is None:
        return None
    scaled = [residuals[:, :3] / data.sd_pos[:, None]]
    if not data.position_only:
        if data.sd_rot is None:
            return None
        scaled.append(residuals[:, 3:] / data.sd_rot[:, None])
    rows = np.hstack(scaled)
    rows = rows[np.all(np.isfinite(rows), axis=1)]  # poses a model cannot assemble are left out
    return float(np.mean(rows**2)) if rows.size else None


def _skeletons(
    nominal: Mechanism, calibrated: Mechanism, data: Measurements, before: Predictions, after: Predictions, placement: Placement | None
) -> list[dict]:
    """Both models' skeletons at the poses of largest, median and smallest position error after calibration."""
    errors = np.linalg.norm(after.residuals[:, :3], axis=1)
    usable = [k for k in np.argsort(-np.nan_to_num(errors, nan=-1.0)) if before.configurations[k] is not None and after.configurations[k] is not None]
    if not usable:
        return []
    picks = {"largest error after": usable[0], "median error after": usable[len(usable) // 2], "smallest error after": usable[-1]}
    chosen: list[dict] = []
    for why, k in list(picks.items())[:SKELETON_POSES]:
        if any(entry["index"] == int(k) for entry in chosen):
            continue
        chosen.append(
            {
                "pose": data.pose_ids[k],
                "index": int(k),
                "why": why,
                "before": skeleton_points(nominal, before.configurations[k], placement),
                "after": skeleton_points(calibrated, after.configurations[k]),
            }
        )
    return chosen


def _unit(mech: Mechanism, joint: int) -> str:
    """``m`` for a prismatic joint, ``rad`` otherwise."""
    kind = mech.model.joints[joint].shortname()
    return "m" if kind in PRISMATIC_JOINTS else "rad"


def _rows(array: np.ndarray) -> list:
    """Nested float lists with None for NaN (JSON has no NaN)."""
    values = np.asarray(array, dtype=float)
    if values.ndim == 1:
        return [None if not np.isfinite(v) else float(v) for v in values]
    return [_rows(row) for row in values]
