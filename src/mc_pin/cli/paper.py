"""``mc-pin paper-study``: the paper's section 5 on MultiCraft (Table II), reproduced and compared (:mod:`mc_pin.paper.study`)."""

from __future__ import annotations

from pathlib import Path

import typer

from .app import MAX_COUNT, MAX_JOBS, JsonOpt, command, console, declare, save_json, show_progress


@command("paper-study")
def paper_study(
    seeds: int = typer.Option(20, "--seeds", min=1, max=MAX_COUNT, help="Seeds (actual robots) to average over."),
    json: Path | None = JsonOpt,
    plots: Path | None = typer.Option(None, "--plots", help="Folder for the PNG plots."),
    out: Path | None = typer.Option(None, "--out", help="Folder for everything: table.md, table.json, plots, a calibrated URDF and its report."),
    jobs: int = typer.Option(1, "--jobs", min=1, max=MAX_JOBS, help="Seeds run in parallel (joblib)."),
    dask_scheduler: str | None = typer.Option(None, "--dask-scheduler", help="Run the seeds on this Dask cluster."),
    plan_poses: bool = typer.Option(True, "--plan/--no-plan", help="Add row 3 with planned poses versus random ones."),
) -> None:
    """Reproduce the paper's section 5 on MultiCraft (Table II), paper mode against mc-pin mode."""
    import time

    from ..paper.multicraft import XACRO
    from ..paper.study import OUT_FILES, ROWS, aggregate, markdown, paper_set, planned_poses, plot_files, run_seeds, write_folder, write_plots

    start = time.perf_counter()
    if out is not None:
        plots = plots or out / "plots"
        json = json or out / "table.json"
    declare(
        [XACRO],
        ("--json", json, "json"),
        *[("--plots", path, "plot") for path in ([] if plots is None else plot_files(plots))],
        *[("--out", path, "any") for path in ([] if out is None else [out / name for name in OUT_FILES])],
        folders=[("--out", out), ("--plots", plots)],
    )
    paper = paper_set()
    console.print("paper mode: 5 offsets + 10 critical a_f (" + ", ".join(paper.critical_a_f) + ") + 15 j_f")
    planned = None
    if plan_poses:
        with show_progress("paper study: planning row 3's poses", ROWS[2][2]) as bar:
            planned = planned_poses(progress=bar.count)
    with show_progress("paper study: seeds", seeds) as bar:
        results = run_seeds(seeds, paper, planned, jobs, dask_scheduler, progress=bar.advance)
    rows = [row for result in results for row in result["rows"]]
    table = aggregate(rows)
    elapsed = time.perf_counter() - start
    print(markdown(table), file=console.file)  # plain: the Markdown table must not be wrapped
    for row in table:
        if row["mode"] == "paper":
            console.print(
                f"paper mode, {row['poses']} poses: pinv norm {row['pinv_norm_before']:.3g} -> {row['pinv_norm_after']:.3g}; "
                "dropped most often: " + ", ".join(row["dropped_most_often"])
            )
    console.print(f"{seeds} seeds in {elapsed:.1f} s")
    save_json(json, {"rows": table, "per_seed": rows, "seeds": seeds, "seconds": elapsed, "critical_a_f": paper.critical_a_f})
    if plots is not None:
        write_plots(table, results[0]["details"], plots)
    if out is not None:
        write_folder(table, results[0]["details"], out)
