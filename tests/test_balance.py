"""Balanced realizations of a badly scaled sum-of-modes plant, against independent gramians.

The HDD voice-coil plant written as a series of companion-form sections has entries of 8e9;
LAPACK's Sylvester solver perturbs its Lyapunov equations on some BLAS kernels and not on
others (scipy then warns).  The Hankel singular values are checked against those of the
gramians in the modal basis, the balanced realization against the plant's transfer function.
"""

import warnings

import numpy as np
import pytest

from dobgen import balance
from dobgen.lti import freqresp, series, tf2ss


def _hdd_series(f_hf: float):
    J, B, K, kt = 0.95e-7, 3.8679e-5, 0.0437, 0.0046
    w1, wz, wp = 2 * np.pi * 13000 * f_hf, 2 * np.pi * 8600, 2 * np.pi * 8500
    return series(
        tf2ss([kt / J], [1, B / J, K / J]),
        tf2ss([w1**2], [1, 2 * 0.1 * w1, w1**2]),
        tf2ss(np.array([1, 2 * 0.004 * wz, wz**2]) * wp**2 / wz**2, [1, 2 * 0.01 * wp, wp**2]),
    )


def _modal_hsv(g):
    """Hankel singular values from the gramians in the modal basis, W_ij = -M_ij / (l_i +
    conj l_j) (independent of LAPACK's ?trsyl)."""
    lam, V = np.linalg.eig(g.A)
    Bm, Cm = np.linalg.solve(V, g.B.astype(complex)), g.C @ V
    den = lam[:, None] + lam.conj()[None, :]
    Wc = -(Bm @ Bm.conj().T) / den
    Wo = -(Cm.conj().T @ Cm) / den.T
    return np.sqrt(np.sort(np.abs(np.linalg.eigvals(Wc @ Wo)))[::-1])


@pytest.mark.parametrize("f_hf", [0.9, 1.0, 1.1])
def test_gramians_of_a_badly_scaled_plant(f_hf):
    g = _hdd_series(f_hf)
    assert np.max(np.abs(g.A)) > 1e9
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning reaches the caller
        Wc, Wo = balance._gramians(g.A, g.B, g.C, False)
    hsv = np.sqrt(np.sort(np.abs(np.linalg.eigvals(Wc @ Wo)))[::-1])
    ref = _modal_hsv(g)
    assert np.allclose(hsv, ref, rtol=1e-5, atol=1e-9 * ref[0])


@pytest.mark.parametrize("f_hf", [0.9, 1.1])
def test_balanced_realization_of_a_badly_scaled_plant(f_hf):
    g = _hdd_series(f_hf)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gb = balance.balanced(g)
    w = 2 * np.pi * np.array([10.0, 300.0, 8500.0, 13000.0, 40000.0])
    a, b = freqresp(g, w), freqresp(gb, w)
    assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a))
    Wc, Wo = balance._solve_gramians(gb.A, gb.B, gb.C, False)
    # balanced: both gramians the same diagonal matrix
    scale = np.max(np.abs(Wc))
    assert np.max(np.abs(Wc - Wo)) <= 1e-6 * scale
    assert np.max(np.abs(Wc - np.diag(np.diag(Wc)))) <= 1e-6 * scale
