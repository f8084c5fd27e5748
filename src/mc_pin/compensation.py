"""Compensation, the paper's third step: commands of the calibrated controller.

For a target tool pose T the calibrated controller sends the encoder readings

    a_v^C = g^-1(f^-1(T, j_f^C), a_f^C, j_f^C) - offsets^C

where ^C marks calibrated values: f^-1 is solved by Gauss-Newton on the
calibrated arm (:meth:`Mechanism.joints_from_tool_pose`, least squares when the
arm cannot reach every pose), g^-1 closes the calibrated legs with the arm
fixed (:meth:`Mechanism.actuators_from_joints`), and the encoder offsets are
taken off because an encoder reads true value - offset.  Each pose is
warm-started from the previous one, as a controller following a path would.

Targets may also be arm joint values (``commands_for_joints``): then only g^-1
is needed.

Target files (``read_targets``) are CSV, UTF-8, first line the header, one
row per pose: ``pose`` (a unique id), then either ``x, y, z`` (tool position in
the world frame, m) with optional ``qw, qx, qy, qz`` (tool orientation, unit
quaternion, scalar first), or one column per arm joint, named after the joint
(rad or m).  Position-only targets are solved for the position alone (the
orientation is left to the arm).  Command files (``write_commands``) have
``pose``, one column per actuated joint (the reading to command, as an
encoder reports it: a revolute actuator without limits in (-pi, pi], see
:meth:`Mechanism.encoder_readings`) and
``ik_residual`` (the norm of the f^-1 residual, see ``commands_for_poses``;
0 for joint targets).  An arm of fewer than 6 joints cannot reach every full
pose: it reaches the position (to a few nm) and the orientation as closely as
it can, and the residual says how closely.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import KinematicsError, MeasurementError, NotIndependentError, OutputError, WorkspaceError
from .measurements import MAX_POSITION, POSE, POSITION, QUATERNION, column_index, parse_number, read_table, unit_quaternion
from .mechanism import LIMIT_SLACK, Mechanism
from .outputs import check_not_input, write_text

RESIDUAL = "ik_residual"

#: A residual of f^-1 below this is a reached target (m, or m and rad mixed).
REACHED = 1e-9

#: Largest actuator step per iteration when a constrained mechanism is driven to a target (rad or m).
MAX_COMMAND_STEP = 0.05

#: Targets a constrained mechanism's descent from home leaves unreached are solved again from the solutions of
#: this many reached targets, the nearest first (:func:`_restart_unreached`).
RESTARTS = 2

#: ... then from home with one actuator moved this fraction of the way to an end of its sampling range (no unit).
START_REACH = 0.9


# ------------------------------------------------------------------- commands


def commands_for_poses(
    mech: Mechanism,
    targets: Sequence[pin.SE3],
    position_only: bool = False,
    labels: Sequence[str] | None = None,
    guess: np.ndarray | None = None,
    max_residual: float | None = None,
    branch: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Encoder readings to command so that the calibrated robot reaches ``targets``.

    Args:
        mech: The calibrated mechanism.
        targets: K target ``tool_to_world`` placements (m).
        position_only: Solve f^-1 for the tool position only.
        labels: K names of the poses for error messages (default ``pose k``).
        guess: Arm joints to start f^-1 from: (n,) for the first pose or
            (K, n) for each pose (poses that stand alone: each one's passive
            joints are then solved from home, not from the previous pose's).
            Default: home for the first pose, then the
            previous solution, with home as the fallback when a start does not
            reach the target within the arm limits.  Tool positions on an arm
            of more than 3 joints are redundant: every pose then starts from
            home (or the given first guess; the previous solution is the
            fallback), so that the free joints do not drift from row to row
            and the commands do not depend on the row order.
        max_residual: When given, a pose whose f^-1 residual exceeds it raises
            :class:`WorkspaceError` (the target is out of reach).
        branch: (K, nq) configurations, one per pose, on whose assembly
            branch each pose is solved (the nominal controller's
            configurations for the same targets, see
            :func:`mc_pin.validation.validate`): f^-1 starts from their arm
            joints (unless ``guess`` is given) and keeps that start's answer
            unless it passes an arm limit or another start reaches the target
            where it does not; g^-1 closes the legs from them.  Without it, a
            pose with its own guess closes its legs from home, which can be
            another assembly branch (a 5-bar's other elbow: the tool a metre
            away).

    Returns:
        ``(commands, residuals)``: (K, m) readings, columns in the order of
        ``mech.actuated``, and (K,) f^-1 residual norms as
        :meth:`Mechanism.joints_from_tool_pose` returns them (m; for full
        poses on an arm of fewer than 6 joints, the position error and the
        rotation error weighted in m/rad: the position comes first).

    Raises:
        KinematicsError: a subclass naming the pose (outside the workspace,
            singular, not converged).  Mechanisms whose loops constrain
            the arm joints go through :func:`commands_by_actuators`.
    """
    targets = list(targets)
    labels = _labels(labels, len(targets))
    if not mech.independent:
        return commands_by_actuators(mech, targets, position_only, labels, guess if branch is None else branch, max_residual)
    branches = _configuration_guesses(mech, branch, len(targets))
    if branches is not None and guess is None:
        guess = np.array([mech.arm_values(q) for q in branches])
    first, guesses = _guesses(mech, guess, len(targets))
    home = mech.arm_values(mech.q_home)
    ranges = mech.arm_ranges()
    redundant = position_only and mech.n_arm > 3  # n - 3 arm joints free: see _starts
    commands = np.zeros((len(targets), mech.n_actuated))
    residuals = np.zeros(len(targets))
    j_v, q = None, None
    for k, (target, label) in enumerate(zip(targets, labels)):
        _check_target(target, label)
        starts = _starts(None if guesses is None else guesses[k], first, home, j_v, redundant)
        j_v, residual = _inverse_tool_pose(mech, target, starts, position_only, ranges, keep_first=branches is not None)
        _check_reached(label, residual, max_residual)
        # The legs from the pose's branch configuration, else from home, never
        # from the previous pose (a chain of warm starts drifts from branch to
        # branch: the Disney leg's tool 0.2-0.3 m off); without a branch, the
        # residual includes how far g from home puts the tool (the robot's miss).
        leg_start = branches[k] if branches is not None else None
        q = mech.configuration_from_joints(j_v, leg_start, where=label)
        commands[k] = mech.encoder_readings(mech.actuator_values(q))
        residuals[k] = residual if branches is not None else max(residual, _branch_miss(mech, commands[k], q, label))
    return commands, residuals


