"""Likely causes of a poor fit, each one tested on the data, not guessed.

- Units and robot: distances between the measured tool points of two poses
  do not depend on the measurement frame, so they are compared with the
  nominal model's directly (the model's at marker 1's best-fit place on the tool) (a ratio near 1000: millimetres; a large mismatch:
  data of another robot or a robot file that does not match).
- Orientation convention: the relative rotation R_i^T R_j between two poses
  does not depend on the measurement frame, and the tool's rotation error
  only conjugates it, so the quaternion column orders are compared by how
  well one rotation maps the model's relative rotation vectors onto the
  measured ones (Kabsch).
- Frame: when the base is not estimated, a closed-form best-fit frame that
  lowers the residual a lot names the frame.
- Singularity: training poses near a singularity of the loops, where
  tolerance-sized errors fold them by radians
  (:func:`mc_pin.simulation.closure_motion`).
- Outliers: the worst poses against the median error.
- Noise: the stated noise against the fit's residual.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from .exceptions import McPinError
from .problem import Problem
from .registration import align, register, tool_poses

#: A relative-distance mismatch beyond this fraction of the distances names the robot file.
DISTANCE_MISMATCH = 0.02
#: A column order whose relative-rotation mismatch is below this fraction of the file's is named.
ORDER_GAIN = 0.3


def likely_causes(problem: Problem, result, unreached: list[str], poor: bool = True) -> list[str]:
    """One sentence per cause that the data support, most specific first (``poor``: the residual is above the noise)."""
    causes = []
    if unreached:
        causes.append(
            f"the calibrated model cannot reach {len(unreached)} training poses within the joint limits: "
            + "; ".join(unreached[:3])
        )
    if not poor:
        return causes
    try:
        model = tool_poses(problem.nominal, problem.data)
    except McPinError:
        model = None
    if model is not None:
        causes += _distances(problem, model, _tool_point(problem)) + _orientations(problem, model) + _frame(problem, result)
    causes += _near_singularity(problem) + _worst_poses(result) + _noise(problem, result)
    return causes


def _near_singularity(problem: Problem) -> list[str]:
    """The training poses where the nominal's closures are near a singularity (above :data:`~mc_pin.simulation.SINGULAR_MOTION`)."""
    from .parameters import ParameterSet
    from .simulation import SINGULAR_MOTION, closure_motion

    nominal = problem.nominal
    if not nominal.closures:
        return []
    params = ParameterSet(nominal)
    near = []
    for pose, reading in zip(problem.data.pose_ids, problem.data.readings):
        try:
            motion = closure_motion(params, nominal.configuration_from_actuators(reading + nominal.offsets))
        except McPinError:
            continue  # a pose the nominal cannot reach: said by the other causes
        if motion > SINGULAR_MOTION:
            near.append((motion, pose))
    if not near:
        return []
    shown = ", ".join(f"{pose} ({motion:.3g} rad)" for motion, pose in sorted(near, reverse=True)[:3])
    return [
        f"{len(near)} poses near a singularity of the loops, where manufacturing-tolerance errors move their joints by over "
        f"{SINGULAR_MOTION:g} rad at first order and the fit can stop in a local minimum: {shown}; leave them out or measure away from it"
    ]


