"""The calibration problem: the weighted residual of one data set and its Jacobian.

Residual of pose k (world, i.e. measurement, frame; m and rad), in this order:

- marker 1, the tool point: p_k - p_k^M (3 rows);
- the orientation, when measured: log3(R_k (R_k^M)^T) (3 rows);
- markers 2..M, points o_m rigidly on the tool (tool-frame coordinates):
  p_k + R_k o_m - p_km^M (3 rows each).

Each row is divided by its measurement SD.  The unknowns are the errors of a
:class:`~mc_pin.parameters.ParameterSet` (geometry, the mechanism's) followed
by the marker offsets o_2..o_M (``marker2.x`` ...; not part of the robot, so
never exported).  Their columns: the observation Jacobian of
:mod:`mc_pin.derivatives` at the tool point (twist [linear; angular], world
axes), moved to each marker point (v - skew(R o_m) w), and R_k for o_m.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from . import batched
from .exceptions import EstimationError, RobotFileError
from .measurements import Measurements
from .mechanism import Mechanism
from .parameters import ParameterSet
from .streaming import Factor, leverage_basis

#: Default measurement standard deviations when neither the file nor the user
#: states them: 0.1 mm and 0.01 deg (the paper's study, row 2).
DEFAULT_SD_POS = 1e-4
DEFAULT_SD_ROT = float(np.deg2rad(0.01))
#: Intermediate models of the fit let arm joints and actuators pass their
#: limits by this fraction of the range (see Mechanism.arm_limit_margin).
ESTIMATION_ARM_MARGIN = 0.05
#: Jacobians larger than this (bytes) are memoised at two points only.
MEMO_JACOBIAN_BYTES = 32 * 2**20
#: A weighted Jacobian (rows x unknowns) larger than this (bytes) is never held:
#: with the linear loss each evaluation streams it, pose chunk by pose chunk,
#: into the triangular factor of its normal equations (:mod:`mc_pin.streaming`);
#: 64 MB is about 1,400 MultiCraft poses with every parameter.
STREAM_BYTES = 64 * 2**20
#: Poses per chunk of a streamed evaluation (a chunk's rows: 6 x 64 x unknowns doubles).
STREAM_POSES = 64
#: A fit evaluation's g from a pose's previous solution is kept when it moved no configuration
#: coordinate more than this (rad or m); else the pose is solved from the nominal's configuration.
#: Between evaluations the parameters move a little and so do the solutions; a solve that lands
#: on another assembly branch (a leg flipped) jumps by far more.
WARM_START_STEP = 0.1
#: Poses per batched closure solve (the starts from home, each evaluation's g): its
#: arrays and the solutions held grow with the poses.
SOLVE_BLOCK = 4096
#: Each pose's closure inverse from its last solve (:attr:`mc_pin.closure.Solution.inverse`) is kept for
#: the next evaluation's chord steps while all of them take at most this many bytes (MultiCraft:
#: 1.8 kB a pose, about 37,000 poses); beyond, each evaluation's g starts from configurations alone.
CARRY_INVERSE_BYTES = 64 * 2**20


@dataclass(frozen=True)
class Noise:
    """The measurement standard deviations and whether anyone stated them.

    Attributes:
        sd_pos: Position SD (m) where the file has no ``sd_pos``.
        sd_rot: Rotation SD (rad) where the file has no ``sd_rot``.
        stated: True when the file or the user gave them; False for the
            defaults (the fit test then uses absolute bounds instead).
        estimated: True when sd_rot was set from the data's variance
            components (:mod:`mc_pin.variance`), sd_pos keeping its default.
    """

    sd_pos: float = DEFAULT_SD_POS
    sd_rot: float = DEFAULT_SD_ROT
    stated: bool = False
    estimated: bool = False


@dataclass
class Residuals:
    """One evaluation of the problem.

    Attributes:
        mechanism: The mechanism with the errors applied.
        weighted: Weighted residual (rows / SD, rejected poses 0).
        jacobian: Weighted Jacobian (rows x unknowns), or None (not asked
            for, or streamed: then ``factor``).
        position_errors: (K, M, 3) model minus measured marker positions (m).
        rotation_errors: (K, 3) log3 of model times measured^T (rad), or None.
        factor: A streamed evaluation's (A, b) (:meth:`Factor.compressed`:
            A^T A = J^T J, A^T b = J^T r, |b| = |r|), else None.
        configurations: Per pose, the configuration q of g there (rad, m),
            or None (a point the model cannot assemble).
    """

    mechanism: Mechanism | None
    weighted: np.ndarray
    jacobian: np.ndarray | None
    position_errors: np.ndarray
    rotation_errors: np.ndarray | None
    factor: tuple[np.ndarray, np.ndarray] | None = None
    configurations: list[np.ndarray] | None = None

    def compressed(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) with J's normal equations and r's norm: (J, r) itself when held, else the streamed factor's."""
        if self.factor is not None:
            return self.factor
        if self.jacobian is None:
            raise ValueError("an evaluation without its Jacobian has no normal equations")
        return self.jacobian, self.weighted


