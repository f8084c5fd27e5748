"""Choosing calibration poses: greedy selection then DETMAX-style exchange.

From M candidate poses (drawn from the calibration workspace) choose K that
maximise an observability criterion of the stacked, scaled observation matrix
over the identifiable parameters (identified on all candidates):

- ``D`` and ``O1``: log det(A), A = sum_k J_k^T J_k the information matrix
  (O1, Borm-Menq, is det(A)^(1/2L) / sqrt(K): for a fixed K both rank pose
  sets alike);
- ``O3``: the smallest singular value of the stacked matrix, sqrt(lambda_min(A)).

Greedy: add the candidate that raises the criterion most (A regularised by
1e-9 I until it has full rank).  Exchange (Mitchell's DETMAX, one pose at a
time): swap a chosen pose for a candidate while that raises the criterion,
for a bounded number of passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .derivatives import observation_jacobian
from .exceptions import KinematicsError, ParameterError
from .identification import identify, observability_indices
from .parameters import ParameterSet
from .simulation import Workspace

CRITERIA = ("O1", "O3", "D")


class Criterion:
    """The observability of any pose set, over fixed identifiable columns and scales.

    Built from the candidate set so that planned and random pose sets are
    compared on the same parameters and the same column scaling.
    """

    def __init__(self, params: ParameterSet, readings: np.ndarray, position_only: bool, jobs: int = 1) -> None:
        self.params, self.rows, self.jobs = params, 3 if position_only else 6, jobs
        blocks = self.blocks(readings, scaled=False)
        identification = identify(blocks.reshape(-1, len(params)), params.names, len(readings))
        self.kept = identification.kept
        self.scales = identification.scales[self.kept]

    def blocks(self, readings: np.ndarray, scaled: bool = True) -> np.ndarray:
        """Per pose, the (scaled, kept-column) observation rows: K x rows x L."""
        params = self.params
        if self.jobs > 1 and len(readings) > 1:
            from joblib import Parallel, delayed

            from .threads import single_threaded
            from .workers import parallel

            chunks = np.array_split(readings, min(self.jobs, len(readings)))
            with parallel():
                parts = Parallel(n_jobs=self.jobs)(delayed(single_threaded)(observation_jacobian, params.mech, params, c) for c in chunks)
            jacobian = np.vstack(parts)
        else:
            jacobian = observation_jacobian(params.mech, params, readings)
        blocks = jacobian.reshape(len(readings), 6, len(params))[:, : self.rows]
        return blocks[:, :, self.kept] * self.scales if scaled else blocks

    def observability(self, readings: np.ndarray) -> dict[str, float]:
        """O1-O5 of a pose set."""
        matrix = self.blocks(readings).reshape(-1, len(self.kept))
        return observability_indices(np.linalg.svd(matrix, compute_uv=False), len(readings))


@dataclass
class Plan:
    """Chosen poses.

    Attributes:
        index: Chosen candidate indices.
        draws: Their coordinates (arm joints or actuator values).
        readings: Their commanded encoder readings.
        criterion: The criterion name; ``measure`` evaluates any pose set.
        observability: O1-O5 of the chosen set.
    """

    index: np.ndarray
    draws: np.ndarray
    readings: np.ndarray
    criterion: str
    measure: Criterion
    observability: dict[str, float]


def _score(information: np.ndarray, criterion: str) -> float:
    if criterion == "O3":
        return float(np.sqrt(max(np.linalg.eigvalsh(information)[0], 0.0)))
    sign, logdet = np.linalg.slogdet(information)
    return float(logdet) if sign > 0 else -np.inf


def plan(
    params: ParameterSet,
    space: Workspace,
    poses: int,
    candidates: int = 300,
    criterion: str = "O1",
    rng: np.random.Generator | None = None,
    position_only: bool = False,
    exchange_passes: int = 2,
    progress=None,
    jobs: int = 1,
) -> Plan:
    """Choose ``poses`` of ``candidates`` random poses of ``space``: greedy, then DETMAX exchanges.

    ``jobs`` > 1 computes the candidates' Jacobians in parallel (joblib).
    """
    if criterion not in CRITERIA:
        raise ParameterError(criterion, "unknown criterion", "O1, O3 or D")
    if poses > candidates:
        raise ParameterError("--poses", f"cannot choose {poses} of {candidates} candidates")
    draws, readings = _candidates(params.mech, space, rng or np.random.default_rng(0), candidates)
    try:
        measure = Criterion(params, readings, position_only, jobs)
        scaled = measure.blocks(readings)
    except KinematicsError as error:  # a candidate the fit's g cannot solve: the error names the robot file
        where = error.where if params.mech.source in error.where else f"{params.mech.source}: candidate {error.where}"
        raise KinematicsError(where, error.what, error.hint) from error
    infos = np.einsum("kri,krj->kij", scaled, scaled)
    chosen, information = _greedy(infos, scaled.shape[1], poses, criterion, progress)
    chosen = _exchanged(infos, chosen, information, criterion, exchange_passes)
    index = np.array(chosen, dtype=int)
    return Plan(index, draws[index], readings[index], criterion, measure, measure.observability(readings[index]))


def _candidates(mech, space: Workspace, rng: np.random.Generator, candidates: int) -> tuple[np.ndarray, np.ndarray]:
    """``candidates`` reachable draws of ``space`` and their encoder readings, drawn as ``simulate`` draws its
    poses (:func:`mc_pin.simulation.reachable_poses`: the same assembly branch, unreachable draws redrawn).

    Raises:
        KinematicsError: naming the robot file, when too few draws can be reached.
    """
    from .simulation import reachable_poses

    return reachable_poses(mech, space, rng, candidates)


def _greedy(infos: np.ndarray, rows: int, poses: int, criterion: str, progress=None) -> tuple[list[int], np.ndarray]:
    """Add the candidate that most improves the criterion, ``poses`` times (D-optimal until the information has full rank).

    Returns the chosen candidates and their information matrix (sum of ``infos``).
    """
    size = infos.shape[1]
    chosen: list[int] = []
    information = 1e-9 * np.eye(size)
    for step in range(poses):
        rule = "D" if len(chosen) * rows < size else criterion
        scores = [(_score(information + infos[k], rule), k) for k in range(len(infos)) if k not in chosen]
        best = max(scores)[1]
        chosen.append(best)
        information = information + infos[best]
        if progress is not None:
            progress(step + 1)
    information -= 1e-9 * np.eye(size)
    return chosen, information


def _exchanged(infos: np.ndarray, chosen: list[int], information: np.ndarray, criterion: str, passes: int) -> list[int]:
    """DETMAX: swap a chosen pose (``information``: of the chosen) for the best candidate while the
    criterion improves, at most ``passes`` sweeps."""
    chosen = list(chosen)
    current = _score(information, criterion)
    for _ in range(passes):
        improved = False
        for position, k in enumerate(list(chosen)):
            without = information - infos[k]
            score, candidate = max((_score(without + infos[c], criterion), c) for c in range(len(infos)) if c not in chosen)
            if score > current + 1e-12 * max(1.0, abs(current)):
                chosen[position], information, current, improved = candidate, without + infos[candidate], score, True
        if not improved:
            break
    return chosen


def random_observability(result: Plan, space: Workspace, rng: np.random.Generator) -> dict[str, float]:
    """O1-O5 of as many random reachable poses of ``space`` as ``result`` chose: the baseline a plan is compared with."""
    from .simulation import reachable_poses

    _, readings = reachable_poses(result.measure.params.mech, space, rng, len(result.readings))
    return result.measure.observability(readings)


def poses_csv(result: Plan, space: Workspace) -> str:
    """The POSES.csv text of a plan: ``pose``, the arm joints (arm-space plans), then the commanded actuators (m, rad)."""
    mech = result.measure.params.mech
    arm = space.space == "arm"
    header = ["pose"] + ([j.name for j in mech.arm] if arm else []) + [j.name for j in mech.actuated]
    lines = [",".join(header)]
    for k, (draw, reading) in enumerate(zip(result.draws, result.readings)):
        values = (list(draw) if arm else []) + list(reading)
        lines.append(",".join([f"p{k:03d}"] + [f"{v:.17g}" for v in values]))
    return "\n".join(lines) + "\n"
