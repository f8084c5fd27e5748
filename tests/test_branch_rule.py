"""The one assembly-branch rule (mc_pin.branch): a pose solved without a start of its own takes the configuration the
mechanism reaches from home when its actuators move straight to the pose's values (issue #12)."""

from __future__ import annotations

import numpy as np
import pytest

import mc_pin
from mc_pin.branch import Path, on_branch
from mc_pin.closure import Solution, solve
from mc_pin.simulation import workspace

from conftest import REPO, along_straight_path


@pytest.fixture(scope="module")
def cassie():
    return mc_pin.load(REPO / "tests" / "models" / "cassie_like", tool="foot")


def test_rule_follows_the_straight_path_where_the_direct_solve_jumps(cassie) -> None:
    """At random actuator values of the Cassie-like leg, g (no guess) and tool_pose_from_readings agree with an
    independent 64-step continuation at every pose both solve, including poses where Newton from home alone lands
    on another branch (the knee, centimetres to decimetres at the foot)."""
    draws = workspace(cassie).sample(np.random.default_rng(0), 40)
    wheres = [f"draw {k}" for k in range(len(draws))]
    solutions, errors = cassie.solver.solutions_from_actuators(draws, None, wheres)
    jumped, compared, cut = 0, 0, 0
    for k, (a, solution) in enumerate(zip(draws, solutions)):
        try:
            followed = cassie.tool_pose_at(along_straight_path(cassie, a)).translation
        except mc_pin.McPinError:
            # The path is cut (the loops open on the way): no answer from another branch, an error naming the pose.
            assert solution is None and wheres[k] in str(errors[k])
            cut += 1
            continue
        if solution is None:
            continue
        compared += 1
        assert np.linalg.norm(cassie.tool_pose_at(solution.q).translation - followed) < 1e-9
        assert np.linalg.norm(cassie.tool_pose_from_readings(a - cassie.offsets).translation - followed) < 1e-9
        direct = solve(cassie.system, cassie.solver._first_starts(a[None], [None])[0], cassie.nonactuated_v).q
        jumped += np.linalg.norm(cassie.tool_pose_at(direct).translation - followed) > 1e-3
    assert compared >= 25 and jumped >= 2 and cut >= 1, (compared, jumped, cut)


def test_rule_is_the_direct_solve_near_home(cassie) -> None:
    """Close to home the direct solve and the continuations agree: the answer is the one-step (direct) answer, up to
    the coordinates of internal motions (the rods' spin about their axes), which no pose determines."""
    home = cassie.actuator_values(cassie.q_home)
    values = home + np.random.default_rng(1).uniform(-0.05, 0.05, (5, cassie.n_actuated))
    path = Path(cassie.actuated, cassie.actuated_v, cassie.nonactuated_v)
    for a, result in zip(values, on_branch(cassie, path, values)):
        assert isinstance(result, Solution)
        direct = solve(cassie.system, cassie.solver._first_starts(a[None], [None])[0], cassie.nonactuated_v)
        moved = np.abs(result.q - direct.q)
        assert np.delete(moved, [cassie.model.joints[j].idx_q for j in range(1, cassie.model.njoints)
                                 if cassie.model.joints[j].idx_v in cassie.internal_v]).max() < 1e-9
        assert np.linalg.norm(cassie.tool_pose_at(result.q).translation - cassie.tool_pose_at(direct.q).translation) < 1e-12
