"""The batched affine maps of the analytic center against evaluating each basis element
(cvxpy's own evaluation, one point at a time)."""

import cvxpy as cp
import numpy as np
import pytest

from dobgen.hinf import determinism
from dobgen.hinf.affine import Unsupported, affine_coefficients


def _lmi_like(rng):
    """Blocks with the atoms of the synthesis LMIs: products with constants on both sides,
    transposes, stacks, negation, scalar promotion and division."""
    n, m = 4, 2
    X = cp.Variable((n, n), symmetric=True)
    Ah, Bh = cp.Variable((n, n)), cp.Variable((n, m))
    Dh = cp.Variable((1, m))
    A, B, C = rng.standard_normal((n, n)), rng.standard_normal((n, 1)), rng.standard_normal((m, n))
    M = cp.bmat(
        [
            [A @ X + X @ A.T + B @ Dh @ C, Ah.T + A, Bh],
            [(Ah.T + A).T, -X, np.ones((n, m))],
            [Bh.T, np.ones((m, n)), -3.0 * np.eye(m)],
        ]
    )
    blocks = [
        -((M + M.T) / 2) - 1e-7 * np.eye(M.shape[0]),
        cp.bmat([[X, np.eye(n)], [np.eye(n), X]]) - 0.5 * np.eye(2 * n),
        cp.bmat([[2.0 * np.eye(1), Dh], [Dh.T, 2.0 * np.eye(m)]]),
        X[0:2, 0:2] + np.eye(2),
    ]
    return [X, Ah, Bh, Dh], blocks


def test_batched_maps_equal_the_evaluated_ones():
    variables, exprs = _lmi_like(np.random.default_rng(3))
    bases = [determinism._basis(v) for v in variables]
    F0, Fk = affine_coefficients(variables, bases, exprs)
    _, G0, Gk = determinism._evaluated_maps(variables, exprs, bases)
    assert len(F0) == len(G0) == 4
    p = sum(len(b) for b in bases)
    for f0, g0, fk, gk in zip(F0, G0, Fk, Gk):
        assert fk.shape == gk.shape and fk.shape[0] == p
        # the same operations on the same numbers: identical to the last bit
        assert np.array_equal(f0, g0) and np.array_equal(fk, gk)
        assert np.array_equal(fk, np.swapaxes(fk, 1, 2))  # symmetrized


def test_maps_reproduce_the_expression_at_a_point():
    rng = np.random.default_rng(5)
    variables, exprs = _lmi_like(rng)
    bases = [determinism._basis(v) for v in variables]
    F0, Fk = affine_coefficients(variables, bases, exprs)
    x = rng.standard_normal(Fk[0].shape[0])
    for v, val in zip(variables, determinism._unpack(x, bases, variables)):
        v.value = (val + val.T) / 2 if v.is_symmetric() else val
    for f0, fk, e in zip(F0, Fk, exprs):
        want = np.atleast_2d(e.value)
        got = f0 + np.tensordot(x, fk, axes=1)
        assert np.max(np.abs(got - (want + want.T) / 2)) <= 1e-12 * np.max(np.abs(want))


def test_an_unhandled_atom_falls_back_to_evaluation():
    X = cp.Variable((3, 3), symmetric=True)
    e = cp.diag(cp.diag(X)) + np.eye(3)
    bases = [determinism._basis(X)]
    with pytest.raises(Unsupported):
        affine_coefficients([X], bases, [e])
    got = determinism._affine_maps([X], [e])
    want = determinism._evaluated_maps([X], [e], bases)
    assert all(np.array_equal(a, b) for a, b in zip(got[1] + got[2], want[1] + want[2]))
