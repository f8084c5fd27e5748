"""The assembly-branch rule: which solution of the loop closures a pose takes.

A closed loop has several solutions for the same actuator values (a knee
bent forwards or backwards, the twin of three revolute joints standing for a
ball joint), and a Newton solve lands on the one whose basin its start lies
in.  mc-pin has one rule, used wherever a pose is solved without a
configuration of its own to start from (g and g^-1 without a guess, or where
the guess fails: the fit's first solve of every pose,
``Mechanism.tool_pose_from_readings``, simulate, validate and compensate):

    A pose's configuration is the one the mechanism reaches from its assembly
    configuration (``q_home``: the robot file's ``<group_state
    name="assembly">``, else the assembled mid-range guess) when the fixed
    joints (the actuators for g, the arm joints for g^-1) move along the
    straight line from their home values to the pose's, revolute ones the
    shorter way round, with the loops closed all along.

Numerically, predictor-corrector continuation along that line, every pose at
once (:func:`mc_pin.closure.solve_many`): each step is predicted to first
order along the closed mechanism (the tangent of the closures at the last
solution) and corrected by Newton.  A step is accepted only when the
correction stays within :data:`CORRECTION` of the predicted move and the
move within :data:`MAX_MOVE`; otherwise it is halved, and after an accepted
step the next one doubles.  A step of :data:`MIN_STEP` of the path is
accepted whenever Newton converges (a singular configuration on the path,
where branches meet and no step follows its prediction: the checks of the
answer judge a singular end), and the path is cut, the pose unsolved, where
even it does not converge (the loops open on the way).  The first step is the
whole path: the direct solve from home is the fast path, kept where its
Newton correction is small, i.e. where it follows the first-order path and
cannot have jumped to another branch.  A direct solve that jumps (a leg's
knee, 0.3 m at the tool on a Cassie-like leg; the twin of a ball joint near
its gimbal lock, 0.1 mm on a calibrated one) moves far from its prediction
and is refined.  Coordinates of internal motions (:attr:`Mechanism.internal_v`,
a rod's spin about its axis) are left out of both measures: the path decides
them and nothing sees them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from . import solvers
from .closure import Solution, solve_many
from .exceptions import KinematicsError

if TYPE_CHECKING:
    from .mechanism import Joint, Mechanism

#: A continuation step is accepted when Newton's correction of its first-order
#: prediction is at most this fraction of the predicted move (largest
#: configuration coordinate, m or rad): then the step is in the regime where
#: the prediction is right to first order, on the path it predicts.
CORRECTION = 0.25

#: ... and when the predicted move is at most this (m or rad): a longer one is
#: a tangent blown up near a singular configuration, where branches meet.
MAX_MOVE = 0.5

#: Moves below this (m or rad) are accepted whatever their correction (round-off).
MIN_MOVE = 1e-8

#: The shortest step, as a fraction of the path: a step this short that still
#: fails means the path is cut (the loops do not close on the way).
MIN_STEP = 1.0 / 4096.0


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


def on_branch(
    mech: Mechanism, path: Path, values: np.ndarray, wheres: list[str] | None = None, keep_inverses: bool = False
) -> list[Solution | KinematicsError]:
    """Per row of ``values`` (K, len(fixed)), the closure solution of the rule (unchecked: limits and
    conditioning are the caller's), or, where the path is cut, the ConvergenceError of the direct solve (of the
    shortest step that failed when the direct solve converged off its prediction).

    ``values`` are true joint values (actuators: readings + offsets).  With ``keep_inverses``, the solutions carry
    the inverse of their closure block (:attr:`Solution.inverse`, see :func:`mc_pin.closure.solve_many`).
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    wheres = [f"pose {k}" for k in range(len(values))] if wheres is None else list(wheres)
    model = mech.model
    home = solvers.joint_values(model, path.fixed, mech.q_home)
    revolute = solvers.periodic(model, path.fixed)
    deltas = solvers.shorter_way(values - home, revolute)
    count = len(values)
    done, step = np.zeros(count), np.ones(count)  # per pose: the fraction of its path closed, the next step
    configurations = np.tile(mech.q_home, (count, 1))
    jacobians = [mech.home_closure_jacobian] * count
    results: list[Solution | KinematicsError | None] = [None] * count
    direct: list[KinematicsError | None] = [None] * count
    active = np.arange(count)
    kept = np.ones(model.nv, dtype=bool)
    kept[mech.internal_v] = False
    while active.size:
        fractions = np.minimum(done[active] + step[active], 1.0)
        starts, moves = np.empty((active.size, model.nq)), np.empty(active.size)
        for i, k in enumerate(active.tolist()):
            target = values[k] if fractions[i] == 1.0 else home + deltas[k] * fractions[i]
            current = solvers.joint_values(model, path.fixed, configurations[k])
            move = np.zeros(model.nv)
            move[path.free_v] = solvers._tangent(jacobians[k], path.free_v, path.fixed_v) @ solvers.shorter_way(target - current, revolute)
            starts[i] = solvers.with_joint_values(pin.integrate(model, configurations[k], move), path.fixed, target)
            moves[i] = np.abs(move[kept]).max(initial=0.0)
        found = solve_many(mech.system, starts, path.free_v, wheres=[wheres[k] for k in active], keep_inverses=keep_inverses)
        going = []
        for i, (k, result) in enumerate(zip(active.tolist(), found)):
            shortest = step[k] * 0.5 < MIN_STEP
            if isinstance(result, Solution) and (shortest or _followed(mech, kept, starts[i], result.q, moves[i])):
                configurations[k], jacobians[k], done[k] = result.q, result.jacobian, fractions[i]
                if fractions[i] == 1.0:
                    results[k] = result
                    continue
                step[k] = min(2.0 * step[k], 1.0)
            else:
                if direct[k] is None and not isinstance(result, Solution):
                    direct[k] = result  # the direct solve's error: how far the pose itself is from closing
                step[k] *= 0.5
                if step[k] < MIN_STEP:  # the loops do not close on the way: the path is cut
                    results[k] = direct[k] or result
                    continue
            going.append(k)
        active = np.array(going, dtype=int)
    return results  # type: ignore[return-value]


def _followed(mech: Mechanism, kept: np.ndarray, predicted: np.ndarray, solved: np.ndarray, move: float) -> bool:
    """Whether a step's solution follows its first-order prediction: correction within CORRECTION of the move,
    the move within MAX_MOVE (coordinates ``kept``: all but the internal motions')."""
    if move <= MIN_MOVE:
        return True
    correction = np.abs(pin.difference(mech.model, predicted, solved)[kept]).max(initial=0.0)
    return move <= MAX_MOVE and correction <= CORRECTION * move


__all__ = ["Path", "on_branch", "CORRECTION", "MAX_MOVE", "MIN_STEP"]