def _pairs(count: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(count, k=1)
    return i, j


def _tool_point(problem: Problem) -> np.ndarray:
    """Marker 1 in the nominal tool frame (m), best-fit in closed form with the frame; zero where that fails.

    A tracker target or marker 1 is rarely at the tool frame's origin: the
    model's distances are those of this point, not of the origin.
    """
    try:
        return register(problem.nominal, problem.data).tool_offset.translation
    except McPinError:
        return np.zeros(3)


def _distances(problem: Problem, model: list[pin.SE3], tool_point: np.ndarray) -> list[str]:
    """Distances between the measured points of two poses against the model's (``tool_point`` in the tool frame)."""
    measured = problem.data.positions
    points = np.array([p.act(tool_point) for p in model])
    i, j = _pairs(len(points))
    d_model = np.linalg.norm(points[i] - points[j], axis=1)
    d_measured = np.linalg.norm(measured[i] - measured[j], axis=1)
    valid = d_model > 1e-6
    if not valid.any():
        return []
    ratio = float(np.median(d_measured[valid] / d_model[valid]))
    if not 0.5 < ratio < 2.0:
        unit = " (millimetres?)" if 300 < ratio < 3000 else ""
        return [f"measured distances between poses are {ratio:.3g} times the model's: positions in other units{unit}, or data of another robot"]
    mismatch = float(np.sqrt(np.mean((d_measured - d_model) ** 2)))
    if mismatch > DISTANCE_MISMATCH * float(np.sqrt(np.mean(d_model**2))):
        return [
            f"distances between poses (independent of the measurement frame) disagree with the nominal model by "
            f"{1e3 * mismatch:.3g} mm RMS: a robot file that does not match the robot, readings in other columns, or data of another robot"
        ]
    return []


def _relative_rotations(rotations: np.ndarray) -> np.ndarray:
    """Rotation vectors of R_i^T R_j over all pose pairs (tool-frame axes times angle)."""
    i, j = _pairs(len(rotations))
    return Rotation.from_matrix(np.einsum("kji,kjl->kil", rotations[i], rotations[j])).as_rotvec()


def _orientations(problem: Problem, model: list[pin.SE3]) -> list[str]:
    """R_i^T R_j of the measurements is the model's conjugated by the tool's fixed rotation error Y
    (Y^T R_i^T X^T X R_j Y): their rotation vectors differ by Y alone, found by Kabsch.
    """
    data = problem.data
    quaternions_read = data.quaternions
    if quaternions_read is None or len(data) < 3:
        return []
    model_vectors = _relative_rotations(np.array([p.rotation for p in model]))

    def mismatch(quaternions: np.ndarray) -> float:
        rotations = Rotation.from_quat(quaternions[:, [1, 2, 3, 0]]).as_matrix()  # scipy: scalar last
        # Only the residual is used: it is the minimum even where the rotation is not
        # unique (a planar mechanism's relative rotations all about one axis).
        _, rssd, _ = align(_relative_rotations(rotations), model_vectors)
        return rssd / float(np.sqrt(len(model_vectors)))

    own = mismatch(quaternions_read)
    if own < 0.02:
        return []
    if data.orientation_layout == "quaternion":
        names = ("qw", "qx", "qy", "qz")
        # Only the scalar's place is testable (a permutation of x, y, z is a
        # conjugation or an inversion of the rotations): try the cyclic orders.
        orders = [tuple(np.roll(np.arange(4), k)) for k in range(4)]
        best = min(orders, key=lambda order: mismatch(quaternions_read[:, order]))
        if best != (0, 1, 2, 3) and mismatch(quaternions_read[:, best]) < ORDER_GAIN * own:
            order = ", ".join(names[k] for k in np.argsort(best))
            return [f"the quaternion columns fit the model only read in another order: the file's columns look like ({order})"]
    return [
        f"relative rotations between poses (independent of the measurement frame) disagree with the model by "
        f"{np.degrees(own):.3g} deg RMS: another orientation convention, or a tool frame that rotates differently"
    ]


def _frame(problem: Problem, result) -> list[str]:
    if sum(p.kind == "base" for p in result.params.parameters) == 6:
        return []
    try:
        registered = register(problem.nominal, problem.data).rms_position
    except McPinError:
        return []
    if registered < 0.5 * result.evaluation.rms_position:
        return [
            f"the measurement frame is not the model's world: a best-fit frame alone leaves {1e3 * registered:.3g} mm "
            f"against the fit's {1e3 * result.evaluation.rms_position:.3g} mm; estimate base.* (the default)"
        ]
    return []


def _worst_poses(result) -> list[str]:
    errors = result.evaluation.position_errors
    median = float(np.median(errors))
    order = np.argsort(-errors)[:3]
    worst = [k for k in order if errors[k] > 3.0 * median]
    if not worst:
        return []
    shown = ", ".join(f"{result.evaluation.pose_ids[k]} ({1e3 * errors[k]:.3g} mm)" for k in worst)
    return [f"outlier poses: {shown} against a median of {1e3 * median:.3g} mm; check them or use --loss soft_l1"]


def _noise(problem: Problem, result) -> list[str]:
    evaluation = result.evaluation
    if problem.noise.stated:
        factor = float(np.sqrt(evaluation.variance_factor))
        return [
            f"the residual is {factor:.3g} times the stated noise: if the noise is larger, state it "
            "(--sd-pos, --sd-rot or sd_pos, sd_rot columns)"
        ]
    return [
        f"the fit leaves {1e3 * evaluation.rms_position:.3g} mm RMS, beyond a measurement system's noise; "
        "state the noise (--sd-pos) if it is that large"
    ]
