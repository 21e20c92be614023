"""Plants from measured data: a frequency response read, a rational model fitted to it.

File formats (``plant.frd``; one SISO response, strictly increasing frequencies)
    ``.csv``   a header row naming the columns, ``#`` comment lines allowed; separated by
               ``,``, ``;`` or tabs (as the header shows), a byte-order mark allowed.  Frequency:
               ``freq_hz`` or ``freq_rad_s``.  Response: ``mag_db`` and ``phase_deg``,
               or ``mag`` (absolute) and ``phase_deg``, or ``real`` and ``imag``.
    ``.npz``   arrays with the same names, or ``response`` (complex) with a frequency array.
    ``.mat``   the same variable names (scipy.io.loadmat), e.g. from MATLAB
               ``save('p.mat', 'freq_hz', 'response')``.

Fit
    Relaxed vector fitting (Gustavsen and Semlyen, "Rational approximation of frequency
    domain responses by vector fitting", IEEE Trans. Power Delivery 14(3), 1999; Gustavsen,
    "Improving the pole relocating properties of vector fitting", ibid. 21(3), 2006), strictly
    proper (no constant term: eq. 16 needs D = 0), relative weighting (each point weighted by
    1/|H|, so every decade counts), frequencies normalized, unstable poles reflected into
    the left half plane, 20 pole relocations.  The order is the one given, or the
    smallest order 1..max_order whose largest relative error over the data is within the
    limit; a fit above it is refused (:class:`dobgen.errors.SpecError` naming the worst
    frequency and the order the smallest sufficient raise of the limit accepts, so that the
    refusal and the acceptance name the same order).  The error at every frequency is kept
    in :class:`FrdFit` (reported in design.json).

Noise-aware limit
    Measured data carry noise, so even the true model errs at every point by the noise
    itself, and the worst of N points by more.  The relative noise level sigma (RMS of
    |H_meas / H - 1|) is estimated from the data alone: the second difference of log H
    along the points cancels the smooth response and leaves the noise (variance 6 sigma^2
    for independent noise), and its median absolute value is robust to the few points at a
    sharp resonance (:func:`noise_level`).  For complex Gaussian noise the largest of N
    values of |e| exceeds ``sigma sqrt(ln(N / p))`` with probability about p; with p = 1 %
    the fit is accepted when its worst error is within
    ``max(max_error, sigma sqrt(ln(100 N)))``: ``max_error`` bounds the model error beyond
    what the noise explains (400 points with 2 % noise: the limit is about 6.5 %, the true
    model's worst point about 5 %).  The nominal model may be fitted too, at a
    lower order below ``fit.nominal_max_hz``, or given as ``plant.nominal_state_space``.

The loop figures on the measured points themselves are :mod:`dobgen.loop.data`.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from dobgen.errors import SpecError
from dobgen.lti import StateSpace, siso
from dobgen.spec.reader import MAX_DATA_BYTES, read_regular

__all__ = [
    "ITERATIONS",
    "W_RANGE",
    "Frd",
    "FrdFit",
    "load_frd",
    "vector_fit",
    "fit_order",
    "fitted_plant",
    "noise_level",
    "noise_limit",
]

ITERATIONS = 20
NOISE_FALSE_REFUSAL = 0.01  # probability that the true model's worst point exceeds the limit
W_RANGE = (1e-6, 1e12)  # rad/s: measured frequencies outside it are not a motion-control plant


@dataclass(frozen=True, eq=False)
class Frd:
    """A measured SISO frequency response."""

    w: np.ndarray  # rad/s, increasing
    H: np.ndarray  # complex response
    source: str = ""

    @property
    def f_hz(self) -> np.ndarray:
        return self.w / (2 * np.pi)


@dataclass(frozen=True, eq=False)
class FrdFit:
    """A rational model fitted to an :class:`Frd`, with its error at every frequency."""

    model: StateSpace
    order: int
    rel_error: np.ndarray  # |H_fit - H| / |H| at every data frequency
    w: np.ndarray
    noise: float = float("nan")  # estimated relative noise level of the data (RMS)
    limit: float = float("nan")  # the worst-error limit the fit was accepted against

    @property
    def max_error(self) -> float:
        return float(np.max(self.rel_error))

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean(self.rel_error**2)))

    def as_dict(self) -> dict:
        k = int(np.argmax(self.rel_error))
        return {
            "order": self.order,
            "max_rel_error": self.max_error,
            "rms_rel_error": self.rms_error,
            "worst_hz": float(self.w[k] / 2 / np.pi),
            "points": int(self.w.size),
            "noise_rel_rms": self.noise,
            "limit_rel_error": self.limit,
            "rel_error": self.rel_error.tolist(),
            "freq_hz": (self.w / 2 / np.pi).tolist(),
        }


# ---------------------------------------------------------------------------
# reading


def _from_columns(cols: dict, where: str) -> Frd:
    def get(*names):
        for n in names:
            if n in cols:
                return np.asarray(cols[n], dtype=float).ravel()
        return None

    f = get("freq_hz")
    w = 2 * np.pi * f if f is not None else get("freq_rad_s", "w")
    if w is None:
        raise SpecError(
            "plant.frd", f"{where}: no frequency column (freq_hz or freq_rad_s); has {sorted(cols)}"
        )
    if "response" in cols or "H" in cols:
        H = np.asarray(cols.get("response", cols.get("H")), dtype=complex).ravel()
    elif get("real") is not None and get("imag") is not None:
        H = get("real") + 1j * get("imag")
    elif get("phase_deg") is not None and (get("mag_db") is not None or get("mag") is not None):
        mag = 10 ** (get("mag_db") / 20) if get("mag_db") is not None else get("mag")
        H = mag * np.exp(1j * np.radians(get("phase_deg")))
    else:
        raise SpecError(
            "plant.frd",
            f"{where}: expected mag_db|mag with phase_deg, real with imag, or a complex "
            f"'response'; has {sorted(cols)}",
        )
    if w.size != H.size or w.size < 8:
        raise SpecError(
            "plant.frd", f"{where}: {w.size} frequencies and {H.size} responses (need >= 8 of each)"
        )
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(H))):
        raise SpecError("plant.frd", f"{where}: non-finite values")
    if np.any(w <= 0) or np.any(np.diff(w) <= 0):
        raise SpecError(
            "plant.frd", f"{where}: frequencies must be positive and strictly increasing"
        )
    if np.any(w < W_RANGE[0]) or np.any(w > W_RANGE[1]):
        raise SpecError(
            "plant.frd",
            f"{where}: frequencies must lie in {W_RANGE[0]:g}..{W_RANGE[1]:g} rad/s "
            f"(got {np.min(w):.3g}..{np.max(w):.3g})",
        )
    if np.any(np.abs(H) == 0):
        raise SpecError("plant.frd", f"{where}: a zero response (relative fit errors need |H| > 0)")
    return Frd(w, H, where)


def load_frd(path: str | Path) -> Frd:
    """Read a measured frequency response (.csv, .npz, .mat; see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    Frd
    """
    p = Path(path)
    suffix = p.suffix.lower()
    raw = read_regular(p, "plant.frd", MAX_DATA_BYTES)  # no FIFO, device or huge file
    try:
        if suffix == ".csv":
            # utf-8-sig: spreadsheet exports start with a byte-order mark; ';' or tab separated
            # files (a spreadsheet in a locale with a decimal comma uses ';') are read when the
            # header shows it
            lines = [
                ln
                for ln in raw.decode("utf-8-sig").splitlines()
                if ln.strip() and not ln.lstrip().startswith("#")
            ]
            sep = next((d for d in (",", ";", "\t") if lines and d in lines[0]), ",")
            rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=sep))
            if len(rows) < 2:
                raise SpecError("plant.frd", f"{p}: expected a header row and data rows")
            head = [h.strip() for h in rows[0]]
            try:
                data = np.array([[float(x) for x in r] for r in rows[1:]])
            except ValueError as e:
                hint = (
                    "; numbers need a decimal point, not a decimal comma"
                    if sep != "," and "," in str(e)
                    else ""
                )
                raise SpecError("plant.frd", f"{p}: non-numeric data ({e}){hint}") from None
            if data.ndim != 2 or data.shape[1] != len(head):
                raise SpecError("plant.frd", f"{p}: every row needs {len(head)} values")
            return _from_columns({h: data[:, i] for i, h in enumerate(head)}, str(p))
        if suffix == ".npz":
            import zipfile

            if not zipfile.is_zipfile(io.BytesIO(raw)):  # np.load would try it as a pickle
                raise SpecError(
                    "plant.frd",
                    f"{p}: cannot be read: not an .npz archive (numpy.savez writes one)",
                )
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                return _from_columns({k: z[k] for k in z.files}, str(p))
        if suffix == ".mat":
            from scipy.io import loadmat

            m = loadmat(io.BytesIO(raw))
            return _from_columns({k: v for k, v in m.items() if not k.startswith("__")}, str(p))
    except OSError as e:
        raise SpecError("plant.frd", f"cannot read {p}: {e}") from None
    except SpecError:
        raise
    except (
        ValueError,
        TypeError,
        NotImplementedError,
        EOFError,
    ) as e:  # corrupt npz / mat, MATLAB v7.3
        raise SpecError("plant.frd", f"{p}: cannot be read ({e})") from None
    except Exception as e:  # noqa: BLE001  scipy's MatReadError and friends: a bad file, not a bug
        if (
            type(e).__module__.startswith(("scipy.io", "numpy", "zipfile"))
            or "Mat" in type(e).__name__
        ):
            raise SpecError(
                "plant.frd", f"{p}: cannot be read as {suffix} ({type(e).__name__}: {e})"
            ) from None
        raise
    raise SpecError("plant.frd", f"{p}: expected a .csv, .npz or .mat file")


# ---------------------------------------------------------------------------
# vector fitting


def _initial_poles(w: np.ndarray, order: int) -> np.ndarray:
    """Lightly damped complex pairs log-spaced over the band (and one real pole for odd orders)."""
    npair = order // 2
    beta = np.geomspace(w[0], w[-1], max(npair, 1))[:npair]
    poles = []
    for b in beta:
        poles += [complex(-0.01 * b, b), complex(-0.01 * b, -b)]
    if order % 2:
        poles.append(complex(-np.sqrt(w[0] * w[-1]), 0.0))
    return np.array(poles)


def _basis(s: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Real-coefficient basis: 1/(s-a) for real a; 1/(s-a)+1/(s-a*), j/(s-a)-j/(s-a*) for pairs."""
    cols = []
    k = 0
    while k < len(poles):
        a = poles[k]
        if a.imag == 0:
            cols.append(1 / (s - a.real))
            k += 1
        else:
            cols += [1 / (s - a) + 1 / (s - np.conj(a)), 1j / (s - a) - 1j / (s - np.conj(a))]
            k += 2
    return np.array(cols).T


def _real_form(poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A (real block diagonal) and b with c^T (sI - A)^-1 b = the basis of :func:`_basis`."""
    n = len(poles)
    A = np.zeros((n, n))
    b = np.zeros(n)
    k = 0
    while k < n:
        a = poles[k]
        if a.imag == 0:
            A[k, k], b[k] = a.real, 1.0
            k += 1
        else:
            A[k : k + 2, k : k + 2] = [[a.real, a.imag], [-a.imag, a.real]]
            b[k] = 2.0
            k += 2
    return A, b


def _sorted_pairs(ev: np.ndarray) -> np.ndarray:
    """Eigenvalues as real poles and (upper, lower) conjugate pairs, unstable ones reflected."""
    ev = np.where(ev.real > 0, -ev.real + 1j * ev.imag, ev)
    tol = 1e-9 * np.maximum(np.abs(ev), 1e-300)
    real = np.sort(ev[np.abs(ev.imag) <= tol].real)
    upper = ev[ev.imag > tol]
    upper = upper[np.argsort(upper.imag)]
    out = [complex(r, 0.0) for r in real]
    for a in upper:
        out += [a, np.conj(a)]
    return np.array(out)


def _lstsq(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    scale = np.linalg.norm(M, axis=0)
    scale[scale == 0] = 1.0
    x, *_ = np.linalg.lstsq(M / scale, rhs, rcond=None)
    return x / scale


def vector_fit(w: np.ndarray, H: np.ndarray, order: int, iterations: int = ITERATIONS) -> FrdFit:
    """Strictly proper rational fit of order ``order`` to H(jw), relatively weighted.

    Parameters
    ----------
    w : numpy.ndarray
        Angular frequencies (rad/s), increasing.
    H : numpy.ndarray
        Complex response at ``w``.
    order : int
        Number of poles.
    iterations : int
        Pole relocations.

    Returns
    -------
    FrdFit
    """
    ws = float(w[-1])  # normalized frequency: s' = s / ws
    s = 1j * w / ws
    wt = 1.0 / np.abs(H)  # relative error
    poles = _initial_poles(w / ws, order)
    for _ in range(iterations):
        # relaxed VF (Gustavsen 2006): sigma = sum ct_i phi_i + dt with a free dt and the
        # normalization Re sum_k sigma(s_k) = K, which avoids the trivial solution
        Phi = _basis(s, poles)
        n = Phi.shape[1]
        M = np.hstack([Phi, -H[:, None] * Phi, -H[:, None]]) * wt[:, None]
        rows = np.vstack([M.real, M.imag])
        norm = np.concatenate([np.zeros(n), np.sum(Phi, axis=0).real, [w.size]])
        lam = np.linalg.norm(rows) / w.size
        x = _lstsq(
            np.vstack([rows, lam * norm]), np.concatenate([np.zeros(2 * w.size), [lam * w.size]])
        )
        ct, dt = x[n : 2 * n], x[2 * n]
        if abs(dt) < 1e-8:
            dt = 1e-8
        A, b = _real_form(poles)
        poles = _sorted_pairs(np.linalg.eigvals(A - np.outer(b, ct) / dt))
    Phi = _basis(s, poles) * wt[:, None]
    rhs = H * wt
    c = _lstsq(np.vstack([Phi.real, Phi.imag]), np.concatenate([rhs.real, rhs.imag]))
    A, b = _real_form(poles)
    model = StateSpace(A * ws, (b * ws)[:, None], c[None, :], np.zeros((1, 1)))
    err = np.abs(siso(model, w) - H) / np.abs(H)
    return FrdFit(model, order, err, w)


def noise_level(H: np.ndarray) -> float:
    """Relative noise level (RMS of |H_meas / H - 1|) of a response sampled densely.

    The second difference of log H along the points, d_k = l_(k-1) - 2 l_k + l_(k+1), leaves
    independent relative noise e with E|d|^2 = 6 sigma^2 (the smooth response contributes
    (step)^2 times its curvature); for complex Gaussian noise |d| is Rayleigh with median
    sqrt(6 ln 2) sigma.  The median ignores the few points at a resonance sharper than the
    point spacing.
    """
    H = np.asarray(H, complex)
    if H.size < 5:
        return 0.0
    lg = np.log(np.abs(H)) + 1j * np.unwrap(np.angle(H))
    d = np.abs(lg[:-2] - 2 * lg[1:-1] + lg[2:])
    return float(np.median(d) / np.sqrt(6 * np.log(2)))


def noise_limit(H: np.ndarray, max_error: float) -> tuple[float, float]:
    """(estimated noise level, worst-error limit): ``max(max_error, sigma sqrt(ln(N / p)))``
    with p = :data:`NOISE_FALSE_REFUSAL` (see the module docstring)."""
    sigma = noise_level(H)
    return sigma, max(max_error, sigma * float(np.sqrt(np.log(H.size / NOISE_FALSE_REFUSAL))))


def _accepts(fit: FrdFit, limit: float) -> bool:
    return fit.max_error <= limit and bool(np.all(np.isfinite(fit.model.A)))


def fit_order(
    frd: Frd, order: int, max_order: int, max_error: float, what: str = "plant", w_max: float = 0.0
) -> FrdFit:
    """The given order, or the smallest order 1..max_order whose worst relative error is
    within the noise-aware limit ``max(max_error, sigma sqrt(ln(100 N)))`` (sigma: the
    estimated noise level, :func:`noise_limit`).

    A fit above the limit is refused (:class:`~dobgen.errors.SpecError`); the refusal names
    the order a raised ``max_error`` would accept (the one named is the one accepted).
    """
    keep = frd.w <= w_max if w_max else np.ones(frd.w.size, bool)
    w, H = frd.w[keep], frd.H[keep]
    if w.size < 8:
        raise SpecError(
            "plant.fit", f"only {w.size} data points below the nominal fit limit (need >= 8)"
        )
    sigma, limit = noise_limit(H, max_error)
    orders = [order] if order else list(range(1, max_order + 1))
    fits = []
    for n in orders:
        fit = vector_fit(w, H, n)
        fit = FrdFit(fit.model, fit.order, fit.rel_error, fit.w, sigma, limit)
        if _accepts(fit, limit):
            return fit
        fits.append(fit)
    raise SpecError("plant.fit", _refusal(fits, what, order, max_order, sigma, limit))


def _refusal(
    fits: list[FrdFit], what: str, order: int, max_order: int, sigma: float, limit: float
) -> str:
    """The refusal: the best fit, and the smallest raise of max_error with the order it
    accepts (the smallest order within it: the order a re-run with that limit returns)."""
    finite = [f for f in fits if np.all(np.isfinite(f.model.A))] or fits
    best = min(finite, key=lambda f: (f.max_error, f.order))
    raise_to = float(np.ceil(best.max_error * 1e4) / 1e4)  # 0.01 % steps, at or above it
    accepted = next(f for f in finite if f.max_error <= raise_to)  # smallest order within it
    k = int(np.argmax(accepted.rel_error))
    tried = f"order {order}" if order else f"orders 1..{max_order}"
    noise = (
        f"; the data's noise level {100 * sigma:.2f} % RMS allows {100 * limit:.2f} % at the "
        "worst point"
        if limit > 0 and sigma > 0
        else ""
    )
    return (
        f"the {what} fit is refused: {tried}, none within {100 * limit:.2f} % at every frequency"
        f"{noise}; the closest is order {accepted.order}, erring by "
        f"{100 * accepted.max_error:.2f} % at {accepted.w[k] / 2 / np.pi:.1f} Hz (RMS "
        f"{100 * accepted.rms_error:.2f} %): plant.fit.max_error = {raise_to:.4g} accepts order "
        f"{accepted.order}; or raise plant.fit.max_order, or check the data"
    )


@lru_cache(maxsize=16)
def fitted_plant(frd_spec) -> tuple[FrdFit, FrdFit | None]:
    """(plant fit, nominal fit or None) for a :class:`~dobgen.spec.schema.FrdSpec`, cached."""
    frd = load_frd(frd_spec.path)
    P = fit_order(frd, frd_spec.order, frd_spec.max_order, frd_spec.max_error)
    Pn = None
    if frd_spec.nominal_order:
        Pn = fit_order(
            frd,
            frd_spec.nominal_order,
            frd_spec.nominal_order,
            max(frd_spec.max_error, 0.2),
            "nominal model",
            frd_spec.nominal_max_rad_s,
        )
    return P, Pn
