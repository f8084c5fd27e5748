#!/usr/bin/env python
"""Benchmark of the kinematics core on MultiCraft: g, g^-1 and the Pinocchio floor.

Prints the time per pose of

- g^-1 (``actuators_from_joints``) and g (``joints_from_actuators``), single
  calls from the home configuration (cold start);
- the same through the batch API, which warm-starts each solve from the
  previous one, on random poses and on a smooth path (consecutive poses close,
  the case warm starts are for);
- g over K poses at once (``Solver.solutions_from_actuators``: batched Newton
  and checks), from home (cold) and warm-started from the solutions of a model
  1e-6 away: their configurations alone ("q only"), and with the closure
  inverses of their batched solves (what each evaluation of a calibration
  starts from: chord steps, :func:`mc_pin.closure.solve_many`);
- the observation Jacobian (``pinocchio`` method, every parameter) per pose:
  the single-pose ``Linearization`` and the stacked ``stacked_jacobians``;
- one ``pin.forwardKinematics`` + ``pin.computeJointJacobians`` call on the
  same model: the floor a Python solver built on Pinocchio cannot beat.

Every figure is also printed as a ratio to that floor, measured in the same
run (the machine may be shared).  Times are CPU times of this process
(``time.process_time``; BLAS single-threaded) unless ``--clock wall``: on a
loaded machine the CPU time is what the code costs, the wall time what the
other processes leave.

Poses: theta1, theta2, theta4, theta5 uniform in [-45, 45] deg and l uniform
in [0.8, 1.4] m (the paper's workspace), seeded.

Targets on a 2-core machine: g at most 200 us per pose, g^-1 at most 100 us;
batched over poses, g at most 14 floors per pose and the observation Jacobian
at most 42 floors.

Each figure is the best of ``--repeat`` passes (the pass least disturbed by
other processes): single calls give the median and the mean over poses,
batches the batch time divided by the number of poses (a mean).

``--profile N`` also runs the stacked observation Jacobian under cProfile
and prints its N most expensive functions (internal time per pose): where the
time beyond the floor goes.

Usage: python scripts/bench_kinematics.py [--poses 500] [--repeat 3] [--wrist-rotation] [--json FILE] [--profile N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: small matrices, no spinning BLAS threads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pinocchio as pin

from mc_pin.paper.multicraft import L_RANGE, THETA_MAX, load_multicraft

TARGET_G_US = 200.0
TARGET_GINV_US = 100.0
TARGET_G_FLOORS = 14.0
TARGET_JACOBIAN_FLOORS = 42.0
CLOCK = time.process_time


def random_poses(count: int, wrist_rotation: bool, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    columns = [
        rng.uniform(-THETA_MAX, THETA_MAX, count),
        rng.uniform(-THETA_MAX, THETA_MAX, count),
        rng.uniform(*L_RANGE, count),
        rng.uniform(-THETA_MAX, THETA_MAX, count),
        rng.uniform(-THETA_MAX, THETA_MAX, count),
    ]
    if wrist_rotation:
        columns.append(rng.uniform(-np.pi, np.pi, count))
    return np.column_stack(columns)


def smooth_path(count: int, wrist_rotation: bool) -> np.ndarray:
    """A Lissajous path through the workspace: consecutive poses a few mrad / mm apart."""
    t = np.linspace(0.0, 2.0 * np.pi, count)
    amplitude = 0.9 * THETA_MAX
    middle, half = 0.5 * (L_RANGE[0] + L_RANGE[1]), 0.45 * (L_RANGE[1] - L_RANGE[0])
    columns = [
        amplitude * np.sin(t),
        amplitude * np.sin(2 * t + 0.3),
        middle + half * np.sin(3 * t),
        amplitude * np.sin(4 * t + 1.0),
        amplitude * np.cos(3 * t),
    ]
    if wrist_rotation:
        columns.append(0.9 * np.pi * np.sin(t))
    return np.column_stack(columns)


def per_call_us(function, inputs: np.ndarray, repeat: int) -> tuple[float, float]:
    """Median and mean over inputs of the time of one call (us); the best of ``repeat`` passes.

    The best pass is the one least disturbed by other processes on the machine.
    """
    medians, means = [], []
    for _ in range(repeat):
        times = []
        for row in inputs:
            start = CLOCK()
            function(row)
            times.append(CLOCK() - start)
        medians.append(statistics.median(times))
        means.append(statistics.fmean(times))
    return 1e6 * min(medians), 1e6 * min(means)


def per_pose_batch_us(function, inputs: np.ndarray, repeat: int) -> tuple[float, int]:
    """Batch time / poses (us), the best of ``repeat`` runs, and the number of failed poses."""
    times, failed = [], 0
    for _ in range(repeat):
        start = CLOCK()
        result = function(inputs, on_error="skip")
        times.append((CLOCK() - start) / len(inputs))
        failed = max(failed, len(result.errors))
    return 1e6 * min(times), failed


def floor_us(mech, repeat: int, number: int = 2000) -> dict[str, float]:
    model, data, q = mech.model, mech.model.createData(), mech.q_home
    results = {}
    for name, call in (
        ("forwardKinematics", lambda: pin.forwardKinematics(model, data, q)),
        ("computeJointJacobians", lambda: pin.computeJointJacobians(model, data, q)),
        (
            "forwardKinematics + computeJointJacobians",
            lambda: (pin.forwardKinematics(model, data, q), pin.computeJointJacobians(model, data, q)),
        ),
    ):
        best = []
        for _ in range(repeat):
            start = CLOCK()
            for _ in range(number):
                call()
            best.append((CLOCK() - start) / number)
        results[name] = 1e6 * min(best)
    return results


def batched_g_us(mech, actuators: np.ndarray, guesses, repeat: int, inverses=None) -> tuple[float, int]:
    """g over all poses at once (Solver.solutions_from_actuators): time / poses (us), the best of ``repeat``, failures."""
    times, failed = [], 0
    for _ in range(repeat):
        start = CLOCK()
        _, errors = mech.solver.solutions_from_actuators(actuators + mech.offsets, guesses, inverses=inverses)
        times.append((CLOCK() - start) / len(actuators))
        failed = max(failed, len(errors))
    return 1e6 * min(times), failed


def jacobian_solutions(mech, configurations: list) -> list:
    """The batched closure solutions at these configurations (what a fit's Jacobian reuses: their closure Jacobians and inverses)."""
    actuators = np.array([mech.actuator_values(q) for q in configurations])
    solutions, _ = mech.solver.solutions_from_actuators(actuators, configurations, keep_inverses=True)
    return solutions


def jacobian_us(mech, params, configurations: list, repeat: int) -> dict[str, float]:
    """Observation Jacobian (pinocchio method) per pose (us): single-pose Linearization and stacked, best of ``repeat``."""
    from mc_pin.derivatives import Linearization, stacked_jacobians

    delta = np.zeros(len(params))
    solutions = jacobian_solutions(mech, configurations)
    results = {}
    for name, call in (
        ("single-pose Linearization", lambda: [Linearization(mech, params, delta, s.q).pinocchio() for s in solutions]),
        ("stacked over poses", lambda: stacked_jacobians(mech, params, delta, solutions)),
    ):
        call()  # warm up (parameter caches)
        best = []
        for _ in range(repeat):
            start = CLOCK()
            call()
            best.append((CLOCK() - start) / len(solutions))
        results[name] = 1e6 * min(best)
    return results


def profile_jacobian(mech, params, configurations: list, top: int, passes: int = 5) -> list[dict]:
    """The ``top`` functions of the stacked Jacobian by internal time under cProfile, per pose (us), ``passes`` passes.

    Profiling slows every Python call, so the figures add up to more than the
    unprofiled time; their shares are what to read.
    """
    import cProfile
    import pstats

    from mc_pin.derivatives import stacked_jacobians

    delta = np.zeros(len(params))
    solutions = jacobian_solutions(mech, configurations)
    stacked_jacobians(mech, params, delta, solutions)  # warm up (parameter caches)
    profiler = cProfile.Profile()
    for _ in range(passes):
        profiler.runcall(stacked_jacobians, mech, params, delta, solutions)
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    poses = passes * len(solutions)
    rows = sorted(stats.items(), key=lambda item: -item[1][2])[:top]
    return [
        {"function": f"{os.path.basename(file)}:{line}({name})", "calls_per_pose": calls / poses, "us_per_pose": 1e6 * internal / poses}
        for (file, line, name), (_, calls, internal, _, _) in rows
    ]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=3, help="passes; the best is reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--wrist-rotation", action="store_true", help="n = 6 (theta6 actuated directly)")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu", help="CPU time of this process (default) or wall time")
    parser.add_argument("--profile", type=int, default=0, metavar="N", help="also print the N costliest functions of the stacked Jacobian")
    return parser.parse_args(argv)


