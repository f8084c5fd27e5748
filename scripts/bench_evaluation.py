#!/usr/bin/env python
"""Benchmark of one fit evaluation on MultiCraft: what each step of a calibration costs.

For each pose count K (default 35 and 2240) this simulates a MultiCraft data
set (every closable parameter perturbed at the manufacturing tolerances,
0.1 mm / 0.01 deg noise, full poses; not timed), then evaluates the
calibration problem (``mc_pin.problem.Problem.evaluate``: the parameter
errors applied to the model, g at every pose, the tool-pose residuals and,
with the Jacobian, the observation Jacobian of every parameter) along a path
a fit takes: from the nominal towards the true errors, each point halving the
distance left (the steps of a converging fit), ``--points`` points.  The
first point's solves start from the nominal's configurations; the later ones
are what a fit's evaluations cost.

Prints, per K, the CPU time of one evaluation with and without the Jacobian
(the median and the best over the path's points after the first) and the
same per pose as a ratio to Pinocchio's floor measured in the same run (one
``forwardKinematics`` + ``computeJointJacobians`` on MultiCraft).  CPU time
of this process (``time.process_time``; BLAS single-threaded): the machine
may be shared.

Usage: python scripts/bench_evaluation.py [--poses 35,2240] [--points 8] [--seed 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: small matrices, no spinning BLAS threads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from bench_calibrate import floor_us  # noqa: E402  (the same floor: MultiCraft's forwardKinematics + computeJointJacobians)

from mc_pin.derivatives import closable  # noqa: E402
from mc_pin.paper.multicraft import load_multicraft, paper_workspace  # noqa: E402
from mc_pin.parameters import ParameterSet  # noqa: E402
from mc_pin.problem import Problem  # noqa: E402
from mc_pin.simulation import parameter_errors, simulate  # noqa: E402


def evaluation_ms(mech, params: ParameterSet, count: int, points: int, seed: int) -> dict[str, tuple[float, float]]:
    """(median, best) CPU ms of one evaluation with and without the Jacobian along a converging fit's path."""
    rng = np.random.default_rng(seed)
    errors = parameter_errors(params, rng)
    data = simulate(mech, params.apply(errors), paper_workspace(mech), count, rng, 1e-4, np.deg2rad(0.01))
    measurements = data.measurements([j.name for j in mech.actuated], False)
    out = {}
    for label, jacobian in (("with Jacobian", True), ("residual only", False)):
        problem = Problem(mech, params, measurements)
        problem.starts()  # the nominal's configurations, solved from home once (the fit's set-up)
        times = []
        for point in range(points):
            vector = np.zeros(len(params) + problem.extra)
            vector[: len(params)] = (1.0 - 0.5**point) * errors + 1e-9 * point  # never zero errors after the first
            start = time.process_time()
            problem.evaluate(params, vector, jacobian=jacobian)
            times.append(time.process_time() - start)
        later = times[1:]
        out[label] = (1e3 * statistics.median(later), 1e3 * min(later))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", default="35,2240", help="comma-separated pose counts")
    parser.add_argument("--points", type=int, default=8, help="evaluations along the path (the first not counted)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if args.points < 2:
        parser.error("--points must be at least 2")
    counts = [int(k) for k in args.poses.split(",") if k]
    mech = load_multicraft()
    params = closable(ParameterSet(mech))[0]
    floor = floor_us()
    print(f"MultiCraft, {len(params)} parameters, full poses; Pinocchio floor {floor:.2f} us (CPU, this run)")
    print("| K | evaluation | median ms | best ms | median floors per pose |")
    print("|---|---|---|---|---|")
    for count in counts:
        for label, (median, best) in evaluation_ms(mech, params, count, args.points, args.seed).items():
            print(f"| {count} | {label} | {median:.2f} | {best:.2f} | {1e3 * median / (count * floor):.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
