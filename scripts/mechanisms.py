"""Every bundled mechanism through the same pipeline: Jacobian cross-check and noise-free calibration.

For MultiCraft (n = 5 and 6), the 5-bar, the hexapod, the Tricept and the
UR5, UR10 and Panda: the four Jacobian methods against ``pinocchio`` (max
relative difference over 5 poses), then a noise-free simulated calibration
(all identifiable parameters, ``lm``, 35 full poses) and the section 5.2 test
on 20 fresh well-conditioned poses.  The 5-bar, a planar linkage, keeps its
base and tool exact (a planar robot cannot compensate out-of-plane errors) and
draws poses in a box around its home pose (its joints have no limits).

    python scripts/mechanisms.py
"""

from __future__ import annotations

import numpy as np

from mc_pin.derivatives import METHODS, observation_jacobian
from mc_pin.exceptions import NotIndependentError
from mc_pin.pipeline import parameters, round_trip
from mc_pin.robots import load_robot
from mc_pin.simulation import reachable_poses, workspace

CASES = (
    ("multicraft", None, None, ()),
    ("multicraft6", None, None, ()),
    ("tests/models/5bar_linkage", "effector", {"mot2": (-0.2, 0.3), "free2": (0.0, 0.4)}, ("base", "tool")),
    ("hexapod", None, None, ()),
    ("tricept", None, None, ()),
    ("ur5", None, None, ()),
    ("ur10", None, None, ()),
    ("panda", None, None, ()),
)


def main() -> None:
    print("| model | parameters | identified | paper | autodiff | finite_diff | before mm | after mm | reduction % | calibrate s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for model, tool, ranges, exact in CASES:
        mech = load_robot(model, tool)
        params = parameters(mech)
        rng = np.random.default_rng(5)
        _, readings = reachable_poses(mech, workspace(mech, ranges), rng, 5)
        reference = observation_jacobian(mech, params, readings)
        scale = np.abs(reference).max()
        diffs = []
        for method in METHODS[:1] + METHODS[2:]:
            try:
                diffs.append(f"{np.abs(observation_jacobian(mech, params, readings, method) - reference).max() / scale:.1e}")
            except NotIndependentError:
                diffs.append("n/a")
        result = round_trip(mech, rng, params=params, exact=exact, ranges=ranges)
        check = result.summary()
        print(
            f"| {model} | {len(params)} | {check['identified']} | {' | '.join(diffs)} | "
            f"{1e3 * check['mean_error_before_m']:.4f} | {1e3 * check['mean_error_after_m']:.7f} | "
            f"{check['reduction_percent']:.4f} | {result.seconds['calibrate']:.2f} |"
        )


if __name__ == "__main__":
    main()
