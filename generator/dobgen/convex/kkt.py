"""The Newton system of a conic barrier problem, assembled on its fixed sparsity structure.

The convex DO problem in cvxpy's conic form has a few dense columns (the Youla
coefficients, which every frequency-point cone reads) and many sparse ones (one auxiliary
variable per cone). The Hessian ``P / mu + A' W A`` (W: the barrier's block-diagonal
Hessian) is assembled here by blocks: the sparse-sparse block as a sparse product, the
blocks that touch the dense columns as dense products with ``A``'s dense columns, each
entry written into a KKT pattern computed once per problem. The KKT matrix is the same as
the one formed by sparse products of the whole matrices (up to the summation order of the
entries); only its assembly is cheaper.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["DENSE_COLUMN_NNZ", "NewtonSystem"]

DENSE_COLUMN_NNZ = 8  # a column of A with more entries than this is handled as dense


def _csr_order(rows: np.ndarray, cols: np.ndarray, shape) -> tuple[sp.csr_array, np.ndarray]:
    """A CSR matrix with the pattern of (rows, cols) and the position in its data of each
    given entry (entries are distinct)."""
    m = sp.csr_array((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
    m.sort_indices()
    order = np.empty(rows.size, dtype=np.int64)
    order[m.data.astype(np.int64) - 1] = np.arange(rows.size)
    return m, order


class NewtonSystem:
    """The (Jacobi-scaled) KKT system of ``f / mu + Phi(b - A z)`` under ``A_eq z = b_eq``.

    Parameters
    ----------
    P : sparse array
        The objective's quadratic term (n x n).
    A : sparse array
        The cone rows (m x n).
    Aeq : sparse array
        The equality rows (k x n).
    w_rows, w_cols : ndarray
        The pattern of the barrier Hessian W (m x m), in the order its values are given.
    """

    def __init__(self, P, A, Aeq, w_rows: np.ndarray, w_cols: np.ndarray):
        A = sp.csc_array(A)
        m, n = A.shape
        dense = np.diff(A.indptr) > DENSE_COLUMN_NNZ
        self.n, self.k = n, Aeq.shape[0]
        self.dcols, self.scols = np.flatnonzero(dense), np.flatnonzero(~dense)
        self.perm = np.concatenate([self.scols, self.dcols])  # sparse variables first
        ns = self.scols.size
        self.ns = ns
        self.As = sp.csr_array(A[:, self.scols])
        self.AsT = sp.csr_array(self.As.T)
        self.Ad = A[:, self.dcols].toarray()
        Pp = sp.csr_array(sp.csr_array(P)[self.perm][:, self.perm])
        self.Pss = sp.csr_array(Pp[:ns, :ns])
        self.Psd = Pp[:ns, ns:].toarray()
        self.Pdd = Pp[ns:, ns:].toarray()
        self.W, self.w_order = _csr_order(w_rows, w_cols, (m, m))
        # the coupling block's structure: sparse variables that reach a dense column through W
        pat = abs(sp.csr_array(self.AsT.astype(bool).astype(float)))
        reach = pat @ abs(self.W).astype(bool).astype(float) @ (self.Ad != 0).astype(float)
        reach = reach + (self.Psd != 0)
        self.sd_rows, self.sd_cols = np.nonzero(reach)
        self.Aeq = sp.coo_array(sp.csc_array(Aeq)[:, self.perm])
        self.Aeq_csr = sp.csr_array(self.Aeq)

    def _blocks(self, w: np.ndarray, mu: float):
        """(H_ss sparse, H_sd dense, H_dd dense) of the permuted Hessian at W's values w."""
        self.W.data = w[self.w_order]
        WAd = self.W @ self.Ad
        Hss = sp.csr_array(self.Pss / mu + self.AsT @ self.W @ self.As)
        Hsd = self.Psd / mu + self.AsT @ WAd
        Hdd = self.Pdd / mu + self.Ad.T @ WAd
        return Hss, Hsd, Hdd

    def solve(self, w: np.ndarray, mu: float, g: np.ndarray, r_eq: np.ndarray):
        """The Newton step dz (solving H dz + A_eq' y = -g, A_eq dz = r_eq) and dz' H dz.

        The dense variables are eliminated last (a Schur complement of the sparse variables
        and the equality multipliers, factorized sparse); when that block is singular, the
        whole KKT matrix is factorized instead. Two steps of iterative refinement on the
        whole system either way.

        Parameters
        ----------
        w : ndarray
            W's values (in the pattern's order).
        mu : float
            The barrier weight.
        g : ndarray
            The gradient of ``f / mu + Phi`` (original variable order).
        r_eq : ndarray
            The equality residual ``b_eq - A_eq z``.
        """
        Hss, Hsd, Hdd = self._blocks(w, mu)
        ns = self.ns
        h = np.concatenate([Hss.diagonal(), np.diag(Hdd)])
        d = np.where(h > 0, 1 / np.sqrt(np.where(h > 0, h, 1.0)), 1.0)
        ds, dd = d[:ns], d[ns:]
        blk = _Scaled(
            sp.csr_array(Hss * ds[:, None] * ds[None, :]),
            Hsd * ds[:, None] * dd[None, :],
            Hdd * dd[:, None] * dd[None, :],
            sp.csr_array(self.Aeq_csr * d[None, :]),
            ns,
        )
        gp = g[self.perm]
        rhs = np.concatenate([-d * gp, r_eq])
        inv = blk.inverse() or self._full(blk)
        y = inv(rhs)
        for _ in range(2):  # iterative refinement: the step to the accuracy of the residual
            y = y + inv(rhs - blk.matvec(y))
        dzp = d * y[: self.n]
        hs = Hss @ dzp[:ns] + Hsd @ dzp[ns:]
        hd = Hsd.T @ dzp[:ns] + Hdd @ dzp[ns:]
        quad = float(dzp[:ns] @ hs + dzp[ns:] @ hd)
        dz = np.empty(self.n)
        dz[self.perm] = dzp
        return dz, quad

    def _full(self, blk: _Scaled):
        """The whole KKT matrix factorized (sparse LU): its solve."""
        ns, nd, k = self.ns, self.dcols.size, self.k
        Hc = blk.ss.tocoo()
        vsd = blk.sd[self.sd_rows, self.sd_cols]
        ri, ci = np.meshgrid(np.arange(nd), np.arange(nd), indexing="ij")
        ea = sp.coo_array(blk.eq)
        rows = np.concatenate(
            [Hc.row, self.sd_rows, ns + self.sd_cols, ns + ri.ravel(), self.n + ea.row, ea.col]
        )
        cols = np.concatenate(
            [Hc.col, ns + self.sd_cols, self.sd_rows, ns + ci.ravel(), ea.col, self.n + ea.row]
        )
        vals = np.concatenate([Hc.data, vsd, vsd, blk.dd.ravel(), ea.data, ea.data])
        K = sp.csc_array((vals, (rows, cols)), shape=(self.n + k, self.n + k))
        return spla.splu(K).solve