def _branch_miss(mech: Mechanism, command: np.ndarray, q: np.ndarray, label: str) -> float:
    """How far (m) the tool of g at ``command`` (readings), solved from home as measured readings are, is from its
    place at ``q``: 0 on home's branch, inf when the loops do not close from home (the residual the robot meets)."""
    if not mech.closures:
        return 0.0
    try:
        (reached,) = mech.configurations_from_readings(command[None, :], [label])
    except KinematicsError:
        return np.inf
    return float(np.linalg.norm(mech.tool_pose_at(reached).translation - mech.tool_pose_at(q).translation))


def _starts(guess: np.ndarray | None, first: np.ndarray | None, home: np.ndarray, previous: np.ndarray | None, redundant: bool) -> list[np.ndarray]:
    """Arm joints f^-1 starts from for one pose, in order: the pose's own ``guess`` then home; for the first
    pose ``first`` (or home); then the ``previous`` solution then home.

    ``redundant`` targets (tool positions on more than 3 joints) leave n - 3
    arm joints free: warm starts would carry the previous pose's free joints
    along (the commands would depend on the row order and drift to the
    limits), so every pose starts from ``first`` (or home), the previous
    solution its fallback.
    """
    if guess is not None:
        return [guess, home]
    if previous is None:
        return [home if first is None else first]
    if redundant:
        return [home if first is None else first, previous]
    return [previous, home]


def _check_target(target: pin.SE3, label: str) -> None:
    """KinematicsError naming the pose when a target is not a finite placement."""
    if not isinstance(target, pin.SE3) or not np.all(np.isfinite(target.homogeneous)):
        raise KinematicsError(label, "the target pose is not a finite placement")


def _check_reached(label: str, residual: float, max_residual: float | None) -> None:
    """WorkspaceError when an f^-1 residual exceeds ``max_residual`` (when given): the target is out of reach."""
    if max_residual is not None and not residual <= max_residual:
        raise WorkspaceError(
            label,
            f"the target is out of reach: f^-1 residual {residual:.3g} (bound {max_residual:.3g})",
            "the calibrated arm cannot reach this pose",
        )


