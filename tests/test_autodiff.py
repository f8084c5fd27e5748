"""The CasADi autodiff Jacobian method against the ``pinocchio`` method.

Agreement is measured as max|A - B| / max|B| over all poses and parameters.
At a nonzero delta the two differ by ~1e-10: Pinocchio's ``Jexp6``, used by the
``pinocchio`` method for the 6D error coordinates, loses digits to cancellation
for |xi| in [1e-4, 1e-2] (5e-10 at 1e-3, 4e-9 at 1e-4 against a 60-digit
reference), while the symbolic exp6 switches to its Taylor series below
|w| = 0.1 (1e-16, test_exp6_derivative_is_exact).  With an exact Jexp6 in the
reference the agreement at delta ~ 1e-3 is 1e-14 or better.
"""

from __future__ import annotations

import math
import time
from decimal import Decimal, getcontext

import numpy as np
import pinocchio as pin
import pytest

from mc_pin import autodiff, derivatives
from mc_pin.closure import Closure
from mc_pin.description import Description
from mc_pin.exceptions import ConvergenceError, KinematicsError, ParameterError
from mc_pin.mechanism import Mechanism
from mc_pin.parameters import ParameterSet
from mc_pin.pipeline import parameters
from mc_pin.robots import load_robot
from mc_pin.simulation import reachable_poses, workspace

from conftest import REPO, paper_poses

#: Two Jacobians agree when their largest relative difference is below this (no unit).
AGREEMENT = 1e-9


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def both(mech, params, readings, delta=None) -> tuple[np.ndarray, np.ndarray]:
    a = derivatives.observation_jacobian(mech, params, readings, "autodiff", delta)
    b = derivatives.observation_jacobian(mech, params, readings, "pinocchio", delta)
    return a, b


def multicraft_readings(mech: Mechanism, count: int, seed: int) -> np.ndarray:
    wrist = mech.n_arm == 6
    result = mech.actuators_from_joints(paper_poses(count, seed, wrist), on_error="skip")
    assert len(result.values) >= count - 1
    return result.values


# ------------------------------------------------------------- exp6 itself


def _exp6_decimal(xi: list[Decimal]) -> list[Decimal]:
    """[vec(R); p] of exp6 in 60-digit arithmetic (series of sin/t, (1-cos)/t^2, (t-sin)/t^3)."""
    v, w = xi[:3], xi[3:]
    t = sum(x * x for x in w)
    powers = [Decimal(1)]
    for _ in range(39):
        powers.append(-t * powers[-1])
    a, b, c = (sum(power / Decimal(math.factorial(2 * k + o)) for k, power in enumerate(powers)) for o in (1, 2, 3))
    k = [[Decimal(0), -w[2], w[1]], [w[2], Decimal(0), -w[0]], [-w[1], w[0], Decimal(0)]]
    k2 = [[sum(k[i][m] * k[m][j] for m in range(3)) for j in range(3)] for i in range(3)]
    eye = [[Decimal(int(i == j)) for j in range(3)] for i in range(3)]
    rotation = [[eye[i][j] + a * k[i][j] + b * k2[i][j] for j in range(3)] for i in range(3)]
    v_matrix = [[eye[i][j] + b * k[i][j] + c * k2[i][j] for j in range(3)] for i in range(3)]
    return [rotation[i][j] for j in range(3) for i in range(3)] + [sum(v_matrix[i][m] * v[m] for m in range(3)) for i in range(3)]


