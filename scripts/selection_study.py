"""Benchmark (not a test): which level-selection rule predicts best on data not used to tune it.

    python scripts/selection_study.py [--quick] [--per-robot N] [--first-seed S] [--json study.json] [--plot study.png]

Simulated campaigns on example-robot-data's arms (UR10, Panda, TIAGo, z1,
Kinova Jaco 2, xArm 7), each drawn at random from its seed:

- the actual robot: every joint placement and encoder offset perturbed by a
  Gaussian of SD 0, 0.05, 0.2 or 1 (mm and mrad alike; 0: only the unknown
  measurement frame and tool, the base+tool model is exact);
- error sources no geometric model contains: a gear error per revolute
  joint, A sin(n a + phi) (A up to 0 / 0.3 / 1 / 3 mrad, n = 1..3), and an
  elastic deflection c tau_g(q) under gravity (Pinocchio's
  computeGeneralizedGravity on the nominal model, c scaled to a largest
  deflection of 0 / 0.3 / 1 / 3 mrad over the training postures);
- measured by a tracker 0.42 m from the model's world in a random
  orientation: 4 markers of one rigid body, or one point 5 cm along the tool
  frame's z and 0, 5 or 20 mm off that axis (on most arms the flange axis);
  noise SD 0.1, 0.2 or 0.5 mm per coordinate; 25, 50 or 100 training
  postures drawn in the inner 70 % of every joint range;
- test postures: 30 fresh ones inside the training ranges and up to 30
  outside them (some joint beyond its inner 70 %), compared with the
  noise-free truth.

Each campaign is calibrated once with mc-pin's defaults (every level fitted
on all training poses and scored by leave-one-pose-out); each rule then picks
a level from the same scores, and its error on the test postures is divided
by the oracle's (the level best on those test postures).  Printed per rule:
mean and worst ratio inside and outside the training ranges, and how often
the rule picked the oracle.  Also listed: how often the default's level did
not converge or refused a test posture, and how often the re-identification
proposed parameters (their smallest |estimate| / SD, their largest
rotation) and the default took them.

The rules: the default (:func:`mc_pin.selection._choose`: each larger level
kept only if a one-sided Wilcoxon signed-rank test of the paired
leave-one-out squared errors says it is better, at SIGNIFICANCE) and the
same test at 2.5 % and 5 %; one standard error (the smallest level whose
mean leave-one-out squared error is within one SE of the lowest); the
lowest leave-one-out RMS; the same Wilcoxon chain on "extremes blocked"
held-out errors (per limited joint, the training poses beyond its 10 % and
90 % quantiles left out together, by the hat matrix: held-out postures at
the edges of the training ranges, the nearest the training data come to
extrapolation); always the full identifiable set; always base+tool.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from mc_pin.estimation import estimate
from mc_pin.exceptions import McPinError
from mc_pin.mocap import inner_ranges, observe, outside
from mc_pin.outputs import write_json
from mc_pin.pipeline import parameters
from mc_pin.problem import Problem
from mc_pin.robots import example_robot_data_dir, load_robot
from mc_pin.selection import SIGNIFICANCE, _choose, _squared
from mc_pin.simulation import TEST_CONDITION, parameter_errors, reachable_poses, workspace

#: Robot file (relative to example-robot-data's robots folder) and tool frame.
ROBOTS = {
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
    "tiago": ("tiago_description/robots/tiago.urdf", "arm_tool_link"),
    "z1": ("z1_description/urdf/z1.urdf", "link06"),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
}
#: 4 markers of one rigid body on the tool, in the tool frame (m).
BODY = np.array([[0.03, 0.0, 0.05], [0.0, 0.06, 0.04], [-0.05, -0.02, 0.06], [0.02, -0.05, 0.08]])
#: Fraction of each joint range left out at both ends for the training postures.
INNER = 0.15
TEST_POSES = 30


@dataclass(frozen=True)
class Campaign:
    """One simulated calibration campaign (lengths m, angles rad)."""

    robot: str
    seed: int
    poses: int
    noise: float
    geometry: float
    gear: float
    elastic: float
    markers: int
    lever: float


def campaigns(per_robot: int, quick: bool, first: int = 0) -> list[Campaign]:
    """``per_robot`` campaigns per robot (seeds ``first``, ``first`` + 1, ...), their settings drawn from the seed."""
    out = []
    for r, robot in enumerate(ROBOTS):
        for k in range(first, first + per_robot):
            seed = 1000 * r + k
            rng = np.random.default_rng(seed)
            out.append(
                Campaign(
                    robot,
                    seed,
                    int(rng.choice([25, 50] if quick else [25, 50, 100])),
                    float(rng.choice([1e-4, 2e-4, 5e-4])),
                    float(rng.choice([0.0, 5e-5, 2e-4, 1e-3])),
                    float(rng.choice([0.0, 3e-4, 1e-3, 3e-3])),
                    float(rng.choice([0.0, 3e-4, 1e-3, 3e-3])),
                    int(rng.choice([1, 4])),
                    float(rng.choice([0.0, 0.005, 0.02])),
                )
            )
    return out


class Actual:
    """The simulated robot: perturbed geometry plus the unmodelled gear and elastic errors, seen by a tracker."""

    def __init__(self, mech, params, campaign: Campaign, rng: np.random.Generator):
        self.mech = mech
        self.robot = params.apply(parameter_errors(params, rng, campaign.geometry, campaign.geometry, campaign.geometry, exact=("base", "tool")))
        self.robot.arm_limit_margin = 0.05
        self.revolute = np.array([j.unit == "rad" for j in mech.actuated])
        m = len(mech.actuated)
        self.gear = campaign.gear * rng.uniform(0.5, 1.0, m) * self.revolute
        self.harmonic = rng.integers(1, 4, m)
        self.phase = rng.uniform(0.0, 2.0 * np.pi, m)
        self.compliance = 0.0
        self.elastic = campaign.elastic
        axis = rng.normal(size=3)
        rotation = pin.exp3(rng.uniform(0.0, np.pi) * axis / np.linalg.norm(axis))
        direction = rng.normal(size=3)
        self.frame = pin.SE3(rotation, 0.42 * direction / np.linalg.norm(direction))
        self.body = BODY if campaign.markers > 1 else np.array([[campaign.lever, 0.0, 0.05]])
        self.noise = campaign.noise

    def _torques(self, readings: np.ndarray) -> np.ndarray:
        """Gravity torques at the actuated joints of the nominal robot (N m), per pose."""
        model, data = self.mech.model, self.mech.model.createData()
        configurations = self.mech.configurations_from_readings(readings, [f"pose {k}" for k in range(len(readings))])
        index = [j.idx_v for j in self.mech.actuated]
        return np.array([pin.computeGeneralizedGravity(model, data, q)[index] for q in configurations]) * self.revolute

    def calibrate_compliance(self, readings: np.ndarray) -> None:
        """Scale the compliance so that the largest deflection over ``readings`` is ``elastic`` (rad)."""
        largest = np.abs(self._torques(readings)).max()
        self.compliance = self.elastic / largest if largest > 0 else 0.0

    def turned(self, readings: np.ndarray) -> np.ndarray:
        """What the joints really turn to at ``readings``: the gear and elastic errors added."""
        gear = self.gear * np.sin(self.harmonic * (readings + self.mech.offsets) + self.phase)
        elastic = self.compliance * self._torques(readings) if self.compliance else 0.0
        return readings + gear + elastic

    def measure(self, readings: np.ndarray, rng: np.random.Generator, noise: bool = True, prefix: str = "p"):
        data = observe(self.robot, self.turned(readings), self.frame, self.body, self.noise if noise else 0.0, rng, prefix=prefix)
        data.readings = readings
        return data


def draw(mech, ranges, count: int, rng: np.random.Generator) -> np.ndarray:
    """Encoder readings of ``count`` well-conditioned postures within ``ranges`` (None: the joint limits)."""
    return reachable_poses(mech, workspace(mech, ranges, margin=0.05), rng, count, TEST_CONDITION)[1] - mech.offsets


def run(campaign: Campaign, mech, params) -> dict:
    """Calibrate one campaign; per level its leave-one-out errors and its test RMS inside and outside the training ranges."""
    rng = np.random.default_rng(campaign.seed + 7)
    actual = Actual(mech, params, campaign, rng)
    training = inner_ranges(mech, INNER)
    readings = draw(mech, training, campaign.poses, rng)
    actual.calibrate_compliance(readings)
    train = actual.measure(readings, rng)
    inside = draw(mech, training, TEST_POSES, rng)
    wide = draw(mech, None, 10 * TEST_POSES, rng)
    beyond = wide[outside(wide, training, [j.name for j in mech.actuated])][:TEST_POSES]
    truths = {"inside": (inside, actual.measure(inside, rng, noise=False).positions)}
    if len(beyond):
        truths["outside"] = (beyond, actual.measure(beyond, rng, noise=False).positions)
    result = estimate(mech, params, train)
    problem = Problem(mech, params, train, result.noise)
    blocks = extreme_blocks(mech, readings)
    levels = []
    for level in result.levels:
        fit = level.fit
        row = {
            "name": level.name,
            "count": len(level.validation.parameters),
            "converged": bool(fit.converged),
            "loo_squared": _squared(level).tolist(),
            "loo_rms": level.validation.rms,
            "blocked_squared": blocked_squared(problem, fit, blocks).tolist(),
        }
        for where, (test, truth) in truths.items():
            errors = _test_errors(fit.mechanism, test, truth)
            row[where] = float(np.sqrt(np.mean(errors[np.isfinite(errors)] ** 2)))
            row[f"{where}_unreached"] = int(np.count_nonzero(~np.isfinite(errors)))
        levels.append(row)
    added = _added(result, mech, params, train)
    return {"campaign": asdict(campaign), "levels": levels, "default": result.chosen_level, "reidentified": added}


def extreme_blocks(mech, readings: np.ndarray, fraction: float = 0.1) -> list[np.ndarray]:
    """Per limited joint, the training poses below its ``fraction`` quantile and those above its 1 - ``fraction`` one."""
    blocks = []
    for column, joint in enumerate(mech.actuated):
        if joint.has_range:
            low, high = np.quantile(readings[:, column], [fraction, 1.0 - fraction])
            blocks += [np.flatnonzero(readings[:, column] <= low), np.flatnonzero(readings[:, column] >= high)]
    return [b for b in blocks if b.size]


def blocked_squared(problem, fit, blocks: list[np.ndarray]) -> np.ndarray:
    """Per block, the mean squared position error (m^2) of its poses predicted by the fit without them (hat matrix); inf if unidentified."""
    residuals = problem.evaluate(fit.params, fit.vector)
    u, singular, _ = np.linalg.svd(residuals.jacobian, full_matrices=False)
    basis = u[:, singular > singular[0] * 1e-10]
    rows, sd = problem.rows, problem.row_sd
    position = ~problem.rotation_rows()[:rows]
    out = []
    for block in blocks:
        index = (block[:, None] * rows + np.arange(rows)).reshape(-1)
        spared = np.eye(index.size) - basis[index] @ basis[index].T
        if np.linalg.cond(spared) > 1e10:
            out.append(np.inf)
            continue
        error = (np.linalg.solve(spared, residuals.weighted[index]) * sd[index]).reshape(len(block), rows)[:, position]
        out.append(float(np.mean(np.sum(error.reshape(len(block), -1, 3) ** 2, axis=2))))
    return np.array(out)


def _test_errors(calibrated, readings: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Position error (m) of the calibrated model at each test posture; inf where it refuses the reading."""
    calibrated.arm_limit_margin = 0.05  # a fitted offset may move a joint a little past its limit
    try:
        predicted = np.array([p.translation for p in calibrated.tool_pose_from_readings(readings)])
    except McPinError:
        if len(readings) == 1:
            return np.array([np.inf])
        half = len(readings) // 2
        return np.concatenate([_test_errors(calibrated, readings[:half], truth[:half]), _test_errors(calibrated, readings[half:], truth[half:])])
    return np.linalg.norm(predicted - truth, axis=1)


