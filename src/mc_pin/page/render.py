"""The calibration report as one self-contained HTML page, drawn from REPORT.json alone.

No network and no external file: the style sheet and the 3D view's script are
inline, figures are inline SVG (:mod:`mc_pin.page.figures`), and the 3D
view's data is a JSON island read by the script.  Every number shown that
comes straight from the report carries ``data-key`` (its JSON path) and
``data-value`` (the report's value), so tests can check the page against the
report.  A section whose report fields are missing says "not available"
instead of drawing anything.
"""

from __future__ import annotations

import html
import json
from importlib import resources
from typing import Any

import numpy as np

from .. import __version__, palette
from . import figures

#: Largest error vector in the 3D view, as a fraction of the scene's size, at the default magnification.
VECTOR_FRACTION = 0.12
#: Parameter names listed per reason for leaving them out (all of them in the table below).
LISTED_NAMES = 40
#: Most correlated pairs listed under the heatmap.
CORRELATED_PAIRS = 10
#: Up to this many estimates the heatmap and the pairs sit side by side; beyond, one above the other.
SPLIT_HEATMAP = 30

_SCALE = {"m": (1e3, "mm"), "rad": (1e3, "mrad")}
_SECTIONS = {
    "summary": "Summary",
    "residuals": "Residuals",
    "parameters": "Parameters",
    "cross-validation": "Cross-validation",
    "correlation": "Correlation",
    "robot": "Robot in 3D",
}
#: A validation document (``"kind": "validation"``: held-out data, no estimates) draws these.
VALIDATION_SECTIONS = ("summary", "residuals", "robot")


def page(report: dict, title: str | None = None) -> str:
    """The HTML text of the report page (of a calibration, or of a validation on held-out data)."""
    diag = report.get("diagnostics")
    validation = report.get("kind") == "validation"
    title = title or ("mc-pin validation report" if validation else "mc-pin calibration report")
    drawers = {
        "summary": lambda: _summary(report, diag),
        "residuals": lambda: _residual_section(diag, validation),
        "parameters": lambda: _parameter_section(report, diag),
        "cross-validation": lambda: _cross_validation_section(report),
        "correlation": lambda: _correlation_section(report),
        "robot": lambda: _view_section(diag),
    }
    shown = VALIDATION_SECTIONS if validation else tuple(_SECTIONS)
    sections = [drawers[name]() for name in shown]
    nav = "".join(f'<a href="#{name}">{_SECTIONS[name]}</a>' for name in shown)
    style = resources.files(__package__).joinpath("style.css").read_text(encoding="utf-8")
    script = resources.files(__package__).joinpath("view3d.js").read_text(encoding="utf-8")
    scene = _scene(diag)
    island = json.dumps(scene, allow_nan=False).replace("</", "<\\/") if scene else "null"
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(title)}</title><style>{style}</style></head><body>"
        f'<header><h1>{_e(title)}</h1><p class="sub">mc-pin {_e(__version__)}</p><nav>{nav}</nav></header><main>'
        + "".join(sections)
        + f'</main><script type="application/json" id="scene-data">{island}</script><script>{script}</script></body></html>\n'
    )


# ------------------------------------------------------------------ helpers


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _number(key: list, value: float | None, scale: float = 1.0, digits: int = 4, tag: str = "span") -> str:
    """A number from the report at JSON path ``key``, shown times ``scale``."""
    if value is None:
        return f'<{tag} class="na">n/a</{tag}>'
    attributes = f"data-key='{_e(json.dumps(key))}' data-value=\"{float(value)!r}\" data-scale=\"{scale!r}\""
    return f"<{tag} class=\"num\" {attributes}>{format_number(value * scale, digits)}</{tag}>"


def format_number(value: float, digits: int = 4) -> str:
    """``digits`` significant digits, no exponent for everyday magnitudes."""
    return f"{value:.{digits}g}"


def _not_available(what: str) -> str:
    return f'<p class="na">{_e(what)}: not available in this report.</p>'


