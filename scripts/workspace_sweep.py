"""Sweep MultiCraft's workspace boundary and beyond through g^-1 and g, and count wrong answers.

    OPENBLAS_NUM_THREADS=1 python scripts/workspace_sweep.py [--samples N] [--seed S]

g^-1 (``actuators_from_joints``) gets arm poses with theta1,2,4,5 in
[-80, 80] deg and l in [0.4, 1.9] m (the arm limits are +-50 deg and
[0.75, 1.45] m): a grid, uniform draws, and draws with one or two coordinates
on a limit or just inside or outside it.  g (``joints_from_actuators``) gets
actuator vectors covering and exceeding the actuator limits (legs 1-3
[0.25, 1.85] m, legs 4-5 [0.25, 0.60] m): the leg lengths of those arm poses
(so many lie beyond the arm limits), leg vectors with one leg on a limit or
just past it, and uniform draws in a box wider than the limits.  Both run as
batches with ``on_error="skip"``.

Every pose is counted as tried, solved (an answer returned), refused (a
project exception) or wrong (an answer returned that fails an independent
check).  The checks use plain numpy and MultiCraft's nominal geometry written out
here, not the model:

- the leg lengths of the arm joints (returned by g, or given to g^-1) equal
  the actuators (given to g, or returned by g^-1) to 1e-9 m;
- every joint of the returned configuration lies within the limits written
  here from the nominal geometry and the robot file (arm, legs, the legs' universal
  joints +-80 deg), and the closure residual is below 1e-12;
- the returned configuration is the nominal assembly: its universal-joint
  angles are the ones computed in numpy from the leg directions, each leg's
  proximal and distal joint centres (Pinocchio placements) are the numpy ones,
  and the tool pose is the numpy forward kinematics.

Also reported: poses refused although numpy finds them within every limit and
well conditioned ("refused although reachable"; g^-1 only, and g on the leg
lengths of such poses), g answers that are a valid assembly other than the
pose the actuators came from ("other assembly"), and the batch bookkeeping
(every row solved or in ``errors``, no NaN).  Exit status 1 when any answer is
wrong or the bookkeeping fails.
"""

from __future__ import annotations

import argparse
import itertools
import re
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from mc_pin.exceptions import KinematicsError
from mc_pin.mechanism import SINGULARITY_BOUND
from mc_pin.paper.multicraft import load_multicraft

# --- MultiCraft's nominal geometry and the robot file's limits, written out independently ----------

BASE_RADIUS, TUBE_RADIUS, TUBE_DROP = 0.50, 0.12, 0.10
WRIST_RADIUS, WRIST_DROP, TOOL_BASE_RADIUS = 0.20, 0.40, 0.15
TOOL_LENGTH, L_HOME = 0.10, 1.1
BASE_AZIMUTHS, WRIST_AZIMUTHS = (90.0, 210.0, 330.0), (90.0, 0.0)
#: Tilt of each leg's base frame (about its y axis) towards the tube, as in the robot file.
BASE_TILT = np.arctan2(TUBE_RADIUS - BASE_RADIUS, L_HOME - TUBE_DROP)
WRIST_TILT = np.arctan2(TOOL_BASE_RADIUS - WRIST_RADIUS, WRIST_DROP)

THETA_LIMIT = np.radians(50.0)
ARM_LOWER = np.array([-THETA_LIMIT, -THETA_LIMIT, 0.75, -THETA_LIMIT, -THETA_LIMIT])
ARM_UPPER = np.array([THETA_LIMIT, THETA_LIMIT, 1.45, THETA_LIMIT, THETA_LIMIT])
LEG_LOWER = np.full(5, 0.25)
LEG_UPPER = np.array([1.85, 1.85, 1.85, 0.60, 0.60])
#: An actuator value (a reading) may pass its limits by 1 % of the range, at least 1 mm (README: readings at the limits).
LEG_TOLERANCE = np.maximum(0.01 * (LEG_UPPER - LEG_LOWER), 1e-3)
U_LIMIT = np.radians(80.0)

#: The swept region: well beyond the limits.
SWEEP_ARM_LOWER = np.array([np.radians(-80.0), np.radians(-80.0), 0.4, np.radians(-80.0), np.radians(-80.0)])
SWEEP_ARM_UPPER = -SWEEP_ARM_LOWER
SWEEP_ARM_UPPER[2] = 1.9
SWEEP_LEG_LOWER = np.full(5, 0.10)
SWEEP_LEG_UPPER = np.array([2.0, 2.0, 2.0, 0.75, 0.75])

LEGS = [f"leg{i}" for i in range(1, 6)]

