"""Benchmark on real data (not a test): leave-one-out held-out error on a measured data set.

    python scripts/real_data.py ROBOT.urdf DATA.csv [--tool FRAME]
    python scripts/real_data.py --mobile [--seed N] [--poses 79] [--held 20] [--noise 5e-4]

For every pose: calibrate with mc-pin's defaults on the others (registration,
level selection by leave-one-out inside the training poses), predict the
left-out pose from its readings.  Prints the held-out RMS and max, the levels
chosen, and the same for every level forced (base+tool, +offsets, +geometry).

``--mobile``: a simulated stand-in of a mobile manipulator measured by motion
capture (example-robot-data's TIAGo, every placement and offset perturbed,
the measurement frame 0.42 m / 90 deg away, 4 markers of one rigid body,
training postures in the inner 70 % of every joint range, held-out postures
outside it).  Compares the defaults with the full identifiable set (what
FIGAROH fits) on the held-out postures, and shows the largest joint rotation
estimate with its SD (an over-fitted set re-identifies a weak rotation far
beyond manufacturing errors).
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


def mobile(seed: int, count: int, held: int, noise: float, unmodelled: float) -> None:
    """The simulated mobile manipulator: defaults against the full set on postures outside the training ranges."""
    import pinocchio as pin

    from mc_pin.mocap import inner_ranges, observe, outside
    from mc_pin.robots import example_robot_data_dir
    from mc_pin.simulation import TEST_CONDITION, parameter_errors, reachable_poses, workspace

    mech = load_robot(example_robot_data_dir() / "tiago_description" / "robots" / "tiago.urdf", "arm_tool_link")
    params = parameters(mech)
    rng = np.random.default_rng(seed)
    actual = params.apply(parameter_errors(params, rng, 1e-3, 1e-3, 1e-3, exact=("base", "tool")))
    actual.arm_limit_margin = 0.05
    frame = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, np.pi / 2), np.array([0.42, 0.0, 0.0]))
    body = np.array([[0.03, 0.0, 0.05], [0.0, 0.06, 0.04], [-0.05, -0.02, 0.06], [0.02, -0.05, 0.08]])
    training = inner_ranges(mech, 0.15)

    def readings(ranges, size):
        return reachable_poses(mech, workspace(mech, ranges, margin=0.05), rng, size, TEST_CONDITION)[1] - mech.offsets

    phases = rng.uniform(0.0, 2.0 * np.pi, len(mech.actuated))
    revolute = np.array([j.unit == "rad" for j in mech.actuated])

    def measured(values, prefix):
        """What motion capture sees; the robot turns each revolute joint by a gear error unmodelled * sin(a + phase)."""
        turned = values + revolute * unmodelled * np.sin(values + phases)
        data = observe(actual, turned, frame, body, noise, rng, prefix=prefix)
        data.readings = values
        return data

    train = measured(readings(training, count), "p")
    wide = readings(None, 8 * held)
    test = measured(wide[outside(wide, training, [j.name for j in mech.actuated])][:held], "h")
    print(
        f"{len(train)} training postures, {len(test)} held-out postures outside the training ranges, noise {1e3 * noise:g} mm, "
        f"unmodelled gear error {1e3 * unmodelled:g} mrad"
    )
    print("| model | level | parameters | held-out RMS mm | held-out max mm | largest joint rotation estimate mrad |")
    print("|---|---|---|---|---|---|")
    for name, options in (("defaults", {}), ("full identifiable set", {"select": "all"})):
        result = estimate(mech, params, train, **options)
        predicted = np.array([p.translation for p in result.mechanism.tool_pose_from_readings(test.readings)])
        errors = np.linalg.norm(predicted - test.positions, axis=1)
        rotations = [k for k, p in enumerate(result.params.parameters) if p.unit == "rad" and p.group not in ("base", "tool")]
        k = max(rotations, key=lambda i: abs(result.values[i]))
        largest = f"{result.params.names[k]} {1e3 * result.values[k]:+.3g} +- {1e3 * result.sd[k]:.2g}"
        print(f"| {name} | {result.chosen_level or 'forced'} | {len(result.params)} | {1e3 * np.sqrt(np.mean(errors**2)):.3f} | "
              f"{1e3 * errors.max():.3f} | {largest} |")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("robot", nargs="?")
    parser.add_argument("data", nargs="?")
    parser.add_argument("--tool", default=None)
    parser.add_argument("--mobile", action="store_true", help="the simulated mobile manipulator instead of a data set")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--poses", type=int, default=79)
    parser.add_argument("--held", type=int, default=20)
    parser.add_argument("--noise", type=float, default=5e-4)
    parser.add_argument("--unmodelled", type=float, default=1e-3, help="--mobile: amplitude of an unmodelled gear error (rad)")
    args = parser.parse_args()
    if args.mobile:
        mobile(args.seed, args.poses, args.held, args.noise, args.unmodelled)
        return
    if args.robot is None or args.data is None:
        parser.error("give ROBOT and DATA, or --mobile")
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