def _inverse_tool_pose(
    mech: Mechanism, target: pin.SE3, starts: list[np.ndarray], position_only: bool, ranges: np.ndarray, keep_first: bool = False
) -> tuple[np.ndarray, float]:
    """f^-1 from the first start that reaches the target within the arm limits, else the best try.

    "Best" prefers a solution within the arm limits, then a reached target,
    then the smaller residual.  With ``keep_first`` the first start is the
    branch to stay on: a later start's answer replaces its answer only by
    being within the limits where it is not, or reaching the target where it
    does not, never by a smaller residual alone (below 6 degrees of freedom
    no start reaches a full pose, and another elbow's least-squares answer can
    be a hair closer).
    """
    best: tuple[tuple[bool, bool, float], np.ndarray, float] | None = None
    for start in starts:
        j_v, residual = mech.joints_from_tool_pose(target, start, position_only)
        inside = bool(np.all((j_v >= ranges[:, 0] - LIMIT_SLACK) & (j_v <= ranges[:, 1] + LIMIT_SLACK)))
        key = (not inside, residual > REACHED, 0.0 if keep_first else residual)
        if best is None or key < best[0]:
            best = (key, j_v, residual)
        if inside and residual <= REACHED:
            break
    if best is None:
        raise ValueError("no start pose given")
    return best[1], best[2]


