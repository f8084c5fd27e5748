"""Can the loops of a robot.urdf + robot.yaml folder close at all?  Pinocchio and SciPy only, many starts.

    python scripts/closure_multistart.py tests/models/kangaroo_like_2legs --starts 200
    python scripts/closure_multistart.py tests/models/kangaroo_like_2legs --starts 50 --each

An independent check of mc-pin's assembly (it shares no code with mc_pin):
the URDF is read by ``pinocchio.buildModelFromUrdf`` and each robot.yaml pair
of frames ``closed_loop`` by ``model.getFrameId``, as Gepetto's own loader
reads them; then ``scipy.optimize.least_squares`` minimises the stacked
closure residuals over the whole configuration from ``--starts`` random
starts (the neutral configuration first; revolute coordinates uniform in
+-pi rad, prismatic ones in +-0.1 m).  Residuals, in frame A of each pair:
3d, the position of frame B (m); 6d, Pinocchio's log6 of A^-1 B (m, rad).
The Jacobian is analytic (frame Jacobians).  Prints the smallest max |residual|
found, the closure farthest from closed there, and the distribution over starts.
With ``--each``, every closure is also minimised alone first.  Only folders whose yaml has no ``joint_name`` / ``joint_type`` are read as
written (those rebuild joints, which this check does not do).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from scipy.optimize import least_squares

#: Residual evaluations per start (least_squares' max_nfev): a start still above
#: 1e-3 after them sits in a local minimum, not on its way to closing.
MAX_EVALUATIONS = 200


@dataclass(frozen=True)
class Pair:
    """One closure: frames A and B (Pinocchio frame ids) and its type, ``3d`` or ``6d``."""

    name: str
    frame_a: int
    frame_b: int
    kind: str


@dataclass(frozen=True)
class Closest:
    """The outcome of the multi-start search.

    Attributes:
        best: Smallest max |residual| over the starts (m or rad).
        worst_pair: The closure farthest from closed at the best start, and its max |residual|.
        per_start: max |residual| at the end of every start.
    """

    best: float
    worst_pair: tuple[str, float]
    per_start: np.ndarray


def read_pairs(folder: Path) -> tuple[pin.Model, list[Pair]]:
    """The model and the closures of a Gepetto folder, read with Pinocchio and PyYAML only."""
    model = pin.buildModelFromUrdf(str(folder / "robot.urdf"))
    sidecar = yaml.safe_load((folder / "robot.yaml").read_text(encoding="utf-8"))
    if sidecar.get("joint_name"):
        raise SystemExit(f"{folder}: robot.yaml rebuilds joints (joint_name / joint_type): not read as written here")
    pairs = [
        Pair(f"{a} to {b}", model.getFrameId(a), model.getFrameId(b), str(t).lower())
        for (a, b), t in zip(sidecar["closed_loop"], sidecar["type"])
    ]
    return model, pairs


class Residual:
    """Stacked closure residual of a configuration v (a tangent vector from the neutral configuration) and its Jacobian."""

    def __init__(self, model: pin.Model, pairs: list[Pair]) -> None:
        self.model, self.pairs, self.data = model, pairs, model.createData()
        self.q0 = pin.neutral(model)

    def _kinematics(self, v: np.ndarray) -> np.ndarray:
        q = pin.integrate(self.model, self.q0, v)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return q

    def __call__(self, v: np.ndarray) -> np.ndarray:
        self._kinematics(v)
        return np.concatenate([self._error(p)[0] for p in self.pairs])

    def _error(self, pair: Pair) -> tuple[np.ndarray, pin.SE3]:
        a_to_b = self.data.oMf[pair.frame_a].actInv(self.data.oMf[pair.frame_b])
        return (a_to_b.translation if pair.kind == "3d" else pin.log6(a_to_b).vector), a_to_b

    def jacobian(self, v: np.ndarray) -> np.ndarray:
        """d residual / dv: frame Jacobians of A and B, in A's axes; the 6d rows through Jlog6."""
        self._kinematics(v)
        rows = []
        for pair in self.pairs:
            _, a_to_b = self._error(pair)
            j_a = pin.getFrameJacobian(self.model, self.data, pair.frame_a, pin.LOCAL)
            j_b = pin.getFrameJacobian(self.model, self.data, pair.frame_b, pin.LOCAL)
            # Body twist of B relative to A, in B's axes: J_B - Ad(B^-1 A) J_A.
            relative = j_b - a_to_b.inverse().action @ j_a
            if pair.kind == "3d":
                rows.append(a_to_b.rotation @ relative[:3])  # d(p_B in A) = R_AB v_B
            else:
                rows.append(pin.Jlog6(a_to_b) @ relative)
        # The columns are along pin.integrate from q0 + v, i.e. d/dv of integrate(q0, v) = Jintegrate.
        return np.vstack(rows) @ pin.dIntegrate(self.model, self.q0, v, pin.ArgumentPosition.ARG1)


def starts(model: pin.Model, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """The neutral configuration, then random ones: revolute coordinates in +-pi rad, prismatic in +-0.1 m."""
    half = np.full(model.nv, np.pi)
    for joint in model.joints[1:]:
        if joint.shortname().startswith("JointModelP"):
            half[joint.idx_v : joint.idx_v + joint.nv] = 0.1
    return [np.zeros(model.nv)] + [rng.uniform(-half, half) for _ in range(count - 1)]


def closest(folder: Path, count: int, seed: int = 0, only: str | None = None) -> Closest:
    """Minimise the closure residual from ``count`` starts; the smallest max |residual| and where it stays open.

    ``only``: the closures whose pair name (``<frame A> to <frame B>``) contains it, the others left out.
    """
    model, pairs = read_pairs(folder)
    if only is not None:
        pairs = [pair for pair in pairs if only in pair.name]
        if not pairs:
            raise SystemExit(f"{folder}: no closure pair named like '{only}'")
    residual = Residual(model, pairs)
    ends = []
    for v in starts(model, count, np.random.default_rng(seed)):
        ends.append(least_squares(residual, v, jac=residual.jacobian, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=MAX_EVALUATIONS).x)
    per_start = np.array([np.abs(residual(v)).max() for v in ends])
    best = ends[int(np.argmin(per_start))]
    residual(best)
    errors = [(pair.name, float(np.abs(residual._error(pair)[0]).max())) for pair in pairs]
    return Closest(float(per_start.min()), max(errors, key=lambda e: e[1]), per_start)


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--starts", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", help="only the closures whose '<frame A> to <frame B>' contains this text")
    parser.add_argument("--each", action="store_true", help="also every closure alone (a loop that cannot close alone never closes)")
    args = parser.parse_args(argv)
    began = time.perf_counter()
    if args.each:
        _, pairs = read_pairs(args.folder)
        for pair in pairs:
            alone = closest(args.folder, args.starts, args.seed, pair.name)
            print(f"{pair.name} ({pair.kind}) alone: smallest max |residual| {alone.best:.4g}")
    result = closest(args.folder, args.starts, args.seed, args.only)
    quantiles = np.quantile(result.per_start, [0.0, 0.1, 0.5, 0.9])
    which = f" (closures like '{args.only}')" if args.only else ""
    print(f"{args.folder}{which}: {args.starts} starts, {time.perf_counter() - began:.1f} s")
    print(f"smallest max |closure residual|: {result.best:.4g} (m or rad)")
    print(f"farthest from closed there: {result.worst_pair[0]}, {result.worst_pair[1]:.4g}")
    print("max |residual| over starts, min / 10 % / median / 90 %: " + " / ".join(f"{x:.4g}" for x in quantiles))


if __name__ == "__main__":
    main(sys.argv[1:])
