"""The state-space primitives against independent evaluations.

Frequency responses against C (sI - A)^-1 B + D solved one frequency at a time, in batches of
any size; the controller form and the discretizations against scipy.signal, whose
operations they repeat (so the results are bit-identical, not merely close).
"""

import numpy as np
import pytest
import scipy.signal

import dobgen.lti as lti
from dobgen.lti import StateSpace, c2d, freqresp, tf2ss


def _system(n: int, m: int, p: int, seed: int, dt: float = 0.0) -> StateSpace:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)  # stable
    if dt:
        A = A / (np.max(np.abs(np.linalg.eigvals(A))) * 1.1)
    B, C, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    return StateSpace(A, B, C, D, dt)


def _plain(g: StateSpace, w: np.ndarray) -> np.ndarray:
    s = np.exp(1j * w * g.dt) if g.dt else 1j * w
    I = np.eye(g.n)
    return np.array([g.C @ np.linalg.solve(sk * I - g.A, g.B) + g.D for sk in s])


@pytest.mark.parametrize("dt", [0.0, 1e-3])
@pytest.mark.parametrize("nw", [20, 200])  # below and above the modal path's threshold
def test_freqresp_matches_plain_evaluation(dt, nw):
    g = _system(7, 2, 3, seed=4, dt=dt)
    w = np.logspace(-1, np.log10(np.pi / dt) - 1e-3 if dt else 3, nw)
    got, want = freqresp(g, w), _plain(g, w)
    assert got.shape == (nw, 3, 2)
    assert np.max(np.abs(got - want)) <= 1e-11 * np.max(np.abs(want))


def test_freqresp_in_small_batches_is_identical(monkeypatch):
    # an ill-conditioned eigenbasis (a Jordan-like chain) forces the Hessenberg solves
    n = 12
    A = -np.eye(n) + np.diag(np.full(n - 1, 50.0), 1)
    g = StateSpace(A, np.ones((n, 1)), np.ones((1, n)), np.zeros((1, 1)))
    w = np.logspace(-2, 3, 301)
    one = freqresp(g, w)
    monkeypatch.setattr(lti, "CHUNK_BYTES", 16 * n * (n + 1) * 7)  # 7 frequencies per batch
    assert lti._chunk(n, 1) == 7
    batched = freqresp(g, w)
    assert np.array_equal(one, batched)
    want = _plain(g, w)
    assert np.max(np.abs(batched - want)) <= 1e-9 * np.max(np.abs(want))


def test_freqresp_memory_is_bounded():
    # 250 states: one batch of 20,000 frequencies would be 20 GB; a batch stays within the limit
    assert 16 * 250 * 251 * lti._chunk(250, 1) <= lti.CHUNK_BYTES
    assert lti._chunk(250, 1) >= 1


@pytest.mark.parametrize(
    "num,den",
    [
        ([1.0], [1.0, 2.0, 3.0]),
        ([2.0, 3.0, 5.0], [4.0, 1.0, 7.0]),
        ([1e8], [1.0, 3e2, 1.2e11 / 7, 5.0]),
        ([3.0, -1.0], [0.5, 0.25, 0.0, 2.0, 1.0]),
    ],
)
def test_tf2ss_is_scipy_controller_form(num, den):
    g = tf2ss(num, den)
    for got, want in zip((g.A, g.B, g.C, g.D), scipy.signal.tf2ss(num, den)):
        assert np.array_equal(got, np.atleast_2d(want))


def test_tf2ss_defers_to_scipy_on_a_nearly_zero_leading_coefficient():
    with pytest.warns(scipy.signal.BadCoefficients):
        g = tf2ss([1e-16, 1.0, 2.0], [1.0, 3.0, 2.0])
    want = scipy.signal.tf2ss([1e-16, 1.0, 2.0], [1.0, 3.0, 2.0])
    assert np.array_equal(g.A, want[0]) and np.array_equal(g.C, want[2])


@pytest.mark.parametrize("method,scipy_method", [("zoh", "zoh"), ("tustin", "bilinear")])
def test_c2d_is_scipy_cont2discrete(method, scipy_method):
    g = _system(5, 1, 1, seed=9)
    fs = 2000.0
    d = lti._c2d_raw(g, fs, method, None)  # c2d itself balances first
    want = scipy.signal.cont2discrete((g.A, g.B, g.C, g.D), 1 / fs, method=scipy_method)
    for got, ref in zip((d.A, d.B, d.C, d.D), want[:4]):
        assert np.array_equal(got, ref)
    assert d.dt == 1 / fs
    balanced = c2d(g, fs, method)
    assert np.allclose(freqresp(balanced, [10.0, 900.0]), freqresp(d, [10.0, 900.0]), rtol=1e-10)