def _section(anchor: str, title: str, body: str, note: str = "") -> str:
    note_html = f'<p class="note">{note}</p>' if note else ""
    return f'<section id="{anchor}"><h2>{_e(title)}</h2>{note_html}{body}</section>'


def _sd(diag: dict | None, key: str) -> float | None:
    """Median of a per-pose stated SD (the file's or the default)."""
    values = (diag or {}).get("data", {}).get(key)
    finite = [v for v in values or [] if v is not None]
    return float(np.median(finite)) if finite else None


def _norms(diag: dict, which: str, rows: slice, inliers: bool) -> np.ndarray:
    residual = figures._array(diag["poses"][which]["residual"])
    norms = np.linalg.norm(residual[:, rows], axis=1)
    if inliers:
        norms = norms[~np.array(diag["poses"]["outlier"], dtype=bool)]
    return norms[np.isfinite(norms)]


# ------------------------------------------------------------------ summary


def _summary(report: dict, diag: dict | None) -> str:
    items = _data_cards(report, diag)
    for label, key, which in (("before", "rms_position_before_m", "before"), ("after", "rms_position_after_m", "after")):
        value = _number([key], report.get(key), 1e3)
        largest = ""
        if diag:
            norms = _norms(diag, which, slice(0, 3), inliers=which == "after")
            largest = f" <small>max {format_number(1e3 * norms.max())}</small>" if norms.size else ""
            if which == "before":
                largest += f"<br><small>{_e(diag['poses']['before'].get('model', 'nominal'))} model</small>"
        items.append((f"RMS position {label}", f"{value} mm{largest}"))
    if report.get("rms_rotation_before_rad") is not None:
        rotation = " → ".join(_number([key], report.get(key), 1e3) for key in ("rms_rotation_before_rad", "rms_rotation_after_rad"))
        items.append(("RMS rotation before → after", f"{rotation} mrad"))
    if report.get("kind") == "validation":
        items.append(("held-out variance factor", _variance_factor(report, "held-out")))
        items.append(("outside the training ranges", _outside(report)))
    else:
        items.append(("variance factor s²", _variance_factor(report)))
        items.append(("fit versus noise", _verdict(report)))
    cards = "".join(
        f'<div class="card{" wide" if k in ("robot", "data") else ""}"><div class="label">{_e(k)}</div>'
        f'<div class="value" id="card-{_slug(k)}">{v}</div></div>'
        for k, v in items
    )
    where = f"{_file(diag['robot']['source'])} on {_file(diag['data']['source'])}: {diag['data']['poses']} poses, " if diag else ""
    solver = f"{_e(report.get('method', '?'))} (loss {_e(report.get('loss', '?'))}, {_e(report.get('iterations', '?'))} evaluations, " + (
        "converged)" if report.get("converged") else '<b class="bad">not converged</b>)'
    )
    level = f" at level {_e(report['chosen_level'])} (chosen by cross-validation)" if report.get("chosen_level") else ""
    what = (
        f"held out from the calibration of {_file(report.get('calibrated_model', '?'))}"
        if report.get("kind") == "validation"
        else f"{len(report.get('estimates', {}))} parameters{level} estimated by {solver}"
    )
    line = (
        f'<p class="summary-line" id="summary-line">{where}{what}; '
        f'RMS position {_number(["rms_position_before_m"], report.get("rms_position_before_m"), 1e3)} mm before, '
        f'{_number(["rms_position_after_m"], report.get("rms_position_after_m"), 1e3)} mm after.</p>'
    )
    return f'<section id="summary">{line}<div class="cards">{cards}</div></section>'