def test_exp6_derivative_is_exact():
    """The symbolic exp6 and its derivative to round-off on both sides of the Taylor switch."""
    import casadi

    getcontext().prec = 60
    xi = casadi.SX.sym("xi", 6)
    rotation, translation = autodiff._exp6(xi)
    value = casadi.vertcat(casadi.reshape(rotation, 9, 1), translation)
    function = casadi.Function("f", [xi], [value, casadi.jacobian(value, xi)])
    rng = np.random.default_rng(0)
    step = Decimal("1e-28")
    for scale in (0.0, 1e-4, 1e-3, 0.09, 0.11, 1.0):
        point = rng.normal(0.0, scale, 6) if scale else np.zeros(6)
        exact = [Decimal(float(x)) for x in point]
        ours, jacobian = (np.array(m) for m in function(point))
        reference = np.array([float(x) for x in _exp6_decimal(exact)])
        columns = []
        for k in range(6):
            plus, minus = list(exact), list(exact)
            plus[k] += step
            minus[k] -= step
            columns.append([float((p - m) / (2 * step)) for p, m in zip(_exp6_decimal(plus), _exp6_decimal(minus))])
        assert np.abs(ours.reshape(-1) - reference).max() < 1e-15
        assert np.abs(jacobian - np.array(columns).T).max() < 1e-15
        if scale:
            motion = pin.exp6(point)
            np.testing.assert_allclose(reference[9:], motion.translation, atol=1e-15)


# ------------------------------------------------------------------ MultiCraft


@pytest.mark.parametrize("name", ["multicraft", "multicraft6"])
def test_multicraft_all_parameters(name, request):
    mech = request.getfixturevalue(name)
    params = ParameterSet(mech)
    readings = multicraft_readings(mech, 4, seed=11)
    a, b = both(mech, params, readings)
    assert a.shape == (6 * len(readings), len(params))
    assert relative(a, b) < AGREEMENT


@pytest.mark.parametrize("name", ["multicraft", "multicraft6"])
def test_multicraft_at_nonzero_delta(name, request):
    mech = request.getfixturevalue(name)
    params = ParameterSet(mech)
    delta = np.random.default_rng(3).normal(0.0, 1e-3, len(params))
    actual = params.apply(delta)
    readings = multicraft_readings(mech, 3, seed=12)
    a, b = both(actual, params, readings, delta)
    assert relative(a, b) < AGREEMENT


def test_single_pose_and_cache(multicraft):
    params = ParameterSet(multicraft)
    reading = multicraft_readings(multicraft, 1, seed=13)[0]
    first = derivatives.observation_jacobian(multicraft, params, reading, "autodiff")
    assert first.shape == (6, len(params))
    symbolic = autodiff.symbolic_mechanism(params)
    assert autodiff.symbolic_mechanism(params) is symbolic
    # The symbolic model belongs to the parameter set, not to the linearisation mechanism.
    delta = np.zeros(len(params))
    delta[0] = 1e-4
    derivatives.observation_jacobian(params.apply(delta), params, reading, "autodiff", delta)
    assert autodiff.symbolic_mechanism(params) is symbolic
    # A subset is another parameter set: its own model, same columns.
    subset = params.select("leg1*", "arm_l*", "tool.z")
    part = derivatives.observation_jacobian(multicraft, subset, reading, "autodiff")
    columns = [params.names.index(n) for n in subset.names]
    np.testing.assert_allclose(part, first[:, columns], rtol=0, atol=1e-12 * np.abs(first).max())


def test_tool_pose_matches_pinocchio(multicraft):
    params = ParameterSet(multicraft)
    delta = np.random.default_rng(4).normal(0.0, 1e-3, len(params))
    actual = params.apply(delta)
    reading = multicraft_readings(multicraft, 1, seed=14)[0]
    q = actual.configuration_from_actuators(reading + actual.offsets)
    pose = autodiff.symbolic_mechanism(params).tool_pose(delta, reading, q)
    reference = actual.tool_pose_at(q)
    np.testing.assert_allclose(pose[:3], reference.translation, atol=1e-14)
    np.testing.assert_allclose(pose[3:].reshape(3, 3, order="F"), reference.rotation, atol=1e-14)


def test_guess_from_another_version(multicraft):
    """``mech`` only supplies the root-finder's guess: Newton closes the loops at delta from it."""
    params = ParameterSet(multicraft)
    reading = multicraft_readings(multicraft, 1, seed=16)
    delta = np.zeros(len(params))
    delta[params.names.index("leg1_length.offset")] = 1e-3
    a = autodiff.observation_jacobian(multicraft, params, reading, delta)[0]
    b = derivatives.observation_jacobian(params.apply(delta), params, reading, "pinocchio", delta)
    assert relative(a, b) < AGREEMENT


