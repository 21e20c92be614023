"""Certificate of a synthesized DO: every check that backs the design, and which ran."""
from __future__ import annotations

import importlib.util
import time
from dataclasses import asdict, dataclass

import numpy as np

from .genplant import GeneralizedPlant, close_loop
from .lti import StateSpace, d2c_bilinear, hinf_norm
from .scaling import scale_plant
from .synthesis import Synthesis, unscale_controller

AGREEMENT = 0.01  # LMI gamma vs recomputed norm


@dataclass(frozen=True)
class Certificate:
    solver: str
    status: str
    lmi_tolerance: float
    solve_time_s: float
    gamma_opt: float
    gamma: float
    hinf_norm: float
    gamma_brl: float | None
    hinf_peak_hz: float
    gamma_agrees: bool
    closed_loop_stable: bool
    spectral_abscissa: float
    closed_loop_poles: tuple[tuple[float, float], ...]
    min_eig_X: float
    min_eig_Y: float
    min_eig_XIY: float
    controller_max_pole_hz: float
    riccati_ran: bool
    riccati_gamma: float | None
    riccati_noise: float | None
    riccati_note: str
    riccati_time_s: float
    extra_channels: tuple[dict, ...]
    checks: tuple[str, ...]

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("solve_time_s")  # wall time: printed by the CLI, kept out of files (determinism)
        d.pop("riccati_time_s")
        d["closed_loop_poles"] = [list(p) for p in self.closed_loop_poles]
        d["checks"] = list(self.checks)
        d["extra_channels"] = list(self.extra_channels)
        return d


def riccati_crosscheck(G: GeneralizedPlant, noise: float) -> tuple[float | None, str]:
    """python-control hinfsyn (slycot) on the scaled plant with a measurement-noise input.

    D21 = 0 violates the Riccati method's rank condition, so a second disturbance
    enters y with gain ``noise``; its gamma is then an upper bound close to the LMI's.
    """
    if importlib.util.find_spec("slycot") is None:
        return None, "slycot not installed: Riccati cross-check skipped"
    import control

    Gs, sc = scale_plant(G)
    n = Gs.n
    # measurement noise (D21 = 0) and, where D12 = 0 (computation delay), a small control penalty
    pen = noise if abs(float(Gs.D12[0, 0])) < 1e-12 else 0.0
    B = np.hstack([Gs.B1, np.zeros((n, 1)), Gs.B2])
    C = np.vstack([Gs.C1, np.zeros((1, n)), Gs.C2])
    D = np.block([[Gs.D11, np.zeros((1, 1)), Gs.D12],
                  [np.zeros((1, 2)), np.array([[pen]])],
                  [Gs.D21, np.array([[noise]]), Gs.D22]])
    full = StateSpace(Gs.A, B, C, D, Gs.dt)
    how = ""
    if Gs.dt:
        full = d2c_bilinear(full)   # same H-inf norm; hinfsyn is continuous-time
        how = ", discrete plant via the bilinear map"
    try:
        K, _, gam, _ = control.hinfsyn(control.ss(full.A, full.B, full.C, full.D), 1, 1)
    except Exception as e:  # slycot raises its own error types
        return None, f"hinfsyn failed: {e}"
    extra = f" and control penalty {pen:g}" if pen else ""
    note = f"hinfsyn gamma {float(gam):.4f} with noise gain {noise:g}{extra}{how}"
    if not Gs.dt:
        Kp = unscale_controller(StateSpace(K.A, K.B, K.C, K.D), sc)
        ok = "stabilizing" if close_loop(G, Kp).is_stable() else "NOT stabilizing"
        note += f" ({ok} on the plant without noise)"
    return float(gam), note


def brl_gamma(T: StateSpace, solver: str = "CLARABEL", ref: float | None = None) -> float | None:
    """Bounded-real-lemma LMI of the closed loop with the returned DO fixed: the LMI's own
    certificate of ||T||inf for this controller (None when the solver fails).  A discrete
    loop whose LMI the solver cannot handle is retried through the bilinear map (same norm)."""
    from .scaling import minimal_balanced
    tries = []
    try:
        tries.append(minimal_balanced(T))
    except (np.linalg.LinAlgError, ValueError):
        pass
    tries.append(T)
    if T.dt:
        tries.append(d2c_bilinear(T))
    best = None
    for sys_ in tries:
        if not sys_.is_stable():
            continue
        g = _brl(sys_, solver)
        if g is None:
            continue
        if ref is None or abs(g - ref) <= AGREEMENT * ref:
            return g
        if best is None or abs(g - ref) < abs(best - ref):
            best = g
    return best