def commands_by_actuators(
    mech: Mechanism,
    targets: Sequence[pin.SE3],
    position_only: bool = False,
    labels: Sequence[str] | None = None,
    guess: np.ndarray | None = None,
    max_residual: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Commands for a mechanism whose loops constrain its arm joints (no g^-1 from arm joints).

    The tool target is solved with the closures and the actuators free:
    Levenberg-Marquardt on the actuator values a, the configuration
    g(a) closing the loops at every step (warm-started), the Jacobian
    d e / d a = E dq/da with dq/da from the closure Jacobian (implicit function
    theorem) and E the tool-point Jacobian (rotation rows d log3).  A
    mechanism with fewer than 6 degrees of freedom gets the least-squares
    answer: the position first, the rotation weighing 1e-3 m/rad, as
    :meth:`Mechanism.joints_from_tool_pose`; its residual is returned.

    ``guess``: (nq,) or (K, nq) configurations to start from, the branch each
    pose is assembled on.  By default every pose starts from home (poses in a
    file are no path: a chain of warm starts drifts from branch to branch, and
    the free actuators of a redundant target would depend on the row order),
    and the residual returned is the one the robot meets: every trial's
    loops are closed as g closes a pose's readings (the assembly-branch rule of
    :mod:`mc_pin.branch`: the robot at home moving its actuators straight to
    the commands), so that the commands reach the target on that branch.
    Arguments and results otherwise as :func:`commands_for_poses`.
    """
    targets = list(targets)
    labels = _labels(labels, len(targets))
    starts = _configuration_guesses(mech, guess, len(targets))
    rows = slice(0, 3) if position_only else slice(0, 6)
    weight = 1.0 if mech.n_actuated >= 6 else 1e-3
    commands = np.zeros((len(targets), mech.n_actuated))
    residuals = np.zeros(len(targets))
    configurations = []
    for k, (target, label) in enumerate(zip(targets, labels)):
        _check_target(target, label)
        start = None if starts is None else starts[k]
        q, residuals[k] = _reach_by_actuators(mech, target, start, rows, weight, label)
        if start is not None and residuals[k] > REACHED:  # the descent from home too, judged on the start's branch
            q, residuals[k] = _better(mech, target, (q, float(residuals[k])), None, start, rows, weight, label)
        configurations.append(q)
    if starts is None:
        _restart_unreached(mech, targets, configurations, residuals, rows, weight, labels)
    for k, (q, residual, label) in enumerate(zip(configurations, residuals, labels)):
        commands[k] = mech.encoder_readings(mech.actuator_values(q))
        if max_residual is not None and not residual <= max_residual:
            raise WorkspaceError(label, f"the target is out of reach: residual {residual:.3g} (bound {max_residual:.3g})")
    return commands, residuals


def _restart_unreached(
    mech: Mechanism, targets: list[pin.SE3], configurations: list[np.ndarray], residuals: np.ndarray, rows: slice,
    weight: float, labels: list[str],
) -> None:
    """Multi-start for the targets the descent from home left unreached (in place).

    Levenberg-Marquardt over the actuators stops in local minima: a
    Cassie-like leg reaches the foot position with its knee motor 0.3 rad
    short of the commands that reach the target, the foot's orientation
    1e-4 rad off.  The starts, in order: the solutions of the :data:`RESTARTS`
    reached targets nearest to the target (tool positions, m), then home with
    one actuator at a time moved to :data:`START_REACH` of the way to either
    end of its sampling range (:meth:`Mechanism.sampling_range`), each start
    assembled by the branch rule.  The first start whose answer reaches the
    target ends the search.  A restart's trials are closed warm-started from
    its start, and its answer is judged where the robot is at those commands,
    the assembly-branch rule's configuration (:mod:`mc_pin.branch`): it
    replaces the first answer when its residual there is smaller.  Targets
    reached on the way serve as starts for the later ones.
    """
    positions = np.array([target.translation for target in targets]).reshape(-1, 3)
    axis_starts = _axis_starts(mech)
    for k in np.argsort(residuals):
        if residuals[k] <= REACHED:
            continue
        reached = np.flatnonzero(residuals <= REACHED)
        nearest = reached[np.argsort(np.linalg.norm(positions[reached] - positions[k], axis=1))][:RESTARTS]
        for start in [configurations[j] for j in nearest] + axis_starts:
            best = (configurations[k], float(residuals[k]))
            configurations[k], residuals[k] = _better(mech, targets[k], best, start, None, rows, weight, labels[k])
            if residuals[k] <= REACHED:
                break


def _better(
    mech: Mechanism, target: pin.SE3, best: tuple[np.ndarray, float], start: np.ndarray | None, branch: np.ndarray | None,
    rows: slice, weight: float, label: str,
) -> tuple[np.ndarray, float]:
    """``best`` (configuration, residual), or the descent from ``start`` (None: from home) when it reaches nearer.

    The descent's commands are judged where the robot is at them: its loops
    closed from ``branch`` (the configuration whose assembly branch the pose
    is on), or, without one, by the assembly-branch rule (:mod:`mc_pin.branch`).
    """
    try:
        q, _ = _reach_by_actuators(mech, target, start, rows, weight, label)
        there = mech.configuration_from_actuators(mech.actuator_values(q), branch, where=label)
    except KinematicsError:
        return best
    residual = float(np.linalg.norm(_actuator_pose_error(mech, there, target, rows, weight)[0]))
    return (there, residual) if residual < best[1] else best


def _axis_starts(mech: Mechanism) -> list[np.ndarray]:
    """Home with one actuator moved START_REACH of the way to each end of its sampling range, assembled by the
    branch rule (those that do not assemble left out)."""
    home = mech.actuator_values(mech.q_home)
    starts = []
    for i, joint in enumerate(mech.actuated):
        for end in mech.sampling_range(joint):
            a = home.copy()
            a[i] += START_REACH * (end - home[i])
            try:
                starts.append(mech.configuration_from_actuators(a, where="multi-start"))
            except KinematicsError:
                continue
    return starts


def _reach_by_actuators(
    mech: Mechanism, target: pin.SE3, start: np.ndarray | None, rows: slice, weight: float, label: str, iterations: int = 100
) -> tuple[np.ndarray, float]:
    """Damped Gauss-Newton on the actuators towards ``target``; the assembled configuration and the residual norm.

    Each trial's loops are closed from ``start`` (warm-started along the
    steps), or, without a start, by the assembly-branch rule, as g solves
    readings: the residual is then the robot's.
    """
    a = mech.actuator_values(mech.q_home if start is None else start)
    q = _closed(mech, a, start, label)
    error, jacobian = _actuator_pose_error(mech, q, target, rows, weight)
    norm, damping = float(np.linalg.norm(error)), 1e-9
    eye = np.eye(mech.n_actuated)
    for _ in range(iterations):
        if norm < 1e-14:
            break
        improved = False
        while damping < 1e8:
            step = np.linalg.lstsq(np.vstack([jacobian, np.sqrt(damping) * eye]), np.concatenate([-error, np.zeros(len(a))]), rcond=None)[0]
            length = np.linalg.norm(step)
            if length > MAX_COMMAND_STEP:
                step *= MAX_COMMAND_STEP / length
            try:
                q_try = _closed(mech, a + step, None if start is None else q, label)
            except KinematicsError:
                damping *= 10.0
                continue
            error_try, jacobian_try = _actuator_pose_error(mech, q_try, target, rows, weight)
            if np.linalg.norm(error_try) < norm:
                improved = True
                break
            damping *= 10.0
        if not improved:
            break
        done = norm - np.linalg.norm(error_try) <= 1e-15 * max(norm, 1.0) and np.linalg.norm(step) < 1e-13
        a, q, error, jacobian = a + step, q_try, error_try, jacobian_try
        norm, damping = float(np.linalg.norm(error)), max(damping / 10.0, 1e-12)
        if done:
            break
    return q, norm


def _closed(mech: Mechanism, a: np.ndarray, guess: np.ndarray | None, label: str) -> np.ndarray:
    """The configuration at actuator values ``a`` (true values): from ``guess``, else on the assembly branch
    of the rule (:mod:`mc_pin.branch`: continuation from home), where the robot is when it reads ``a``."""
    return mech.configuration_from_actuators(a, guess, where=label)


def _actuator_pose_error(mech: Mechanism, q: np.ndarray, target: pin.SE3, rows: slice, weight: float):
    """[p - p*; w log3(R R*^T)] at the assembled q and its derivative with respect to the actuators."""
    pose = mech.tool_pose_at(q)
    tool = mech.tool_jacobian_at(q).copy()
    rotation_error = pose.rotation @ target.rotation.T
    tool[3:] = weight * pin.Jlog3(rotation_error) @ rotation_error.T @ tool[3:]  # d log3(exp(w) M)
    dq_da = mech.configuration_from_actuator_tangent(q)
    error = np.concatenate([pose.translation - target.translation, weight * pin.log3(rotation_error)])
    return error[rows], (tool @ dq_da)[rows]


def _configuration_guesses(mech: Mechanism, guess: np.ndarray | None, count: int) -> np.ndarray | None:
    """(K, nq) starting configurations from (nq,) or (K, nq), or None for home then the previous solution."""
    if guess is None:
        return None
    guess = np.asarray(guess, dtype=float)
    if guess.shape == (mech.model.nq,):
        return np.tile(guess, (count, 1))
    if guess.shape != (count, mech.model.nq):
        raise KinematicsError("guess", f"expected ({mech.model.nq},) or ({count}, {mech.model.nq}) configurations, got {guess.shape}")
    return guess


def commands_for_joints(mech: Mechanism, j_v: np.ndarray, labels: Sequence[str] | None = None) -> np.ndarray:
    """Encoder readings putting the calibrated arm at ``j_v`` (K, n): g^-1 - offsets.

    Returns:
        (K, m) readings, columns in the order of ``mech.actuated``.

    Raises:
        KinematicsError: a subclass naming the pose.
    """
    j_v = np.asarray(j_v, dtype=float)
    if j_v.ndim == 1:
        j_v = j_v.reshape(1, -1)
    if j_v.ndim != 2 or j_v.shape[1] != mech.n_arm:
        raise KinematicsError("arm joints", f"expected (K, {mech.n_arm}) values, got shape {j_v.shape}")
    labels = _labels(labels, len(j_v))
    _check_independent(mech)
    commands = np.zeros((len(j_v), mech.n_actuated))
    q = None
    for k, (row, label) in enumerate(zip(j_v, labels)):
        if not np.all(np.isfinite(row)):
            raise KinematicsError(label, "the target arm joints are not finite")
        q = mech.configuration_from_joints(row, q, where=label)
        commands[k] = mech.encoder_readings(mech.actuator_values(q))
    return commands


def _labels(labels: Sequence[str] | None, count: int) -> list[str]:
    if labels is None:
        return [f"pose {k}" for k in range(count)]
    labels = [str(label) for label in labels]
    if len(labels) != count:
        raise KinematicsError("labels", f"{len(labels)} labels for {count} poses")
    return labels


def _guesses(mech: Mechanism, guess: np.ndarray | None, count: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(first guess, per-pose guesses) from the ``guess`` argument."""
    if guess is None:
        return None, None
    guess = np.asarray(guess, dtype=float)
    if guess.shape == (mech.n_arm,):
        return guess, None
    if guess.shape != (count, mech.n_arm):
        raise KinematicsError("guess", f"expected ({mech.n_arm},) or ({count}, {mech.n_arm}) arm joints, got {guess.shape}")
    return None, guess


