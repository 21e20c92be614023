"""The structured Newton system of the convex central point against a dense direct solve.

dobgen.convex.kkt assembles ``H = P / mu + A' W A`` by blocks (sparse columns, dense
columns) and solves the KKT system with the dense variables eliminated last; here the same
step is computed by forming H densely and solving the whole KKT matrix with numpy, on a
random problem with the structure of the convex DO problem (dense coefficient columns read
by every cone, one sparse variable per cone, equalities touching both kinds).
"""

import numpy as np
import scipy.sparse as sp

from dobgen.convex.central import _Cones
from dobgen.convex.kkt import DENSE_COLUMN_NNZ, NewtonSystem, _Scaled


class _Dims:
    def __init__(self, zero, nonneg, soc):
        self.zero, self.nonneg, self.soc = zero, nonneg, soc
        self.psd, self.exp, self.p3d = [], 0, []


def _problem(seed, nd=6, ncone=40, nl=30, k=4):
    """A (P, A, Aeq, cones, z, slack) with nd dense columns and one sparse variable per cone."""
    rng = np.random.default_rng(seed)
    ns = ncone + k
    n = ns + nd
    dims = _Dims(k, nl, [3] * ncone)
    m = k + nl + 3 * ncone
    A = np.zeros((m, n))
    A[:k, ncone : ncone + k] = np.eye(k)  # equality-defined sparse variables ...
    A[:k, ns:] = rng.standard_normal((k, nd))  # ... tied to the dense ones
    for i in range(nl):
        A[k + i, i % ncone] = -1.0
    for j in range(ncone):  # cone j: (t_j, a_j' x, b_j' x)
        r = k + nl + 3 * j
        A[r, j] = -1.0
        A[r + 1 : r + 3, ns:] = rng.standard_normal((2, nd))
    z = np.zeros(n)
    z[:ncone] = 5.0 + rng.random(ncone)
    z[ns:] = 0.1 * rng.standard_normal(nd)
    s = rng.random(m) + 1.0
    s[:k] = 0.0
    for j in range(ncone):  # strictly inside each cone
        r = k + nl + 3 * j
        s[r] = 3.0 + np.hypot(s[r + 1], s[r + 2])
    b = s + A @ z
    L = rng.standard_normal((n, 3))
    P = L @ L.T
    cones = _Cones(dims, m)
    return sp.csr_array(P), sp.csr_array(A), b, cones, z


def _dense_step(P, A, b, cones, z, mu, g, r_eq):
    s = b - A @ z
    _, w = cones.derivatives(s)
    rows, cols = cones.pattern()
    W = np.zeros((s.size, s.size))
    W[rows, cols] = w
    Ad = A.toarray()
    H = P.toarray() / mu + Ad.T @ W @ Ad
    Aeq = Ad[: cones.nz]
    k, n = Aeq.shape
    K = np.block([[H, Aeq.T], [Aeq, np.zeros((k, k))]])
    y = np.linalg.solve(K, np.concatenate([-g, r_eq]))
    dz = y[:n]
    return dz, float(dz @ H @ dz), w


def test_structured_newton_step_is_the_dense_kkt_solution():
    for seed in range(3):
        P, A, b, cones, z = _problem(seed)
        assert np.sum(np.diff(sp.csc_array(A).indptr) > DENSE_COLUMN_NNZ) == 6  # dense split used
        mu = 10.0 ** (-seed)
        rng = np.random.default_rng(10 + seed)
        g = rng.standard_normal(z.size)
        r_eq = 1e-3 * rng.standard_normal(cones.nz)
        ref, quad_ref, w = _dense_step(P, A, b, cones, z, mu, g, r_eq)
        system = NewtonSystem(P, A, A[: cones.nz], *cones.pattern())
        dz, quad = system.solve(w, mu, g, r_eq)
        assert np.max(np.abs(dz - ref)) <= 1e-10 * np.max(np.abs(ref)), seed
        assert abs(quad - quad_ref) <= 1e-10 * abs(quad_ref), seed


def test_whole_kkt_factorization_solves_the_same_system():
    # the fallback (whole KKT matrix by sparse LU) and the elimination agree on the same blocks
    P, A, b, cones, z = _problem(5)
    system = NewtonSystem(P, A, A[: cones.nz], *cones.pattern())
    _, w = cones.derivatives(b - A @ z)
    Hss, Hsd, Hdd = system._blocks(w, 0.5)
    blk = _Scaled(Hss, Hsd, Hdd, system.Aeq_csr, system.ns)
    r = np.random.default_rng(0).standard_normal(system.n + system.k)
    y1, y2 = blk.inverse()(r), system._full(blk)(r)
    assert np.max(np.abs(blk.matvec(y1) - r)) <= 1e-9 * np.max(np.abs(r))
    assert np.max(np.abs(y1 - y2)) <= 1e-9 * np.max(np.abs(y2))