class Problem:
    """The calibration problem: a mechanism, parameters and one data set."""

    def __init__(self, nominal: Mechanism, params: ParameterSet, data: Measurements, noise: Noise = Noise()) -> None:
        self.nominal, self.params, self.data, self.noise = nominal, params, data, noise
        self.rows = data.rows_per_pose
        self.markers = data.marker_count
        self.marker_names = [f"marker{m}.{a}" for m in range(2, self.markers + 1) for a in "xyz"]
        self.measured = data.tool_poses()
        self.measured_points = data.marker_positions
        self._measured_rotation = np.array([pose.rotation for pose in self.measured]).reshape(-1, 3, 3)
        self._measured_translation = np.array([pose.translation for pose in self.measured]).reshape(-1, 3)
        pos = data.sd_pos if data.sd_pos is not None else np.full(len(data), noise.sd_pos)
        rot = data.sd_rot if data.sd_rot is not None else np.full(len(data), noise.sd_rot)
        blocks = [pos, pos, pos] + ([] if data.position_only else [rot, rot, rot]) + [pos] * (3 * (self.markers - 1))
        self.row_sd = np.column_stack(blocks).reshape(-1)
        #: 1 for rows in use, 0 for rows of poses rejected as outliers.
        self.row_weight = np.ones(self.row_sd.size)
        #: Weighted Jacobians above this size (bytes) are streamed, this many poses a chunk.
        self.stream_bytes, self.stream_poses = STREAM_BYTES, STREAM_POSES
        #: Evaluations computed (memo hits not counted), and a callback given their count after each
        #: streamed one (a long command's progress: one evaluation of 100,000 poses takes seconds).
        self.evaluations = 0
        self.on_evaluation: Callable[[int], object] | None = None
        #: Start of g at each pose: the nominal's configuration, solved from home (set on the first solve).
        self._guesses: list[np.ndarray | None] | None = None
        #: ... or, once a fit has accepted a point (:meth:`follow`), the configurations there.
        self._branch: list[np.ndarray] | None = None
        #: Each pose's last continued configuration: the next evaluation's start there (see _solve).
        self._previous: list[np.ndarray | None] | None = None
        #: Each pose's closure inverse from its last solve (None: not kept, see CARRY_INVERSE_BYTES).
        self._inverses: list[np.ndarray | None] | None = None
        self._where_list: list[str] | None = None
        self._memo: dict[tuple, Residuals] = {}

    @property
    def extra(self) -> int:
        """Number of marker-offset unknowns after the geometric ones."""
        return len(self.marker_names)

    def names(self, params: ParameterSet) -> list[str]:
        """Names of the unknowns of ``params``: its names, then the marker offsets."""
        return params.names + self.marker_names

    def rotation_rows(self) -> np.ndarray:
        """Mask of the orientation rows."""
        mask = np.zeros(self.rows, dtype=bool)
        if not self.data.position_only:
            mask[3:6] = True
        return np.tile(mask, len(self.data))

    def streams(self, width: int, loss: str = "linear") -> bool:
        """Whether a Jacobian of ``width`` unknowns is streamed (too large to hold; only with the linear loss)."""
        return loss == "linear" and len(self.data) * self.rows * width * 8 > self.stream_bytes

    @property
    def following(self) -> bool:
        """Whether a fit has accepted a point (:meth:`follow`): g then starts from the configurations there."""
        return self._branch is not None

    def used_poses(self) -> np.ndarray:
        """Mask of the poses in use (not rejected)."""
        return self.row_weight.reshape(len(self.data), self.rows)[:, 0] > 0

    def evaluate(
        self, params: ParameterSet, vector: np.ndarray, jacobian: bool = True, trial: bool = False, dense: bool = False
    ) -> Residuals:
        """The residual at unknowns ``vector`` = [errors of ``params``; marker offsets] (m, rad).

        With ``jacobian``, its weighted Jacobian too: held whole, or, when
        larger than ``stream_bytes`` and not ``dense`` (robust losses need
        the rows), streamed into :attr:`Residuals.factor`.  A ``trial`` point
        of the solver that the model cannot assemble (an offset step beyond
        an actuator limit) gives an infinite residual, which makes the trust
        region shrink, instead of an error; so does, once the fit follows a
        branch (:meth:`follow`), a pose that g cannot solve from its
        configuration there (no start from home, which may be another branch).
        """
        vector = np.asarray(vector, dtype=float)
        width = len(params) + self.extra
        stream = jacobian and not dense and self.streams(width)
        key = (tuple(params.names), vector.tobytes(), self.row_weight.tobytes())
        known = self._memo.get(key)
        if known is not None and (not jacobian or known.jacobian is not None or (stream and known.factor is not None)):
            return known  # the solver's last points, the final covariance: each evaluated once
        self.evaluations += 1
        try:
            result = self._evaluate(params, vector, jacobian, Factor(width) if stream else None, stay=trial and self._branch is not None)
        except EstimationError:
            if not trial:
                raise
            size = len(self.data) * self.rows
            inf = np.full(size, np.inf)
            factor = (np.zeros((width + 1, width)), np.full(width + 1, np.inf)) if stream else None
            zeros = None if stream else np.zeros((size, width))
            return Residuals(None, inf, zeros, np.full((len(self.data), self.markers, 3), np.inf), None, factor)
        if stream and self.on_evaluation is not None:
            self.on_evaluation(self.evaluations)
        # Four points (least_squares' last ones, the final covariance), or two when
        # the Jacobians are large: memory stays a few Jacobians, not a growing list.
        held = 4 if result.jacobian is None or result.jacobian.nbytes <= MEMO_JACOBIAN_BYTES else 2
        while len(self._memo) >= held:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = result
        return result

    def pose_leverages(self, params: ParameterSet, vector: np.ndarray, relative: float) -> np.ndarray:
        """(K, rows, rows): the pose blocks H_kk = J_k (J^T J)^+ J_k^T of the weighted Jacobian's hat matrix at ``vector``.

        The pseudo-inverse keeps the singular values above ``relative`` times
        the largest.  From J's left singular vectors when J is held; streamed,
        by a second pass over the pose chunks (:func:`~mc_pin.streaming.leverage_basis`).
        """
        residuals = self.evaluate(params, vector)
        count, rows = len(self.data), self.rows
        if residuals.jacobian is not None:
            u, singular, _ = np.linalg.svd(residuals.jacobian, full_matrices=False)
            basis = u[:, singular > singular[0] * relative] if singular.size else u[:, :0]
            blocks = basis.reshape(count, rows, -1)
            return np.einsum("kir,kjr->kij", blocks, blocks)
        mapping, _ = leverage_basis(residuals.compressed()[0], relative)
        out = np.empty((count, rows, rows))

        def consume(chunk: slice, jacobian_rows: np.ndarray, _: np.ndarray) -> None:
            block = (jacobian_rows @ mapping).reshape(-1, rows, mapping.shape[1])
            out[chunk] = np.einsum("kir,kjr->kij", block, block)

        self._evaluate(params, vector, True, consume)
        return out

    def _evaluate(self, params: ParameterSet, vector: np.ndarray, jacobian: bool, sink=None, stay: bool = False) -> Residuals:
        """The residual and, with ``jacobian``, the weighted Jacobian: held, or each pose chunk's rows
        given to ``sink`` (a :class:`Factor`, whose (A, b) the result carries, or a callable
        ``sink(poses, weighted rows, weighted residual)``); ``stay``: g solved from the branch only (:meth:`_solve`)."""
        delta, offsets = vector[: len(params)], vector[len(params) :].reshape(-1, 3)
        try:
            # Zero errors: the nominal itself, not a rebuilt copy (round-off in the copy can
            # move a far pose across the edge of Newton's basin, where the nominal was solved).
            mech = params.apply(delta) if len(params) and np.any(delta) else self.nominal
        except RobotFileError as error:  # the values tried, not the robot file, are at fault
            raise EstimationError(
                f"{self.data.source}: parameter values tried by the fit",
                f"the model cannot be assembled with them: {error.what}",
                "the estimate left the range the loops can absorb; check the data or the model",
            ) from error
        mech.arm_limit_margin = ESTIMATION_ARM_MARGIN  # measured poses were reached: limits must not veto them
        count, orientation = len(self.data), not self.data.position_only
        scale = self.row_weight / self.row_sd
        residual = np.empty((count, self.rows))
        matrix = np.zeros((count, self.rows, len(params) + self.extra)) if jacobian and sink is None else None
        positions = np.empty((count, self.markers, 3))
        rotations = np.empty((count, 3)) if orientation else None
        give = (lambda _, rows, residual: sink.add(rows, residual)) if isinstance(sink, Factor) else sink
        # Poses in chunks: each chunk's kinematics (Pinocchio once per pose, the
        # closure Jacobians of the solves) serve its residual and Jacobian rows.
        # g is solved a block of whole chunks at a time (a pose's solution, with its
        # closure Jacobian, is about 4 kB: 400 MB at K = 100,000 if all were held).
        step = batched.CHUNK if sink is None else self.stream_poses
        block_size, begin = -(-SOLVE_BLOCK // step) * step, 0
        held: list = []
        configurations: list[np.ndarray] = []
        for start in range(0, count, step):
            chunk = slice(start, min(start + step, count))
            if start >= begin + len(held):
                begin, held = start, self._solve(mech, slice(start, min(start + block_size, count)), stay)
                configurations += [s.q for s in held]
            solved = held[chunk.start - begin : chunk.stop - begin]
            kin = batched.pose_kinematics(mech, [s.q for s in solved], [s.jacobian for s in solved], batched.solution_inverses(mech, solved))
            errors = batched.tool_pose_errors(kin, self._measured_rotation[chunk], self._measured_translation[chunk])
            arms = np.einsum("kij,mj->kmi", kin.tool_rotation, offsets)  # R_k o_m
            positions[chunk, 0] = errors[:, :3]
            positions[chunk, 1:] = kin.tool_translation[:, None, :] + arms - self.measured_points[chunk, 1:]
            parts = [errors[:, :3]] + ([errors[:, 3:]] if orientation else []) + [positions[chunk, 1:].reshape(errors.shape[0], -1)]
            residual[chunk] = np.concatenate(parts, axis=1)
            if rotations is not None:
                rotations[chunk] = errors[:, 3:]
            if matrix is not None:
                matrix[chunk] = self._jacobian_rows(mech, params, delta, kin, arms, chunk)
            elif give is not None and jacobian:
                rows = scale[chunk.start * self.rows : chunk.stop * self.rows]
                block = self._jacobian_rows(mech, params, delta, kin, arms, chunk).reshape(rows.size, -1)
                give(chunk, block * rows[:, None], residual[chunk].reshape(-1) * rows)
        weighted = residual.reshape(-1) * scale
        weighted_jacobian = None
        if matrix is not None:  # scaled in place: one (rows x unknowns) array, not two
            weighted_jacobian = matrix.reshape(weighted.size, -1)
            weighted_jacobian *= scale[:, None]
        factor = sink.compressed() if isinstance(sink, Factor) else None
        return Residuals(mech, weighted, weighted_jacobian, positions, rotations, factor, configurations)

    def _jacobian_rows(self, mech: Mechanism, params: ParameterSet, delta: np.ndarray, kin, arms: np.ndarray, chunk: slice) -> np.ndarray:
        """(chunk, rows, unknowns): tool point, [rotation], other markers (v - skew(R o_m) w), R_k for o_m."""
        twists = batched.observation_jacobians(mech, params, delta, kin)  # (chunk, 6, P)
        size, width = len(params), len(params) + self.extra
        block = np.zeros((twists.shape[0], self.rows, width))
        block[:, :3, :size] = twists[:, :3]
        row = 3
        if not self.data.position_only:
            # The rotation residual is log3(M), M = R R_meas^T: a world rotation
            # omega changes it by Jlog3(M) M^T omega (the identity only at M = I;
            # without it the fit converges linearly where the residual is large).
            rotation_error = kin.tool_rotation @ self._measured_rotation[chunk].transpose(0, 2, 1)
            maps = np.array([pin.Jlog3(m) for m in rotation_error]) @ rotation_error.transpose(0, 2, 1)
            block[:, 3:6, :size] = maps @ twists[:, 3:]
            row = 6
        for m in range(self.markers - 1):
            skew = np.array([pin.skew(arm) for arm in arms[:, m]])
            block[:, row : row + 3, :size] = twists[:, :3] - skew @ twists[:, 3:]
            block[:, row : row + 3, size + 3 * m : size + 3 * m + 3] = kin.tool_rotation
            row += 3
        return block

    def _solve(self, mech: Mechanism, poses: slice = slice(None), stay: bool = False) -> list:
        """g at the poses ``poses`` (all): closure Solutions in pose order, each on the branch the fit follows.

        A pose's branch is its configuration at the fit's last accepted point
        (:meth:`follow`), or, before a fit accepted one, the nominal's there,
        solved from home once.  Its solve starts from the pose's last
        *continued* solution (:meth:`_warm`), else from its branch.  Starts
        never come from another pose, nor from a solve that jumped: a trial
        point far off can put a leg on its other assembly branch, and a fit
        warm-started from there stays on it (lm then stops at a minimum tens
        of millimetres off, on Gepetto's Cassie-like leg).  ``stay``: from the
        branch only, no start from home (:meth:`follow`).

        Raises EstimationError naming the first pose the model cannot reach.
        """
        wheres = self._wheres()[poses]
        readings = self.data.readings[poses] + mech.offsets
        rows = np.arange(len(self.data))[poses]
        branch: list[np.ndarray | None] = self.starts() if self._branch is None else list(self._branch)
        solutions = self._warm(mech, readings, rows, wheres, branch)
        cold = [i for i, solution in enumerate(solutions) if solution is None]
        if cold:
            found, errors = mech.solver.solutions_from_actuators(
                readings[cold], [branch[rows[i]] for i in cold], [wheres[i] for i in cold], first_error=True, stay=stay, keep_inverses=True
            )
            if errors:
                k = min(errors)
                why = f"the model cannot reach this pose: {errors[k].what}"
                raise EstimationError(wheres[cold[k]], why, "check the data or the model") from errors[k]
            for i, solution in zip(cold, found):
                solutions[i] = solution
                if solution is not None and self._inverses is not None and self._previous is not None and self._previous[rows[i]] is branch[rows[i]]:
                    self._inverses[rows[i]] = _own(solution.inverse)  # solved from the pose's next start: its inverse there
        return solutions

    def _warm(self, mech: Mechanism, readings: np.ndarray, rows: np.ndarray, wheres: list[str], branch: list) -> list:
        """Per pose of ``rows``, g from its last continued solution, or None where that does not continue ``branch``.

        The answer becomes the pose's next start only when it moved no
        configuration coordinate more than :data:`WARM_START_STEP` from this
        one.  Between evaluations the parameters move a little and Newton
        needs fewer iterations than from the branch's configuration.  An
        answer that jumps (or a start that does not converge within a few
        iterations) is not continued: the pose is solved from its branch, as
        without warm starts, and its start is kept.
        """
        if self._previous is None:
            self._previous = list(branch)
            size = mech.system.size
            if len(self.data) * size * size * 8 <= CARRY_INVERSE_BYTES:
                self._inverses = [None] * len(self.data)
        solutions: list = [None] * len(rows)
        warm = [i for i, k in enumerate(rows) if self._previous[k] is not None]
        if not warm:
            return solutions
        starts = [self._previous[rows[i]] for i in warm]
        inverses = None if self._inverses is None else [self._inverses[rows[i]] for i in warm]
        found, _ = mech.solver.solutions_from_actuators(
            readings[warm], starts, [wheres[i] for i in warm], retry=False, inverses=inverses, keep_inverses=True
        )
        for i, start, solution in zip(warm, starts, found):
            if solution is None:
                continue
            if np.abs(solution.q - start).max() <= WARM_START_STEP:
                solutions[i] = solution
                self._previous[rows[i]] = solution.q
                if self._inverses is not None:
                    self._inverses[rows[i]] = _own(solution.inverse)
            elif start is branch[rows[i]]:
                solutions[i] = solution  # what the solve from the branch's configuration gives: not continued
        return solutions

    def follow(self, params: ParameterSet, vector: np.ndarray) -> None:
        """Start every later solve of g from the configurations at ``vector`` (a point the fit accepted).

        Continuation along the fit: from the nominal's configurations, Newton
        converges to the branch of the data only near the nominal.  At an
        estimate a few tenths of a degree away (links of a centimetre turned
        by 9e-5 m errors), a pose near a singular configuration fails from
        there and was solved again from home, on its other branch, or not,
        under steps of 1e-12: the residual is not continuous there and lm
        stops short (a planar delta: 0.18 mm left where the model fits to 1e-9 m).
        Started from the last accepted point, each pose stays on the branch
        the fit has followed from the nominal: a trial point moves the
        starts only once the fit accepts it, and a trial pose g cannot solve
        from its start there makes the trial unreachable (the fit shortens
        its step) instead of being solved from home.

        Raises EstimationError naming the first pose the model cannot reach at ``vector``.
        """
        # With the Jacobian: the fit evaluates its start next and the solver's accepted points have it (the memo).
        configurations = self.evaluate(params, vector).configurations
        if configurations is not None and len(configurations) == len(self.data):
            self._branch, self._previous = configurations, list(configurations)

    def _wheres(self) -> list[str]:
        """Where each pose is, for errors ("FILE: pose ID"), built once."""
        if self._where_list is None:
            self._where_list = [f"{self.data.source}: pose {pose}" for pose in self.data.pose_ids]
        return self._where_list

    def starts(self) -> list[np.ndarray | None]:
        """The start of g at each pose: the nominal's configuration, solved from home once (None where it fails).

        In blocks of SOLVE_BLOCK poses: one batched Newton's arrays grow with its poses.
        """
        if self._guesses is None:
            nominal, wheres, guesses = self.nominal, self._wheres(), []
            for begin in range(0, len(self.data), SOLVE_BLOCK):
                block = slice(begin, begin + SOLVE_BLOCK)
                solutions, _ = nominal.solver.solutions_from_actuators(self.data.readings[block] + nominal.offsets, None, wheres[block])
                guesses += [None if s is None else s.q for s in solutions]
            self._guesses = guesses
        return self._guesses

    def with_noise(self, noise: Noise) -> Problem:
        """The same problem with other measurement SDs, g's starts shared (the nominal is not solved again).

        The evaluations held (with their Jacobian held, or none asked) carry
        over, each row rescaled by old SD / new SD: the model is the same, only
        the weights change (variance components re-weight at the last round's
        estimate).  Streamed ones do not (their factor mixes the rows).
        """
        other = Problem(self.nominal, self.params, self.data, noise)
        other.stream_bytes, other.stream_poses = self.stream_bytes, self.stream_poses
        other._guesses, other._branch = self.starts(), self._branch
        ratio = self.row_sd / other.row_sd
        for key, known in self._memo.items():
            if known.factor is None and key[2] == other.row_weight.tobytes():
                jacobian = None if known.jacobian is None else known.jacobian * ratio[:, None]
                other._memo[key] = replace(known, weighted=known.weighted * ratio, jacobian=jacobian)
        return other

    def subproblem(self, poses: np.ndarray | list[int]) -> Problem:
        """The same problem on the poses ``poses`` (row indices), each solve started where this problem's starts
        (on the branch it follows).

        Cross-validation refits and predicts on subsets of the poses: from the
        nominal's configurations of the problem on all poses, g starts on the same
        assembly branch and converges in a few Newton steps instead of coming from home.
        """
        poses = np.asarray(poses, dtype=int)
        sub = Problem(self.nominal, self.params, self.data.subset(poses), self.noise)
        sub.stream_bytes, sub.stream_poses = self.stream_bytes, self.stream_poses
        starts = self.starts()
        sub._guesses = [starts[k] for k in poses]
        sub._branch = None if self._branch is None else [self._branch[k] for k in poses]
        return sub

    def reject(self, poses: np.ndarray) -> None:
        """Leave these poses out of the fit (weight 0)."""
        for k in poses:
            self.row_weight[k * self.rows : (k + 1) * self.rows] = 0.0


__all__ = ["Problem", "Noise", "Residuals", "DEFAULT_SD_POS", "DEFAULT_SD_ROT"]


def _own(inverse: np.ndarray | None) -> np.ndarray | None:
    """A copy of a solution's closure inverse (a view into its whole batch's array, which it would keep alive)."""
    return None if inverse is None else inverse.copy()
