"""An n-actuator multirate controller as data: the SISO blocks the generated C runs.

Per PES sample (period ``ts``) the controller reads one error sample e and writes an
``m x n`` block of commands (period ``ts / m``):

1. every outer controller ``Cd_j`` (at ``ts``) steps once on e: ``c_j``;
2. a DO at ``ts`` (if any) steps once per channel on e: ``v_j = c_j + d_j``, else ``v_j = c_j``;
3. every multirate filter ``Fm_j`` (at ``ts / m``) steps m times on the held ``v_j``; a DO at
   ``ts / m`` steps m times per channel on the held e and is added to the filter output:
   ``u_j[i] = Fm_j(v_j) + d_j[i]``. A channel without a filter outputs ``v_j`` m times.

Every block is SISO, so each can use the single-part structures (dense, modal, sos), their
scaling and their error bounds. A DO with inputs ``[e, v_1 .. v_n]`` (the residual form,
which reads the commands it helps to make) is turned into the equivalent SIMO DO from e by
closing its command inputs through the outer controllers (exact; see :func:`do_from_e`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from dobgen.errors import CodegenError
from dobgen.lti import StateSpace
from dobgen.pipeline.schema import MAX_ENTRY

__all__ = [
    "MultiSpec",
    "RATE_RTOL",
    "do_from_e",
    "do_channel",
    "spec_from_problem",
    "spec_from_dict",
    "check_name",
]

RATE_RTOL = 1e-4
NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,39}$")


@dataclass(frozen=True, eq=False)
class MultiSpec:
    """A multi-actuator controller to generate: the outer controllers per channel (at ``ts``),
    the multirate filters (``filters[j]`` may be None: no filter on channel j; commands at
    ``ts / m``) and the DO, SIMO (1 input e, n outputs) at ``ts`` or ``ts / m``, or None."""

    name: str
    ts: float
    m: int
    channels: tuple
    outer: tuple
    filters: tuple
    do: StateSpace | None
    e_full_scale: float
    do_res: StateSpace | None = None

    def __post_init__(self):
        validate(self)

    @property
    def n(self) -> int:
        return len(self.channels)

    @property
    def do_fast(self) -> bool:
        """True when the DO runs at ts / m (added to the filter outputs)."""
        return self.do is not None and self.m > 1 and _same(self.do.dt, self.ts / self.m)


def _same(a: float, b: float) -> bool:
    return bool(a) and abs(a - b) <= RATE_RTOL * b


def check_name(name: str, what: str) -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise CodegenError(
            f"{what} {name!r} is not a C identifier part: lower-case letters, digits "
            "and '_', starting with a letter, at most 40 characters"
        )
    return name


def _siso_at(g, dt: float, what: str) -> None:
    if not isinstance(g, StateSpace):
        raise CodegenError(f"{what}: not a state space")
    if g.shape != (1, 1):
        raise CodegenError(f"{what}: must be SISO (got {g.shape[0]} outputs, {g.shape[1]} inputs)")
    if not _same(g.dt, dt):
        raise CodegenError(f"{what}: sample time {g.dt:.6g} s, expected {dt:.6g} s")
    if not (
        np.all(np.isfinite(g.A))
        and np.all(np.isfinite(g.B))
        and np.all(np.isfinite(g.C))
        and np.all(np.isfinite(g.D))
    ):
        raise CodegenError(f"{what}: non-finite entries")


def validate(s: MultiSpec) -> None:
    """Every consistency check, each a CodegenError naming the part."""
    check_name(s.name, "model name")
    n = len(s.channels)
    if n < 1:
        raise CodegenError("at least one actuator channel is needed")
    for c in s.channels:
        check_name(c, "channel name")
    if len(set(s.channels)) != n:
        raise CodegenError(f"channel names must be unique (got {', '.join(s.channels)})")
    if not (isinstance(s.m, int) and 1 <= s.m <= 16):
        raise CodegenError(
            f"m (command updates per PES sample) must be an integer in 1..16 (got {s.m})"
        )
    if not (np.isfinite(s.ts) and s.ts > 0):
        raise CodegenError(f"ts must be a positive finite period (got {s.ts})")
    if not (np.isfinite(s.e_full_scale) and s.e_full_scale > 0):
        raise CodegenError(
            f"the error full scale must be positive and finite (got {s.e_full_scale})"
        )
    for what, seq in (("outer controllers", s.outer), ("multirate filters", s.filters)):
        if len(seq) != n:
            raise CodegenError(
                f"{len(seq)} {what} for {n} channels ({', '.join(s.channels)}): one each"
            )
    for c, g, f in zip(s.channels, s.outer, s.filters):
        _siso_at(g, s.ts, f"outer controller {c}")
        if f is not None:
            _siso_at(f, s.ts / s.m, f"multirate filter {c}")
    if s.do is not None and s.do_res is not None:
        raise CodegenError("give the DO in one form only (from e, or in residual form)")
    if s.do_res is not None:
        d = s.do_res
        if d.shape != (n, n + 1) or not _same(d.dt, s.ts):
            raise CodegenError(
                f"a DO in residual form maps [e, v (n)] to n injections at ts "
                f"(got {d.shape[1]} inputs, {d.shape[0]} outputs, dt {d.dt:.6g} s)"
            )
    if s.do is not None:
        d = s.do
        if d.shape != (n, 1):
            raise CodegenError(
                f"the DO must map e to the {n} command channels (1 input, {n} outputs; "
                f"got {d.shape[1]} inputs, {d.shape[0]} outputs)"
            )
        if not (_same(d.dt, s.ts) or _same(d.dt, s.ts / s.m)):
            raise CodegenError(
                f"the DO's sample time {d.dt:.6g} s is neither ts = {s.ts:.6g} s nor "
                f"ts/m = {s.ts / s.m:.6g} s"
            )


def do_from_e(do: StateSpace, outer: list[StateSpace]) -> StateSpace:
    """The SIMO DO from e of a DO with inputs ``[e, v_1 .. v_n]`` (v = outer(e) + injection).

    With ``inj = Cq xq + Dqe e + Dqv v``, ``xq+ = Aq xq + Bqe e + Bqv v`` and ``v = Cc xc + Dc e +
    inj`` (xc the outer controllers' states), eliminating v gives an LTI system from e to inj
    with the states ``[xq, xc]`` (a copy of the outer controllers: minimal realizations per
    channel drop what the channel does not see). Exact; requires ``I - Dqv`` invertible.
    """
    n = len(outer)
    if do.shape != (n, n + 1):
        raise CodegenError(
            f"a DO with command inputs needs {n + 1} inputs [e, v (n)] and {n} outputs "
            f"(got {do.shape[1]} inputs, {do.shape[0]} outputs)"
        )
    Aq, Bqe, Bqv = do.A, do.B[:, :1], do.B[:, 1:]
    Cq, Dqe, Dqv = do.C, do.D[:, :1], do.D[:, 1:]
    nc = [g.n for g in outer]
    Ac = _blkdiag([g.A for g in outer])
    Bc = np.vstack([g.B for g in outer]) if sum(nc) else np.zeros((0, 1))
    Cc = _blkdiag([g.C for g in outer], rows=n, cols=sum(nc))
    Dc = np.vstack([g.D for g in outer])
    Mi = np.eye(n) - Dqv
    if np.linalg.cond(Mi) > 1e12:
        raise CodegenError(
            "the DO's feedthrough from the commands makes the loop algebraic (I - Dv singular)"
        )
    M = np.linalg.inv(Mi)
    # inj = M (Cq xq + Dqv Cc xc + (Dqe + Dqv Dc) e)
    Kq, Kc, Ke = M @ Cq, M @ Dqv @ Cc, M @ (Dqe + Dqv @ Dc)
    A = np.block([[Aq + Bqv @ Kq, Bqv @ (Cc + Kc)], [np.zeros((Ac.shape[0], Aq.shape[0])), Ac]])
    B = np.vstack([Bqe + Bqv @ (Dc + Ke), Bc])
    C = np.hstack([Kq, Kc])
    return StateSpace(A, B, C, Ke, do.dt)


def _blkdiag(ms, rows=None, cols=None) -> np.ndarray:
    ms = [np.atleast_2d(np.asarray(x, float)) for x in ms]
    r = sum(x.shape[0] for x in ms) if rows is None else rows
    c = sum(x.shape[1] for x in ms) if cols is None else cols
    out = np.zeros((r, c))
    i = j = 0
    for x in ms:
        if x.size:
            out[i : i + x.shape[0], j : j + x.shape[1]] = x
        i += x.shape[0] if rows is None else 1
        j += x.shape[1]
    return out


def do_channel(do: StateSpace, j: int) -> StateSpace:
    """Channel j of a SIMO DO as a SISO system (not yet minimal)."""
    return StateSpace(do.A, do.B, do.C[j : j + 1], do.D[j : j + 1], do.dt)


def _as_do(do, outer, n: int, form: str) -> dict:
    """``{"do": SIMO from e or None, "do_res": residual form or None}``."""
    if do is None:
        return {"do": None, "do_res": None}
    if not isinstance(do, StateSpace):
        raise CodegenError("the DO must be a discrete StateSpace")
    if form not in ("residual", "e"):
        raise CodegenError(f"unknown DO form {form!r}; valid: residual, e")
    if do.shape == (n, 1):
        return {"do": do, "do_res": None}
    if do.shape != (n, n + 1):
        raise CodegenError(
            f"the DO must map e (1 input) or [e, v (n)] ({n + 1} inputs) to the {n} "
            f"command channels; got {do.shape[1]} inputs, {do.shape[0]} outputs"
        )
    if form == "residual":
        return {"do": None, "do_res": do}
    return {"do": do_from_e(do, outer), "do_res": None}


def spec_from_problem(
    problem,
    do=None,
    name: str = "multi",
    e_full_scale: float | None = None,
    do_form: str = "residual",
) -> MultiSpec:
    """A :class:`MultiSpec` from a ``dobgen.multi`` Problem (its outer controllers, filters,
    periods and actuator names) and a DO (SIMO from e, or with inputs ``[e, v (n)]``: run in
    that residual form, or with ``do_form="e"`` converted by :func:`do_from_e`).
    ``e_full_scale`` defaults to one track pitch (the error input is clamped there)."""
    outer = list(problem.controllers)
    efs = float(problem.track_pitch) if e_full_scale is None else float(e_full_scale)
    return MultiSpec(
        name,
        float(problem.ts),
        int(problem.m),
        tuple(problem.names),
        tuple(outer),
        tuple(problem.filters),
        e_full_scale=efs,
        **_as_do(do, outer, problem.n, do_form),
    )


def spec_from_dict(
    d: dict,
    do=None,
    name: str | None = None,
    e_full_scale: float | None = None,
    do_form: str = "residual",
) -> MultiSpec:
    """A :class:`MultiSpec` from a dict: ``ts``, ``m``, ``channels`` (names), ``outer`` and
    ``filters`` (lists of StateSpace or ``to_dict()`` dicts; a filter may be None), optional
    ``do`` (same forms as :func:`spec_from_problem`), ``e_full_scale`` and ``name``."""
    if not isinstance(d, dict):
        raise CodegenError("the controller description must be a dict or a dobgen.multi Problem")
    missing = [k for k in ("ts", "m", "channels", "outer", "filters") if k not in d]
    if missing:
        raise CodegenError(f"the controller description lacks {', '.join(missing)}")

    def ss(x, what):
        if x is None or isinstance(x, StateSpace):
            return x
        try:
            g = StateSpace.from_dict(x)
        except (KeyError, ValueError, TypeError) as e:
            raise CodegenError(f"{what}: not a state space ({e})") from None
        big = max((float(np.max(np.abs(a))) for a in (g.A, g.B, g.C, g.D) if a.size), default=0)
        if big > MAX_ENTRY:  # a NaN compares False: the non-finite check below names it
            raise CodegenError(f"{what}: an entry exceeds {MAX_ENTRY:g}")
        return g

    chans = tuple(d["channels"])
    outer = [ss(g, f"outer controller {c}") for c, g in zip(chans, d["outer"])]
    filt = [ss(g, f"multirate filter {c}") for c, g in zip(chans, d["filters"])]
    dd = do if do is not None else ss(d.get("do"), "DO")
    efs = e_full_scale if e_full_scale is not None else d.get("e_full_scale", 1.0)
    try:
        m_given = float(d["m"])
        ts = float(d["ts"])
    except (TypeError, ValueError):
        raise CodegenError(f"ts and m must be numbers (got {d['ts']!r}, {d['m']!r})") from None
    if not (m_given.is_integer() and m_given >= 1):
        raise CodegenError(
            f"m (command updates per PES sample) must be a positive integer, got {d['m']!r}"
        )
    m = int(m_given)
    return MultiSpec(
        name or d.get("name", "multi"),
        ts,
        m,
        chans,
        tuple(outer),
        tuple(filt),
        e_full_scale=float(efs),
        **_as_do(dd, outer, len(chans), do_form),
    )