def measure(args: argparse.Namespace) -> dict:
    """Every figure of the report (us per pose; batches as (time, failed poses))."""
    from mc_pin.parameters import ParameterSet

    mech = load_multicraft(wrist_rotation=args.wrist_rotation)
    poses = random_poses(args.poses, args.wrist_rotation, args.seed)
    path = smooth_path(args.poses, args.wrist_rotation)
    # Actuator values of every pose by single (cold) solves, so that g gets exactly these poses.
    actuators = np.array([mech.actuators_from_joints(row) for row in poses])
    path_actuators = np.array([mech.actuators_from_joints(row) for row in path])

    # Warm up (imports, caches).
    for row in poses[:20]:
        mech.actuators_from_joints(row)
    for row in actuators[:20]:
        mech.joints_from_actuators(row)

    figures = {
        "model": f"MultiCraft n={mech.n_arm} (nq={mech.model.nq}, {len(mech.closures)} closures)",
        "poses": args.poses,
        "g_inv_single_us": per_call_us(mech.actuators_from_joints, poses, args.repeat),
        "g_single_us": per_call_us(mech.joints_from_actuators, actuators, args.repeat),
        "g_inv_batch_random_us": per_pose_batch_us(mech.actuators_from_joints, poses, args.repeat),
        "g_batch_random_us": per_pose_batch_us(mech.joints_from_actuators, actuators, args.repeat),
        "g_inv_batch_path_us": per_pose_batch_us(mech.actuators_from_joints, path, args.repeat),
        "g_batch_path_us": per_pose_batch_us(mech.joints_from_actuators, path_actuators, args.repeat),
        "floor_us": floor_us(mech, args.repeat),
    }
    params = ParameterSet(mech)
    nearby = params.apply(np.full(len(params), 1e-6))  # the previous evaluation of a calibration
    warm = [nearby.configuration_from_actuators(row + nearby.offsets) for row in actuators]
    # What a calibration's evaluation starts from: the last evaluation's batched solutions, with their closure inverses.
    previous, _ = nearby.solver.solutions_from_actuators(actuators + nearby.offsets, warm, keep_inverses=True)
    inverses = [None if solution is None else solution.inverse for solution in previous]
    figures["g_batched_cold_us"] = batched_g_us(mech, actuators, None, args.repeat)
    figures["g_batched_warm_q_us"] = batched_g_us(mech, actuators, warm, args.repeat)
    figures["g_batched_warm_us"] = batched_g_us(mech, actuators, warm, args.repeat, inverses)
    figures["jacobian_us"] = jacobian_us(mech, params, warm[: min(len(warm), 200)], args.repeat)
    figures["parameters"] = len(params)
    if args.profile > 0:
        figures["jacobian_profile"] = profile_jacobian(mech, params, warm[: min(len(warm), 200)], args.profile)
    return figures