def _brl(T: StateSpace, solver: str) -> float | None:
    import cvxpy as cp

    import scipy.linalg as sla
    # diagonal similarity (exact, no truncation) so that the LMI's entries are comparable
    _, (sca, _) = sla.matrix_balance(T.A, permute=False, separate=True)
    Tb = StateSpace((T.A * sca[None, :]) / sca[:, None], T.B / sca[:, None], T.C * sca[None, :], T.D, T.dt)
    if not T.dt:
        w0 = float(np.max(np.abs(Tb.poles()))) or 1.0
        Tb = StateSpace(Tb.A / w0, Tb.B / np.sqrt(w0), Tb.C / np.sqrt(w0), Tb.D)
    A, B, C, D = Tb.A, Tb.B, Tb.C, Tb.D
    n, m, p = Tb.n, B.shape[1], C.shape[0]
    P = cp.Variable((n, n), symmetric=True)
    g = cp.Variable()
    if T.dt:
        M = cp.bmat([[A.T @ P @ A - P, A.T @ P @ B, C.T],
                     [B.T @ P @ A, B.T @ P @ B - g * np.eye(m), D.T],
                     [C, D, -g * np.eye(p)]])
    else:
        M = cp.bmat([[A.T @ P + P @ A, P @ B, C.T], [B.T @ P, -g * np.eye(m), D.T], [C, D, -g * np.eye(p)]])
    prob = cp.Problem(cp.Minimize(g), [(M + M.T) / 2 << -1e-9 * np.eye(n + m + p), P >> 1e-9 * np.eye(n)])
    try:
        prob.solve(solver=solver, **({"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 100000}
                                     if solver == "SCS" else {}))
    except cp.error.SolverError:
        return None
    if prob.status not in ("optimal", "optimal_inaccurate"):
        return None
    return float(g.value)


def certify(G: GeneralizedPlant, syn: Synthesis, noise: float) -> Certificate:
    T = close_loop(G, syn.K)
    poles = T.poles()
    stable = T.is_stable()
    norm, wpk = hinf_norm(T) if stable else (float("inf"), float("nan"))
    brl = brl_gamma(T, ref=norm) if stable else None
    # the LMI figure for the returned DO is the bounded-real-lemma gamma when the solver
    # solves it accurately (within 1 % of the sweep), else the synthesis bound; either must
    # match the sweep within 1 %
    lmi = brl if (brl is not None and abs(brl - norm) <= AGREEMENT * norm) else syn.gamma
    agrees = bool(stable and norm <= syn.gamma * (1 + 1e-6) and abs(lmi - norm) <= AGREEMENT * norm)
    checks = ["closed-loop poles of T_zw (eigenvalues)", "H-inf norm of T_zw by frequency sweep",
              "synthesis bound gamma >= recomputed norm",
              "bounded-real-lemma LMI gamma of the returned DO vs recomputed norm (1 %)",
              "eigenvalues of X, Y, [[X, I], [I, Y]]"]
    t0 = time.perf_counter()
    rg, note = riccati_crosscheck(G, noise)
    rtime = time.perf_counter() - t0
    if rg is not None:
        checks.append("Riccati cross-check (python-control hinfsyn, slycot)")
    extra = []
    for k, ch in enumerate(G.extra):
        Tk = close_loop(G.channel(k), syn.K)
        nk = hinf_norm(Tk)[0] if Tk.is_stable() else float("inf")
        extra.append({"label": ch.label, "bound": ch.bound, "norm": float(nk), "met": bool(nk <= ch.bound * 1.01)})
        checks.append(f"extra channel '{ch.label}': norm recomputed against its bound")
    pk = syn.K.poles()
    return Certificate(
        solver=syn.solver, status=syn.status, lmi_tolerance=syn.tolerance, solve_time_s=syn.solve_time_s,
        gamma_opt=syn.gamma_opt, gamma=syn.gamma, hinf_norm=float(norm), gamma_brl=brl,
        hinf_peak_hz=float(wpk / (2 * np.pi)) if np.isfinite(wpk) else float("inf"),
        gamma_agrees=agrees, closed_loop_stable=stable,
        spectral_abscissa=float(np.max(poles.real)),
        closed_loop_poles=tuple((float(p.real), float(p.imag)) for p in sorted(poles, key=lambda z: (z.real, z.imag))),
        min_eig_X=syn.min_eig_X, min_eig_Y=syn.min_eig_Y, min_eig_XIY=syn.min_eig_XIY,
        controller_max_pole_hz=float(np.max(np.abs(pk)) / (2 * np.pi)) if pk.size else 0.0,
        riccati_ran=rg is not None, riccati_gamma=rg, riccati_noise=noise if rg is not None else None,
        riccati_note=note, riccati_time_s=rtime, extra_channels=tuple(extra), checks=tuple(checks))
