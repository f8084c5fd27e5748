"""Observation Jacobians and the paper's implicit derivatives (issue "Jacobians four ways").

- ``paper`` (eqs. 8-10, 31-33), ``pinocchio`` (implicit function theorem on the
  whole closure residual) and ``finite_diff`` (central differences through g)
  agree on MultiCraft, the 5-bar and UR5.  (Autodiff is tested in
  test_autodiff.py.)
- Eq. 8: dg/da_v = [dg^-1/dj_v]^-1 equals the central difference of g in the
  actuator values; dg^-1/dj_v equals the central difference of g^-1.
- Eqs. 9-10: dg/da_f = -[dg^-1/dj_v]^-1 dg^-1/da_f (and the same for j_f)
  equals the central difference of g on mechanisms rebuilt by ``apply``.
- ``apply`` moves the tool by the Jacobian times the error, to first order:
  the remainder is quadratic in the step.
- ``mc-pin jacobians`` writes its JSON.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mc_pin.derivatives import Linearization, closable, observation_jacobian, pose_error
from mc_pin.exceptions import ParameterError
from mc_pin.paper.multicraft import load_multicraft
from mc_pin.parameters import ParameterSet
from mc_pin.robots import load_robot
from mc_pin.simulation import parameter_errors, workspace

FIVE_BAR = Path(__file__).resolve().parent / "models" / "5bar_linkage"
POSES = 10


def _workspace_readings(mech, count: int, seed: int) -> np.ndarray:
    """Encoder readings a_v = g^-1(j_v) - offsets at j_v drawn in the (test) workspace, away from the limits."""
    draws = workspace(mech, margin=0.1).sample(np.random.default_rng(seed), count)
    return mech.actuators_from_joints(draws).values - mech.offsets


def _fivebar_readings(mech, count: int, seed: int) -> np.ndarray:
    """The 5-bar has no joint limits: arm joints near its assembled home pose, unreachable ones skipped."""
    draws = mech.arm_values(mech.q_home) + np.random.default_rng(seed).uniform(-0.2, 0.2, (3 * count, mech.n_arm))
    batch = mech.actuators_from_joints(draws, on_error="skip")
    assert len(batch.index) >= count
    return batch.values[:count] - mech.offsets


@pytest.fixture(scope="module")
def robots() -> dict:
    """name -> (mechanism, parameters, readings at POSES poses)."""
    multicraft = load_multicraft()
    fivebar = load_robot(FIVE_BAR, "effector")
    ur5 = load_robot("ur5")
    return {
        "multicraft": (multicraft, ParameterSet(multicraft), _workspace_readings(multicraft, POSES, 0)),
        "fivebar": (fivebar, closable(ParameterSet(fivebar))[0], _fivebar_readings(fivebar, POSES, 1)),
        "ur5": (ur5, ParameterSet(ur5), _workspace_readings(ur5, POSES, 2)),
    }


def _max_relative_difference(a: np.ndarray, b: np.ndarray, poses: int) -> float:
    """max over poses of max|A - B| / max|B| (B the reference)."""
    worst = 0.0
    for block_a, block_b in zip(np.split(a, poses), np.split(b, poses)):
        scale = np.abs(block_b).max()
        assert scale > 0.0
        worst = max(worst, float(np.abs(block_a - block_b).max() / scale))
    return worst


# ------------------------------------------------------ Jacobians three ways


@pytest.mark.parametrize("robot", ["multicraft", "fivebar", "ur5"])
def test_paper_pinocchio_and_finite_differences_agree(robots, robot):
    mech, params, readings = robots[robot]
    assert readings.shape == (POSES, mech.n_actuated)
    reference = observation_jacobian(mech, params, readings, "pinocchio")
    assert reference.shape == (6 * POSES, len(params))
    paper = observation_jacobian(mech, params, readings, "paper")
    finite = observation_jacobian(mech, params, readings, "finite_diff")
    assert _max_relative_difference(paper, reference, POSES) < 1e-9
    assert _max_relative_difference(finite, reference, POSES) < 1e-6
    # Not vacuous: the Jacobian has many non-zero columns and changes from pose to pose.
    blocks = reference.reshape(POSES, 6, len(params))
    assert np.sum(np.abs(reference).max(axis=0) > 1e-9) > len(params) // 3
    assert np.abs(blocks[0] - blocks[1]).max() > 1e-3


def test_one_pose_is_one_block_of_the_stack(robots):
    mech, params, readings = robots["multicraft"]
    stacked = observation_jacobian(mech, params, readings[:3], "pinocchio")
    single = observation_jacobian(mech, params, readings[1], "pinocchio")
    assert single.shape == (6, len(params))
    np.testing.assert_allclose(single, stacked[6:12], rtol=0, atol=1e-12 * np.abs(single).max())


def test_unknown_method_raises_parameter_error(robots):
    mech, params, readings = robots["ur5"]
    with pytest.raises(ParameterError, match="unknown Jacobian method"):
        observation_jacobian(mech, params, readings[0], "symbolic")


# --------------------------------------------------- eqs. 8-10 against g, g^-1

H = 1e-6


@pytest.fixture(scope="module")
def multicraft_points(robots):
    """Three assembled MultiCraft configurations with their Linearization (all parameters)."""
    mech, params, _ = robots["multicraft"]
    draws = workspace(mech, margin=0.1).sample(np.random.default_rng(7), 3)
    points = []
    for draw in draws:
        q = mech.configuration_from_joints(draw)
        points.append((draw, q, Linearization(mech, params, np.zeros(len(params)), q)))
    return points


def test_inverse_kinematics_derivative_is_the_central_difference_of_g_inverse(robots, multicraft_points):
    mech, _, _ = robots["multicraft"]
    for j_v, q, lin in multicraft_points:
        analytic = lin.inverse_kinematics_derivatives()["dginv_djv"]
        assert analytic.shape == (mech.n_actuated, mech.n_arm)
        numeric = np.column_stack(
            [(mech.actuators_from_joints(j_v + H * e, q) - mech.actuators_from_joints(j_v - H * e, q)) / (2 * H) for e in np.eye(mech.n_arm)]
        )
        np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-7 * np.abs(analytic).max())


def test_eq8_dg_dav_is_the_inverse_and_the_central_difference_of_g(robots, multicraft_points):
    mech, _, _ = robots["multicraft"]
    for j_v, q, lin in multicraft_points:
        dg_dav = np.linalg.inv(lin.inverse_kinematics_derivatives()["dginv_djv"])  # eq. 8
        a_v = mech.actuator_values(q)
        np.testing.assert_allclose(mech.joints_from_actuators(a_v, q), j_v, atol=1e-10)  # g(g^-1(j_v)) = j_v
        numeric = np.column_stack(
            [(mech.joints_from_actuators(a_v + H * e, q) - mech.joints_from_actuators(a_v - H * e, q)) / (2 * H) for e in np.eye(mech.n_actuated)]
        )
        np.testing.assert_allclose(dg_dav, numeric, rtol=0, atol=1e-7 * np.abs(dg_dav).max())


#: a_f (leg placements, distal attachments of base and wrist legs) and j_f (arm DH) parameters.
EQ9_PARAMETERS = [
    "leg1_u1.x",
    "leg2_u2.z",
    "leg3_u1.y",
    "leg1.frame2.z",
    "leg3.frame2.y",
    "leg4_u1.x",
    "leg5_u1.z",
    "leg5.frame2.z",
    "arm_theta2.a",
    "arm_l.alpha",
    "arm_theta4.d",
]


def test_eq9_and_eq10_dg_dp_is_the_central_difference_of_g(robots, multicraft_points):
    mech, params, _ = robots["multicraft"]
    columns = [params.names.index(n) for n in EQ9_PARAMETERS]
    perturbed = {}
    for k in columns:
        step = np.zeros(len(params))
        step[k] = H
        perturbed[k] = (params.apply(step), params.apply(-step))
    for _, q, lin in multicraft_points:
        derivatives = lin.inverse_kinematics_derivatives()
        dg_dp = -np.linalg.inv(derivatives["dginv_djv"]) @ derivatives["dginv_dp"]  # eqs. 9, 10
        a_v = mech.actuator_values(q)
        for k in columns:
            plus, minus = perturbed[k]
            numeric = (plus.joints_from_actuators(a_v, q) - minus.joints_from_actuators(a_v, q)) / (2 * H)
            assert np.abs(numeric).max() > 1e-3, params.names[k]  # the parameter does move the arm
            np.testing.assert_allclose(dg_dp[:, k], numeric, rtol=0, atol=1e-7 * max(1.0, np.abs(numeric).max()), err_msg=params.names[k])


# ------------------------------------------------------- first-order apply


@pytest.mark.parametrize("robot", ["multicraft", "fivebar", "ur5"])
def test_apply_moves_the_tool_by_the_jacobian_to_first_order(robots, robot):
    mech, params, readings = robots[robot]
    readings = readings[:3]
    jacobian = observation_jacobian(mech, params, readings, "pinocchio")
    direction = parameter_errors(params, np.random.default_rng(3))
    nominal = [mech.tool_pose_at(mech.configuration_from_actuators(r + mech.offsets)) for r in readings]

    def remainder(t: float) -> tuple[float, float]:
        moved = params.apply(t * direction)
        error = np.concatenate(
            [pose_error(moved.tool_pose_at(moved.configuration_from_actuators(r + moved.offsets)), p) for r, p in zip(readings, nominal)]
        )
        linear = jacobian @ (t * direction)
        return float(np.abs(error - linear).max()), float(np.abs(linear).max())

    steps = [4.0, 2.0, 1.0]
    results = [remainder(t) for t in steps]
    for (big, linear), (small, _) in zip(results, results[1:]):
        assert small < 1e-2 * linear  # first order: the remainder is much smaller than the change
        assert 3.0 < big / small < 5.0  # second order: halving the step divides it by about 4


# ------------------------------------------------------------- command line


def test_cli_jacobians_writes_its_json(tmp_path):
    from mc_pin.cli import main

    out = tmp_path / "jacobians.json"
    with pytest.raises(SystemExit) as exit_info:
        main(["jacobians", "multicraft", "--poses", "3", "--json", str(out)])
    assert exit_info.value.code in (0, None)
    document = json.loads(out.read_text(encoding="utf-8"))
    assert set(document) >= {"model", "poses", "parameters", "max_rel_diff", "seconds_per_pose"}
    mech = load_robot("multicraft")
    assert document["model"] == mech.source
    assert document["poses"] == 3
    assert document["parameters"] == len(closable(ParameterSet(mech))[0])
    assert set(document["max_rel_diff"]) == {"paper", "autodiff", "finite_diff"}
    assert set(document["seconds_per_pose"]) == {"paper", "pinocchio", "autodiff", "finite_diff"}
    assert 0.0 <= document["max_rel_diff"]["paper"] < 1e-9
    assert 0.0 <= document["max_rel_diff"]["finite_diff"] < 1e-6
    assert all(isinstance(v, float) and v > 0.0 for v in document["seconds_per_pose"].values())