def _data_cards(report: dict, diag: dict | None) -> list[tuple[str, str]]:
    """Robot, data and stated noise (or, not stated, the SDs the fit's weights assumed)."""
    if not diag:
        return []
    data = diag["data"]
    noise = [f"{format_number(1e3 * v)} mm" for v in [_sd(diag, "sd_pos_m")] if v is not None]
    noise += [f"{format_number(1e3 * v)} mrad" for v in [_sd(diag, "sd_rot_rad")] if v is not None]
    stated = ", ".join(noise)
    assumed = report.get("noise")
    if not stated and isinstance(assumed, dict) and not assumed.get("stated", True):
        pairs = [(assumed.get("sd_pos_m"), "mm"), (assumed.get("sd_rot_rad"), "mrad")][: 2 if data["measured_dof"] == 6 else 1]
        weights = [f"{format_number(1e3 * v)} {unit}" for v, unit in pairs if isinstance(v, (int, float))]
        stated = '<span class="na">not stated</span>' + (f" <small>(weights assume {', '.join(weights)})</small>" if weights else "")
    count = data.get("markers", 1)
    markers = f" at the tool point, {count} markers (the page draws the tool point)" if _is_number(count) and count > 1 else ""
    return [
        ("robot", f"{_file(diag['robot']['source'])} <small>tool {_e(diag['robot']['tool'])}</small>"),
        ("data", f"{_file(data['source'])} <small>{data['poses']} poses, {data['measured_dof']} DOF measured{markers}</small>"),
        ("stated noise (SD)", stated or _NOT_AVAILABLE),
    ]


def _slug(label: str) -> str:
    """An id from a label: ``fit versus noise`` -> ``fit-versus-noise``."""
    return "-".join("".join(c if c.isascii() and c.isalnum() else " " for c in label.lower()).split())


def _file(path: str) -> str:
    """A file's name, its full path on hover."""
    name = str(path).replace("\\", "/").rstrip("/").rsplit("/", 1)[-1] or str(path)
    return f'<span title="{_e(path)}">{_e(name)}</span>'


_NOT_AVAILABLE = '<span class="na">not available</span>'


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _outside(report: dict) -> str:
    """Held-out poses with a reading outside the training data's range of that joint (extrapolation)."""
    outside = report.get("outside_training_ranges")
    if not isinstance(outside, list):
        return _NOT_AVAILABLE
    if not outside:
        return "none <small>(or no training data given)</small>" if report.get("training") is None else "none"
    shown = ", ".join(map(str, outside[:LISTED_NAMES])) + (" ..." if len(outside) > LISTED_NAMES else "")
    return f'{len(outside)} poses <small>(hatched in the bars): {_e(shown)}</small>'


def _noise_stated(report: dict) -> bool | None:
    """Whether the fit's noise was stated (None: the report does not say)."""
    for holder in (report.get("fit_test"), report.get("noise")):
        if isinstance(holder, dict) and isinstance(holder.get("noise_stated", holder.get("stated")), bool):
            return holder.get("noise_stated", holder.get("stated"))
    return None


def _variance_factor(report: dict, what: str = "fitted") -> str:
    """s² = RSS / dof in units of the stated variance (or of the assumed one, noise not stated):
    the fit test's, else the after-evaluation's."""
    for key in (["fit_test", "variance_factor"], ["after", "variance_factor"]):
        holder = report.get(key[0])
        if isinstance(holder, dict) and _is_number(holder.get(key[1])):
            relative = "assumed" if _noise_stated(report) is False else "stated"
            return _number(key, holder[key[1]], 1.0, 3) + f" <small>({what} noise {format_number(np.sqrt(holder[key[1]]), 3)} × {relative})</small>"
    return _NOT_AVAILABLE


