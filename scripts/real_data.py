"""Benchmark on real data (not a test): leave-one-out held-out error on a measured data set.

    python scripts/real_data.py ROBOT.urdf DATA.csv [--tool FRAME]

For every pose: calibrate with mc-pin's defaults on the others (registration,
level selection by 5-fold cross-validation inside the training poses), predict
the left-out pose from its readings.  Prints the held-out RMS and max, the
levels chosen, and the same for every level forced (base+tool, +offsets,
+geometry).
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from mc_pin.estimation import estimate
from mc_pin.measurements import read
from mc_pin.pipeline import parameters
from mc_pin.robots import load_robot


def held_out(mech, params, data, **options) -> tuple[np.ndarray, collections.Counter]:
    errors, chosen = [], collections.Counter()
    for k in range(len(data)):
        train = data.subset([i for i in range(len(data)) if i != k])
        result = estimate(mech, params, train, structural=None, **options)
        chosen[result.chosen_level or "forced"] += 1
        predicted = result.mechanism.tool_pose_from_readings(data.readings[k])
        errors.append(np.linalg.norm(predicted.translation - data.positions[k]))
    return np.array(errors), chosen


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("robot")
    parser.add_argument("data")
    parser.add_argument("--tool", default=None)
    args = parser.parse_args()
    mech = load_robot(args.robot, args.tool)
    params = parameters(mech)
    data = read(args.data, [j.name for j in mech.actuated], ignored=mech.unread_columns)
    rows = [("defaults (cross-validated level)", params, {})]
    groups = params.groups
    for name, keep in (("base+tool", ("base", "tool")), ("+offsets", ("base", "tool", "a_v")), ("+geometry", None)):
        chosen = params if keep is None else params.subset([k for k, g in enumerate(groups) if g in keep])
        rows.append((f"{name} forced", chosen, {"select": "all"}))
    print(f"{len(data)} poses, leave-one-out held-out position error")
    print("| model | held-out RMS mm | held-out max mm | levels chosen |")
    print("|---|---|---|---|")
    for name, chosen, options in rows:
        errors, levels = held_out(mech, chosen, data, **options)
        shown = ", ".join(f"{level} x{count}" for level, count in levels.items())
        print(f"| {name} | {1e3 * np.sqrt(np.mean(errors**2)):.3f} | {1e3 * errors.max():.3f} | {shown} |")


if __name__ == "__main__":
    main()