def _added(result, mech, params, train) -> dict | None:
    """What the re-identification added over +geometry: the names, and the largest |estimate| / SD and |rotation| (rad)."""
    from mc_pin.estimation import _covariance

    by_name = {level.name: level for level in result.levels}
    if "+re-identified" not in by_name or "+geometry" not in by_name:
        return None
    more, base = by_name["+re-identified"].fit, set(by_name["+geometry"].fit.params.names)
    residuals = Problem(mech, params, train, result.noise).evaluate(more.params, more.vector)
    sd = np.sqrt(np.clip(np.diag(_covariance(residuals.jacobian, residuals.weighted)), 0.0, None))[: len(more.params)]
    new = [k for k, name in enumerate(more.params.names) if name not in base]
    rotations = [abs(more.values[k]) for k in new if more.params.parameters[k].unit == "rad"]
    return {
        "names": [more.params.names[k] for k in new],
        "smallest_z": float(min(abs(more.values[k]) / sd[k] for k in new)),
        "largest_rotation": max(rotations, default=0.0),
    }


# ----------------------------------------------------------------------------- rules


def _eligible(levels: list[dict]) -> list[bool]:
    return [row["converged"] or row["name"] != "+re-identified" for row in levels]


def _as_levels(levels: list[dict]):
    """The campaign's levels as the selection's Level objects (one fold per pose)."""
    from mc_pin.selection import CrossValidation, Fold, Level

    out = []
    for row in levels:
        errors = np.sqrt(np.array(row["loo_squared"]))
        folds = [Fold(k, [str(k)], np.array([e]), None) for k, e in enumerate(errors)]
        out.append(Level(row["name"], CrossValidation([""] * row["count"], folds, 0.0)))
    return out