def report_line(label: str, value, target: float, floor: float, unit: str = "us") -> str:
    """One row: the figure, its ratio to the floor, the target (in us or in floors) and the verdict."""
    failed = ""
    if isinstance(value, tuple):  # a batch: (time, failed poses)
        value, count = value
        failed = f"  ({count} poses failed)" if count else ""
    bound = target if unit == "us" else target * floor
    verdict = "ok" if value <= bound else "MISSED"
    return f"  {label:38s} {value:8.1f} us {value / floor:6.1f} floors  target <= {target:5g} {unit:6s} {verdict}{failed}"


def print_report(figures: dict, args: argparse.Namespace) -> None:
    floor = figures["floor_us"]["forwardKinematics + computeJointJacobians"]
    print(figures["model"], f"- {args.poses} poses, {args.clock} time per pose (us), best of {args.repeat} passes")
    print("  single calls: median and mean over poses; batches (warm starts): batch time / poses")
    for label, value, target in (
        ("g^-1 single call (cold), median", figures["g_inv_single_us"][0], TARGET_GINV_US),
        ("g^-1 single call (cold), mean", figures["g_inv_single_us"][1], TARGET_GINV_US),
        ("g^-1 batch, random poses, mean", figures["g_inv_batch_random_us"], TARGET_GINV_US),
        ("g^-1 batch, smooth path, mean", figures["g_inv_batch_path_us"], TARGET_GINV_US),
        ("g single call (cold), median", figures["g_single_us"][0], TARGET_G_US),
        ("g single call (cold), mean", figures["g_single_us"][1], TARGET_G_US),
        ("g batch, random poses, mean", figures["g_batch_random_us"], TARGET_G_US),
        ("g batch, smooth path, mean", figures["g_batch_path_us"], TARGET_G_US),
    ):
        print(report_line(label, value, target, floor))
    print(f"batched over poses ({figures['parameters']} parameters for the Jacobian), per pose:")
    print(report_line("g, all poses at once, cold starts", figures["g_batched_cold_us"], TARGET_G_FLOORS, floor, "floors"))
    print(report_line("g, all poses at once, warm, q only", figures["g_batched_warm_q_us"], TARGET_G_FLOORS, floor, "floors"))
    print(report_line("g, all poses at once, warm starts", figures["g_batched_warm_us"], TARGET_G_FLOORS, floor, "floors"))
    for name, value in figures["jacobian_us"].items():
        print(report_line("observation Jacobian, " + name, value, TARGET_JACOBIAN_FLOORS, floor, "floors"))
    print("floor, one call on the same model (us):")
    for name, value in figures["floor_us"].items():
        print(f"  {name:44s} {value:8.2f}")
    if "jacobian_profile" in figures:
        print("stacked observation Jacobian under cProfile, internal time per pose (profiling inflates each call):")
        for row in figures["jacobian_profile"]:
            print(f"  {row['us_per_pose']:8.2f} us {row['calls_per_pose']:7.3f} calls  {row['function']}")


def write_json(figures: dict, path: str) -> None:
    """The figures as JSON, each (time, count) pair split into two keys."""
    out = dict(figures)
    for key in ("g_inv_single_us", "g_single_us"):
        out[key], out[key.replace("_us", "_mean_us")] = figures[key]
    batches = ("g_inv_batch_random_us", "g_batch_random_us", "g_inv_batch_path_us", "g_batch_path_us", "g_batched_cold_us")
    for key in batches + ("g_batched_warm_q_us", "g_batched_warm_us"):
        out[key], out[key.replace("_us", "_failed")] = figures[key]
    with open(path, "w", encoding="utf-8") as stream:
        json.dump(out, stream, indent=2)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    figures = measure(args)
    print_report(figures, args)
    if args.json:
        write_json(figures, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
