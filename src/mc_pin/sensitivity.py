"""Sensitivity of the tool position to each parameter (the paper's step before estimation).

For parameter i with manufacturing tolerance t_i (``parameters.MANUFACTURING_SD``: 0.1 mm, 0.1 deg),
its sensitivity is the RMS over N workspace poses of |J_pos[:, i]| t_i: the
tool position error (m) a one-SD error of that parameter alone causes.
Kugiumtzis' analysis of MultiCraft (section 2.2) found 10-15 critical leg
parameters out of 160; the ten leg (a_f) parameters ranked highest here are
the paper's "10 critical a_f".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .derivatives import observation_jacobian
from .parameters import ParameterSet
from .simulation import reachable_poses, workspace


@dataclass
class Sensitivity:
    """Parameters ranked by their effect on the tool position (m), largest first."""

    names: list[str]
    groups: list[str]
    values: np.ndarray

    def top(self, count: int, group: str | None = None) -> list[str]:
        """The ``count`` most sensitive parameters (of one group)."""
        return [n for n, g in zip(self.names, self.groups) if group is None or g == group][:count]

    def rows(self) -> list[dict]:
        return [{"parameter": n, "group": g, "rms_position_m": float(v)} for n, g, v in zip(self.names, self.groups, self.values)]


def sensitivity(
    params: ParameterSet, poses: int = 50, seed: int = 0, ranges: dict[str, tuple[float, float]] | None = None
) -> Sensitivity:
    """Rank ``params`` by RMS |J_pos column| x tolerance over ``poses`` random workspace poses."""
    mech = params.mech
    _, readings = reachable_poses(mech, workspace(mech, ranges), np.random.default_rng(seed), poses)
    jacobian = observation_jacobian(mech, params, readings).reshape(poses, 6, len(params))[:, :3]
    effect = np.sqrt(np.mean(np.sum(jacobian**2, axis=1), axis=0)) * params.tolerances
    order = np.argsort(-effect, kind="stable")
    return Sensitivity([params.names[k] for k in order], [params.groups[k] for k in order], effect[order])
