"""Which parameters a data set can identify, and how well.

Input: the stacked, noise-weighted observation matrix W J (rows: 3 or 6 per
pose, each divided by its measurement SD; columns: the requested parameters).

- Columns are scaled to unit norm (so m and rad columns compare).
- The identifiable subset comes from QR with column pivoting of the scaled
  matrix: a column is kept while |R_kk| > :data:`RANK_TOLERANCE` |R_00|, i.e.
  while it adds a direction that is not (numerically) a combination of the
  columns already kept.  Pivots that agree within :data:`PIVOT_TIE` are a
  tie, and a tie goes to the earlier parameter (:func:`pivoted_qr`), so that
  of two exactly dependent parameters the same one is kept whatever the
  round-off of the Jacobian.  Each dropped parameter gets its reason: no effect at
  all on the tool pose, or the kept parameters it depends on (least-squares
  coefficients of its column on the kept columns).
- Judged with the noise (:func:`noise_limited`, on request): a parameter
  added beyond ``keep`` whose standard deviation from these data exceeds its
  manufacturing tolerance is not identifiable from them, whatever its pivot.
- The paper's diagnostic (section 5.1): the most parallel column pairs and the
  angles between them.
- The condition number and the observability indices O1-O5 from the singular
  values of the scaled matrix (not of J^T J), with L parameters and K poses:
  O1 (Borm-Menq) = (s_1 ... s_L)^(1/L) / sqrt(K); O2 (Driels-Pathre) =
  s_min / s_max; O3 (Nahvi) = s_min; O4 (Nahvi-Hollerbach, noise
  amplification) = s_min^2 / s_max; O5 (Sun-Hollerbach) = 1 / sum(1 / s_i^2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .exceptions import IdentifiabilityError

#: Relative threshold on |R_kk| of the pivoted QR of the scaled (unit-column)
#: matrix.  Not round-off's 1e-12 but the size of second-order effects: a
#: parameter whose own first-order effect is below 1e-5 of the strongest is
#: outweighed by the curvature of the model at tolerance-sized errors
#: (0.1 mm on a 0.3 m lever, 0.1 deg: 3e-4 to 2e-3 relative), so fitting it
#: fits that curvature and the fit crawls along its direction (a Cassie-like
#: leg: pivots 3e-6 and 2e-7, condition number 3e7, lm 80 evaluations instead
#: of 20 for a residual of 0.15 um instead of 0.5 um).
RANK_TOLERANCE = 1e-5
#: The data-coverage check lets the data's pivots fall this factor below
#: RANK_TOLERANCE before it says they identify less than the reference: the
#: same parameter's pivot moves by a factor with the poses, and a pivot just
#: under the threshold is not a missing direction.
COVERAGE_SLACK = 1e-2
#: A column whose norm is below this fraction of the largest has no effect.
#: (With the parameters' tolerances given, :func:`identify` also drops the
#: columns whose effect at tolerance is below its tolerance times the
#: strongest's: same second-order argument as RANK_TOLERANCE, applied to the
#: column's size instead of its independence.)
NO_EFFECT = 1e-10
#: A column whose norm is below this has no effect whatever the others: a unit error
#: (1 m or 1 rad) of the parameter moves the weighted residual by less than 1e-6
#: (noise SDs, or m on unweighted rows); alone it would be "estimated" from round-off.
NO_EFFECT_FLOOR = 1e-6
#: Relative tolerance within which two pivot candidates (the norms of their
#: columns with the chosen ones projected out) are a tie, broken by column
#: order: the earlier parameter is chosen.  Exactly dependent parameters (a
#: universal joint's two placements along the same axis) have equal candidate
#: norms, and round-off of the Jacobian (1e-15 relative, amplified to at most
#: 1e-15 / RANK_TOLERANCE = 1e-10 in a candidate norm above the rank
#: threshold) decided between them in LAPACK's pivoting; 1e-6 is far above
#: that and far below what matters for conditioning.
PIVOT_TIE = 1e-6
#: Of several dependent parameters, the one of the earliest group is kept (by
#: ``Parameter.group``): base and tool (what registration sets), then encoder
#: offsets, then joint placements and everything else.  So a base height is
#: never carried by a prismatic joint's offset.
PRIORITY = (("base", "tool"), ("a_v",))


def priority_groups(groups: Sequence[str]) -> list[list[int]]:
    """Column groups of :data:`PRIORITY` for parameters of these groups (``Parameter.group``)."""
    return [[k for k, group in enumerate(groups) if group in level] for level in PRIORITY]


@dataclass
class Identification:
    """The outcome of the identifiability analysis.

    Attributes:
        names: All requested parameter names.
        kept: Indices (into names) of the identifiable subset, in input order.
        dropped: Reason per dropped parameter name.
        parallel_pairs: (name_i, name_j, angle_deg) of the most parallel columns.
        singular_values: Of the scaled matrix over the kept columns.
        singular_values_all: Of the scaled matrix over all requested columns.
        condition_number: s_max / s_min over the kept columns.
        observability: O1..O5.
        scales: Column scale factors (1 / column norm; 0 for no effect).
        pivots: |R_kk| / |R_00| of the pivoted QR, in pivot order (the
            columns added to ``keep``, relative to its largest).
    """

    names: list[str]
    kept: np.ndarray
    dropped: dict[str, str]
    parallel_pairs: list[tuple[str, str, float]]
    singular_values: np.ndarray
    singular_values_all: np.ndarray
    condition_number: float
    observability: dict[str, float]
    scales: np.ndarray = field(repr=False)
    pivots: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def kept_names(self) -> list[str]:
        return [self.names[k] for k in self.kept]

    def summary(self) -> dict:
        return {
            "identified": self.kept_names,
            "dropped": self.dropped,
            "parallel_pairs": [{"a": a, "b": b, "angle_deg": angle} for a, b, angle in self.parallel_pairs],
            "condition_number": self.condition_number,
            "observability": self.observability,
            "pseudo_inverse_norm": 1.0 / float(self.singular_values[-1]) if self.singular_values.size else None,
        }


def observability_indices(singular_values: np.ndarray, poses: int) -> dict[str, float]:
    """O1-O5 from the singular values of the scaled observation matrix."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0 or s[-1] <= 0:
        return {f"O{k}": 0.0 for k in range(1, 6)}
    smin, smax = s.min(), s.max()
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(poses)),
        "O2": float(smin / smax),
        "O3": float(smin),
        "O4": float(smin**2 / smax),
        "O5": float(1.0 / np.sum(1.0 / s**2)),
    }


