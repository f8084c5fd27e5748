"""The paper's section 5 on MultiCraft (n = 5), reproduced and then beaten side by side.

For each seed: an actual robot (every parameter perturbed, lengths SD 0.1 mm,
angles SD 0.1 deg, offsets SD 0.1 mm; base and tool exact, as in the paper),
20 test poses (theta uniform in [-45, 45] deg, l in [0.8, 1.4] m), and for each
of the three noise rows of Table II a simulated calibration data set:

1. no noise, K = 35 full poses;
2. SD 0.1 mm and 0.01 deg (our assumption: Table II is missing), K = 35;
3. SD 0.1 mm, positions only, K = 70.

Two modes on the same data and the same test poses:

- ``paper``: the paper's 30 parameters (5 encoder offsets, the 10 critical a_f
  from the sensitivity step, the 15 j_f), the angle-based reduction of section
  5.1, the one-shot ``linear`` estimate;
- ``mc-pin``: every parameter, the automatic identifiable subset, ``lm``.

A fourth comparison (``planned``): row 3 with K poses planned by
:mod:`mc_pin.planning` against the K random ones of the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..derivatives import observation_jacobian
from ..estimation import Problem, estimate
from ..export import to_urdf
from ..identification import reduce_by_angles
from ..parameters import ParameterSet
from ..pipeline import RoundResult, draw_truth, round_trip
from ..sensitivity import sensitivity
from ..validation import Validation, validate
from .multicraft import load_multicraft, paper_parameters, paper_ranges, paper_workspace

#: Rows of Table II: (position SD m, rotation SD rad, poses, position only).
ROWS = (
    (0.0, 0.0, 35, False),
    (1e-4, float(np.deg2rad(0.01)), 35, False),
    (1e-4, 0.0, 70, True),
)
TEST_POSES = 20
#: The paper's reduction: columns closer than this (deg) are near-dependent.
PAPER_MIN_ANGLE = 4.0


@dataclass(frozen=True)
class PaperSet:
    """The paper's 30 parameters: a_v offsets, the 10 critical a_f, the 15 j_f (priority order)."""

    names: list[str]
    critical_a_f: list[str]


def paper_set(seed: int = 0, poses: int = 50) -> PaperSet:
    """The paper's parameter choice, with the sensitivity step (Kugiumtzis) run on our model.

    Leg parameters whose column is identical to an encoder offset (a leg's
    own prismatic placement along the leg) are the offset itself, already in
    a_v, so they are not counted among the critical a_f.
    """
    mech = load_multicraft()
    groups = paper_parameters(mech)
    ranking = sensitivity(ParameterSet(mech), poses, seed, paper_ranges(mech))
    duplicates = {name.replace(".offset", ".z") for name in groups["a_v"].names}
    critical = [n for n in ranking.top(len(ranking.names), "a_f") if n not in duplicates][:10]
    return PaperSet(groups["a_v"].names + critical + groups["j_f"].names, critical)


def planned_poses(candidates: int = 300, seed: int = 12345, progress=None) -> np.ndarray:
    """Row 3's planned pose set: K arm poses of the calibration distribution chosen on O1 (position only).

    ``progress``, when given, is called with the number of poses chosen.
    """
    from ..planning import plan

    nominal = load_multicraft()
    space, rng = paper_workspace(nominal), np.random.default_rng(seed)
    return plan(ParameterSet(nominal), space, ROWS[2][2], candidates, "O1", rng, True, progress=progress).draws


def run_seed(seed: int, paper: PaperSet, rows=ROWS, planned_poses: np.ndarray | None = None, keep: bool = False) -> dict:
    """All rows and modes for one seed: one actual robot and one test set, a data set per row.

    Returns ``{"rows": [...], "details": {...}}``; details (per-pose errors,
    singular values, one calibrated mechanism) only when ``keep``.
    """
    nominal = load_multicraft()
    everything = ParameterSet(nominal)
    rng = np.random.default_rng(seed)
    truth = draw_truth(everything, rng, exact=("base", "tool"))
    test = paper_workspace(nominal, calibration=False).sample(rng, TEST_POSES)
    calibration = paper_workspace(nominal)
    paper_params = ParameterSet.from_names(nominal, paper.names)
    results, details = [], {}
    for index, (noise_pos, noise_rot, poses, position_only) in enumerate(rows):
        base = {"noise_pos_m": noise_pos, "noise_rot_rad": noise_rot, "poses": poses, "position_only": position_only, "seed": seed}
        noise = {"noise_pos": noise_pos, "noise_rot": noise_rot, "position_only": position_only}
        # mc-pin mode: all parameters, automatic identifiable set, lm (the protocol's poses are rich: no level selection)
        ours = round_trip(nominal, rng, params=everything, truth=truth, space=calibration, poses=poses, program=test, **noise, **OURS)
        paper_row, paper_detail = _paper_mode(nominal, paper_params, ours, test)
        results.append({**base, **paper_row})
        predicted = float(np.sqrt(np.mean(ours.estimate.predicted_position_sd(_readings(nominal, test)) ** 2)))
        results.append({**base, "mode": "mc-pin", **_table_row(ours.validation, len(ours.estimate.params)), "predicted_rms_m": predicted})
        if keep:
            details[index] = {**paper_detail, **_our_detail(ours)}
        if position_only and planned_poses is not None:
            planned = round_trip(
                nominal, rng, params=everything, truth=truth, space=calibration, poses=len(planned_poses), draws=planned_poses,
                program=test, **noise, **OURS,
            )
            for label, fitted in (("planned", planned), ("random", ours)):
                results.append({**base, **_planning_row(label, fitted)})
    return {"rows": results, "details": details}


