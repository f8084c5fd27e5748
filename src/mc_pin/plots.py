"""Plots, written atomically in the format of their suffix: PNG, PDF or SVG (another suffix is refused).

Drawn on :class:`matplotlib.figure.Figure` (no pyplot state, no backend
switch, no display).  Colours come from :mod:`mc_pin.palette`: one colour per
mode (uncalibrated, paper, mc-pin...) in every plot, with a legend naming it.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from . import palette
from .outputs import plot_format, write_bytes


def _figure(width: float = 7.0, height: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    return fig, fig.subplots()


def _save(fig, path: str | Path) -> Path:
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format=plot_format(path), dpi=120)
    return write_bytes(path, buffer.getvalue())


def _finish(fig, ax, path: str | Path, xlabel: str, ylabel: str, title: str) -> Path:
    """Labels, legend, log grid, then the atomic save."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def sensitivity_plot(names: list[str], values: np.ndarray, path: str | Path, count: int = 30) -> Path:
    """Bar plot of the ``count`` most sensitive parameters (mm of tool position per tolerance)."""
    fig, ax = _figure(8.0, 4.5)
    shown = min(count, len(names))
    ax.bar(range(shown), 1e3 * np.asarray(values[:shown]), color=palette.AFTER)
    ax.set_xticks(range(shown), names[:shown], rotation=75, fontsize=7)
    ax.set_ylabel("RMS tool position error per tolerance (mm)")
    ax.set_title("Sensitivity: effect of a one-SD error of each parameter")
    return _save(fig, path)


def pose_errors_plot(errors: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path, title: str) -> Path:
    """Per test pose, position error before and after calibration, for each mode (log scale, mm)."""
    fig, ax = _figure()
    before = next(iter(errors.values()))[0]
    poses = np.arange(1, before.size + 1)
    ax.semilogy(poses, 1e3 * before, "-o", color=palette.BEFORE, label="uncalibrated")
    for (mode, (_, after)), marker in zip(errors.items(), ("s", "^", "v", "d")):
        ax.semilogy(poses, np.maximum(1e3 * after, 1e-9), f"-{marker}", color=palette.mode_colour(mode), label=f"calibrated, {mode}")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # poses are counted
    return _finish(fig, ax, path, "test pose", "position error (mm)", title)


def singular_values_plot(series: dict[str, np.ndarray], path: str | Path, title: str) -> Path:
    """Singular values of the scaled observation matrix, before and after the reduction."""
    fig, ax = _figure()
    seen: set[str] = set()
    for label, values in series.items():
        values = np.asarray(values)
        colour = palette.mode_colour(label)
        style = "--x" if colour in seen else "-o"  # a mode's second series (after its reduction): dashed, crosses
        seen.add(colour)
        ax.semilogy(np.arange(1, values.size + 1), np.maximum(values, 1e-17), style, markersize=4, color=colour, label=label)
    return _finish(fig, ax, path, "index", "singular value (scaled columns)", title)


def reduction_plot(table: list[dict], path: str | Path) -> Path:
    """Reduction of the mean position error per row and mode (%), with the spread over seeds."""
    fig, ax = _figure(9.0, 4.5)
    labels = []
    for row in table:
        noise = "no noise" if row["noise_pos_m"] == 0 else ("pos. only" if row["position_only"] else "noise")
        mode = row["mode"].replace(" poses", "").replace("mc-pin ", "mc-pin\n")
        labels.append(f"{noise}\n{mode}")
    values = [row["reduction_percent"] for row in table]
    spread = [row.get("reduction_percent_sd", 0.0) for row in table]
    colors = [palette.mode_colour(row["mode"]) for row in table]
    from matplotlib.patches import Patch

    ax.bar(range(len(values)), values, yerr=spread, color=colors, ecolor=palette.MEASURED, capsize=3, zorder=2)
    ax.set_xticks(range(len(values)), labels, fontsize=7)
    band = ax.axhspan(60, 90, color=palette.NOISE, alpha=0.2, zorder=1, label="paper: 60-90 %")
    modes = [Patch(color=palette.mode_colour(mode), label=mode) for mode in dict.fromkeys(row["mode"] for row in table)]
    ax.set_ylabel("reduction of mean position error (%)")
    ax.set_ylim(0, 105)
    ax.legend(handles=[*modes, band], loc="upper left", bbox_to_anchor=(1.0, 1.0), title="mode", fontsize=8)
    return _save(fig, path)