#: Tolerances of the independent checks.
LENGTH_TOL = 1e-9  # m: leg lengths, joint centres, tool pose
ANGLE_TOL = 1e-8  # rad: universal-joint angles
RESIDUAL_TOL = 1e-12
SLACK = 1e-9  # limits, as the model enforces them
#: A pose is "clearly" within or beyond a limit by this margin (m or rad), and
#: "clearly" regular below half the singularity bound.
MARGIN = 1e-7


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def radial(radius: float, azimuth_deg: float, z: float = 0.0) -> np.ndarray:
    a = np.radians(azimuth_deg)
    return np.array([radius * np.cos(a), radius * np.sin(a), z])


@dataclass
class Reference:
    """The numpy kinematics of one arm pose (world frame, SI units)."""

    legs: np.ndarray  # (5,) leg lengths, legs 1..5
    proximal: np.ndarray  # (5, 3) proximal joint centres
    distal: np.ndarray  # (5, 3) distal joint centres
    u_angles: np.ndarray  # (5, 2) universal-joint angles (u1, u2) on the nominal assembly
    tool_position: np.ndarray
    tool_rotation: np.ndarray


def reference(j_v: np.ndarray) -> Reference:
    """Leg lengths, joint centres, U-joint angles and tool pose from the nominal geometry.

    Tube axes R_tube = Rx(theta1) Ry(theta2), upper U centre u = l R_tube e_z,
    tool-base axes R_tube Rx(theta4) Ry(theta5) (the tool frame's axes: at j_v = 0
    they are the world axes).  Each leg's base frame is Rz(azimuth) Ry(tilt) in
    the base (legs 1-3) or tube axes (legs 4-5); the U joint turns u1 about its
    y axis, then u2 about the new x axis, and the leg runs along the resulting
    z axis: direction = Ry(u1) Rx(u2) e_z = (cos u2 sin u1, -sin u2, cos u2 cos u1).
    With |u1|, |u2| < 90 deg that gives one (u1, u2) per direction.
    """
    theta1, theta2, length, theta4, theta5 = j_v[:5]
    tube = rot_x(theta1) @ rot_y(theta2)
    upper = length * tube[:, 2]
    tool_base = tube @ rot_x(theta4) @ rot_y(theta5)
    proximal, distal, frames = [], [], []
    for azimuth in BASE_AZIMUTHS:
        proximal.append(radial(BASE_RADIUS, azimuth))
        distal.append(upper + tube @ radial(TUBE_RADIUS, azimuth, -TUBE_DROP))
        frames.append(rot_z(np.radians(azimuth)) @ rot_y(BASE_TILT))
    for azimuth in WRIST_AZIMUTHS:
        proximal.append(upper + tube @ radial(WRIST_RADIUS, azimuth, -WRIST_DROP))
        distal.append(upper + tool_base @ radial(TOOL_BASE_RADIUS, azimuth))
        frames.append(tube @ rot_z(np.radians(azimuth)) @ rot_y(WRIST_TILT))
    proximal, distal = np.array(proximal), np.array(distal)
    vectors = distal - proximal
    legs = np.linalg.norm(vectors, axis=1)
    u_angles = []
    for frame, vector, leg in zip(frames, vectors, legs):
        d = frame.T @ vector / leg
        u_angles.append([np.arctan2(d[0], d[2]), -np.arcsin(np.clip(d[1], -1.0, 1.0))])
    return Reference(legs, proximal, distal, np.array(u_angles), upper + TOOL_LENGTH * tool_base[:, 2], tool_base)


def leg_lengths(j_v: np.ndarray) -> np.ndarray:
    return reference(j_v).legs


def conditioning(j_v: np.ndarray, h: float = 1e-6) -> float:
    """Condition number of dg^-1/dj_v by central differences of the numpy leg lengths."""
    columns = []
    for k in range(5):
        step = np.zeros(5)
        step[k] = h
        columns.append((leg_lengths(j_v + step) - leg_lengths(j_v - step)) / (2 * h))
    return float(np.linalg.cond(np.column_stack(columns)))


def reachability(j_v: np.ndarray) -> str:
    """``"in"``: clearly within every limit and regular; ``"out"``: clearly beyond one
    limit (or clearly singular); ``"edge"``: neither (within MARGIN of a limit)."""
    ref = reference(j_v)
    values = np.concatenate([j_v, ref.legs, ref.u_angles.ravel()])
    lower = np.concatenate([ARM_LOWER, LEG_LOWER, np.full(10, -U_LIMIT)])
    upper = np.concatenate([ARM_UPPER, LEG_UPPER, np.full(10, U_LIMIT)])
    room = np.minimum(values - lower, upper - values).min()
    if room < -MARGIN:
        return "out"
    cond = conditioning(j_v)
    if cond > 2.0 * SINGULARITY_BOUND:
        return "out"
    return "in" if room > MARGIN and cond < 0.5 * SINGULARITY_BOUND else "edge"


