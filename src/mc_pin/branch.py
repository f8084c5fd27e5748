"""The assembly-branch rule: which solution of the loop closures a pose takes.

A closed loop has several solutions for the same actuator values (a knee
bent forwards or backwards, the twin of three revolute joints standing for a
ball joint), and a Newton solve lands on the one whose basin its start lies
in.  mc-pin has one rule, used wherever a pose is solved without a
configuration of its own to start from (g and g^-1 without a guess: the fit's
first solve of every pose, ``Mechanism.tool_pose_from_readings``, simulate,
validate and compensate):

    A pose's configuration is the one the mechanism reaches from its assembly
    configuration (``q_home``: the robot file's ``<group_state
    name="assembly">``, else the assembled mid-range guess) when the fixed
    joints (the actuators for g, the arm joints for g^-1) move along the
    straight line from their home values to the pose's, revolute ones the
    shorter way round, with the loops closed all along.

Numerically, continuation with n equal steps, each Newton solve started from
the previous step's solution moved to first order along the closed mechanism
(:func:`mc_pin.closure.solve_many`, every pose at once); n = 1 is the direct
solve from home.  n is doubled until two successive answers are the same
configuration (every coordinate within :data:`SAME_BRANCH`, revolute ones
modulo a turn), up to :data:`MAX_STEPS`, whose answer stands when none agree.
The direct solve is thus the fast path, kept where the two-step continuation
agrees with it; a pose whose direct solve jumps to another branch (a leg's
knee, 0.3 m at the tool on a Cassie-like leg) gets the continuation's answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from . import solvers
from .closure import Solution, solve_many
from .exceptions import ConvergenceError

if TYPE_CHECKING:
    from .mechanism import Joint, Mechanism

#: Two continuations land on the same branch when no configuration coordinate
#: differs by more than this (m or rad; revolute coordinates modulo 2 pi).
#: Newton closes the loops to 1e-12, so one solution found twice agrees to
#: about 1e-10; two branches differ by whole joint angles.
SAME_BRANCH = 1e-6

#: Largest number of continuation steps; doubled from 1 (the direct solve).
MAX_STEPS = 32


@dataclass(frozen=True)
class Path:
    """The joints a continuation moves and the coordinates it solves for.

    Attributes:
        fixed: The joints set along the path (the actuators, or the arm joints).
        fixed_v: Their velocity indices.
        free_v: The velocity indices the closures are solved for.
    """

    fixed: list[Joint]
    fixed_v: np.ndarray
    free_v: np.ndarray


def on_branch(mech: Mechanism, path: Path, values: np.ndarray, wheres: list[str] | None = None) -> list[Solution | ConvergenceError]:
    """Per row of ``values`` (K, len(fixed)), the closure solution of the rule (unchecked: limits and
    conditioning are the caller's), or the ConvergenceError of its direct solve when no continuation converges.

    ``values`` are true joint values (actuators: readings + offsets).
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    wheres = [f"pose {k}" for k in range(len(values))] if wheres is None else list(wheres)
    home = solvers.joint_values(mech.model, path.fixed, mech.q_home)
    deltas = solvers.shorter_way(values - home, solvers.periodic(mech.model, path.fixed))
    results: list[Solution | ConvergenceError | None] = [None] * len(values)
    previous: list[Solution | None] = [None] * len(values)
    reached = np.zeros(len(values))  # per pose, the farthest fraction of its path the last level closed
    pending = np.arange(len(values))
    steps = 1
    while pending.size and steps <= MAX_STEPS:
        answers, fractions = _continued(mech, path, home, values[pending], deltas[pending], steps, [wheres[k] for k in pending])
        going = []
        for k, answer, fraction in zip(pending.tolist(), answers, fractions):
            if steps == 1 and isinstance(answer, ConvergenceError):
                results[k] = answer  # the direct solve's error stands unless a continuation converges
            if isinstance(answer, Solution):
                before = previous[k]
                if (before is not None and _same(mech, before.q, answer.q)) or steps == MAX_STEPS:
                    results[k] = answer
                    continue
                previous[k] = answer
            elif previous[k] is not None and (steps == MAX_STEPS or fraction <= reached[k]):
                results[k] = previous[k]  # the finest continuation that converged
                continue
            elif steps > 1 and fraction <= reached[k]:
                continue  # halving the steps closed no more of the path: it is cut (the error stands)
            reached[k] = fraction
            going.append(k)
        pending = np.array(going, dtype=int)
        steps *= 2
    return results  # type: ignore[return-value]


def _continued(
    mech: Mechanism, path: Path, home: np.ndarray, values: np.ndarray, deltas: np.ndarray, steps: int, wheres: list[str]
) -> tuple[list[Solution | ConvergenceError], np.ndarray]:
    """Continuation in ``steps`` equal steps from home to ``values`` = home + ``deltas`` (K, m; revolute ones up to
    whole turns), every pose at once, the last step at ``values`` exactly: per pose its last solution (or the error
    of the step that failed), and the fraction of the path it closed (0 to 1)."""
    model, system = mech.model, mech.system
    count = len(deltas)
    configurations = np.tile(mech.q_home, (count, 1))
    jacobians = [mech.home_closure_jacobian] * count
    out: list[Solution | ConvergenceError] = [ConvergenceError("continuation", np.inf, 0, "not solved")] * count
    closed = np.zeros(count)
    alive = np.arange(count)
    revolute = solvers.periodic(model, path.fixed)
    for step in range(1, steps + 1):
        fraction = step / steps
        starts = np.empty((alive.size, model.nq))
        for i, k in enumerate(alive.tolist()):
            target = values[k] if step == steps else home + deltas[k] * fraction
            current = solvers.joint_values(model, path.fixed, configurations[k])
            move = np.zeros(model.nv)
            tangent = solvers._tangent(jacobians[k], path.free_v, path.fixed_v)
            move[path.free_v] = tangent @ solvers.shorter_way(target - current, revolute)
            starts[i] = solvers.with_joint_values(pin.integrate(model, configurations[k], move), path.fixed, target)
        found = solve_many(system, starts, path.free_v, wheres=[wheres[k] for k in alive])
        kept = []
        for k, result in zip(alive.tolist(), found):
            out[k] = result
            if isinstance(result, Solution):
                configurations[k], jacobians[k], closed[k] = result.q, result.jacobian, fraction
                kept.append(k)
        alive = np.array(kept, dtype=int)
        if not alive.size:
            break
    return out, closed


def _same(mech: Mechanism, q1: np.ndarray, q2: np.ndarray) -> bool:
    """Whether two solutions are one configuration: every coordinate within SAME_BRANCH (revolute ones modulo a
    turn), the coordinates of internal motions (:attr:`Mechanism.internal_v`, which the path decides and nothing
    else sees) left out, and the tool pose within SAME_BRANCH (m, rad)."""
    difference = pin.difference(mech.model, q1, q2)
    revolute = _revolute_v(mech)
    difference[revolute] -= 2.0 * np.pi * np.round(difference[revolute] / (2.0 * np.pi))
    difference[mech.internal_v] = 0.0
    if np.abs(difference).max(initial=0.0) > SAME_BRANCH:
        return False
    moved = (mech.tool_pose_at(q1).inverse() * mech.tool_pose_at(q2)).homogeneous - np.eye(4)
    return bool(np.abs(moved).max() <= SAME_BRANCH)


def _revolute_v(mech: Mechanism) -> np.ndarray:
    """Velocity indices of the one-coordinate revolute joints of the mechanism (their angles are modulo 2 pi)."""
    joints = [j for j in mech.joints.values() if j.nv == 1]
    return np.array([j.idx_v for j, p in zip(joints, solvers.periodic(mech.model, joints)) if p], dtype=int)


__all__ = ["Path", "on_branch", "SAME_BRANCH", "MAX_STEPS"]