def test_errors(multicraft, fivebar, capfd):
    params = ParameterSet(multicraft)
    reading = multicraft_readings(multicraft, 1, seed=17)
    delta = np.zeros(len(params))
    delta[params.names.index("leg1_length.offset")] = 5.0  # 5 m: no root near Pinocchio's nominal solution
    with pytest.raises(ConvergenceError, match="pose 0"):
        autodiff.observation_jacobian(multicraft, params, reading, delta)
    assert capfd.readouterr().err == ""  # CasADi's failure dump is kept off stderr
    with pytest.raises(KinematicsError, match="not a version"):
        autodiff.observation_jacobian(fivebar, params, reading, np.zeros(len(params)))
    with pytest.raises(ParameterError):
        autodiff.observation_jacobian(multicraft, params, reading, np.zeros(3))
    assert autodiff.observation_jacobian(multicraft, params, np.zeros((0, multicraft.n_actuated)), np.zeros(len(params))) == []


# ------------------------------------------------------------------------ UR5


def test_ur5_all_parameters():
    mech = load_robot("ur5")
    params = ParameterSet(mech)
    rng = np.random.default_rng(5)
    readings = rng.uniform(-2.0, 2.0, (3, mech.n_actuated))
    a, b = both(mech, params, readings)
    assert relative(a, b) < AGREEMENT
    delta = rng.normal(0.0, 1e-3, len(params))
    a, b = both(params.apply(delta), params, readings, delta)
    assert relative(a, b) < AGREEMENT


# ---------------------------------------------------------------------- 5-bar


def closable(mech: Mechanism, params: ParameterSet) -> np.ndarray:
    """Parameters whose closure effect is in the range of the closure Jacobian (the loop stays closable)."""
    lin = derivatives.Linearization(mech, params, np.zeros(len(params)), mech.q_home)
    jac = lin.closure_jacobian[:, mech.nonactuated_v]
    effect = lin.closure_effect
    rest = effect - jac @ np.linalg.lstsq(jac, effect, rcond=1e-10)[0]
    return np.abs(rest).max(axis=0) < 1e-9 * np.abs(effect).max()


def fivebar_readings(mech: Mechanism, count: int, seed: int) -> np.ndarray:
    """Readings near the assembled home pose (the 5-bar's workspace is small)."""
    rng = np.random.default_rng(seed)
    readings = mech.actuator_values(mech.q_home) + rng.uniform(-0.1, 0.1, (count, mech.n_actuated))
    result = mech.joints_from_actuators(readings, on_error="skip")
    assert len(result.index) >= count - 1
    return readings[result.index]


def test_fivebar_in_plane_parameters(fivebar):
    params = ParameterSet(fivebar)
    mask = closable(fivebar, params)
    names = [n for n, ok in zip(params.names, mask) if ok]
    # Out of plane: z, rx, ry of every joint placement and of the closure frame.
    assert not any(n.endswith((".z", ".rx", ".ry")) for n in names if not n.startswith(("base.", "tool.")))
    assert {"mot1.offset", "mot2.offset", "free1.x", "free2.rz", "closedloop1_B.y", "base.rx", "tool.z"} <= set(names)
    subset = params.subset(np.flatnonzero(mask))
    readings = fivebar_readings(fivebar, 3, seed=6)
    a, b = both(fivebar, subset, readings)
    assert relative(a, b) < AGREEMENT
    # Out-of-plane columns: the dropped closure rows (z, rx, ry) have zero Jacobian, so the
    # pinocchio method's least squares solves only the in-plane rows too, and the two agree.
    a, b = both(fivebar, params, readings)
    assert relative(a, b) < AGREEMENT


def test_fivebar_at_nonzero_delta(fivebar):
    params = ParameterSet(fivebar)
    mask = closable(fivebar, params)
    # Translations of the coaxial revolute pair at the 6d closure (closedloop1_A/B, and
    # the closure frame when it has parameters) separate the two axes: the loop gains a
    # degree of freedom and the perturbed mechanism is rejected as underdetermined.
    coaxial = ("closedloop1_A.x", "closedloop1_A.y", "closedloop1_B.x", "closedloop1_B.y", "loop1.frame2.x", "loop1.frame2.y")
    keep = [k for k in np.flatnonzero(mask) if params.names[k] not in coaxial]
    subset = params.subset(keep)
    delta = np.random.default_rng(7).normal(0.0, 1e-3, len(subset))
    actual = subset.apply(delta)
    readings = fivebar_readings(fivebar, 3, seed=8)
    a, b = both(actual, subset, readings, delta)
    assert relative(a, b) < AGREEMENT