# --- the independent check of a returned configuration --------------------------------


class Checker:
    """Checks answers of g and g^-1 on one MultiCraft mechanism against the numpy model."""

    def __init__(self, mech) -> None:
        self.mech = mech
        self.model, self.data = mech.model, mech.model.createData()
        names = [j.name for j in mech.actuated]
        self.leg_columns = [names.index(f"{leg}_length") for leg in LEGS]
        self.u_q = np.array([[mech.joints[f"{leg}_u{k}"].idx_q for k in (1, 2)] for leg in LEGS])
        self.u1_id = [mech.joints[f"{leg}_u1"].id for leg in LEGS]
        self.length_id = [mech.joints[f"{leg}_length"].id for leg in LEGS]
        self.length_q = [mech.joints[f"{leg}_length"].idx_q for leg in LEGS]
        self.arm_q = [j.idx_q for j in mech.arm]
        if [j.name for j in mech.arm][:5] != ["arm_theta1", "arm_theta2", "arm_l", "arm_theta4", "arm_theta5"]:
            raise SystemExit("not the MultiCraft arm")

    def configuration(self, q: np.ndarray, j_v: np.ndarray, a_v: np.ndarray) -> list[str]:
        """Problems of a returned configuration q said to hold arm joints j_v and actuators a_v."""
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(j_v)) and np.all(np.isfinite(a_v))):
            return ["not finite"]
        return self._held(q, j_v, a_v) + self._against_reference(q, j_v, a_v)

    def _held(self, q: np.ndarray, j_v: np.ndarray, a_v: np.ndarray) -> list[str]:
        """q holds j_v and a_v, closes its loops, and keeps every joint within its limits."""
        problems = []
        if np.abs(q[self.arm_q] - j_v).max() > 1e-12:
            problems.append("configuration does not hold the returned arm joints")
        if np.abs(q[self.length_q] - a_v[self.leg_columns]).max() > 1e-12:
            problems.append("configuration does not hold the actuators")
        residual = np.abs(self.mech.system.residual(q)).max()
        if not residual < RESIDUAL_TOL:
            problems.append(f"closure residual {residual:.2g}")
        if np.any(j_v < ARM_LOWER - SLACK) or np.any(j_v > ARM_UPPER + SLACK):
            problems.append("arm joints outside the arm limits")
        legs = a_v[self.leg_columns]
        if np.any(legs < LEG_LOWER - LEG_TOLERANCE - SLACK) or np.any(legs > LEG_UPPER + LEG_TOLERANCE + SLACK):
            problems.append("actuators outside their limits")
        if np.any(np.abs(q[self.u_q]) > U_LIMIT + SLACK):
            problems.append("a universal joint outside +-80 deg")
        return problems

    def _against_reference(self, q: np.ndarray, j_v: np.ndarray, a_v: np.ndarray) -> list[str]:
        """q against the numpy forward kinematics of j_v: leg lengths, joint angles and centres, tool pose."""
        problems = []
        ref = reference(j_v)
        gap = np.abs(ref.legs - a_v[self.leg_columns]).max()
        if not gap <= LENGTH_TOL:
            problems.append(f"numpy leg lengths differ by {gap:.2g} m")
        if not np.abs(q[self.u_q] - ref.u_angles).max() <= ANGLE_TOL:
            problems.append("universal-joint angles are not the nominal assembly's")
        pin.forwardKinematics(self.model, self.data, q)
        for k in range(5):
            if np.abs(self.data.oMi[self.u1_id[k]].translation - ref.proximal[k]).max() > LENGTH_TOL:
                problems.append(f"{LEGS[k]}: proximal joint centre misplaced")
            if np.abs(self.data.oMi[self.length_id[k]].translation - ref.distal[k]).max() > LENGTH_TOL:
                problems.append(f"{LEGS[k]}: distal joint centre misplaced")
        tool = pin.updateFramePlacement(self.model, self.data, self.mech.tool_frame)
        if np.abs(tool.translation - ref.tool_position).max() > LENGTH_TOL:
            problems.append("tool position differs from the numpy forward kinematics")
        if np.abs(tool.rotation - ref.tool_rotation).max() > LENGTH_TOL:
            problems.append("tool rotation differs from the numpy forward kinematics")
        return problems


# --- inputs ------------------------------------------------------------------------------


