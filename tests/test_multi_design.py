"""The DO's building blocks against independent computations, and a small design."""

import dataclasses

import numpy as np
import pytest

from dobgen.lti import StateSpace, freqresp, hinf_norm
from dobgen.multi import benchmark as bm
from dobgen.multi.basis import basis_response, benchmark_poles, orthonormal_basis
from dobgen.multi.multirate import lift_loop, lift_plant
from dobgen.multi.observer import do_block, residual_generator
from dobgen.multi.reduce import hankel_balance, truncate

needs_data = pytest.mark.skipif(not bm.DATA_DIR.exists(), reason="benchmark data not present")


def test_basis_is_orthonormal_in_h2():
    poles = [0.0, 0.0, 0.5, 0.9 * np.exp(0.3j), 0.9 * np.exp(0.3j), 0.99 * np.exp(1.2j)]
    A, B = orthonormal_basis(poles)
    assert np.max(np.abs(A @ A.T + B @ B.T - np.eye(A.shape[0]))) < 1e-10
    # independent: <phi_i, phi_j> = (1/pi) int_0^pi phi_i^* phi_j dOmega by quadrature
    om = np.linspace(0, np.pi, 400001)
    Phi = basis_response(A, B, om, 1.0)[:, 1:]
    wt = np.full(om.size, 1.0 / (om.size - 1))
    wt[[0, -1]] /= 2
    G = (Phi.conj().T @ (Phi * wt[:, None])).real
    assert np.max(np.abs(G - np.eye(A.shape[0]))) < 1e-3
    # and the poles are the ones asked for
    got = np.sort_complex(np.linalg.eigvals(A))
    want = np.sort_complex(np.array([0, 0, 0.5] + [p for q in poles[3:] for p in (q, np.conj(q))]))
    assert np.max(np.abs(got - want)) < 1e-6


@needs_data
def test_residual_is_blind_to_the_injection_on_the_nominal_only():
    p = bm.hdd_dual_stage()
    R = residual_generator(lift_plant(p, p.cases[p.nominal]))
    assert R.is_stable()
    w = 2 * np.pi * np.array([50.0, 700.0, 3000.0, 6000.0, 15000.0])
    Rf = freqresp(R, w)[:, 0, :]

    def delta(case):
        L = lift_loop(p, case)
        H = freqresp(L.sys, w)
        o, i = L.outputs, L.inputs["inj"]
        meas = np.concatenate([H[:, o["pes"], i], H[:, o["v"], i]], axis=1)
        return np.einsum("km,kmj->kj", Rf, meas), np.abs(H[:, o["v"], i]).max()

    d0, scale = delta(p.cases[p.nominal])
    d9, _ = delta(p.cases[8])
    assert np.max(np.abs(d0)) < 1e-8 * scale
    assert np.max(np.abs(d9)) > 1e-3


def test_balanced_truncation_obeys_the_twice_the_tail_bound():
    rng = np.random.default_rng(3)
    n = 12
    A = rng.normal(size=(n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    g = StateSpace(A, rng.normal(size=(n, 2)), rng.normal(size=(1, n)), np.zeros((1, 2)), 1.0)
    w_in, w_out = np.array([1.0, 1.0]), np.array([1.0])
    hsv = hankel_balance(g, w_in, w_out)[0]
    for r in (3, 6, 9):
        gr = truncate(g, r, w_in, w_out)
        assert gr.n == r and gr.is_stable()
        err = StateSpace(
            np.block([[g.A, np.zeros((n, r))], [np.zeros((r, n)), gr.A]]),
            np.vstack([g.B, gr.B]),
            np.hstack([g.C, -gr.C]),
            g.D - gr.D,
            1.0,
        )
        assert hinf_norm(err)[0] <= 2 * np.sum(hsv[r:]) * (1 + 1e-6)


@needs_data
def test_do_block_matches_its_parts():
    """DO = Q . residual: its response equals Q(z) times the residual generator's."""
    p = bm.hdd_dual_stage()
    R = residual_generator(lift_plant(p, p.cases[p.nominal]))
    Ab, Bb = orthonormal_basis(benchmark_poles(p.noises, p.ts, 3))
    theta = np.random.default_rng(1).normal(size=(p.n, 1 + Ab.shape[0]))
    do = do_block(R, Ab, Bb, theta)
    assert np.all(do.D[:, 1:] == 0)
    w = 2 * np.pi * np.array([10.0, 1000.0, 9000.0])
    q = basis_response(Ab, Bb, w, p.ts) @ theta.T
    ref = q[:, :, None] * freqresp(R, w)
    assert np.max(np.abs(freqresp(do, w) - ref)) <= 1e-9 * np.max(np.abs(ref))


@needs_data
@pytest.mark.slow
def test_small_design_improves_every_case_within_its_ms_limit():
    from dobgen.multi.convex import Options
    from dobgen.multi.design import design
    from dobgen.multi.simulate import simulate

    p = bm.hdd_dual_stage()
    p2 = dataclasses.replace(p, cases=(p.cases[1], p.cases[8]), nominal=0)
    d = design(p2, Options(n_fir=4, n_log=400, fixed_point=1, max_cuts=3, refine=1, verbose=False))
    for b, f in zip(d.base, d.figures):
        assert f.stable
        assert f.ms <= b.ms * 10 ** (1 / 20) * (1 + 1e-6)
        assert f.three_sigma_pct < b.three_sigma_pct
    # the exact figure with the DO against the benchmark-structure simulation with the DO
    r = simulate(p2, p2.cases[1], do=d.do)
    ref = d.figures[1].three_sigma_pct
    assert abs(r.three_sigma_pct - ref) <= 0.06 * ref