class _Scaled:
    """The scaled KKT matrix by blocks: variables [sparse (ns), dense], then multipliers."""

    def __init__(self, ss, sd, dd, eq, ns: int):
        self.ss, self.sd, self.dd, self.eq, self.ns = ss, sd, dd, eq, ns
        self.eq_s, self.eq_d = sp.csr_array(eq[:, :ns]), eq[:, ns:].toarray()

    def matvec(self, y: np.ndarray) -> np.ndarray:
        ns, nd = self.ns, self.dd.shape[0]
        ys, yd, ye = y[:ns], y[ns : ns + nd], y[ns + nd :]
        top = self.ss @ ys + self.sd @ yd + self.eq_s.T @ ye
        mid = self.sd.T @ ys + self.dd @ yd + self.eq_d.T @ ye
        return np.concatenate([top, mid, self.eq_s @ ys + self.eq_d @ yd])

    def inverse(self):
        """The solve by elimination of the dense variables (None: the rest is singular)."""
        ns, nd = self.ns, self.dd.shape[0]
        k = self.eq.shape[0]
        h, e = self.ss.tocoo(), self.eq_s.tocoo()
        Kss = sp.csc_array(
            (
                np.concatenate([h.data, e.data, e.data]),
                (
                    np.concatenate([h.row, ns + e.row, e.col]),
                    np.concatenate([h.col, e.col, ns + e.row]),
                ),
            ),
            shape=(ns + k, ns + k),
        )
        try:
            lu = spla.splu(Kss)
        except RuntimeError:  # exactly singular
            return None
        Ksd = np.vstack([self.sd, self.eq_d]) if k else self.sd
        X = lu.solve(Ksd) if nd else np.zeros((ns + k, 0))
        S = self.dd - Ksd.T @ X
        if nd:
            Sf = sla.lu_factor(S, check_finite=False)
            if not np.all(np.isfinite(Sf[0])) or np.any(np.diag(Sf[0]) == 0):
                return None
        sel = np.r_[np.arange(ns), np.arange(ns + nd, ns + nd + k)]

        def solve(r: np.ndarray) -> np.ndarray:
            rs, rd = r[sel], r[ns : ns + nd]
            y0 = lu.solve(rs)
            yd = sla.lu_solve(Sf, rd - Ksd.T @ y0, check_finite=False) if nd else rd
            ys = y0 - X @ yd
            out = np.empty(r.size)
            out[sel], out[ns : ns + nd] = ys, yd
            return out

        return solve