def _screen(
    matrix: np.ndarray, names: list[str], keep: list[int] | None, tolerances: np.ndarray | None, effect_tolerance: float
) -> tuple[np.ndarray, dict[str, str]]:
    """Columns of W J with an effect (a boolean mask), and why each other one was dropped.

    No effect: a norm below NO_EFFECT times the largest, or below
    NO_EFFECT_FLOOR.  With ``tolerances`` (m or rad per column), also a
    column whose effect at its tolerance (norm times tolerance) is at most
    ``effect_tolerance`` times the strongest column's (columns of ``keep``
    excepted): unit-norm scaling hides a column's size, and a parameter that
    moves the tool only at second order (its error times the others', at a
    perturbed model: a joint placement's rotation about the joint's own axis)
    looks as independent as any.  Fitting it follows the curvature: lm crawls,
    its steps in the column's scale reach metres (the Disney leg at the
    registration start: columns 1e-7 of the strongest, Gauss-Newton steps of
    100 m), or it wanders to tenths of a radian.
    """
    norms = np.linalg.norm(matrix, axis=0)
    largest = norms.max() if norms.size else 0.0
    effective = norms > max(NO_EFFECT * largest, NO_EFFECT_FLOOR)
    weak = np.zeros(norms.size, dtype=bool)
    if tolerances is not None:
        effects = norms * np.asarray(tolerances, dtype=float)
        weak = effective & (effects <= effect_tolerance * effects.max())
        weak[list(keep or [])] = False  # judged already
        effective &= ~weak
    dropped = {names[k]: "no effect on the measured tool pose" for k in np.flatnonzero(~effective & ~weak)}
    if weak.any():
        second_order = f"effect at manufacturing tolerance below {effect_tolerance:g} of the strongest (second order)"
        dropped.update({names[k]: second_order for k in np.flatnonzero(weak)})
    return effective, dropped