def _check_independent(mech: Mechanism) -> None:
    if not mech.independent:
        raise NotIndependentError(
            mech.source,
            "the loops constrain the arm joints, so actuator commands cannot be computed from arm joints",
            "compensation needs as many actuators as arm joints",
        )


# --------------------------------------------------------------------- files


@dataclass
class Targets:
    """Target poses or arm joints read from a CSV file.

    Attributes:
        source: The file (for messages).
        pose_ids: Pose ids, unique, one per row.
        rows: The file row (line) of each pose, the header being row 1.
        poses: K target ``tool_to_world`` placements (identity rotations when
            ``position_only``), or None for joint targets.
        position_only: The file has x, y, z but no quaternion.
        arm_joints: Names of the arm joints (columns of ``joints``), or empty.
        joints: (K, n) target arm joints, or None for pose targets.
    """

    source: str
    pose_ids: list[str]
    rows: list[int]
    poses: list[pin.SE3] | None = None
    position_only: bool = False
    arm_joints: list[str] | None = None
    joints: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.pose_ids)

    @property
    def labels(self) -> list[str]:
        """``file:row N, pose 'id'`` for each pose, for error messages."""
        return [f"{self.source}:row {row}, pose '{pose}'" for row, pose in zip(self.rows, self.pose_ids)]