def wilcoxon(significance: float):
    def rule(levels: list[dict]) -> int:
        return _choose(_as_levels(levels), _eligible(levels), significance)

    return rule


def blocked(significance: float):
    """The Wilcoxon chain on the joint-extreme blocks' held-out errors instead of single poses."""

    def rule(levels: list[dict]) -> int:
        renamed = [dict(row, loo_squared=row["blocked_squared"]) for row in levels]
        return _choose(_as_levels(renamed), _eligible(levels), significance)

    return rule


def one_se(levels: list[dict]) -> int:
    """The smallest level whose mean held-out squared error is within one standard error of the lowest."""
    squared = [np.array(row["loo_squared"]) for row in levels]
    mean = np.array([s.mean() if ok and np.all(np.isfinite(s)) else np.inf for s, ok in zip(squared, _eligible(levels))])
    best = int(np.argmin(mean))
    bound = mean[best] + squared[best].std(ddof=1) / np.sqrt(squared[best].size)
    return int(np.flatnonzero(mean <= bound)[0])


def lowest(levels: list[dict]) -> int:
    """The level of lowest leave-one-out RMS (ties to the smaller)."""
    rms = [row["loo_rms"] if ok and np.isfinite(row["loo_rms"]) else np.inf for row, ok in zip(levels, _eligible(levels))]
    return int(np.argmin(rms))