def test_fivebar_square_subsystem(fivebar):
    """The planar loop closed in 6d: 3 independent rows (x, y, rz) and 3 of the 4 passive columns."""
    params = ParameterSet(fivebar)
    symbolic = autodiff.symbolic_mechanism(params)
    q = fivebar.q_home
    delta = np.zeros(len(params))
    z = symbolic.assemble(symbolic.charts_of(q), fivebar.actuator_values(q), delta)
    rows, cols = symbolic.selection(np.array(symbolic.residual_jacobian_fun(z, q, delta)))
    assert rows == (0, 1, 5)
    assert len(cols) == 3 and set(cols) <= set(fivebar.nonactuated_v.tolist())
    assert fivebar.joints["free2"].idx_v in cols and fivebar.joints["free1"].idx_v in cols


# ------------------------------------- spherical, free-flyer, continuous joints


def spatial_mechanism(tracker: str = "freeflyer") -> Mechanism:
    """A U-joint arm (continuous + unaligned revolute) with a directly actuated prismatic tube.

    Two S-P legs (a spherical and a spherical ZYX joint, then the prismatic
    actuator) close on the tube in 3d; the spin of each leg about itself is
    idle.  A passive tracker body, a free-flyer closed in 6d on the tool body
    (or a translation joint closed in 3d, which autodiff does not support).
    """
    model = pin.Model()
    u1 = model.addJoint(0, pin.JointModelRUBX(), pin.SE3.Identity(), "arm_u1")
    axis = np.array([0.0, 1.0, 0.1]) / np.linalg.norm([0.0, 1.0, 0.1])
    u2 = model.addJoint(u1, pin.JointModelRevoluteUnaligned(axis), pin.SE3.Identity(), "arm_u2")

    def limits(lower, upper):
        return np.full(1, 100.0), np.full(1, 10.0), np.full(1, lower), np.full(1, upper)

    axis = np.array([0.0, 0.0, 1.0])
    tube = model.addJoint(u2, pin.JointModelPrismaticUnaligned(axis), pin.SE3.Identity(), "arm_l", *limits(0.8, 1.2))
    closures = []
    legs = zip((pin.JointModelSpherical(), pin.JointModelSphericalZYX()), np.radians([90.0, 210.0]))
    for k, (sphere_model, azimuth) in enumerate(legs):
        base = pin.SE3(pin.rpy.rpyToMatrix(0.05, -0.03, 0.1), np.array([0.5 * np.cos(azimuth), 0.5 * np.sin(azimuth), 0.0]))
        sphere = model.addJoint(0, sphere_model, base, f"leg{k + 1}_s")
        length = model.addJoint(sphere, pin.JointModelPZ(), pin.SE3.Identity(), f"leg{k + 1}_length", *limits(0.2, 1.5))
        attachment = pin.SE3(np.eye(3), np.array([0.12 * np.cos(azimuth), 0.12 * np.sin(azimuth), 0.6]))
        closures.append(Closure(f"leg{k + 1}", "3d", length, pin.SE3.Identity(), u2, attachment, f"leg{k + 1}_rod", "tube"))
    origin = pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.2]))
    marker = pin.SE3(pin.rpy.rpyToMatrix(0.2, 0.1, -0.3), np.array([0.05, 0.02, 0.1]))
    if tracker == "freeflyer":
        body = model.addJoint(0, pin.JointModelFreeFlyer(), origin, "tracker")
        closures.append(Closure("tracker", "6d", body, pin.SE3.Identity(), tube, marker, "tracker", "tool_base"))
    else:
        body = model.addJoint(0, pin.JointModelTranslation(), origin, "tracker")
        closures.append(Closure("tracker", "3d", body, pin.SE3.Identity(), tube, marker, "tracker", "tool_base"))
    model.addFrame(pin.Frame("tool", tube, pin.SE3(np.eye(3), np.array([0.0, 0.02, 0.1])), pin.FrameType.OP_FRAME))
    actuated = ["leg1_length", "leg2_length", "arm_l"]
    description = Description("spatial", "<robot name='spatial'/>", model, closures, actuated, {"leg2_length": 0.01})
    return Mechanism(description, tool="tool")