def read_targets(path: str | Path, arm_joints: Sequence[str]) -> Targets:
    """Read a target CSV (see the module docstring).

    Args:
        path: The CSV file.
        arm_joints: Names of the arm joints, allowed as columns (all or none).

    Raises:
        MeasurementError: naming the file, and the row and column at fault.
    """
    path = Path(path)
    source = str(path)
    arm_joints = [str(name) for name in arm_joints]
    for name in arm_joints:
        if name in (POSE, *POSITION, *QUATERNION):
            raise MeasurementError(f"{source}: column '{name}'", f"arm joint '{name}' has the name of a reserved column")
    header_row, header, records = read_table(path)
    columns = _header(header, source, header_row, arm_joints)
    joint_mode = bool(arm_joints) and arm_joints[0] in columns
    numeric = list(arm_joints) if joint_mode else [n for n in (*POSITION, *QUATERNION) if n in columns]
    pose_ids: list[str] = []
    rows: list[int] = []
    values: list[list[float]] = []
    first: dict[str, int] = {}
    for row, cells in records:
        if len(cells) != len(header):
            raise MeasurementError(f"{source}:row {row}", f"{len(cells)} cells, but the header has {len(header)} columns")
        pose = _pose_id(cells[columns[POSE]], f"{source}:row {row}, column '{POSE}'", first)
        first[pose] = row
        numbers = [parse_number(cells[columns[name]], f"{source}:row {row}, column '{name}'") for name in numeric]
        pose_ids.append(pose)
        rows.append(row)
        values.append(numbers if joint_mode else _pose_numbers(numbers, f"{source}:row {row}"))
    table = np.array(values, dtype=float).reshape(len(rows), len(numeric))
    if joint_mode:
        return Targets(source, pose_ids, rows, arm_joints=list(arm_joints), joints=table)
    return Targets(source, pose_ids, rows, poses=_poses(table), position_only=table.shape[1] == 3)


def _pose_id(cell: str, where: str, first: dict[str, int]) -> str:
    """The pose id of a row: not blank, not seen before (``first``: id -> its row)."""
    pose = cell.strip()
    if not pose:
        raise MeasurementError(where, "blank pose id")
    if pose in first:
        raise MeasurementError(where, f"duplicate pose id '{pose}' (first in row {first[pose]})")
    return pose


def _pose_numbers(numbers: list[float], where: str) -> list[float]:
    """A pose target row, x y z (m) [qw qx qy qz]: positions in metres, the quaternion normalized."""
    for name, value in zip(POSITION, numbers):
        if abs(value) > MAX_POSITION:
            raise MeasurementError(
                f"{where}, column '{name}'",
                f"{name} = {value:.6g} looks like millimetres, positions must be in metres",
                "divide the positions by 1000",
            )
    if len(numbers) == 7:
        numbers[3:] = unit_quaternion(numbers[3:], where)
    return numbers


def _poses(table: np.ndarray) -> list[pin.SE3]:
    """Target tool poses of rows x y z [qw qx qy qz] (identity rotation for positions only)."""
    poses = []
    for line in table:
        rotation = np.eye(3)
        if line.size == 7:
            w, x, y, z = line[3:]
            rotation = pin.Quaternion(w, x, y, z).toRotationMatrix()
        poses.append(pin.SE3(rotation, line[:3].copy()))
    return poses


