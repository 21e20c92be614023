"""Certificate of a synthesized DO: every check that backs the design, which ran, and its verdict.

A check has one of three verdicts: ``yes`` (it ran and passed), ``no`` (it ran and failed)
or ``not established`` (it could not be completed: a solver failed, two independent
computations disagree).  Nothing is reported as ``yes`` that did not run and pass.

The closed-loop norm is computed two independent ways (Hamiltonian level sets, and a
frequency sweep refined at every pole and local maximum) and certified a third way by the
bounded-real lemma: an LMI solved by bisection on gamma on the scaled, balanced closed loop,
whose Lyapunov matrix is then verified with numpy (the LMI evaluated at the solver's P must be
negative definite), so the certified bound does not rest on the solver's own status.
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg as sla

from dobgen.balance import balanced_truncation
from dobgen.canonical import round_up
from dobgen.hinf.conditioning import scale_plant
from dobgen.hinf.genplant import GeneralizedPlant, close_loop
from dobgen.hinf.lmi import Synthesis, unscale_controller
from dobgen.loop.method import NO, UNKNOWN, YES, Check, checks_ok
from dobgen.lti import StateSpace, d2c_bilinear, hinf_norm, hinf_norm_grid

__all__ = [
    "AGREEMENT",
    "BrlResult",
    "Certificate",
    "NORM_TWO_WAYS",
    "brl_certify",
    "brl_gamma",
    "certify",
    "riccati_crosscheck",
]

AGREEMENT = 0.01  # BRL gamma vs recomputed norm
NORM_TWO_WAYS = 1e-6  # Hamiltonian vs refined sweep (relative)


@dataclass(frozen=True)
class BrlResult:
    gamma: float | None  # verified upper bound on ||T||inf (None: not established)
    solves: int
    statuses: tuple[str, ...]
    max_eig_lmi: float | None  # largest eigenvalue of the BRL matrix at the verified point (< 0)
    note: str


@dataclass(frozen=True)
class Certificate:
    """The checks behind an H-infinity DO, each with its verdict (``verdicts``), and the
    figures they rest on; ``ok`` is True only when every verdict is "yes"."""

    solver: str
    status: str
    lmi_tolerance: float
    solve_time_s: float
    gamma_opt: float
    gamma: float
    hinf_norm: float
    hinf_norm_sweep: float
    gamma_brl: float | None
    hinf_peak_hz: float
    gamma_agrees: bool  # the BRL check's verdict is "yes"
    brl_verdict: str
    closed_loop_stable: bool
    spectral_abscissa: (
        float | None
    )  # continuous: max Re(s) (rad/s); None for discrete (see spectral_radius)
    spectral_radius: float | None  # discrete: max |z|
    closed_loop_poles: tuple[tuple[float, float], ...]
    min_eig_X: float
    min_eig_Y: float
    min_eig_XIY: float
    controller_max_pole_hz: float  # continuous: max |s| / 2 pi; discrete: max |ln z| fs / 2 pi
    controller_max_pole_radius: float | None  # discrete: max |z| of the DO
    controller_pole_angle_hz: float | None  # discrete: max |arg z| fs / 2 pi
    riccati_ran: bool
    riccati_gamma: float | None
    riccati_noise: float | None
    riccati_note: str
    riccati_time_s: float
    lmi_stages: tuple[dict, ...]
    conditioning: dict
    brl: dict
    extra_channels: tuple[dict, ...]
    verdicts: tuple[Check, ...]

    @property
    def checks(self) -> tuple[str, ...]:
        """Names of the checks that ran (whatever their verdict); the checks themselves, with
        verdict and detail, are ``verdicts``."""
        return tuple(c.name for c in self.verdicts)

    @property
    def ok(self) -> bool:
        """Every check ran and passed: True only when each verdict is "yes" (a check "not
        established" or "no" makes it False; ``dobgen design`` prints the same count)."""
        return checks_ok(self.verdicts)

    def verdict(self, name_start: str) -> str:
        for c in self.verdicts:
            if c.name.startswith(name_start):
                return c.verdict
        return UNKNOWN

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("solve_time_s")  # wall time: printed by the CLI, kept out of files (determinism)
        d.pop("riccati_time_s")
        d["closed_loop_poles"] = [list(p) for p in self.closed_loop_poles]
        d["lmi_stages"] = [{k: v for k, v in s.items() if k != "time_s"} for s in self.lmi_stages]
        d["extra_channels"] = list(self.extra_channels)
        d["verdicts"] = [c.as_dict() for c in self.verdicts]
        d["checks"] = list(self.checks)
        return d


def _hinfsyn(full: StateSpace, gamma_start: float | None):
    """slycot sb10ad (the routine behind python-control's hinfsyn), its gamma bisection started
    at ``gamma_start`` (python-control starts at 1e100, which costs most of the time); falls
    back to the library call when that start fails."""
    if gamma_start is not None:
        try:
            from slycot import sb10ad

            out = sb10ad(
                full.n,
                full.B.shape[1],
                full.C.shape[0],
                1,
                1,
                float(gamma_start),
                full.A,
                full.B,
                full.C,
                full.D,
            )
            return StateSpace(out[1], out[2], out[3], out[4]), float(out[0])
        except Exception:  # noqa: BLE001  (slycot raises its own error types)
            pass
    import control  # dobgen[riccati] brings python-control with slycot

    K, _, gam, _ = control.hinfsyn(control.ss(full.A, full.B, full.C, full.D), 1, 1)
    return StateSpace(K.A, K.B, K.C, K.D), float(gam)


def riccati_crosscheck(
    G: GeneralizedPlant, noise: float, gamma_start: float | None = None
) -> tuple[float | None, str]:
    """python-control hinfsyn (slycot) on the scaled plant with a measurement-noise input.

    D21 = 0 violates the Riccati method's rank condition, so a second disturbance
    enters y with gain ``noise``; its gamma is then an upper bound close to the LMI's.
    ``gamma_start`` (e.g. a few times the LMI optimum) only shortens the Riccati gamma bisection.
    """
    if importlib.util.find_spec("slycot") is None:
        return None, "slycot not installed: Riccati cross-check skipped"
    Gs, sc = scale_plant(G)
    n = Gs.n
    # measurement noise (D21 = 0) and, where D12 = 0 (computation delay), a small control penalty
    pen = noise if abs(float(Gs.D12[0, 0])) < 1e-12 else 0.0
    B = np.hstack([Gs.B1, np.zeros((n, 1)), Gs.B2])
    C = np.vstack([Gs.C1, np.zeros((1, n)), Gs.C2])
    D = np.block(
        [
            [Gs.D11, np.zeros((1, 1)), Gs.D12],
            [np.zeros((1, 2)), np.array([[pen]])],
            [Gs.D21, np.array([[noise]]), Gs.D22],
        ]
    )
    full = StateSpace(Gs.A, B, C, D, Gs.dt)
    how = ""
    if Gs.dt:
        full = d2c_bilinear(full)  # same H-inf norm; hinfsyn is continuous-time
        how = ", discrete plant via the bilinear map"
    try:
        K, gam = _hinfsyn(full, gamma_start)
    except Exception as e:  # noqa: BLE001  (slycot raises its own error types)
        return None, f"hinfsyn failed: {e}"
    extra = f" and control penalty {pen:g}" if pen else ""
    note = f"hinfsyn gamma {float(gam):.4f} with noise gain {noise:g}{extra}{how}"
    if not Gs.dt:
        Kp = unscale_controller(K, sc)
        ok = "stabilizing" if close_loop(G, Kp).is_stable() else "NOT stabilizing"
        note += f" ({ok} on the plant without noise)"
    return float(gam), note


# ---------------------------------------------------------------------------
# bounded-real lemma


def _brl_form(T: StateSpace) -> tuple[StateSpace, float]:
    """The continuous closed loop the BRL is solved on, scaled like the synthesis: the bilinear
    image of a discrete loop (same norm), a balanced realization when the gramians allow it
    (else a diagonal balance), and unit time scale.  Returns it with the relative truncation
    bound (0: exact similarity)."""
    _, (sca, _) = sla.matrix_balance(T.A, permute=False, separate=True)  # exact diagonal similarity
    T = StateSpace(
        (T.A * sca[None, :]) / sca[:, None], T.B / sca[:, None], T.C * sca[None, :], T.D, T.dt
    )
    h = d2c_bilinear(T) if T.dt else T
    bound = 0.0
    try:
        hb, hsv = balanced_truncation(h, 1e-12, min_keep=1)
        if np.all(np.isfinite(hb.A)) and hb.is_stable():
            bound = float(2 * np.sum(hsv[hb.n :]))
            h = hb
    except (np.linalg.LinAlgError, ValueError):
        pass
    _, (sca, _) = sla.matrix_balance(h.A, permute=False, separate=True)
    A = (h.A * sca[None, :]) / sca[:, None]
    B, C = h.B / sca[:, None], h.C * sca[None, :]
    w0 = float(np.max(np.abs(np.linalg.eigvals(A)))) or 1.0
    return StateSpace(A / w0, B / np.sqrt(w0), C / np.sqrt(w0), h.D), bound


def _brl_matrix(A, B, C, D, P, g):
    m, p = B.shape[1], C.shape[0]
    return np.block(
        [[A.T @ P + P @ A, P @ B, C.T], [B.T @ P, -g * np.eye(m), D.T], [C, D, -g * np.eye(p)]]
    )


def _brl_feasible(h: StateSpace, g: float | None, solver: str):
    """Solve the continuous BRL at level g (None: minimize g); return (P, g, status)."""
    import cvxpy as cp

    A, B, C, D = h.A, h.B, h.C, h.D
    n, m, p = h.n, B.shape[1], C.shape[0]
    P = cp.Variable((n, n), symmetric=True)
    gv = cp.Variable() if g is None else g
    M = cp.bmat(
        [[A.T @ P + P @ A, P @ B, C.T], [B.T @ P, -gv * np.eye(m), D.T], [C, D, -gv * np.eye(p)]]
    )
    cons = [(M + M.T) / 2 << -1e-9 * np.eye(n + m + p), P >> 1e-9 * np.eye(n)]
    prob = cp.Problem(cp.Minimize(gv) if g is None else cp.Minimize(0), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as e:
        return None, None, f"solver error: {e}"
    if P.value is None:
        return None, None, prob.status
    gval = float(gv.value) if g is None else g
    return P.value, gval, prob.status


def _verified(h: StateSpace, P, g) -> float | None:
    """Largest eigenvalue of the BRL matrix at (P, g) if P > 0 and the matrix is negative
    definite (checked in floating point with numpy), else None."""
    P = (P + P.T) / 2
    if np.linalg.eigvalsh(P).min() <= 0:
        return None
    M = _brl_matrix(h.A, h.B, h.C, h.D, P, g)
    e = float(np.linalg.eigvalsh((M + M.T) / 2).max())
    return e if e < 0 else None


def brl_certify(
    T: StateSpace, norm: float, solver: str = "CLARABEL", rel_tol: float = 1e-3
) -> BrlResult:
    """Verified bounded-real-lemma bound on ||T||inf, bisected down to within ``rel_tol`` of
    the recomputed norm (a true lower bound).  A point counts only when numpy confirms the
    LMI at the solver's P; if none does, the bound is not established."""
    h, trunc = _brl_form(T)
    statuses, solves = [], 0
    best, best_eig = None, None

    def attempt(g):
        nonlocal solves, best, best_eig
        solves += 1
        P, gv, st = _brl_feasible(h, g, solver)
        statuses.append(f"{'min g' if g is None else f'g={g:.6g}'}: {st}")
        if P is None:
            return False
        # the solver's g, then a little above it: a feasible P stays feasible for larger g
        for gt in (gv, gv * (1 + 1e-6), gv * (1 + 1e-4), gv * (1 + 1e-3)):
            e = _verified(h, P, gt)
            if e is not None:
                if best is None or gt < best:
                    best, best_eig = gt, e
                return True
        return False

    attempt(None)
    lo = norm
    if best is None or best > norm * (1 + AGREEMENT):
        # minimization failed, unverifiable or loose: try fixed levels just above the norm
        for f in (1.001, 1.01):
            if attempt(norm * f):
                break
    hi = best
    if hi is not None:
        for _ in range(8):
            if (hi - lo) <= rel_tol * lo:
                break
            mid = (lo + hi) / 2
            if attempt(mid):
                hi = best
            else:
                lo = mid
    if best is None:
        return BrlResult(
            None,
            solves,
            tuple(statuses),
            None,
            "no solver point passed the numerical verification of the LMI",
        )
    g = round_up(best + trunc, 5)  # upward: still a bound, without the solver's last digits
    note = f"verified BRL bound {g:.6g} ({solves} LMI solves, bisection on gamma"
    if trunc:  # a bound at roundoff level is stated as such: its digits are the kernel's
        note += (
            f"; balanced-truncation bound {trunc:.2g} added)"
            if trunc >= 1e-12
            else "; balanced-truncation bound below 1e-12 added)"
        )
    else:
        note += ")"
    return BrlResult(float(g), solves, tuple(statuses), best_eig, note)


def brl_gamma(T: StateSpace, solver: str = "CLARABEL", ref: float | None = None) -> float | None:
    """Verified bounded-real-lemma bound of ||T||inf (None when it cannot be established)."""
    if not T.is_stable():
        return None
    norm = ref if ref is not None else hinf_norm(T)[0]
    return brl_certify(T, norm, solver).gamma


# ---------------------------------------------------------------------------


def _pole_summary(K: StateSpace) -> tuple[float, float | None, float | None]:
    pk = K.poles()
    if not pk.size:
        return 0.0, None, None
    if not K.dt:
        return float(np.max(np.abs(pk)) / (2 * np.pi)), None, None
    fs = 1.0 / K.dt
    nz = pk[np.abs(pk) > 0]
    nat = (
        float(np.max(np.abs(np.log(nz.astype(complex)))) * fs / (2 * np.pi))
        if nz.size
        else float("inf")
    )
    return nat, float(np.max(np.abs(pk))), float(np.max(np.abs(np.angle(pk))) * fs / (2 * np.pi))


def _stability_check(G: GeneralizedPlant, stable: bool, poles, rho: float) -> Check:
    if G.dt:
        return Check(
            "closed-loop poles of T_zw inside the unit circle",
            YES if stable else NO,
            f"spectral radius {rho:.6f}",
        )
    return Check(
        "closed-loop poles of T_zw in the left half plane",
        YES if stable else NO,
        f"spectral abscissa {float(np.max(poles.real)):.4g} rad/s",
    )


def _norm_checks(T: StateSpace, syn: Synthesis, stable: bool):
    """The closed loop's norm two ways, against the synthesis bound and the verified BRL bound."""
    checks: list[Check] = []
    norm, wpk, sweep = float("inf"), float("nan"), float("inf")
    brl = BrlResult(None, 0, (), None, "closed loop unstable: not run")
    if stable:
        norm, wpk = hinf_norm(T)
        sweep = hinf_norm_grid(T)[0]
        # the sweep is a lower bound: it may fall short of the Hamiltonian peak only by its grid
        # resolution, and must never exceed it
        two = norm * (1 - 1e-3) <= sweep <= norm * (1 + NORM_TWO_WAYS)
        checks.append(
            Check(
                "H-inf norm of T_zw two ways (Hamiltonian level sets; sweep refined at every pole "
                "and local maximum)",
                YES if two else UNKNOWN,
                f"Hamiltonian {norm:.6g}, sweep {sweep:.6g}",
            )
        )
        within = norm <= syn.gamma * (1 + 1e-6)
        checks.append(
            Check(
                "synthesis bound gamma >= recomputed norm",
                YES if within else NO,
                f"gamma {syn.gamma:.6g}, norm {norm:.6g}",
            )
        )
        brl = brl_certify(T, norm, syn.solver)
    if brl.gamma is None:
        brl_v = UNKNOWN
        detail = brl.note
    else:
        brl_v = YES if abs(brl.gamma - norm) <= AGREEMENT * norm else UNKNOWN
        detail = f"{brl.note}; recomputed norm {norm:.6g}"
    checks.append(
        Check(
            "bounded-real-lemma LMI bound of the returned DO vs recomputed norm (1 %)",
            brl_v,
            detail,
        )
    )
    return norm, wpk, sweep, brl, brl_v, checks


def _solver_checks(syn: Synthesis) -> list[Check]:
    """The LMI solver's status at every stage, and the positivity of X, Y."""
    used = [
        s
        for s in syn.stages
        if not s["stage"].startswith("stage 2 attempt") and "rejected" not in s["status"]
    ]
    st_ok = (
        all(s["status"] == "optimal" for s in used) if used else syn.status.startswith("optimal")
    )
    pos = syn.min_eig_X > 0 and syn.min_eig_Y > 0 and syn.min_eig_XIY > 0
    return [
        Check(
            "LMI solver status optimal at every stage",
            YES if st_ok else UNKNOWN,
            "; ".join(
                f"{s['stage'].split(' (')[0]}: {s['status']}, max constraint violation "
                f"{s['max_constraint_violation']:.2g}, {s['iterations']} iterations"
                for s in syn.stages
            ),
        ),
        Check(
            "eigenvalues of X, Y, [[X, I], [I, Y]] positive",
            YES if pos else NO,
            f"{syn.min_eig_X:.3e}, {syn.min_eig_Y:.3e}, {syn.min_eig_XIY:.3e}",
        ),
    ]


def _riccati_check(G: GeneralizedPlant, syn: Synthesis, noise: float):
    t0 = time.perf_counter()
    rg, note = riccati_crosscheck(G, noise, gamma_start=4.0 * syn.gamma_opt)
    rtime = time.perf_counter() - t0
    if rg is not None:
        chk = Check(
            "Riccati cross-check (python-control hinfsyn, slycot): its gamma within 2 % of the "
            "LMI optimum or below",
            YES if rg <= syn.gamma_opt * 1.02 else NO,
            note,
        )
    else:
        chk = Check("Riccati cross-check (python-control hinfsyn, slycot)", UNKNOWN, note)
    return rg, note, rtime, chk


def _extra_checks(G: GeneralizedPlant, syn: Synthesis) -> tuple[list[dict], list[Check]]:
    extra, checks = [], []
    for k, ch in enumerate(G.extra):
        Tk = close_loop(G.channel(k), syn.K)
        nk = hinf_norm(Tk)[0] if Tk.is_stable() else float("inf")
        met = bool(nk <= ch.bound * 1.01)
        extra.append({"label": ch.label, "bound": ch.bound, "norm": float(nk), "met": met})
        checks.append(
            Check(
                f"extra channel '{ch.label}': norm recomputed against its bound",
                YES if met else NO,
                f"norm {nk:.6g}, bound {ch.bound:g}",
            )
        )
    return extra, checks


def certify(G: GeneralizedPlant, syn: Synthesis, noise: float) -> Certificate:
    """Every check of the synthesized DO (see the module docstring), with its verdict."""
    T = close_loop(G, syn.K)
    poles = T.poles()
    stable = T.is_stable()
    rho = float(np.max(np.abs(poles))) if poles.size else 0.0
    checks = [_stability_check(G, stable, poles, rho)]
    norm, wpk, sweep, brl, brl_v, nc = _norm_checks(T, syn, stable)
    checks += nc + _solver_checks(syn)
    rg, note, rtime, rc = _riccati_check(G, syn, noise)
    checks.append(rc)
    extra, ec = _extra_checks(G, syn)
    checks += ec
    nat, krad, kang = _pole_summary(syn.K)
    return Certificate(
        solver=syn.solver,
        status=syn.status,
        lmi_tolerance=syn.tolerance,
        solve_time_s=syn.solve_time_s,
        gamma_opt=syn.gamma_opt,
        gamma=syn.gamma,
        hinf_norm=float(norm),
        hinf_norm_sweep=float(sweep),
        gamma_brl=brl.gamma,
        hinf_peak_hz=float(wpk / (2 * np.pi)) if np.isfinite(wpk) else float("inf"),
        gamma_agrees=brl_v == YES,
        brl_verdict=brl_v,
        closed_loop_stable=stable,
        spectral_abscissa=None if G.dt else float(np.max(poles.real)),
        spectral_radius=rho if G.dt else None,
        closed_loop_poles=tuple(
            (float(p.real), float(p.imag)) for p in sorted(poles, key=lambda z: (z.real, z.imag))
        ),
        min_eig_X=syn.min_eig_X,
        min_eig_Y=syn.min_eig_Y,
        min_eig_XIY=syn.min_eig_XIY,
        controller_max_pole_hz=nat,
        controller_max_pole_radius=krad,
        controller_pole_angle_hz=kang,
        riccati_ran=rg is not None,
        riccati_gamma=rg,
        riccati_noise=noise if rg is not None else None,
        riccati_note=note,
        riccati_time_s=rtime,
        lmi_stages=tuple(syn.stages),
        conditioning=dict(syn.conditioning or {}),
        brl={
            "gamma": brl.gamma,
            "solves": brl.solves,
            "statuses": list(brl.statuses),
            "max_eig_lmi_at_bound": brl.max_eig_lmi,
            "note": brl.note,
        },
        extra_channels=tuple(extra),
        verdicts=tuple(checks),
    )