def _dependencies(scaled: np.ndarray, kept: np.ndarray | list[int], others: np.ndarray, names: list[str]) -> dict[str, str]:
    """Why each column of ``others`` was dropped: the kept columns it depends on, largest coefficients first.

    Every dropped column is regressed on the kept ones at once (one
    least-squares solve over the scaled columns); up to three coefficients
    above 1e-6 are named.
    """
    if not others.size:
        return {}
    coefficients = np.linalg.lstsq(scaled[:, kept], scaled[:, others], rcond=None)[0]
    why: dict[str, str] = {}
    for column, k in enumerate(others):
        order = np.argsort(-np.abs(coefficients[:, column]))[:3]
        parts = ", ".join(f"{names[kept[i]]} ({coefficients[i, column]:+.3g})" for i in order if abs(coefficients[i, column]) > 1e-6)
        why[names[k]] = f"depends on {parts}" if parts else "not identifiable from these poses"
    return why


def identify(
    weighted_jacobian: np.ndarray,
    names: list[str],
    poses: int,
    tolerance: float = RANK_TOLERANCE,
    pairs: int = 10,
    keep: list[int] | None = None,
    reasons: bool = True,
    priority: Sequence[Sequence[int]] | None = None,
    prior_sd: np.ndarray | None = None,
    variance: float = 1.0,
    tolerances: np.ndarray | None = None,
    effect_tolerance: float | None = None,
) -> Identification:
    """Identifiable subset of the columns of W J, with reasons for the others.

    ``reasons`` False skips the dependency of each dropped parameter (and
    ``pairs`` = 0 the parallel pairs): for a reference set, only ``kept`` counts.

    ``keep``: columns to keep first (those of an earlier identification, so
    that a re-identification at the estimate only adds parameters and the
    fitted errors keep their carriers); the pivoting then chooses among the
    others, with what ``keep`` spans projected out.

    ``priority``: groups of columns chosen in this order (after ``keep``),
    each by pivoted QR with what the earlier ones span projected out; the
    columns in no group come last.  Of several dependent parameters the one of
    the earliest group is kept (:data:`PRIORITY` is the documented order).

    ``prior_sd``: per column, the SD of the parameter's error before any
    measurement (its manufacturing tolerance, np.inf for none); given, the
    columns added beyond ``keep`` are judged with the noise
    (:func:`noise_limited`, ``variance`` the variance factor the SDs are
    scaled by) and those the data cannot tell from their tolerance dropped.

    ``tolerances``: per column, a plausible error of its parameter (m or rad,
    the manufacturing tolerance); a column whose effect at it is at most
    ``effect_tolerance`` (default ``tolerance``) of the strongest's is
    dropped before the pivoting (:func:`_screen` says why).

    Raises:
        IdentifiabilityError: no parameter at all is identifiable.
    """
    matrix = np.asarray(weighted_jacobian, dtype=float)
    effective, dropped = _screen(matrix, names, keep, tolerances, tolerance if effect_tolerance is None else effect_tolerance)
    norms = np.linalg.norm(matrix, axis=0)
    scales = np.where(effective, 1.0 / np.where(effective, norms, 1.0), 0.0)
    scaled = matrix * scales
    candidates = np.flatnonzero(effective)
    if candidates.size == 0:
        shown = ", ".join(names[:5]) + (" ..." if len(names) > 5 else "")
        raise IdentifiabilityError(f"parameters {shown}", "no requested parameter has any effect on the measurements")
    first = [k for k in (keep or []) if effective[k]]
    kept, relative = _choose(scaled, candidates, first, priority or [], tolerance)
    limited: dict[int, str] = {}
    while prior_sd is not None:
        # A column the noise rules out is left out of the pivoting, and the rest chosen again: where
        # it was picked, another column of the same direction may be told from its tolerance.
        kept, more = noise_limited(matrix, kept, first, np.asarray(prior_sd, dtype=float), variance)
        limited.update(more)
        if not more:
            break
        kept, relative = _choose(scaled, np.setdiff1d(candidates, list(limited)), first, priority or [], tolerance)
    dropped.update({names[k]: reason for k, reason in limited.items()})
    kept_matrix = scaled[:, kept]
    others = np.sort(np.setdiff1d(candidates, [*kept, *limited]))
    if reasons:
        dropped.update(_dependencies(scaled, kept, others, names))
    else:
        dropped.update({names[k]: "dependent on the identified parameters" for k in others})
    singular_values = np.linalg.svd(kept_matrix, compute_uv=False)
    singular_all = np.linalg.svd(scaled[:, candidates], compute_uv=False)
    return Identification(
        list(names),
        kept,
        dropped,
        parallel_pairs(scaled, names, pairs),
        singular_values,
        singular_all,
        float(singular_values[0] / singular_values[-1]),
        observability_indices(singular_values, poses),
        scales,
        relative,
    )