def named(name: str, fallback: int):
    def rule(levels: list[dict]) -> int:
        names = [row["name"] for row in levels]
        return names.index(name) if name in names else (fallback if fallback >= 0 else len(levels) + fallback)

    return rule


RULES = {
    f"Wilcoxon {100 * SIGNIFICANCE:g} % (default)": wilcoxon(SIGNIFICANCE),
    "Wilcoxon 2.5 %": wilcoxon(0.025),
    "Wilcoxon 5 %": wilcoxon(0.05),
    "one standard error": one_se,
    "extremes blocked, Wilcoxon 1 %": blocked(0.01),
    "extremes blocked, Wilcoxon 5 %": blocked(0.05),
    "lowest leave-one-out": lowest,
    "always +geometry (full identifiable set)": named("+geometry", -1),
    "always base+tool": named("base+tool", 0),
}


def summarise(results: list[dict]) -> None:
    """Per rule: mean and worst test-RMS ratio to the oracle, inside and outside the training ranges."""
    print(f"{len(results)} campaigns; test RMS / oracle's (the level best on those test postures)")
    print("| rule | inside mean | inside worst | outside mean | outside worst | oracle picked (outside) |")
    print("|---|---|---|---|---|---|")
    for name, rule in RULES.items():
        inside, beyond = ratios(results, rule, "inside"), ratios(results, rule, "outside")
        hits = int(np.count_nonzero(beyond == 1.0))
        print(
            f"| {name} | {inside.mean():.3f} | {inside.max():.3f} | {beyond.mean():.3f} | {beyond.max():.3f} | "
            f"{hits}/{beyond.size} |"
        )
    default = RULES[next(iter(RULES))]
    chosen = [r["levels"][default(r["levels"])] for r in results]
    stalled = sum(not row["converged"] for row in chosen)
    refusing = sum(row["inside_unreached"] + row.get("outside_unreached", 0) > 0 for row in chosen)
    print(f"\nthe default's level: not converged in {stalled} campaigns, refused some test postures in {refusing}")
    offered = [r for r in results if r["reidentified"]]
    taken = [r for r, row in zip(results, chosen) if r["reidentified"] and row["name"] == "+re-identified"]
    print(f"re-identification proposed parameters in {len(offered)} campaigns, the default took them in {len(taken)}", end="")
    if offered:
        smallest = min(r["reidentified"]["smallest_z"] for r in offered)
        largest = max(r["reidentified"]["largest_rotation"] for r in offered)
        print(f" (smallest |estimate| / SD {smallest:.2g}, largest added rotation {1e3 * largest:.3g} mrad)", end="")
    print()