def _on_limits(base: np.ndarray, lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``base`` with one or two coordinates per row moved onto a limit, or just inside or outside it."""
    offsets = np.array([-1e-3, -1e-7, -1e-11, 0.0, 1e-11, 1e-7, 1e-3])  # positive: outside
    out = base.copy()
    for row in out:
        for k in rng.choice(base.shape[1], size=rng.integers(1, 3), replace=False):
            delta = rng.choice(offsets)
            row[k] = upper[k] + delta if rng.random() < 0.5 else lower[k] - delta
    return out


def inverse_inputs(samples: int, seed: int, grid_step: int = 1) -> np.ndarray:
    """Arm poses for g^-1: a 5^5 grid over the swept box (every ``grid_step``-th point),
    then ``samples`` draws, half uniform in the swept box, half on the arm limits."""
    rng = np.random.default_rng(seed)
    theta = np.radians([-80.0, -50.0, 0.0, 50.0, 80.0])
    levels = [theta, theta, np.array([0.4, 0.75, 1.1, 1.45, 1.9]), theta, theta]
    grid = np.array(list(itertools.product(*levels)))[::grid_step]
    uniform = rng.uniform(SWEEP_ARM_LOWER, SWEEP_ARM_UPPER, size=(samples // 2, 5))
    limits = _on_limits(rng.uniform(ARM_LOWER, ARM_UPPER, size=(samples - samples // 2, 5)), ARM_LOWER, ARM_UPPER, rng)
    poses = np.vstack([grid, uniform, limits])
    return poses[rng.permutation(len(poses))]


def forward_inputs(samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Actuator vectors for g and the arm pose each came from (NaN rows: none).

    A quarter each: the leg lengths of arm poses in the arm limits widened by
    0.1 (m or rad), of arm poses in the swept box, of poses within the arm
    limits with one or two legs moved onto an actuator limit or just inside or
    outside it, and uniform draws in a box wider than the actuator limits.
    """
    rng = np.random.default_rng(seed + 1)
    quarter = samples // 4
    near = rng.uniform(ARM_LOWER - 0.1, ARM_UPPER + 0.1, size=(quarter, 5))
    swept = rng.uniform(SWEEP_ARM_LOWER, SWEEP_ARM_UPPER, size=(quarter, 5))
    inside = rng.uniform(ARM_LOWER, ARM_UPPER, size=(quarter, 5))
    uniform = rng.uniform(SWEEP_LEG_LOWER, SWEEP_LEG_UPPER, size=(samples - 3 * quarter, 5))
    actuators = np.vstack(
        [
            np.array([leg_lengths(p) for p in np.vstack([near, swept])]).reshape(-1, 5),
            _on_limits(np.array([leg_lengths(p) for p in inside]).reshape(-1, 5), LEG_LOWER, LEG_UPPER, rng),
            uniform,
        ]
    )
    sources = np.vstack([near, swept, np.full((quarter + len(uniform), 5), np.nan)])
    order = rng.permutation(len(actuators))
    return actuators[order], sources[order]


# --- the sweep ---------------------------------------------------------------------------


@dataclass
class Counts:
    tried: int = 0
    solved: int = 0
    refused: int = 0
    wrong: int = 0
    refused_although_reachable: int = 0
    other_assembly: int = 0  # g: a valid answer other than the pose the actuators came from...
    other_assembly_from_within: int = 0  # ... which lay within every limit (an ambiguity inside the workspace)
    bookkeeping: list[str] = field(default_factory=list)
    refusals: Counter = field(default_factory=Counter)
    reasons: Counter = field(default_factory=Counter)
    wrong_examples: list[str] = field(default_factory=list)

    def row(self) -> str:
        return f"tried {self.tried:6d}  solved {self.solved:6d}  refused {self.refused:6d}  wrong {self.wrong}"


def _bookkeeping(result, count: int, width: int) -> list[str]:
    """BatchResult invariants: every row solved or failed, not both; answers finite; errors say which pose."""
    problems = []
    solved, failed = set(result.index.tolist()), set(result.errors)
    if solved & failed:
        problems.append(f"rows both solved and failed: {sorted(solved & failed)[:5]}")
    if solved | failed != set(range(count)):
        problems.append("rows neither solved nor failed")
    if list(result.index) != sorted(result.index):
        problems.append("solved rows out of input order")
    if result.values.shape != (len(result.index), width) or result.configurations.shape[0] != len(result.index):
        problems.append("values and configurations do not match the solved rows")
    if not (np.all(np.isfinite(result.values)) and np.all(np.isfinite(result.configurations))):
        problems.append("NaN or inf among the answers")
    for k, error in result.errors.items():
        if not isinstance(error, KinematicsError) or f"pose {k}" not in str(error):
            problems.append(f"row {k}: error {error!r} does not name its pose")
            break
    return problems


def _reason(error: KinematicsError) -> str:
    """A refusal's kind and what it was about: the input's limits, or a joint of the solution."""
    text = str(error)
    name = type(error).__name__
    if "arm joint value" in text or "actuator value" in text:
        return f"{name}: input beyond its limits"
    found = re.search(r"the solution puts joint '(\w+)'", text)
    if found:
        joint = found.group(1)
        part = "arm joint" if joint.startswith("arm_") else "leg length" if joint.endswith("_length") else "universal joint"
        return f"{name}: solution's {part} beyond its limits"
    return name


def sweep_inverse(mech, poses: np.ndarray, checker: Checker | None = None) -> Counts:
    """g^-1 on ``poses`` (batch, on_error="skip")."""
    checker = checker or Checker(mech)
    result = mech.actuators_from_joints(poses, on_error="skip")
    counts = Counts(tried=len(poses), solved=len(result.index), refused=len(result.errors))
    counts.bookkeeping = _bookkeeping(result, len(poses), mech.n_actuated)
    counts.refusals = Counter(type(e).__name__ for e in result.errors.values())
    counts.reasons = Counter(_reason(e) for e in result.errors.values())
    for row, a_v, q in zip(result.index, result.values, result.configurations):
        problems = checker.configuration(q, poses[row], a_v)
        if np.abs(mech.arm_values(q) - poses[row]).max() > 0.0:
            problems.append("the arm joints moved")
        if problems:
            counts.wrong += 1
            counts.wrong_examples.append(f"g^-1 pose {row} {poses[row].round(6).tolist()}: {'; '.join(problems)}")
    for row in result.errors:
        if reachability(poses[row]) == "in":
            counts.refused_although_reachable += 1
    return counts


def sweep_forward(mech, actuators: np.ndarray, sources: np.ndarray, checker: Checker | None = None) -> Counts:
    """g on ``actuators`` (batch, on_error="skip"); ``sources``: the arm pose of each row (NaN: unknown)."""
    checker = checker or Checker(mech)
    result = mech.joints_from_actuators(actuators, on_error="skip")
    counts = Counts(tried=len(actuators), solved=len(result.index), refused=len(result.errors))
    counts.bookkeeping = _bookkeeping(result, len(actuators), mech.n_arm)
    counts.refusals = Counter(type(e).__name__ for e in result.errors.values())
    counts.reasons = Counter(_reason(e) for e in result.errors.values())
    for row, j_v, q in zip(result.index, result.values, result.configurations):
        problems = checker.configuration(q, j_v, actuators[row])
        if np.abs(mech.actuator_values(q) - actuators[row]).max() > 0.0:
            problems.append("the actuators moved")
        if problems:
            counts.wrong += 1
            counts.wrong_examples.append(f"g pose {row} {actuators[row].round(6).tolist()}: {'; '.join(problems)}")
        elif np.all(np.isfinite(sources[row])) and np.abs(j_v - sources[row]).max() > 1e-6:
            counts.other_assembly += 1
            counts.other_assembly_from_within += reachability(sources[row]) != "out"
    for row in result.errors:
        if np.all(np.isfinite(sources[row])) and reachability(sources[row]) == "in":
            counts.refused_although_reachable += 1
    return counts


def run(samples: int, seed: int = 0, grid_step: int = 1, mech=None) -> dict[str, Counts]:
    mech = mech or load_multicraft()
    checker = Checker(mech)
    poses = inverse_inputs(samples, seed, grid_step)
    actuators, sources = forward_inputs(samples, seed)
    return {"g^-1": sweep_inverse(mech, poses, checker), "g": sweep_forward(mech, actuators, sources, checker)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=20000, help="random poses per map (g^-1 also gets a 3125-pose grid)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    results = run(args.samples, args.seed)
    failed = False
    for name, counts in results.items():
        print(f"{name:5s} {counts.row()}")
        print("      refused:")
        for reason, number in sorted(counts.reasons.items()):
            print(f"        {number:6d}  {reason}")
        print(f"      refused although reachable: {counts.refused_although_reachable}", end="")
        print(f"; other assembly: {counts.other_assembly} ({counts.other_assembly_from_within} from poses within the limits)" if name == "g" else "")
        for line in counts.bookkeeping + counts.wrong_examples[:10]:
            print(f"      {line}")
        failed |= bool(counts.wrong or counts.bookkeeping)
    print(f"{time.perf_counter() - start:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