def _verdict(report: dict) -> str:
    """The fit-versus-noise test: poor or consistent, with its bound and likely causes.

    Without a stated noise the test only checks absolute bounds on the RMS error
    (:data:`mc_pin.goodness.UNSTATED_BOUND_POS`, ``_ROT``): the page says so."""
    test = report.get("fit_test")
    if not isinstance(test, dict) or "poor" not in test:
        return _NOT_AVAILABLE
    bound = test.get("bound")
    limit = f" (s² bound {_number(['fit_test', 'bound'], bound, 1.0, 3)})" if _is_number(bound) else ""
    if test.get("noise_stated") is False:
        from ..goodness import UNSTATED_BOUND_POS, UNSTATED_BOUND_ROT

        limit = (
            f" <small>no noise stated: only the absolute bounds, RMS under {format_number(1e3 * UNSTATED_BOUND_POS)} mm"
            f" and {format_number(1e3 * UNSTATED_BOUND_ROT)} mrad, were tested</small>"
        )
    unreached = test.get("unreached_training_poses") or []
    if not test["poor"]:
        verdict = "consistent with the noise" if test.get("noise_stated") is not False else "within the bounds"
        return f'<span class="good">{verdict}</span>{limit}'
    causes = ([f"training poses not reproduced: {', '.join(map(str, unreached[:8]))}"] if unreached else []) + list(test.get("causes") or [])
    items = "".join(f"<li>{_e(c)}</li>" for c in causes)
    return f'<b class="bad">poor fit</b>{limit}' + (f'<ul class="causes">{items}</ul>' if items else "")


# ------------------------------------------------------------------ residuals


def _residual_section(diag: dict | None, validation: bool = False) -> str:
    if not diag:
        return _section("residuals", "Residuals", _not_available("per-pose residuals (the report has no diagnostics)"))
    sd_pos, sd_rot = _sd(diag, "sd_pos_m"), _sd(diag, "sd_rot_rad")
    poses = diag["poses"]
    which = "held-out poses" if validation else "poses in the fit"
    if sd_pos is None:
        reference = ("", f"Residual components of the {which}; no noise was stated, so there is no reference curve.")
    else:
        reference = (
            "; the dashed line is the RMS norm the stated noise alone would give",
            f"Residual components of the {which} against the stated noise: a good fit looks like the dashed curve.",
        )
    body = (
        f'<h3>Per pose, before and after</h3><p class="note">Sorted by the residual after calibration{reference[0]}.</p>'
        + figures.residual_bars(poses, sd_pos, sd_rot)
        + f'<h3>Distribution after calibration</h3><p class="note">{reference[1]}</p>'
        + figures.histograms(poses, sd_pos, sd_rot)
        + '<h3>Against each reading</h3><p class="note">A missing parameter shows as a trend; noise as a level band.</p>'
        + figures.residuals_vs_readings(poses, sd_pos)
    )
    return _section("residuals", "Residuals", body)


# ------------------------------------------------------------------ parameters


def _parameter_section(report: dict, diag: dict | None) -> str:
    estimates = report.get("estimates")
    if not estimates:
        return _section("parameters", "Parameters", _not_available("estimates"))
    info = (diag or {}).get("parameters", {})
    rows = []
    for name, entry in estimates.items():
        meta = info.get(name, {})
        scale, unit = _SCALE.get(meta.get("unit"), (1.0, meta.get("unit", "")))
        sd = entry.get("sd")
        ratio = abs(entry["value"]) / sd if sd else None
        rows.append(
            f"<tr><td>{_e(name)}</td><td>{_e(meta.get('kind', ''))}</td><td>{_e(meta.get('group', ''))}</td>"
            + _number(["estimates", name, "value"], entry["value"], scale, 5, "td")
            + _number(["estimates", name, "sd"], sd, scale, 3, "td")
            + f"<td>{_e(unit)}</td><td class=\"num\">{'' if ratio is None else format_number(ratio, 3)}</td></tr>"
        )
    table = (
        '<table class="data" id="estimates"><thead><tr><th>parameter</th><th>kind</th><th>group</th><th>value</th>'
        "<th>SD</th><th>unit</th><th>|value| / SD</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>"
    )
    dropped = not_estimated(report)
    dropped_html = _dropped(dropped)
    observability = report.get("observability") or {}
    indices = ", ".join(f"{_e(k)} {_number(['observability', k], v, 1.0, 3)}" for k, v in observability.items())
    facts = (
        f'<p>{len(estimates)} estimated, {len(dropped)} requested but not estimated; condition number '
        f"{_number(['condition_number'], report.get('condition_number'), 1.0, 3)}"
        + (f"; observability {indices}" if indices else "")
        + ".</p>"
    )
    note = "Values and SDs in mm and mrad; SDs from the covariance s² (JᵀWJ)⁻¹."
    return _section("parameters", "Parameters", facts + '<div class="scroll">' + table + "</div>" + dropped_html, note)