def _choose(
    scaled: np.ndarray, candidates: np.ndarray, first: list[int], priority: Sequence[Sequence[int]], tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Kept columns: ``first``, then each priority group and the rest by pivoted QR on what is left.

    A column is added while its pivot exceeds ``tolerance`` times the first
    pivot (the columns have unit norm, so the reference is about 1).  Also
    returns the relative pivots |R_kk| / reference of every group, in order.
    """
    kept = list(first)
    placed = set(first)
    relative: list[np.ndarray] = []
    groups = [[k for k in group if k in set(candidates.tolist())] for group in priority]
    rest = [k for k in candidates if not any(k in group for group in groups)]
    reference = None
    if first:
        reference = float(np.abs(np.diag(np.linalg.qr(scaled[:, first])[1])).max())
    for group in [*groups, rest]:
        columns = np.array([k for k in group if k not in placed], dtype=int)
        if not columns.size:
            continue
        remainder = scaled[:, columns]
        if kept:
            basis = np.linalg.qr(scaled[:, kept])[0]
            remainder = remainder - basis @ (basis.T @ remainder)
        pivots, diagonal = pivoted_qr(remainder)
        if reference is None:
            reference = float(diagonal[0])
        relative.append(diagonal / reference)
        chosen = columns[pivots[: _leading(diagonal > tolerance * reference)]]
        kept += chosen.tolist()
        placed.update(chosen.tolist())
    return np.sort(np.array(kept, dtype=int)), np.concatenate(relative) if relative else np.zeros(0)


def pivoted_qr(matrix: np.ndarray, tie: float = PIVOT_TIE) -> tuple[np.ndarray, np.ndarray]:
    """Column order and |R_kk| of a QR factorisation with column pivoting whose ties go to the earlier column.

    Businger-Golub pivoting (LAPACK's ``geqp3``, ``scipy.linalg.qr(...,
    pivoting=True)``): each step takes the column of largest norm with the
    chosen ones projected out, except that every candidate within ``tie``
    (relative) of the largest counts as largest and the first of them (in
    column order) is taken.  LAPACK has no such tolerance: of two equal
    candidates it took whichever round-off made larger.  The steps run on
    the triangular factor of an unpivoted QR (the same column norms and
    angles, at most as many rows as columns); each chosen direction is
    projected out twice (classical Gram-Schmidt, orthogonal to round-off).

    Returns:
        (the column permutation, the min(rows, columns) values |R_kk| in
        pivot order; columns left with no norm at all follow in their order
        with R_kk = 0).
    """
    matrix = np.asarray(matrix, dtype=float)
    residual = np.array(np.linalg.qr(matrix, mode="r") if matrix.shape[0] > matrix.shape[1] else matrix, dtype=float)
    steps = min(matrix.shape)
    remaining = np.arange(matrix.shape[1])
    order: list[int] = []
    diagonal = np.zeros(steps)
    for step in range(steps):
        norms = np.linalg.norm(residual[:, remaining], axis=0)
        best = norms.max()
        if not best > 0.0:
            break
        pick = int(np.flatnonzero(norms >= (1.0 - tie) * best)[0])
        unit = residual[:, remaining[pick]] / norms[pick]
        order.append(int(remaining[pick]))
        diagonal[step] = norms[pick]
        remaining = np.delete(remaining, pick)
        block = residual[:, remaining]
        for _ in range(2):
            block -= np.outer(unit, unit @ block)
        residual[:, remaining] = block
    return np.array(order + remaining.tolist(), dtype=int), diagonal


def _leading(mask: np.ndarray) -> int:
    """Number of leading True entries of a boolean vector."""
    return int(np.argmin(mask)) if not mask.all() else mask.size


def noise_limited(
    weighted_jacobian: np.ndarray, kept: np.ndarray, first: list[int], prior_sd: np.ndarray, variance: float = 1.0
) -> tuple[np.ndarray, dict[int, str]]:
    """Of the columns of ``kept`` beyond ``first``, drop those whose SD from these data exceeds ``prior_sd``.

    The SDs of the added parameters are those of a least-squares fit of all
    of ``kept`` (weighted rows, so in the parameters' units, m or rad):
    sqrt(variance diag((A^T A)^-1)), A the added columns with what ``first``
    spans projected out (the Schur complement: the information the added
    columns bring beyond the kept ones).  While the largest ratio SD /
    ``prior_sd`` exceeds 1 that column is dropped and the rest judged again.
    A parameter a tolerance-sized error of which moves the weighted residual
    by less than one noise SD beyond what the others can absorb is not
    identifiable from these data: fitting it follows the noise (or the model's
    curvature) far along a weak direction, to estimates hundreds of
    tolerances away (a rotation of a joint about its own centre, whose only
    effect is second order in the other errors).

    Returns:
        (the kept columns, sorted; {dropped column: reason}).
    """
    added = [int(k) for k in kept if int(k) not in set(first)]
    if not added:
        return kept, {}
    columns = weighted_jacobian[:, added]
    if first:
        basis = np.linalg.qr(weighted_jacobian[:, first])[0]
        columns = columns - basis @ (basis.T @ columns)
    limited: dict[int, str] = {}
    while added:
        sd = np.sqrt(max(variance, 0.0) * np.clip(np.diag(np.linalg.pinv(columns.T @ columns)), 0.0, None))
        ratio = sd / prior_sd[added]
        worst = int(np.argmax(ratio))
        if not ratio[worst] > 1.0:
            break
        limited[added[worst]] = (
            f"not identifiable from these data: its SD from them, {ratio[worst]:.3g} times its manufacturing "
            "tolerance, beyond what the identified parameters explain"
        )
        del added[worst]
        columns = np.delete(columns, worst, axis=1)
    return np.sort(np.array([int(k) for k in kept if int(k) not in limited], dtype=int)), limited


def parallel_pairs(scaled: np.ndarray, names: list[str], count: int = 10) -> list[tuple[str, str, float]]:
    """The ``count`` most parallel column pairs and their angles (deg): the paper's manual check."""
    norms = np.linalg.norm(scaled, axis=0)
    valid = np.flatnonzero(norms > 0)
    if valid.size < 2 or count <= 0:
        return []
    unit = scaled[:, valid] / norms[valid]
    cosine = np.abs(unit.T @ unit)
    i, j = np.triu_indices(valid.size, k=1)
    order = np.argsort(-cosine[i, j])[:count]
    return [
        (names[valid[i[o]]], names[valid[j[o]]], float(np.degrees(np.arccos(min(1.0, cosine[i[o], j[o]])))))
        for o in order
    ]


def reference_tolerance(data: Identification, structural: Identification) -> float | None:
    """The pivot threshold at which the data keep the reference's rank, or None when theirs stands.

    :func:`check_coverage` lets data through whose pivots fall below
    RANK_TOLERANCE but above COVERAGE_SLACK times it for directions the model
    identifies on random workspace poses (``structural``): the directions are
    in the data.  Cut at RANK_TOLERANCE, the fit would leave such a direction
    out and absorb the errors along it into the kept parameters with the
    coefficients of these poses; where other poses excite it the calibrated
    model is off (a Cassie-like leg: 0.23 mm at a test pose for 36 nm on the
    training poses, pivot 1.4e-6 in the data, 3.3e-5 in the reference).  So
    the data are cut just below their r-th largest pivot, r the reference's
    rank: the same number of directions as the reference, no more.
    """
    rank = len(structural.kept)
    pivots = np.sort(data.pivots)[::-1]
    if int(np.sum(pivots > RANK_TOLERANCE)) >= rank or pivots.size < rank or not pivots[rank - 1] > COVERAGE_SLACK * RANK_TOLERANCE:
        return None
    return float(pivots[rank - 1] * (1.0 - 1e-6))  # just below: the same pivot, recomputed, may differ in its last digits


def check_coverage(data: Identification, structural: Identification, poses: int) -> None:
    """Refuse data that cannot identify what the model can (too few poses, poses all alike).

    ``structural`` is the identification of the same parameters on many
    random workspace poses: what the model can identify at all.  When these
    data identify fewer, the parameters they cannot tell apart are named.
    """
    if len(data.kept) >= len(structural.kept):
        return
    if data.pivots.size and int(np.sum(data.pivots > COVERAGE_SLACK * RANK_TOLERANCE)) >= len(structural.kept):
        return  # the directions are there, one pivot just under the threshold
    missing = [name for name in structural.kept_names if name not in data.kept_names]
    shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
    raise IdentifiabilityError(
        f"{poses} poses",
        f"data-coverage check: the data have rank {len(data.kept)} but the model identifies {len(structural.kept)} parameters "
        f"on random workspace poses (relative pivot threshold {RANK_TOLERANCE:g}); "
        f"not identifiable from these poses: {shown}",
        "measure more poses spread over the workspace, or calibrate fewer parameters (--params)",
    )


def reduce_by_angles(
    weighted_jacobian: np.ndarray, names: list[str], poses: int, min_angle_deg: float = 4.0
) -> Identification:
    """The paper's manual reduction (section 5.1), automated.

    While two columns of the scaled matrix are closer than ``min_angle_deg``,
    drop the member of the most parallel pair that comes later in ``names``
    (order the names by priority: the paper keeps the encoder offsets a_v,
    then the most sensitive a_f, then j_f).  Exactly dependent columns (angle
    0) go first.
    """
    matrix = np.asarray(weighted_jacobian, dtype=float)
    norms = np.linalg.norm(matrix, axis=0)
    scales = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)
    scaled = matrix * scales
    kept = [k for k in range(len(names)) if norms[k] > 0]
    dropped = {names[k]: "no effect on the measured tool pose" for k in range(len(names)) if norms[k] == 0}
    while len(kept) > 1:
        sub = scaled[:, kept] / np.linalg.norm(scaled[:, kept], axis=0)
        cosine = np.abs(sub.T @ sub)
        np.fill_diagonal(cosine, 0.0)
        i, j = np.unravel_index(np.argmax(cosine), cosine.shape)
        angle = float(np.degrees(np.arccos(min(1.0, cosine[i, j]))))
        if angle >= min_angle_deg:
            break
        first, second = sorted((kept[i], kept[j]))
        dropped[names[second]] = f"parallel to {names[first]} ({angle:.2f} deg)"
        kept.remove(second)
    kept_array = np.array(kept, dtype=int)
    singular_values = np.linalg.svd(scaled[:, kept_array], compute_uv=False)
    return Identification(
        list(names),
        kept_array,
        dropped,
        parallel_pairs(scaled, names),
        singular_values,
        np.linalg.svd(scaled, compute_uv=False),
        float(singular_values[0] / singular_values[-1]),
        observability_indices(singular_values, poses),
        scales,
    )
