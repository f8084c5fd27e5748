"""The report page's figures as inline SVG text, drawn from REPORT.json's ``diagnostics``.

matplotlib draws through :class:`matplotlib.figure.Figure` and its SVG
backend: no pyplot state, no backend switch, no display.  Text stays text
(``svg.fonttype: none``: the page's font, a few kB per figure instead of
glyph paths) and element ids are salted per figure, so several figures share
one page.  Positions are shown in mm, rotations in mrad; colours come from
:mod:`mc_pin.palette`.
"""

from __future__ import annotations

import io
import re
from typing import Any

import numpy as np

from .. import palette

#: Pose labels are written under the bars up to this many poses.
LABELLED_POSES = 60
#: Hatching of the bars of held-out poses outside the training data's joint ranges.
HATCH = "///"
#: Parameter names are written on the heatmap's axes up to this many parameters.
LABELLED_PARAMETERS = 90

_DECIMALS = re.compile(r"(\d\.\d\d)\d+")
# Any: matplotlib types the rcParams keys as literals.
_RC: Any = {"svg.fonttype": "none", "font.family": "sans-serif", "font.size": 9, "axes.spines.top": False, "axes.spines.right": False}


def figure(width: float, height: float):
    """A pyplot-free matplotlib figure (inches)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def to_svg(fig, name: str) -> str:
    """The figure as an inline ``<svg>`` element: no XML prolog, DOCTYPE, metadata or namespace URLs."""
    import matplotlib

    buffer = io.StringIO()
    with matplotlib.rc_context({**_RC, "svg.hashsalt": name}):
        fig.savefig(buffer, format="svg", metadata={"Date": None, "Creator": None})
    text = buffer.getvalue()
    text = text[text.index("<svg") :]
    text = re.sub(r"<metadata>.*?</metadata>", "", text, flags=re.S)
    text = re.sub(r'\s+xmlns(:\w+)?="[^"]*"', "", text)
    text = _DECIMALS.sub(r"\1", text)  # 0.01 pt is far below a pixel
    text = re.sub(r"font-family:[^;\"]*;?\s*", "", text)  # the page's font
    referenced = set(re.findall(r"#([\w.-]+)\)?\"", text)) | set(re.findall(r"url\(#([\w.-]+)\)", text))
    text = re.sub(r'\s+id="([^"]*)"', lambda m: m.group(0) if m.group(1) in referenced else "", text)
    text = re.sub(r"\n\s+", "\n", text)
    return re.sub(r'<svg\b', f'<svg role="img" aria-label="{name}" class="figure"', text, count=1)


def _style(fig) -> None:
    for ax in fig.axes:
        ax.grid(True, which="major", alpha=0.25)
        ax.set_axisbelow(True)


#: A log axis spanning at most this many decades also labels its 2 and 5 minor ticks.
MINOR_LABEL_DECADES = 2.0


def _log_axis(ax) -> None:
    """A log y axis labelled in plain numbers: 0.01, 0.1, 1, and 0.2, 0.5, 2, 5 when it spans few decades."""
    from matplotlib import ticker

    def minor(value: float, _) -> str:
        low, high = ax.get_ylim()
        mantissa = round(value / 10.0 ** np.floor(np.log10(value) + 1e-9), 6)
        few = low > 0 and np.log10(high / low) <= MINOR_LABEL_DECADES
        return f"{value:g}" if few and mantissa in (2.0, 5.0) else ""

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda value, _: f"{value:g}"))
    ax.yaxis.set_minor_formatter(ticker.FuncFormatter(minor))


def _array(rows: list) -> np.ndarray:
    """JSON rows (None for a missing value) as a float array with NaN."""
    return np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)


def residual_bars(poses: dict, sd_pos: float | None, sd_rot: float | None) -> str:
    """Per-pose position (and rotation) residual norms before and after, sorted by the after value, log scale."""
    import matplotlib
    from matplotlib.patches import Patch

    with matplotlib.rc_context(_RC):
        ids = poses["ids"]
        before, after = _array(poses["before"]["residual"]), _array(poses["after"]["residual"])
        quantities = [("position", slice(0, 3), 1e3, "mm", sd_pos)]
        if before.shape[1] == 6:
            quantities.append(("rotation", slice(3, 6), 1e3, "mrad", sd_rot))
        fig = figure(10.0, 2.9 * len(quantities))
        axes = fig.subplots(len(quantities), 1, squeeze=False)[:, 0]
        outlier = np.array(poses["outlier"], dtype=bool)
        outside = np.array(poses.get("outside_training") or [False] * len(ids), dtype=bool)
        for ax, (label, rows, factor, unit, sd) in zip(axes, quantities):
            b = factor * np.linalg.norm(before[:, rows], axis=1)
            a = factor * np.linalg.norm(after[:, rows], axis=1)
            order = np.argsort(-np.nan_to_num(a, nan=np.inf))
            x = np.arange(len(ids))
            ax.bar(x - 0.2, b[order], 0.4, color=palette.BEFORE, label=f"before ({poses['before'].get('model', 'nominal')})")
            colours = [palette.OUTLIER if outlier[k] else palette.AFTER for k in order]
            hatches = [HATCH if outside[k] else "" for k in order]
            ax.bar(x + 0.2, a[order], 0.4, color=colours, hatch=hatches, edgecolor="white", linewidth=0)
            keys = [Patch(color=palette.AFTER, label="after (calibrated)")]  # not the first bar's look: it may be an outlier
            if outlier.any():
                keys.append(Patch(color=palette.OUTLIER, label="after, outlier left out of the fit"))
            if outside.any():
                label_outside = "after, outside the training data's joint ranges"
                keys.append(Patch(facecolor=palette.AFTER, hatch=HATCH, edgecolor="white", lw=0, label=label_outside))
            if sd:
                ax.axhline(
                    factor * sd * np.sqrt(3), color=palette.NOISE, ls="--", lw=1, label=f"stated noise: RMS = {factor * sd * np.sqrt(3):.3g} {unit}"
                )
            _log_axis(ax)
            ax.set_ylabel(f"|{label} residual| ({unit})")
            ax.set_xlim(-0.7, len(ids) - 0.3)
            if len(ids) <= LABELLED_POSES:
                ax.set_xticks(x, [ids[k] for k in order], rotation=90, fontsize=7)
            else:
                ax.set_xticks([])
                ax.set_xlabel(f"{len(ids)} poses, sorted by the residual after calibration")
            handles, _ = ax.get_legend_handles_labels()
            handles = handles[:1] + keys + handles[1:]
            ax.legend(handles=handles, fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=4, frameon=False, borderaxespad=0.2)
        _style(fig)
        return to_svg(fig, "residuals per pose")


def histograms(poses: dict, sd_pos: float | None, sd_rot: float | None) -> str:
    """Residual components after calibration (inliers) against the stated noise's normal density."""
    import matplotlib

    with matplotlib.rc_context(_RC):
        after = _array(poses["after"]["residual"])[~np.array(poses["outlier"], dtype=bool)]
        before = _array(poses["before"]["residual"])
        quantities = [("position", slice(0, 3), 1e3, "mm", sd_pos)]
        if after.shape[1] == 6:
            quantities.append(("rotation", slice(3, 6), 1e3, "mrad", sd_rot))
        fig = figure(5.0 * len(quantities), 3.0)
        axes = fig.subplots(1, len(quantities), squeeze=False)[0]
        for ax, (label, rows, factor, unit, sd) in zip(axes, quantities):
            values = factor * after[:, rows].reshape(-1)
            values = values[np.isfinite(values)]
            ax.hist(values, bins=max(8, min(40, values.size // 6)), density=True, color=palette.AFTER, alpha=0.75, label="after, x/y/z components")
            if sd:
                span = max(4 * factor * sd, np.abs(values).max() if values.size else 0.0)
                grid = np.linspace(-span, span, 200)
                sigma = factor * sd
                ax.plot(grid, _normal(grid, sigma), color=palette.NOISE, lw=2, ls="--", label=f"stated noise N(0, {sigma:.3g} {unit})")
            if values.size:
                fitted = float(np.sqrt(np.mean(values**2)))
                grid = np.linspace(-max(4 * fitted, np.abs(values).max()), max(4 * fitted, np.abs(values).max()), 200)
                ax.plot(grid, _normal(grid, fitted), color=palette.AFTER, lw=1.5, label=f"N(0, {fitted:.3g} {unit}), the residuals' RMS")
            rms_before = factor * np.sqrt(np.nanmean(before[:, rows] ** 2))
            ax.set_title(f"{label}: before RMS {rms_before:.3g} {unit} per component", fontsize=9, color=palette.BEFORE, loc="left")
            ax.set_xlabel(f"{label} residual ({unit})")
            ax.set_ylabel("density")
            handles = ax.get_legend_handles_labels()[0]
            ax.set_ylim(0, ax.get_ylim()[1] * (1.0 + 0.13 * len(handles)))  # headroom: the legend above the bars
            ax.legend(fontsize=8, loc="upper right")
        _style(fig)
        return to_svg(fig, "residual histograms")


def _normal(x: np.ndarray, sigma: float) -> np.ndarray:
    return np.exp(-0.5 * (x / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))


def residuals_vs_readings(poses: dict, sd_pos: float | None) -> str:
    """Signed position residual components after calibration against each actuator's reading."""
    import matplotlib

    with matplotlib.rc_context(_RC):
        readings = _array(poses["readings"])
        after = 1e3 * _array(poses["after"]["residual"])[:, :3]
        outlier = np.array(poses["outlier"], dtype=bool)
        names, units = poses["actuators"], poses.get("reading_units", ["" for _ in poses["actuators"]])
        columns = min(3, len(names))
        rows = int(np.ceil(len(names) / columns))
        fig = figure(3.4 * columns, 2.4 * rows)
        axes = np.atleast_1d(fig.subplots(rows, columns, squeeze=False, sharey=True)).reshape(-1)
        for k, (ax, name, unit) in enumerate(zip(axes, names, units)):
            for component, marker in zip("xyz", "o^s"):
                index = "xyz".index(component)
                ax.scatter(
                    readings[~outlier, k],
                    after[~outlier, index],
                    s=12,
                    marker=marker,
                    color=palette.AFTER,
                    alpha=0.6,
                    label=f"{component}" if k == 0 else None,
                )
                if outlier.any():
                    ax.scatter(
                        readings[outlier, k],
                        after[outlier, index],
                        s=14,
                        marker=marker,
                        color=palette.OUTLIER,
                        label="outlier" if k == 0 and component == "x" else None,
                    )
            if sd_pos:
                ax.axhspan(-2e3 * sd_pos, 2e3 * sd_pos, color=palette.NOISE, alpha=0.15, lw=0, label="±2 SD stated" if k == 0 else None)
            ax.set_xlabel(f"{name} ({unit})" if unit else name)
            if k % columns == 0:
                ax.set_ylabel("residual after (mm)")
        for ax in axes[len(names) :]:
            ax.set_visible(False)
        fig.legend(loc="outside upper right", ncols=5, fontsize=8)
        _style(fig)
        return to_svg(fig, "residuals against readings")


def correlation_heatmap(names: list[str], matrix: list) -> str:
    """Correlation of the estimates, -1 to 1, names on the axes when they fit."""
    import matplotlib

    with matplotlib.rc_context(_RC):
        values = _array(matrix)
        size = min(9.0, 3.0 + 0.09 * len(names))
        fig = figure(size + 1.2, size)
        ax = fig.subplots()
        image = ax.imshow(values, cmap=palette.CORRELATION_MAP, vmin=-1, vmax=1, interpolation="nearest")
        if len(names) <= LABELLED_PARAMETERS:
            font = max(4.0, min(8.0, 500.0 / max(len(names), 1)))
            ax.set_xticks(range(len(names)), names, rotation=90, fontsize=font)
            ax.set_yticks(range(len(names)), names, fontsize=font)
        else:
            ax.set_xlabel(f"{len(names)} estimated parameters")
        fig.colorbar(image, ax=ax, shrink=0.7, label="correlation")
        return to_svg(fig, "correlation of the estimates")