#: mc-pin mode's estimate options.
OURS: dict[str, Any] = {"method": "lm", "structural": None, "select": "all"}


def _paper_mode(nominal, paper_params: ParameterSet, ours: RoundResult, test: np.ndarray) -> tuple[dict, dict]:
    """The paper's 30 parameters on the round's data: angle reduction, one-shot pseudo-inverse; (table row, details)."""
    data, poses = ours.data, len(ours.data)
    weighted = Problem(nominal, paper_params, data).evaluate(paper_params, np.zeros(len(paper_params))).jacobian
    assert weighted is not None
    reduction = reduce_by_angles(weighted, paper_params.names, poses, PAPER_MIN_ANGLE)
    raw = observation_jacobian(nominal, paper_params, data.readings)[_rows(poses, data.position_only)]
    paper_estimate = estimate(nominal, paper_params, data, "linear", identification=reduction, structural=None)
    check = validate(nominal, paper_estimate.mechanism, ours.truth.actual, test)
    row = {
        "mode": "paper",
        **_table_row(check, len(reduction.kept)),
        "dropped": list(reduction.dropped),
        "pinv_norm_before": _pinv_norm(raw),
        "pinv_norm_after": _pinv_norm(raw[:, reduction.kept]),
    }
    detail = {"paper_errors": (check.before, check.after), "paper_singular_values": (reduction.singular_values_all, reduction.singular_values)}
    return row, detail


def _our_detail(ours: RoundResult) -> dict:
    fitted = ours.estimate
    return {
        "mcpin_errors": (ours.validation.before, ours.validation.after),
        "mcpin_singular_values": (fitted.identification.singular_values_all, fitted.identification.singular_values),
        "calibrated_urdf": to_urdf(fitted.mechanism),
        "report": fitted.report(),
    }


def _planning_row(label: str, fitted: RoundResult) -> dict:
    observability = fitted.estimate.identification.observability
    return {
        "poses": len(fitted.data),
        "mode": f"mc-pin {label} poses",
        **_table_row(fitted.validation, len(fitted.estimate.params)),
        "O1": observability["O1"],
        "O3": observability["O3"],
    }


def _rows(poses: int, position_only: bool) -> np.ndarray:
    rows = np.arange(6 * poses).reshape(poses, 6)
    return (rows[:, :3] if position_only else rows).reshape(-1)


def _pinv_norm(matrix: np.ndarray) -> float:
    """Largest singular value of the pseudo-inverse (SI units): 1 / s_min."""
    s = np.linalg.svd(matrix, compute_uv=False)
    return float(1.0 / s[-1]) if s[-1] > 0 else float("inf")


def _readings(nominal, program: np.ndarray) -> np.ndarray:
    return nominal.actuators_from_joints(program).values - nominal.offsets


def _table_row(check: Validation, identified: int) -> dict:
    summary = check.summary()
    return {
        "av_before_m": summary["mean_error_before_m"],
        "max_before_m": summary["max_error_before_m"],
        "av_after_m": summary["mean_error_after_m"],
        "max_after_m": summary["max_error_after_m"],
        "reduction_percent": summary["reduction_percent"],
        "identified": identified,
    }


def aggregate(rows: list[dict]) -> list[dict]:
    """Means and standard deviations over seeds, per (row, mode)."""
    keys = []
    for row in rows:
        key = (row["noise_pos_m"], row["noise_rot_rad"], row["position_only"], row["mode"])
        if key not in keys:
            keys.append(key)
    out = []
    numeric = ("av_before_m", "max_before_m", "av_after_m", "max_after_m", "reduction_percent", "identified", "predicted_rms_m", "O1", "O3", "poses")
    for key in keys:
        group = [r for r in rows if (r["noise_pos_m"], r["noise_rot_rad"], r["position_only"], r["mode"]) == key]
        entry = {"noise_pos_m": key[0], "noise_rot_rad": key[1], "position_only": key[2], "mode": key[3], "seeds": len(group)}
        for name in numeric:
            values = [r[name] for r in group if name in r]
            if values:
                entry[name] = float(np.mean(values))
                entry[name + "_sd"] = float(np.std(values))
        entry["poses"] = int(round(entry["poses"]))
        entry["identified"] = float(entry["identified"])
        if key[3] == "paper":
            dropped = [d for r in group for d in r["dropped"]]
            entry["dropped_most_often"] = sorted(set(dropped), key=lambda d: -dropped.count(d))[:10]
            entry["pinv_norm_before"] = float(np.median([r["pinv_norm_before"] for r in group]))
            entry["pinv_norm_after"] = float(np.median([r["pinv_norm_after"] for r in group]))
        out.append(entry)
    return out


