"""The observation-Jacobian methods compared at the same poses: agreement and time.

:func:`compare_methods` evaluates :func:`~mc_pin.derivatives.observation_jacobian`
by each of :data:`~mc_pin.derivatives.METHODS` (the paper's eqs. 8-10 and
31-33, Pinocchio's frame Jacobians, CasADi autodiff, central finite
differences) one pose at a time, and reports for each its largest relative
difference from Pinocchio's over the poses (max |A - B| / max |B| per pose)
and its median time per pose (s; the median leaves out one-time set-up such
as the CasADi build; finite differences: one call over the poses, divided by
their number).  A method that does not apply (the paper's, on arm
joints that are not independent coordinates) reports None.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .derivatives import METHODS, observation_jacobian
from .exceptions import NotIndependentError
from .mechanism import Mechanism
from .parameters import ParameterSet

#: The method the others are compared with (it works on every mechanism).
REFERENCE = "pinocchio"
#: Methods timed in one call over all poses (:func:`_timed`).
ONE_CALL = ("finite_diff",)


@dataclass(frozen=True)
class MethodComparison:
    """The methods at ``poses`` poses over ``parameters`` parameters.

    Attributes:
        max_rel_diff: Per method but the reference, the largest relative
            difference from the reference over the poses, or None (not applicable).
        seconds_per_pose: Per method, its median time per pose (s), or None.
    """

    poses: int
    parameters: int
    max_rel_diff: dict[str, float | None]
    seconds_per_pose: dict[str, float | None]

    def ratio(self, method: str) -> float:
        """Time per pose relative to the reference (NaN for a method that does not apply)."""
        seconds, reference = self.seconds_per_pose[method], self.seconds_per_pose[REFERENCE]
        return float("nan") if seconds is None or reference is None else seconds / reference


def compare_methods(
    mech: Mechanism, params: ParameterSet, readings: np.ndarray, progress: Callable[[str, int], None] | None = None
) -> MethodComparison:
    """Every method of :data:`~mc_pin.derivatives.METHODS` at the encoder readings (K x m) of K poses.

    ``progress(method, done)`` is called as each method starts and after each
    pose, ``done`` counting poses over all methods so far.
    """
    poses = len(readings)
    blocks: dict[str, np.ndarray | None] = {}
    seconds: dict[str, float | None] = {}
    for done, method in enumerate(METHODS):
        if progress is not None:
            progress(method, done * poses)
        blocks[method], seconds[method] = _timed(mech, params, readings, method, progress, done * poses)
    reference = blocks[REFERENCE]
    assert reference is not None
    diff: dict[str, float | None] = {}
    for method in METHODS:
        result = blocks[method]
        if method != REFERENCE:
            pairs = [] if result is None else zip(np.split(result, poses), np.split(reference, poses))
            diff[method] = None if result is None else float(max(np.abs(a - b).max() / np.abs(b).max() for a, b in pairs))
    return MethodComparison(poses=poses, parameters=len(params), max_rel_diff=diff, seconds_per_pose=seconds)


def _timed(
    mech: Mechanism, params: ParameterSet, readings: np.ndarray, method: str, progress: Callable[[str, int], None] | None, done: int
) -> tuple[np.ndarray | None, float | None]:
    """The stacked (6K x n) Jacobian by ``method`` and its median time per pose (s); (None, None) where it does not apply.

    Finite differences run once over the K poses, their time divided by K:
    the 2P perturbed mechanisms (``ParameterSet.apply``, each assembled and
    analysed) serve every pose, as they do in use, and per pose they would
    dominate the differences' own cost K times over.
    """
    if method in ONE_CALL:
        start = time.perf_counter()
        stacked = observation_jacobian(mech, params, readings, method)
        if progress is not None:
            progress(method, done + len(readings))
        return stacked, (time.perf_counter() - start) / len(readings)
    blocks, times = [], []
    try:
        for k, reading in enumerate(readings):  # one call per pose: the median leaves out one-time set-up
            start = time.perf_counter()
            blocks.append(observation_jacobian(mech, params, reading, method))
            times.append(time.perf_counter() - start)
            if progress is not None:
                progress(method, done + k + 1)
    except NotIndependentError:
        return None, None
    return np.vstack(blocks), float(np.median(times))


__all__ = ["MethodComparison", "compare_methods", "REFERENCE"]
