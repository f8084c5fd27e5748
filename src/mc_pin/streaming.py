"""Least squares over many poses without the whole Jacobian: a streamed triangular factor.

A fit of K poses and n unknowns has a weighted Jacobian J of 6K x n (8 bytes
each: 480 MB at K = 100,000 and n = 100).  Everything the fit needs from J
depends on it only through its normal equations J^T J and J^T r: the
Gauss-Newton and Levenberg-Marquardt steps (the paper's eq. 5.1 iterated),
the gradient, the singular values the identification pivots on and the
covariance s^2 (J^T J)^-1.  Their square root is accumulated here instead,
chunk by chunk of poses: the upper triangular R of the QR factorisation of
[J r],

    R <- qr([R; J_c r_c]) (a tall-skinny QR),   R^T R = [J r]^T [J r],

so memory grows with n^2, not with K n, and the condition number is that of
J, not its square (the hat matrix's tolerance of 1e-10 is below what J^T J
resolves).  With R = [[R_J, z], [0, rho]]: J^T J = R_J^T R_J, J^T r = R_J^T z
and |r|^2 = |z|^2 + rho^2.  So the (n + 1) x n matrix A = [R_J; 0] and the
vector b = [z; rho] (:meth:`Factor.compressed`) are a least-squares problem
with J's normal equations and r's norm: every Gauss-Newton model
|r + J p|^2 = |b + A p|^2, and a solver given (b, A) in place of (r, J) takes
the same steps, tests the same convergence criteria and returns the same
answer (``scipy.optimize.least_squares`` unchanged: its trust-region step is
a function of the singular values and right singular vectors of J and of
U^T r, all equal for A and b).  Robust losses reweight each residual row and
have no such reduction: they use the dense Jacobian.

The pose blocks of the hat matrix, H_kk = J_k (J^T J)^+ J_k^T (leave-one-out,
variance components), come from a second pass over the chunks with the
right singular vectors V and singular values s of A: J_k V s^-1 are the rows
of J's left singular vectors of pose k.
"""

from __future__ import annotations

import numpy as np

#: Rows gathered before each QR reduction: a reduction costs about
#: 2 (rows + n) n^2 flops, so larger blocks waste less on re-reducing R (and
#: the block of 4096 x 100 doubles is 3 MB).
BLOCK_ROWS = 4096


class Factor:
    """The triangular factor R of [J r], accumulated from chunks of rows (module docstring).

    Args:
        width: n, the number of unknowns (columns of J).
        block_rows: Rows gathered before each QR reduction (None: :data:`BLOCK_ROWS`).
    """

    def __init__(self, width: int, block_rows: int | None = None) -> None:
        block_rows = BLOCK_ROWS if block_rows is None else block_rows
        if width < 0 or block_rows < 1:
            raise ValueError(f"width {width} must be >= 0 and block_rows {block_rows} >= 1")
        self.width, self.block_rows = width, block_rows
        self.rows = 0
        self._triangle = np.zeros((0, width + 1))
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0

    def add(self, jacobian: np.ndarray, residual: np.ndarray) -> None:
        """Rows of the weighted Jacobian (m x n) and their weighted residuals (m,)."""
        jacobian = np.asarray(jacobian, dtype=float).reshape(-1, self.width)
        residual = np.asarray(residual, dtype=float).reshape(-1)
        if residual.size != jacobian.shape[0]:
            raise ValueError(f"{jacobian.shape[0]} Jacobian rows but {residual.size} residuals")
        self._pending.append(np.column_stack([jacobian, residual]))
        self._pending_rows += residual.size
        self.rows += residual.size
        if self._pending_rows >= self.block_rows:
            self._reduce()

    def _reduce(self) -> None:
        if self._pending:
            stacked = np.vstack([self._triangle, *self._pending])
            self._triangle = np.asarray(np.linalg.qr(stacked, mode="r"))
            self._pending, self._pending_rows = [], 0

    def triangle(self) -> np.ndarray:
        """R, (n + 1) x (n + 1), upper triangular (zero rows where fewer rows than n + 1 were added)."""
        self._reduce()
        out = np.zeros((self.width + 1, self.width + 1))
        out[: self._triangle.shape[0]] = self._triangle
        return out

    def compressed(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, b): (n + 1) x n and (n + 1,), with A^T A = J^T J, A^T b = J^T r and |b| = |r|."""
        triangle = self.triangle()
        return triangle[:, : self.width], triangle[:, self.width].copy()


def leverage_basis(matrix: np.ndarray, relative: float) -> tuple[np.ndarray, np.ndarray]:
    """(V_r s_r^-1, s): the map from Jacobian rows to the rows of its left singular vectors.

    ``matrix`` is J or any A with A^T A = J^T J; the singular vectors of the
    singular values above ``relative`` times the largest are kept.  A row j of
    J times the map is the row of U (J = U s V^T), so the pose block of the
    hat matrix is (J_k M)(J_k M)^T.
    """
    _, singular, vt = np.linalg.svd(matrix, full_matrices=False)
    kept = singular > singular[0] * relative if singular.size else np.zeros(0, dtype=bool)
    return vt[kept].T / singular[kept], singular


__all__ = ["Factor", "leverage_basis", "BLOCK_ROWS"]
