"""Thread safety: one Mechanism used by 8 threads at once gives the serial answers.

Each thread has its own scratch data (``Mechanism.scratch``): Pinocchio data,
the closure system's constraint data and the solver's warm-start caches.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import mc_pin
from mc_pin.derivatives import closable, observation_jacobian
from mc_pin.paper.multicraft import load_multicraft
from mc_pin.parameters import ParameterSet

from conftest import paper_poses

THREADS = 8


def _concurrently(function, items):
    """``function`` over ``items`` on 8 threads, in order; each thread's first call waits
    for the 8 threads to be there (a barrier), so the calls do overlap."""
    barrier, started = threading.Barrier(THREADS), threading.local()

    def run(item):
        if not getattr(started, "yes", False):
            started.yes = True
            barrier.wait(timeout=60)
        return function(item)

    items = list(items)
    assert len(items) >= THREADS
    with ThreadPoolExecutor(THREADS) as pool:
        return list(pool.map(run, items))


def test_observation_jacobians_from_8_threads_equal_the_serial_ones() -> None:
    mech = load_multicraft()  # a fresh one: no scratch data made yet
    params, _ = closable(ParameterSet(mech))
    readings = mech.actuators_from_joints(paper_poses(40, seed=3)).values
    serial = [observation_jacobian(mech, params, reading, "pinocchio") for reading in readings]
    threaded = _concurrently(lambda reading: observation_jacobian(mech, params, reading, "pinocchio"), readings)
    wrong = [k for k, (a, b) in enumerate(zip(serial, threaded)) if not np.allclose(a, b, rtol=1e-9, atol=1e-12)]
    assert wrong == [], f"{len(wrong)} of {len(readings)} Jacobians differ"
    assert len({id(mech.scratch())}) == 1 and mech.scratch() is mech.scratch()


def test_g_f_and_f_inverse_from_8_threads_equal_the_serial_answers() -> None:
    mech = mc_pin.load(mc_pin.paper.multicraft.XACRO, xacro_args={"wrist_rotation": "false"})
    poses = paper_poses(40, seed=4)
    readings = mech.actuators_from_joints(poses).values

    def answer(k):
        j_v = mech.joints_from_actuators(readings[k])
        tool = mech.tool_pose(j_v)
        return np.concatenate([j_v, tool.translation, tool.rotation.ravel(), mech.actuators_from_joints(poses[k])])

    serial = [answer(k) for k in range(len(poses))]
    threaded = _concurrently(answer, range(len(poses)))
    wrong = [k for k, (a, b) in enumerate(zip(serial, threaded)) if not np.allclose(a, b, rtol=1e-9, atol=1e-10)]
    assert wrong == []
    for j_v, row in zip(poses, serial):
        assert np.allclose(row[:5], j_v, atol=1e-9)  # g(g^-1(j_v)) = j_v: the serial answers are right too


def test_each_thread_has_its_own_scratch_data() -> None:
    mech = load_multicraft()
    seen = _concurrently(lambda _: (mech.scratch(), mech.system, mech.linearization_data), range(THREADS))
    assert len({id(s) for s, _, _ in seen}) == THREADS
    assert len({id(d) for _, _, d in seen}) == THREADS
    assert all(system is scratch.system for scratch, system, _ in seen)


def test_derived_mechanisms_share_the_trees_data_per_thread_and_answer_as_rebuilt_ones() -> None:
    """Mechanisms derived from one nominal (a fit's evaluations, central differences) compute in
    the nominal's Pinocchio datas, one set per thread; used in turn, pose by pose, they answer
    as mechanisms rebuilt from their descriptions, each with datas of its own."""
    nominal = load_multicraft()
    params, _ = closable(ParameterSet(nominal))
    rng = np.random.default_rng(5)
    derived = [params.apply(1e-3 * rng.standard_normal(len(params))) for _ in range(3)]
    rebuilt = [mc_pin.Mechanism(m.description, m.tool_name, q_guess=m.q_home) for m in derived]
    readings = nominal.actuators_from_joints(paper_poses(6, seed=6)).values

    def answers(mechs):
        out = []
        for reading in readings:  # the mechanisms in turn at every pose
            for mech in mechs:
                q = mech.configuration_from_actuators(reading + mech.offsets)
                jacobian = observation_jacobian(mech, params, reading, "pinocchio")
                out.append(np.concatenate([q, mech.tool_pose_at(q).homogeneous.ravel(), jacobian.ravel()]))
        return np.array(out)

    assert np.allclose(answers(derived), answers(rebuilt), rtol=1e-9, atol=1e-12)
    for mech in derived:
        assert mech.scratch().data is nominal.scratch().data
        assert mech.system.data is nominal.system.data
        assert mech.linearization_data is nominal.linearization_data
    assert all(mech.scratch().data is not nominal.scratch().data for mech in rebuilt)
    per_thread = _concurrently(lambda k: derived[k % 3].scratch().data, range(THREADS))
    assert len({id(data) for data in per_thread}) == THREADS