def not_estimated(report: dict) -> dict[str, str]:
    """Every requested parameter the fit did not estimate, with why.

    The reasons: the identification's (``dropped``: unidentifiable, or dependent
    on estimated ones); else, for a parameter of a cross-validation level, that
    the chosen level leaves it out; else (requested, in no level) not identifiable.
    The requested parameters are those ``diagnostics.parameters`` lists.
    """
    reasons = {name: str(reason) for name, reason in (report.get("dropped") or {}).items()}
    estimated = set(report.get("estimates") or {})
    chosen = report.get("chosen_level")
    levels = [lv for lv in report.get("levels") or [] if isinstance(lv, dict)]
    for name in ((report.get("diagnostics") or {}).get("parameters") or {}):
        if name in estimated or name in reasons:
            continue
        holder = next((lv.get("level") for lv in levels if name in (lv.get("parameters") or [])), None)
        if holder is not None and chosen:
            reasons[name] = f"not in the level chosen by cross-validation ({chosen}); estimated at level {holder}"
        else:
            reasons[name] = "not identifiable from these data (in no level)" if levels else "not identifiable from these data"
    return reasons


def _reason_kind(reason: str) -> str:
    if reason.startswith("depends on"):
        return "depend on estimated parameters"
    if reason.startswith("not in the level chosen"):
        return "left out by the chosen level"
    return reason


def _dropped(dropped: dict) -> str:
    """The parameters left out and why: counted by reason, listed in a collapsed table."""
    if not dropped:
        return "<p>Every requested parameter is estimated.</p>"
    names: dict[str, list[str]] = {}
    for name, reason in dropped.items():
        names.setdefault(_reason_kind(reason), []).append(name)
    counts = "".join(
        f"<li><b>{len(group)} {_e(kind)}</b>: {_e(', '.join(group[:LISTED_NAMES]))}{' ...' if len(group) > LISTED_NAMES else ''}</li>"
        for kind, group in names.items()
    )
    rows = "".join(f"<tr><td>{_e(n)}</td><td>{_e(r)}</td></tr>" for n, r in dropped.items())
    return (
        f'<p><b>{len(dropped)} requested, not estimated:</b></p><ul class="reasons">{counts}</ul>'
        '<details class="dropped"><summary>each parameter with its reason (show)</summary>'
        '<table class="data" id="dropped"><thead><tr><th>parameter</th><th>reason</th></tr></thead><tbody>'
        + rows
        + "</tbody></table></details>"
    )


def _cross_validation_section(report: dict) -> str:
    """Each model level's held-out error (k-fold cross-validation), the chosen one marked."""
    levels = report.get("levels")
    title = "Model level chosen by cross-validation"
    if not isinstance(levels, list) or not levels:
        return _section("cross-validation", title, _not_available("cross-validation levels"))
    chosen = report.get("chosen_level")
    worst = max((lv.get("held_out_rms_position_m") or 0.0 for lv in levels), default=0.0) or 1.0
    rows = []
    for k, level in enumerate(levels):
        rms = level.get("held_out_rms_position_m")
        bar = f'<span class="bar" style="width:{100 * (rms or 0.0) / worst:.1f}%"></span>' if _is_number(rms) else ""
        mark = ' class="chosen"' if level.get("level") == chosen else ""
        rows.append(
            f"<tr{mark}><td>{_e(level.get('level', k))}{' (chosen)' if mark else ''}</td><td class=\"num\">{_e(level.get('count', ''))}</td>"
            + _number(["levels", k, "held_out_rms_position_m"], rms, 1e3, 4, "td")
            + _number(["levels", k, "held_out_max_position_m"], level.get("held_out_max_position_m"), 1e3, 4, "td")
            + _number(["levels", k, "train_rms_position_m"], level.get("train_rms_position_m"), 1e3, 4, "td")
            + f'<td class="barcell">{bar}</td></tr>'
        )
    table = (
        '<table class="data" id="levels"><thead><tr><th>level</th><th>parameters</th><th>held-out RMS (mm)</th>'
        "<th>held-out max (mm)</th><th>train RMS (mm)</th><th>held-out RMS</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>"
    )
    note = (
        "Position errors on the poses left out of each fold's fit, pooled over the folds; the train RMS is the level's fit on all poses."
    )
    return _section("cross-validation", title, table, note)