def markdown(table: list[dict]) -> str:
    """Table II as Markdown (mm): means over seeds, ± their standard deviation.

    ``cov. RMS`` is the RMS position error the estimate's covariance predicts
    at the test poses (mc-pin mode); O1 is the Borm-Menq index of the planned
    and random pose sets.
    """
    lines = [
        "| noise | K | mode | AV(dA) mm | max(dA) mm | AV(dC) mm | max(dC) mm | reduction % | identified | cov. RMS(dC) mm | O1 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        noise = "none" if r["noise_pos_m"] == 0 and r["noise_rot_rad"] == 0 else (
            f"{1e3 * r['noise_pos_m']:.1f} mm" + (", pos. only" if r["position_only"] else f", {np.degrees(r['noise_rot_rad']):.2f} deg")
        )
        predicted = f"{1e3 * r['predicted_rms_m']:.5f}" if "predicted_rms_m" in r else ""
        o1 = f"{r['O1']:.4f}" if "O1" in r else ""
        lines.append(
            f"| {noise} | {r['poses']} | {r['mode']} | {1e3 * r['av_before_m']:.4f} | {1e3 * r['max_before_m']:.4f} | "
            f"{1e3 * r['av_after_m']:.5f} ± {1e3 * r['av_after_m_sd']:.5f} | {1e3 * r['max_after_m']:.5f} | "
            f"{r['reduction_percent']:.3f} ± {r['reduction_percent_sd']:.3f} | {r['identified']:.1f} | {predicted} | {o1} |"
        )
    return "\n".join(lines) + "\n"


def run_seeds(
    seeds: int,
    paper: PaperSet,
    planned: np.ndarray | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
    rows=ROWS,
    progress=None,
) -> list[dict]:
    """:func:`run_seed` for seeds 0..seeds-1 with joblib (``jobs`` processes, or a Dask cluster).

    Seed 0 keeps its details (for the plots).  ``progress()`` is called after
    each seed.  Results come back in seed order whatever the backend.
    """
    from joblib import Parallel, delayed, parallel_backend

    from ..threads import single_threaded

    tasks = [delayed(single_threaded)(run_seed, seed, paper, rows, planned, seed == 0) for seed in range(seeds)]
    results = []
    if scheduler is not None:
        from distributed import Client

        from ..exceptions import McPinError

        try:
            client = Client(scheduler)
        except (OSError, ValueError) as error:  # a bad address, or no scheduler there
            raise McPinError(f"--dask-scheduler {scheduler}", f"cannot connect: {error}", "check the scheduler address") from error
        with client, parallel_backend("dask"):
            for result in Parallel(return_as="generator")(tasks):
                results.append(result)
                if progress is not None:
                    progress()
    else:
        from ..workers import parallel

        with parallel():
            for result in Parallel(n_jobs=jobs, return_as="generator")(tasks):
                results.append(result)
                if progress is not None:
                    progress()
    return results


#: The rows of Table II as they appear in file names.
ROW_LABELS = ("row1_no_noise", "row2_noise", "row3_position_only")
#: What ``paper-study --out`` writes besides the table's JSON and the plots.
OUT_FILES = ("table.md", "calibrated_row2_seed0.urdf", "calibrated_row2_seed0_report.json")


def plot_files(folder: Path) -> list[Path]:
    """The PNG files :func:`write_plots` writes into ``folder``."""
    return [folder / "reduction.png"] + [folder / f"{kind}_{label}.png" for label in ROW_LABELS for kind in ("errors", "singular_values")]


def write_plots(table: list[dict], details: dict, folder: Path) -> None:
    """The reduction plot of the aggregated ``table``, and per row seed 0's pose errors and singular values (``details``)."""
    from ..plots import pose_errors_plot, reduction_plot, singular_values_plot

    reduction_plot(table, folder / "reduction.png")
    for index, detail in details.items():
        label = ROW_LABELS[index]
        title = f"seed 0, {label.replace('_', ' ')}"
        pose_errors_plot({"paper": detail["paper_errors"], "mc-pin": detail["mcpin_errors"]}, folder / f"errors_{label}.png", title)
        singular_values_plot(
            {
                "paper, 30 parameters": detail["paper_singular_values"][0],
                "paper, after reduction": detail["paper_singular_values"][1],
                "mc-pin, all parameters": detail["mcpin_singular_values"][0],
                "mc-pin, identifiable": detail["mcpin_singular_values"][1],
            },
            folder / f"singular_values_{label}.png",
            title,
        )


def write_folder(table: list[dict], details: dict, folder: Path) -> None:
    """OUT_FILES: the Markdown table, and row 2's seed-0 calibrated URDF and its report."""
    from ..outputs import write_json, write_text

    write_text(folder / "table.md", markdown(table))
    detail = details[1]
    write_text(folder / "calibrated_row2_seed0.urdf", detail["calibrated_urdf"])
    write_json(folder / "calibrated_row2_seed0_report.json", detail["report"])