def spatial_readings(mech: Mechanism, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    joints = np.column_stack([rng.uniform(-0.3, 0.3, (count, 2)), rng.uniform(0.85, 1.15, count)])
    return mech.actuators_from_joints(joints).values - mech.offsets


def test_spherical_free_flyer_continuous():
    mech = spatial_mechanism()
    assert mech.independent
    params = ParameterSet(mech)
    readings = spatial_readings(mech, 3, seed=9)
    a, b = both(mech, params, readings)
    assert relative(a, b) < AGREEMENT
    delta = np.random.default_rng(10).normal(0.0, 1e-3, len(params))
    a, b = both(params.apply(delta), params, readings, delta)
    assert relative(a, b) < AGREEMENT
    # 3 + 3 + 6 closure rows, all independent; 14 non-actuated coordinates, the two leg spins held.
    symbolic = autodiff.symbolic_mechanism(params)
    assert [(len(rows), len(cols)) for rows, cols in symbolic._selections] == [(12, 12)]


def test_one_root_finder_serves_every_pose_of_a_two_legged_robot():
    """The pivoted QR picks other rows and columns of the closure Jacobian at each pose of the
    WL16-like legs (6d loops); one root-finder, built at the first pose, serves them all (its block
    is as well conditioned) and the Jacobians still agree with the ``pinocchio`` method's."""
    mech = load_robot(REPO / "tests" / "models" / "wl16_like", "foot")
    params = parameters(mech, None)
    _, readings = reachable_poses(mech, workspace(mech), np.random.default_rng(0), 4)
    symbolic = autodiff.symbolic_mechanism(params)
    configurations = [mech.configuration_from_actuators(r + mech.offsets) for r in readings]
    z0 = np.column_stack([symbolic.assemble(symbolic.charts_of(q), r, np.zeros(len(params))) for r, q in zip(readings, configurations)])
    own = {symbolic.selection(j) for j in symbolic.closure_jacobians(z0, np.column_stack(configurations), np.zeros(len(params)))}
    assert len(own) > 1  # without reuse: one CasADi root-finder per pose
    for reading in readings:  # one pose per call, as `mc-pin jacobians` times them
        a, b = both(mech, params, reading[None])
        assert relative(a, b) < AGREEMENT
    assert len(symbolic._selections) == 1


def test_unsupported_joint_type():
    mech = spatial_mechanism(tracker="translation")
    params = ParameterSet(mech)
    readings = spatial_readings(mech, 1, seed=9)
    with pytest.raises(KinematicsError, match="autodiff does not support joint type JointModelTranslation"):
        derivatives.observation_jacobian(mech, params, readings, "autodiff")
    # The other methods are not concerned.
    derivatives.observation_jacobian(mech, params, readings, "pinocchio")


# ---------------------------------------------------------------------- speed


@pytest.mark.bench
def test_speed(multicraft):
    """Per-pose evaluation (cached functions) is well below a millisecond of CasADi work."""
    params = ParameterSet(multicraft)
    readings = multicraft_readings(multicraft, 10, seed=15)
    derivatives.observation_jacobian(multicraft, params, readings, "autodiff")  # build and warm up
    symbolic = autodiff.symbolic_mechanism(params)
    configurations = [multicraft.configuration_from_actuators(r + multicraft.offsets) for r in readings]
    delta = np.zeros(len(params))
    start = time.perf_counter()
    symbolic.jacobians(delta, readings, configurations)
    per_pose = (time.perf_counter() - start) / len(readings)
    assert per_pose < 5e-3  # ~0.3-0.4 ms measured; generous for loaded machines