def _correlation_section(report: dict) -> str:
    corr = (report.get("diagnostics") or {}).get("correlation")
    if not corr or not corr["names"]:
        return _section("correlation", "Correlation of the estimates", _not_available("the estimates' covariance"))
    names, matrix = corr["names"], np.array(corr["matrix"], dtype=float)
    upper = np.triu_indices(len(names), 1)
    order = np.argsort(-np.abs(matrix[upper]))[:CORRELATED_PAIRS]
    pairs = "".join(
        f"<tr><td>{_e(names[upper[0][k]])}</td><td>{_e(names[upper[1][k]])}</td>"
        + _number(["diagnostics", "correlation", "matrix", int(upper[0][k]), int(upper[1][k])], matrix[upper[0][k], upper[1][k]], 1.0, 3, "td")
        + "</tr>"
        for k in order
    )
    table = (
        '<div><h3>Most correlated pairs</h3><table class="data" id="pairs">'
        "<thead><tr><th>parameter</th><th>parameter</th><th>correlation</th></tr></thead><tbody>"
        + pairs
        + "</tbody></table></div>"
    )
    layout = "split" if len(names) <= SPLIT_HEATMAP else "stack"  # a large heatmap takes the page's width
    heatmap = figures.correlation_heatmap(names, corr["matrix"])
    return _section("correlation", "Correlation of the estimates", f'<div class="{layout}">{heatmap}{table}</div>')


# ------------------------------------------------------------------ 3D view


def _view_section(diag: dict | None) -> str:
    if not diag or not diag.get("skeleton", {}).get("poses"):
        return _section("robot", "The robot in 3D", _not_available("skeleton poses"))
    keys = [
        ("measured tool point (ringed: the skeleton's pose)", palette.MEASURED, True),
        ("calibrated skeleton: joints, links, tool", palette.SKELETON, True),
        ("calibrated prediction: error vector, magnified", palette.AFTER, True),
        ("outlier left out of the fit", palette.OUTLIER, any(diag["poses"]["outlier"])),
        ("nominal skeleton and prediction (true scale)", palette.BEFORE, True),
        ("loop closure", palette.NOISE, bool(diag["skeleton"].get("closures"))),
    ]
    legend = "".join(f'<span class="key"><i style="background:{colour}"></i>{_e(label)}</span>' for label, colour, shown in keys if shown)
    controls = (
        '<div class="controls"><label>pose <select id="view-pose"></select></label>'
        '<label>error vectors × <select id="view-magnify"></select></label>'
        '<label><input type="checkbox" id="view-nominal"> nominal model</label>'
        '<button type="button" id="view-reset">reset view</button></div>'
    )
    body = (
        controls
        + '<div class="view-wrap"><canvas id="view3d" width="960" height="560" tabindex="0" '
        'aria-label="the robot in 3D: drag or arrow keys to rotate"></canvas><div id="view-tip" hidden></div></div>'
        + f'<div class="legend">{legend}</div>'
    )
    note = (
        "Drag (or arrow keys) to rotate, wheel (or + and -) to zoom, hover a tool point for its pose.  Skeleton: the joint origins of the "
        "Pinocchio model joined parent to child, the tool point and the loop-closure frames (dashed), in the world frame."
    )
    return _section("robot", "The robot in 3D", body, note)