def _header(header: list[str], source: str, row: int, arm_joints: list[str]) -> dict[str, int]:
    expected = f"expected {POSE}, then x, y, z [, qw, qx, qy, qz] or the arm joints {', '.join(arm_joints)}"
    columns = column_index(header, source, row, [POSE, *POSITION, *QUATERNION, *arm_joints], expected)
    if POSE not in columns:
        raise MeasurementError(f"{source}: column '{POSE}'", f"missing column '{POSE}'", expected)
    pose_columns = [n for n in (*POSITION, *QUATERNION) if n in columns]
    joint_columns = [n for n in arm_joints if n in columns]
    if pose_columns and joint_columns:
        raise MeasurementError(
            f"{source}: column '{joint_columns[0]}'",
            "targets are either tool poses (x, y, z...) or arm joints, not both",
            expected,
        )
    required = arm_joints if joint_columns else list(POSITION)
    for name in required:
        if name not in columns:
            raise MeasurementError(f"{source}: column '{name}'", f"missing column '{name}'", expected)
    present = [n for n in QUATERNION if n in columns]
    if present and len(present) != 4:
        missing = [n for n in QUATERNION if n not in columns][0]
        raise MeasurementError(
            f"{source}: column '{missing}'",
            f"missing column '{missing}': quaternion columns must be all four (qw, qx, qy, qz) or none",
        )
    return columns


def write_commands(
    path: str | Path,
    pose_ids: Sequence[str],
    actuated: Sequence[str],
    commands: np.ndarray,
    residuals: np.ndarray | None = None,
    inputs: Iterable[str | Path] = (),
) -> Path:
    """Write a command CSV atomically: ``pose``, one column per actuated joint, ``ik_residual``.

    Numbers are written with full precision (``repr``).

    Raises:
        OutputError: ``path`` is an input, or its folder does not exist.
    """
    actuated = [str(name) for name in actuated]
    for name in actuated:
        if name in (POSE, RESIDUAL) or actuated.count(name) > 1:
            raise OutputError(f"{path}: column '{name}'", f"actuated joint column '{name}' is reserved or repeated")
    commands = np.asarray(commands, dtype=float).reshape(len(pose_ids), len(actuated))
    residuals = np.zeros(len(pose_ids)) if residuals is None else np.asarray(residuals, dtype=float).reshape(-1)
    check_not_input(path, inputs)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([POSE, *actuated, RESIDUAL])
    for pose, row, residual in zip(pose_ids, commands, residuals):
        writer.writerow([pose, *(repr(float(v) + 0.0) for v in row), repr(float(residual) + 0.0)])
    return write_text(path, buffer.getvalue(), inputs)


def compensate_file(
    mech: Mechanism, targets_path: str | Path, out: str | Path, inputs: Iterable[str | Path] = ()
) -> dict:
    """Read targets, compute the calibrated commands and write them; a summary for the command line.

    Raises:
        MeasurementError, KinematicsError, OutputError.
    """
    refused = [targets_path, *inputs]
    check_not_input(out, refused)
    targets = read_targets(targets_path, [j.name for j in mech.arm])
    if targets.joints is not None:
        commands = commands_for_joints(mech, targets.joints, targets.labels)
        residuals = np.zeros(len(targets))
        kind = "arm joints"
    else:
        assert targets.poses is not None  # a file has either joints or poses (read_targets)
        commands, residuals = commands_for_poses(mech, targets.poses, targets.position_only, targets.labels)
        kind = "tool positions" if targets.position_only else "tool poses"
    write_commands(out, targets.pose_ids, [j.name for j in mech.actuated], commands, residuals, refused)
    unreached = [pose for pose, residual in zip(targets.pose_ids, residuals) if residual > REACHED]
    return {
        "robot": mech.source,
        "tool": mech.tool_name,
        "targets": str(targets_path),
        "target_kind": kind,
        "poses": len(targets),
        "commands": str(out),
        "actuated_joints": [j.name for j in mech.actuated],
        "max_ik_residual": float(residuals.max()) if len(residuals) else 0.0,
        "unreached_poses": unreached,
    }


__all__ = [
    "commands_for_poses",
    "commands_for_joints",
    "read_targets",
    "write_commands",
    "compensate_file",
    "Targets",
]
