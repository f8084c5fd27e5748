"""``mc-pin info`` and ``mc-pin jacobians``: a robot model, its joints, loops and observation Jacobians."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from .app import (
    MAX_COUNT,
    JsonOpt,
    ModelArg,
    ToolOpt,
    chosen_parameters,
    command,
    console,
    declare,
    joint_ranges,
    load_model,
    model_path,
    pose_space,
    save_json,
    show_progress,
)


@command()
def info(model: str = ModelArg, tool: str | None = ToolOpt, json: Path | None = JsonOpt) -> None:
    """Joints by class with ranges, closures, mobility and actuator ranges."""
    from ..simulation import actuator_ranges

    declare([model_path(model)], ("--json", json, "json"))
    mech = load_model(model, tool)
    summary = mech.describe()
    summary["actuator_ranges_over_arm_limits"] = actuator_ranges(mech)
    console.print(f"[bold]{summary['source']}[/bold]  tool frame: {summary['tool']}")
    if summary["tree"]:
        console.print(f"a tree (no loops): {mech.n_arm} arm joints, each read by its encoder")
    else:
        console.print(
            f"mobility {summary['mobility']}, {len(mech.actuated)} actuators, "
            + ("arm joints are independent coordinates" if mech.independent else "arm joints are constrained by the loops")
        )
    for kind in ("arm_joints",) if summary["tree"] else ("arm_joints", "actuated_joints", "passive_joints"):
        console.print(_joint_table(kind, summary[kind], summary["actuator_ranges_over_arm_limits"]))
    _print_info_notes(summary)
    save_json(json, summary)


def _joint_table(kind: str, rows: list[dict], reached: dict[str, list[float]]) -> Table:
    """One joint class with its limits; actuators also with the range g^-1 reaches over the arm limits."""
    table = Table(title=kind.replace("_", " "))
    table.add_column("joint")
    table.add_column("lower")
    table.add_column("upper")
    if kind == "actuated_joints":
        table.add_column("min over arm limits")
        table.add_column("max over arm limits")
    for row in rows:
        cells = [row["name"], _fmt(row["lower"]), _fmt(row["upper"])]
        if kind == "actuated_joints":
            reach = reached.get(row["name"])
            cells += [_fmt(reach[0]), _fmt(reach[1])] if reach else ["-", "-"]
        table.add_row(*cells)
    return table


def _print_info_notes(summary: dict) -> None:
    """Ignored and rebuilt joints, ignored closures, notes and the loop closures of ``info``."""
    if summary["ignored_joints"]:
        table = Table(title="ignored joints (they cannot move the tool)")
        table.add_column("joint")
        table.add_column("why")
        for row in summary["ignored_joints"]:
            table.add_row(row["name"], row["reason"])
        console.print(table)
    for row in summary.get("mimic_joints", []):
        console.print(
            f"mimic joint {row['name']} = {row['multiplier']:g} * {row['leader']} {row['offset']:+g}: "
            "follows its leader (no column or encoder offset of its own, its own limits not checked)"
        )
    if summary["ignored_closures"]:
        console.print("ignored loop closures (not coupled to the tool's path): " + ", ".join(summary["ignored_closures"]))
    for note in summary["notes"]:
        console.print(f"note: {note}")
    if summary["rebuilt_joints"]:
        console.print("rebuilt joints: " + ", ".join(f"{n} ({k})" for n, k in summary["rebuilt_joints"].items()))
    _print_closures(summary["closures"])


def _print_closures(closures: list[dict]) -> None:
    """``info``'s loop closures: frames, how far each stays open at home and its bound."""
    from ..closure import RESIDUAL_TOLERANCE

    if closures:
        table = Table(title="loop closures")
        for column in ("name", "type", "frame1", "frame2", "open at home (m or rad)", "closing bound (m)"):
            table.add_column(column)
        for row in closures:
            table.add_row(row["name"], row["type"], row["frame1"], row["frame2"], f"{row['open_at_home']:.2g}", f"{row['bound']:.2g}")
        console.print(table)
        if any(row["open_at_home"] > RESIDUAL_TOLERANCE for row in closures):
            console.print(
                "note: the loops close only in least squares (the file's numbers are rounded: an exactly redundant closure, "
                "such as a planar loop closed in 3d, is overconstrained by the rounding); residuals below their bound are accepted"
            )


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


@command()
def jacobians(
    model: str = ModelArg,
    tool: str | None = ToolOpt,
    params: list[str] | None = typer.Option(None, "--params", help="Parameter globs (default: all)."),
    poses: int = typer.Option(10, "--poses", min=1, max=MAX_COUNT, help="Random poses."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1),
    ranges: list[str] | None = typer.Option(None, "--range", callback=joint_ranges, help="JOINT=LO:HI where limits are missing."),
    json: Path | None = JsonOpt,
) -> None:
    """Observation Jacobians four ways: paper (eqs. 8-10, 31-33), pinocchio, autodiff, finite differences."""
    import numpy as np

    from ..derivatives import METHODS
    from ..jacobian_methods import REFERENCE, compare_methods
    from ..simulation import reachable_poses

    declare([model_path(model)], ("--json", json, "json"))
    mech = load_model(model, tool)
    chosen = chosen_parameters(mech, params)
    rng = np.random.default_rng(seed)
    space = pose_space(mech, ranges)
    with show_progress("Jacobians: drawing poses", len(METHODS) * poses) as bar:
        _, readings = reachable_poses(mech, space, rng, poses)

        def step(method: str, done: int) -> None:
            bar.describe(f"Jacobians: {method}")
            bar.count(done)

        comparison = compare_methods(mech, chosen, readings, progress=step)
    table = Table(title=f"{mech.source}: {len(chosen)} parameters, {poses} poses")
    for column in ("method", "max rel. diff. vs pinocchio", "median time per pose (ms)", "time / pinocchio"):
        table.add_column(column)
    for method in METHODS:
        diff, seconds = comparison.max_rel_diff.get(method), comparison.seconds_per_pose[method]
        rel = "reference" if method == REFERENCE else ("n/a" if diff is None else f"{diff:.2e}")
        ratio = comparison.ratio(method)
        table.add_row(method, rel, "n/a" if seconds is None else f"{1e3 * seconds:.3f}", "n/a" if np.isnan(ratio) else f"{ratio:.1f}")
    console.print(table)
    if comparison.seconds_per_pose.get("paper", 0.0) is None:
        console.print(
            "paper: n/a: the paper's equations need arm joints that are independent coordinates, and this mechanism's loops constrain them",
            soft_wrap=True,
        )
    save_json(
        json,
        {
            "model": mech.source,
            "poses": poses,
            "parameters": len(chosen),
            "max_rel_diff": comparison.max_rel_diff,
            "seconds_per_pose": comparison.seconds_per_pose,
        },
    )