def _scene(diag: dict | None) -> dict | None:
    """The 3D view's data: skeletons, tool points and the default error magnification."""
    if not diag or not diag.get("skeleton", {}).get("poses"):
        return None
    poses = diag["poses"]
    measured = figures._array(poses["measured_m"])
    after = figures._array(poses["after"]["predicted_m"])
    skeleton = diag["skeleton"]
    points = np.vstack([measured] + [np.array(p["after"]["joints"]) for p in skeleton["poses"]])
    points = points[np.all(np.isfinite(points), axis=1)]
    extent = float(np.max(np.ptp(points, axis=0))) if len(points) else 1.0
    error = np.nanmax(np.linalg.norm(after - measured, axis=1)) if np.isfinite(after).any() else 0.0
    magnify = _round_down_125(VECTOR_FRACTION * extent / error) if error > 0 else 1.0
    return {
        "ids": poses["ids"],
        "measured": poses["measured_m"],
        "before": poses["before"]["predicted_m"],
        "after": poses["after"]["predicted_m"],
        "outlier": poses["outlier"],
        "parents": skeleton["parents"],
        "tool_joint": skeleton["tool_joint"],
        "closures": skeleton["closures"],
        "poses": skeleton["poses"],
        "magnify": max(1.0, float(magnify)),
        "colours": {
            "measured": palette.MEASURED,
            "after": palette.AFTER,
            "before": palette.BEFORE,
            "skeleton": palette.SKELETON,
            "closure": palette.NOISE,
            "outlier": palette.OUTLIER,
        },
    }


def _round_down_125(value: float) -> float:
    """The largest of 1, 2, 5, 10, 20, 50... not above ``value`` (at least 1)."""
    if value <= 1.0:
        return 1.0
    decade = 10.0 ** np.floor(np.log10(value))
    return float(max(step * decade for step in (1.0, 2.0, 5.0) if step * decade <= value))


# ------------------------------------------------------------------ reading


def read_report(path) -> dict:
    """Read a REPORT.json for :func:`page`, checking the fields the page draws.

    Raises:
        ReportError: the file is missing, not JSON, not a calibration report,
            or its diagnostics are inconsistent (naming the field).
    """
    from pathlib import Path

    from ..exceptions import ReportError

    path = Path(path)
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ReportError(str(path), f"cannot read the report: {error.strerror or error}") from error
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReportError(str(path), f"not a JSON file: {error}", "pass the REPORT.json of mc-pin calibrate --report") from error
    if not isinstance(report, dict) or not (isinstance(report.get("estimates"), dict) or report.get("kind") == "validation"):
        raise ReportError(str(path), "not a calibration report: no 'estimates'", "pass the REPORT.json of mc-pin calibrate --report")
    check_diagnostics(report.get("diagnostics"), str(path))
    return report


def check_diagnostics(diag: Any, source: str) -> None:
    """Refuse diagnostics whose per-pose arrays do not match the pose count (or are missing)."""
    from ..exceptions import ReportError

    if diag is None:
        return
    try:
        poses = diag["poses"]
        count = len(poses["ids"])
        rows = diag["data"]["measured_dof"]
        shapes = {
            "readings": (poses["readings"], len(poses["actuators"])),
            "measured_m": (poses["measured_m"], 3),
            "before.residual": (poses["before"]["residual"], rows),
            "after.residual": (poses["after"]["residual"], rows),
            "before.predicted_m": (poses["before"]["predicted_m"], 3),
            "after.predicted_m": (poses["after"]["predicted_m"], 3),
        }
        for name, (array, width) in shapes.items():
            if len(array) != count or any(len(row) != width or any(v is not None and not isinstance(v, (int, float)) for v in row) for row in array):
                raise ReportError(f"{source}: diagnostics.poses.{name}", f"expected {count} rows of {width} numbers")
        if len(poses["outlier"]) != count:
            raise ReportError(f"{source}: diagnostics.poses.outlier", f"expected {count} flags")
        diag["skeleton"]["parents"], diag["robot"]["source"], diag["data"]["source"]
    except (KeyError, TypeError) as error:
        raise ReportError(
            f"{source}: diagnostics", f"missing or malformed field {error}", "write the report again with mc-pin calibrate --report"
        ) from error