def ratios(results: list[dict], rule, where: str) -> np.ndarray:
    """Per campaign with test postures ``where``, the rule's test RMS over the oracle's."""
    out = []
    for result in results:
        levels = result["levels"]
        if where in levels[0]:
            out.append(levels[rule(levels)][where] / min(row[where] for row in levels))
    return np.array(out)


def plot(results: list[dict], path: str):
    """Box plot per rule of the test RMS / oracle's outside the training ranges (log scale)."""
    from mc_pin.plots import _figure, _save

    fig, ax = _figure(8.0, 4.5)
    names = list(RULES)
    ax.boxplot([ratios(results, RULES[name], "outside") for name in names], orientation="horizontal", whis=(0, 100))
    ax.set_yticks(range(1, len(names) + 1), names)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("test RMS outside the training ranges / the best level's")
    ax.set_title(f"{len(results)} simulated campaigns (box: quartiles, whiskers: min and max)")
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 campaigns per robot, at most 50 poses (a few minutes)")
    parser.add_argument("--per-robot", type=int, default=None, help="campaigns per robot (default 10, 2 with --quick)")
    parser.add_argument("--first-seed", type=int, default=0, help="campaign seeds start here (another set of campaigns)")
    parser.add_argument("--robots", nargs="*", default=list(ROBOTS), choices=list(ROBOTS))
    parser.add_argument("--json", default=None, help="write every campaign's levels and errors here")
    parser.add_argument("--plot", default=None, help="PNG/PDF/SVG: each rule's test RMS / oracle's outside the training ranges")
    args = parser.parse_args()
    per_robot = args.per_robot or (2 if args.quick else 10)
    results, refused, started = [], [], time.monotonic()
    mechanisms = {}
    todo = [c for c in campaigns(per_robot, args.quick, args.first_seed) if c.robot in args.robots]
    for k, campaign in enumerate(todo):
        if campaign.robot not in mechanisms:
            relative, tool = ROBOTS[campaign.robot]
            mech = load_robot(example_robot_data_dir() / relative, tool)
            mechanisms[campaign.robot] = (mech, parameters(mech))
        try:
            results.append(run(campaign, *mechanisms[campaign.robot]))
        except McPinError as error:  # a campaign the defaults refuse counts, and is named
            refused.append(f"{campaign.robot} seed {campaign.seed}: {error}")
            print(f"[{k + 1}/{len(todo)}] {refused[-1]}", file=sys.stderr, flush=True)
            continue
        elapsed = time.monotonic() - started
        line = f"[{k + 1}/{len(todo)}] {campaign.robot} seed {campaign.seed}: default {results[-1]['default']} ({elapsed:.0f} s)"
        print(line, file=sys.stderr, flush=True)
    if args.json:
        write_json(args.json, results)
    summarise(results)
    if args.plot:
        print(f"wrote {plot(results, args.plot)}")
    for line in refused:
        print(f"refused by the defaults: {line}")


if __name__ == "__main__":
    main()
