"""Verification of a design on a plant population (issue 13, item 2).

Every member's ZOH plant is closed with the design's discrete outer loop, with and
without the design's discrete DO, with the computation delay: the loop that runs.  For
each: stability (spectral radius), Ms, GM, PM, PES variance (exact, plant-input noise as in
``Design.sampled``), and the disturbance-set figures (:mod:`dobgen.loop.disturbances`: exact
stationary variances, runout by the DFT, PES 3-sigma / RPE / NRPE by simulation).  The
summary gives the worst case, the distribution (mean and percentiles over the stable
members) and the fraction stable, and the envelope of |S| over the population.

Everything reported here is evaluated on the listed members only: a population is a
sample of the uncertainty, not a guarantee between its members.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dobgen.loop.disturbances import DisturbanceSet, Figures, disturbance_set, figures
from dobgen.errors import SpecError
from dobgen.lti import StateSpace, siso
from dobgen.loop.outer import loop_gain
from dobgen.plant.population import Member, members
from dobgen.loop.sampled import SampledMetrics, running_controller, sampled_metrics
from dobgen.spec.parse import Spec

ENVELOPE_POINTS = 400
UNCERTAINTY_POINTS = 4000
PERCENTILES = (50, 90, 95)


def _progress_bar(label: str, total: int):
    try:
        from dobgen.app import progress
        return progress.bar(label, total)
    except ImportError:  # pragma: no cover - the progress module is optional
        import contextlib
        return contextlib.nullcontext(lambda n=1: None)


@dataclass(frozen=True)
class MemberResult:
    """One member's figures in the loop that runs, without and with the DO."""
    name: str
    params: tuple[tuple[str, float], ...]
    without: SampledMetrics
    with_do: SampledMetrics
    fig_without: Figures
    fig_with: Figures

    @property
    def pes_change_pct(self) -> float:
        if not (self.with_do.stable and self.without.stable):
            return float("inf")
        return 100.0 * (self.with_do.pes_var / self.without.pes_var - 1.0)

    @property
    def ms_increase_db(self) -> float:
        return self.with_do.ms_db - self.without.ms_db

    def as_dict(self) -> dict:
        return {"name": self.name, "params": dict(self.params), "without": self.without.as_dict(),
                "with": self.with_do.as_dict(), "figures_without": self.fig_without.as_dict(),
                "figures_with": self.fig_with.as_dict(), "pes_change_pct": self.pes_change_pct,
                "ms_increase_db": self.ms_increase_db}


@dataclass(frozen=True, eq=False)
class Envelope:
    """The envelope (max and min over the members) of |S| in dB, without and with the DO."""
    freq_hz: np.ndarray
    s_max_without: np.ndarray     # dB
    s_max_with: np.ndarray
    s_min_without: np.ndarray
    s_min_with: np.ndarray
    s_nominal_without: np.ndarray
    s_nominal_with: np.ndarray


@dataclass(frozen=True, eq=False)
class PopulationReport:
    """Every member's result, the |S| envelope and the uncertainty check; ``summary()`` for the figures."""
    results: tuple[MemberResult, ...]
    channels: tuple[str, ...]
    has_runout: bool
    sectors_per_rev: int
    revolutions: int
    envelope: Envelope
    uncertainty: dict | None = None     # multiplicative uncertainty fitted from the members

    def summary(self) -> dict:
        return summarize(self.results)

    def as_dict(self) -> dict:
        return {"members": len(self.results), "channels": list(self.channels), "uncertainty": self.uncertainty,
                "sectors_per_rev": self.sectors_per_rev, "revolutions": self.revolutions,
                "summary": self.summary(), "results": [r.as_dict() for r in self.results]}


def _dist(values) -> dict:
    v = np.array([x for x in values if np.isfinite(x)], float)
    if not v.size:
        return {"n": 0}
    out = {"n": int(v.size), "mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p))
    return out


def summarize(results) -> dict:
    """Worst case, distribution and fraction stable, with and without the DO."""
    n = len(results)
    out = {"members": n}
    for side, get, fig in (("without", lambda r: r.without, lambda r: r.fig_without),
                           ("with", lambda r: r.with_do, lambda r: r.fig_with)):
        st = [r for r in results if get(r).stable]
        out[side] = {
            "stable": len(st), "fraction_stable": len(st) / n if n else float("nan"),
            "unstable_members": [r.name for r in results if not get(r).stable],
            "ms_db": _dist(get(r).ms_db for r in st),
            "gm_db": _dist(get(r).gm_db for r in st),
            "pm_deg": _dist(get(r).pm_deg for r in st),
            "pes_var": _dist(get(r).pes_var for r in st),
            "pes_3sigma_exact": _dist(fig(r).pes_3sigma_exact for r in st),
            "pes_3sigma_sim": _dist(fig(r).pes_3sigma_sim for r in st),
            "rpe_pp_sim": _dist(fig(r).rpe_pp_sim for r in st),
            "rro_pp_exact": _dist(fig(r).rro_pp_exact for r in st),
            "nrpe_3sigma_sim": _dist(fig(r).nrpe_3sigma_sim for r in st),
            "nrpe_3sigma_exact": _dist(fig(r).nrpe_3sigma_exact for r in st),
            "disturbance_var": _dist(fig(r).pes_var_exact for r in st),
        }
        worst = max(st, key=lambda r: get(r).ms_db, default=None)
        out[side]["worst_ms_member"] = worst.name if worst else None
        wp = max(st, key=lambda r: get(r).pes_var, default=None)
        out[side]["worst_pes_member"] = wp.name if wp else None
    all_stable = out["with"]["stable"] == n
    w0, w1 = out["without"], out["with"]
    out["all_stable_with_do"] = all_stable
    out["worst_ms_increase_db"] = (w1["ms_db"]["max"] - w0["ms_db"]["max"]) if all_stable and n else float("inf")
    out["worst_pes_change_pct"] = (100 * (w1["pes_var"]["max"] / w0["pes_var"]["max"] - 1)
                                   if all_stable and n else float("inf"))
    out["worst_disturbance_var_change_pct"] = (
        100 * (w1["disturbance_var"]["max"] / w0["disturbance_var"]["max"] - 1) if all_stable and n else float("inf"))
    out["per_member_pes_change_pct"] = _dist(r.pes_change_pct for r in results)
    out["per_member_ms_increase_db"] = _dist(r.ms_increase_db for r in results
                                             if r.with_do.stable and r.without.stable)
    return out


def evaluate_member(m: Member, C_d: StateSpace, K_d: StateSpace, delay: int, dset: DisturbanceSet,
                    shaping: StateSpace | None = None, simulate: bool = True) -> MemberResult:
    """The loop that runs on one member, without and with the DO."""
    out = []
    for K in (None, K_d):
        sm = sampled_metrics(m.P_d, C_d, K, delay, shaping)
        fig = figures(m.P_d, running_controller(C_d, K, delay), dset, simulate_too=simulate and sm.stable)
        out += [sm, fig]
    return MemberResult(m.name, m.params, out[0], out[2], out[1], out[3])


def s_envelope(mem, C_d, K_d, delay, n: int = ENVELOPE_POINTS) -> Envelope:
    """The |S| envelope over the members ``mem`` on ``n`` log-spaced frequencies below Nyquist."""
    dt = C_d.dt
    f = np.geomspace(1.0, 0.5 / dt * (1 - 1e-6), n)
    w = 2 * np.pi * f
    rows0, rows1 = [], []
    for m in mem:
        for K, rows in ((None, rows0), (K_d, rows1)):
            L = loop_gain(m.P_d, running_controller(C_d, K, delay))
            rows.append(-20 * np.log10(np.abs(1 + siso(L, w))))
    a0, a1 = np.array(rows0), np.array(rows1)
    return Envelope(f, a0.max(0), a1.max(0), a0.min(0), a1.min(0), a0[0], a1[0])


def verify_population(mem, C_d: StateSpace, K_d: StateSpace, delay: int, spec: Spec,
                      shaping: StateSpace | None = None, simulate: bool = True) -> PopulationReport:
    """Evaluate the controllers on every member (the nominal one first)."""
    dset = disturbance_set(spec)
    res = []
    with _progress_bar("population", len(mem)) as advance:
        for m in mem:
            res.append(evaluate_member(m, C_d, K_d, delay, dset, shaping, simulate))
            advance()
    return PopulationReport(tuple(res), tuple(c.name for c in dset.channels), dset.runout is not None,
                            dset.sectors_per_rev, dset.revolutions, s_envelope(mem, C_d, K_d, delay),
                            uncertainty_check(mem, C_d, K_d, delay))


def _unstable_poles(P_d: StateSpace) -> int:
    return int(np.sum(np.abs(P_d.poles()) >= 1.0)) if P_d.n else 0


def uncertainty_check(mem, C_d: StateSpace, K_d: StateSpace, delay: int, n: int = UNCERTAINTY_POINTS) -> dict | None:
    """The multiplicative uncertainty |delta(w)| = max_i |P_i / P - 1| over the members (on a grid)
    and the robust-stability test max |delta T| < 1 on the nominal loop, with and without the DO.

    Passing it guarantees stability for every plant P (1 + Delta) with |Delta| <= |delta| at each
    grid frequency and the nominal plant's number of unstable poles: a set that contains the
    members (it is their envelope), checked on the grid only.  None for a single member.
    """
    if len(mem) < 2:
        return None
    nom = mem[0].P_d
    f = np.unique(np.concatenate([np.geomspace(1.0, 0.5 / nom.dt * (1 - 1e-6), n),
                                  np.linspace(1.0, 0.5 / nom.dt * (1 - 1e-6), n)]))
    w = 2 * np.pi * f
    Pn = siso(nom, w)
    delta = np.max([np.abs(siso(m.P_d, w) / Pn - 1) for m in mem[1:]], axis=0)
    same = all(_unstable_poles(m.P_d) == _unstable_poles(nom) for m in mem[1:])
    out = {"grid_points": int(len(w)), "max_delta": float(delta.max()),
           "max_delta_hz": float(f[int(np.argmax(delta))]), "same_unstable_poles": same}
    from dobgen.loop.analysis import disturbance_loop
    for side, K in (("without", None), ("with", K_d)):
        Cu = running_controller(C_d, K, delay)
        nominal_stable = disturbance_loop(nom, Cu).is_stable()
        L = siso(loop_gain(nom, Cu), w)
        dT = delta * np.abs(L / (1 + L))
        k = int(np.argmax(dT))
        out[side] = {"max_delta_T": float(dT[k]), "at_hz": float(f[k]),
                     "robustly_stable": bool(dT[k] < 1 and same and nominal_stable)}
    return out


def verify_design(d, spec: Spec | None = None, limit: int | None = None, simulate: bool = True) -> PopulationReport:
    """Verify a :class:`dobgen.design.Design` on the population of ``spec`` (default: its own).

    Parameters
    ----------
    d : dobgen.design.Design
    spec : dobgen.spec.parse.Spec, optional
        A spec with a ``[population]`` (default: the design's own spec; without one, the
        nominal member only).
    limit : int, optional
        Verify only the first ``limit`` members.
    simulate : bool
        Also run the time-domain simulations of the disturbance set.

    Returns
    -------
    PopulationReport
    """
    from dobgen.pipeline.design import Design
    if not isinstance(d, Design):
        raise TypeError(f"verify_population: expected a Design (dobgen.design), got {type(d).__name__}")
    spec = spec or d.spec
    s = d.sampled
    return verify_population(members(spec, limit), s.C_d, s.K_d, s.delay, spec, s.shaping, simulate)


# ---------------------------------------------------------------------------
# inputs: a design.json with the spec it was made from, or a population file


def with_population_file(spec: Spec, path: str | Path) -> Spec:
    """``spec`` with the ``[population]`` / ``[disturbance_set]`` tables of the TOML file ``path``."""
    import tomllib

    from dobgen.spec.parse import _resolve_population_frd, parse_population_tables
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise SpecError("<population file>", f"cannot read {path}: {e.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError("<population file>", f"{path} is not valid TOML: {e}") from None
    # measured variants (frd = "drive17.csv") are found next to the population file, like a spec's
    from dobgen.plant.population import check_variations
    out = _resolve_population_frd(parse_population_tables(data, spec), Path(path).resolve().parent)
    check_variations(out)
    return out


def controllers_from_json(data: dict, spec: Spec) -> tuple[StateSpace, StateSpace, int, StateSpace | None]:
    """C_d, C_DO_d, delay and the disturbance shaping of a design.json, after checking that
    ``spec`` describes the plant the design was made for (same sample rate and nominal P)."""
    from dobgen.pipeline.design import disturbance_shaping
    from dobgen.plant.build import build_plant
    from dobgen.pipeline.design_json import system
    if abs(float(data["sample_rate_hz"]) - spec.sample_rate_hz) > 1e-9 * spec.sample_rate_hz:
        raise SpecError("sample_rate_hz", f"the spec's sample rate {spec.sample_rate_hz:g} Hz is not the design's "
                        f"{data['sample_rate_hz']:g} Hz")
    from dobgen.errors import CodegenError
    if "P" not in data["systems"]:
        raise CodegenError("design.json: systems.P (the continuous plant the design was made for) is missing")
    if "delay_samples" not in data:  # never guessed: the loop's figures depend on it
        raise CodegenError("design.json: delay_samples (the computation delay of the loop that runs) is missing")
    P_json = system(data, "P")
    P_spec = build_plant(spec).P
    w = 2 * np.pi * np.geomspace(1.0, spec.sample_rate_hz, 200)
    a, b = siso(P_json, w), siso(P_spec, w)
    err = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)))
    if err > 1e-6:
        raise SpecError("plant", f"the spec's plant is not the plant of this design.json (frequency responses "
                        f"differ by up to {100 * err:.3g} %): give the spec the design was made from")
    return system(data, "C_d"), system(data, "C_DO_d"), int(data["delay_samples"]), disturbance_shaping(spec)


def verify_json(path: str | Path, spec: Spec, limit: int | None = None, simulate: bool = True) -> PopulationReport:
    """Verify the controllers of a design.json on the population of ``spec`` (the spec it was designed from)."""
    from dobgen.pipeline.design_json import load_design_json
    data = load_design_json(path)
    C_d, K_d, delay, sh = controllers_from_json(data, spec)
    return verify_population(members(spec, limit), C_d, K_d, delay, spec, sh, simulate)


def with_samples(spec: Spec, samples: int | None) -> Spec:
    """Override the population's number of random samples (adds an empty population if none)."""
    if samples is None:
        return spec
    from dobgen.spec.parse import PopulationSpec
    pop = spec.population or PopulationSpec()
    if samples and not (pop.loop_gain != (0.0, 0.0) or pop.sections):
        raise SpecError("population", "--samples needs ranges to sample: the spec's [population] has none")
    return replace(spec, population=replace(pop, samples=int(samples)))


# ---------------------------------------------------------------------------
# text


def _g(x, fmt="{:.3g}"):
    return fmt.format(x) if isinstance(x, (int, float)) and np.isfinite(x) else "-"


def render(rep: PopulationReport) -> str:
    """The population section of report.md (and the text ``dobgen verify`` prints)."""
    s = rep.summary()
    n = s["members"]
    w0, w1 = s["without"], s["with"]
    chans = ", ".join(rep.channels) + (", repeatable runout" if rep.has_runout else "")
    out = ["## Population verification (the loop that runs on every member)", "",
           f"{n} plants (nominal first); the discrete outer loop and DO are the nominal design's, the plant of "
           f"each member is its ZOH model; disturbances: {chans}. Figures are evaluated on these members only "
           "(sampled, not guaranteed between them).", "",
           f"Stable: **{w1['stable']} / {n}** with the DO, {w0['stable']} / {n} with the outer loop alone."]
    if w1["unstable_members"]:
        out.append(f"Unstable with the DO: {', '.join(w1['unstable_members'])}.")
    out += ["", "| figure (over stable members) | | without DO | with DO |", "|---|---|---:|---:|"]
    rows = (("ms_db", "M_S (dB)", "{:.2f}"), ("gm_db", "GM (dB)", "{:.2f}"), ("pm_deg", "PM (deg)", "{:.1f}"),
            ("pes_var", "PES variance (plant-input noise)", "{:.4e}"),
            ("pes_3sigma_exact", "PES 3-sigma, exact", "{:.4e}"),
            ("pes_3sigma_sim", "PES 3-sigma, simulated", "{:.4e}"))
    if rep.sectors_per_rev:
        rows += (("nrpe_3sigma_exact", f"NRPE 3-sigma, exact (expected over {rep.revolutions} rev)", "{:.4e}"),
                 ("nrpe_3sigma_sim", f"NRPE 3-sigma, simulated ({rep.revolutions} rev)", "{:.4e}"),
                 ("rpe_pp_sim", "RPE peak-to-peak, simulated", "{:.4e}"))
    if rep.has_runout:
        rows += (("rro_pp_exact", "RRO error peak-to-peak, exact", "{:.4e}"),)
    worse_is_low = {"gm_db", "pm_deg"}
    for key, label, fmt in rows:
        a, b = w0[key], w1[key]
        wk = "min" if key in worse_is_low else "max"
        out.append(f"| {label} | worst | {_g(a.get(wk), fmt)} | {_g(b.get(wk), fmt)} |")
        out.append(f"| | mean | {_g(a.get('mean'), fmt)} | {_g(b.get('mean'), fmt)} |")
        out.append(f"| | p50 / p95 | {_g(a.get('p50'), fmt)} / {_g(a.get('p95'), fmt)} | "
                   f"{_g(b.get('p50'), fmt)} / {_g(b.get('p95'), fmt)} |")
    u = rep.uncertainty
    if u is not None:
        verdict = {True: "holds", False: "does not hold"}
        out += ["", f"Multiplicative uncertainty fitted from the members, |delta(w)| = max_i |P_i / P - 1| "
                f"(largest {u['max_delta']:.3g} at {u['max_delta_hz']:.0f} Hz), robust-stability test "
                f"max |delta T| < 1 on a {u['grid_points']}-point grid: with the DO "
                f"{u['with']['max_delta_T']:.3f} at {u['with']['at_hz']:.0f} Hz "
                f"({verdict[u['with']['robustly_stable']]}), outer loop alone {u['without']['max_delta_T']:.3f} "
                f"({verdict[u['without']['robustly_stable']]}). Where it holds, stability is guaranteed for every "
                "plant inside that envelope (not only the members), on the grid"
                + ("" if u["same_unstable_poles"] else "; not applicable: the members differ in unstable poles")
                + "."]
    out += ["", f"Worst-case Ms with the DO minus worst-case Ms without: **{_g(s['worst_ms_increase_db'], '{:+.2f}')} dB**"
            f" (worst members: {w1['worst_ms_member']} with, {w0['worst_ms_member']} without). "
            f"Worst-case PES variance change: **{_g(s['worst_pes_change_pct'], '{:+.1f}')} %**; per member: "
            f"mean {_g(s['per_member_pes_change_pct'].get('mean'), '{:+.1f}')} %, worst "
            f"{_g(s['per_member_pes_change_pct'].get('max'), '{:+.1f}')} %.", "",
            "| member | stable w/o / with | Ms w/o | Ms with | PES change % | parameters |",
            "|---|---|---:|---:|---:|---|"]
    for r in rep.results:
        out.append(f"| {r.name} | {r.without.stable} / {r.with_do.stable} | {_g(r.without.ms_db, '{:.2f}')} | "
                   f"{_g(r.with_do.ms_db, '{:.2f}')} | {_g(r.pes_change_pct, '{:+.1f}')} | "
                   f"{', '.join(f'{k} {v:.4g}' for k, v in r.params) or '-'} |")
    out += ["", "Plots (with --out): population_members.png (Ms and PES per member), population_sensitivity.png "
            "(envelope of |S| with and without the DO)."]
    return "\n".join(out) + "\n"


def figure(rows: int = 1, cols: int = 1, **kw):
    """A matplotlib Figure and its axes (no pyplot, no backend switch), or None without matplotlib."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return None
    fig = Figure(figsize=kw.pop("figsize", (9, 5)))
    return fig, fig.subplots(rows, cols, **kw)


PNG_META = {"Software": None}     # byte-identical PNGs


def make_plots(rep: PopulationReport, outdir: Path) -> list[Path]:
    """Ms and PES per member, and the |S| envelope (PNG); nothing without matplotlib."""
    if figure() is None:
        return []
    outdir = Path(outdir)
    res = rep.results
    x = np.arange(len(res))
    files = []
    fig, ax = figure(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(x, [r.without.ms_db for r in res], "o", label="outer loop alone")
    ax[0].plot(x, [r.with_do.ms_db if r.with_do.stable else np.nan for r in res], "s", label="with DO")
    ax[0].set_ylabel("Ms (dB)")
    ax[0].legend()
    ax[1].plot(x, [r.without.pes_var for r in res], "o", label="outer loop alone")
    ax[1].plot(x, [r.with_do.pes_var if r.with_do.stable else np.nan for r in res], "s", label="with DO")
    ax[1].set_ylabel("PES variance")
    ax[1].set_xlabel("member (0 = nominal)")
    unst = [i for i, r in enumerate(res) if not r.with_do.stable]
    for i in unst:
        ax[0].axvline(i, color="r", alpha=0.3)
    fig.tight_layout()
    files.append(outdir / "population_members.png")
    fig.savefig(files[-1], dpi=90, metadata=PNG_META)
    e = rep.envelope
    fig, ax = figure(figsize=(9, 4.5))
    ax.fill_between(e.freq_hz, e.s_min_without, e.s_max_without, alpha=0.3, label="outer loop alone")
    ax.fill_between(e.freq_hz, e.s_min_with, e.s_max_with, alpha=0.3, label="with DO")
    ax.semilogx(e.freq_hz, e.s_nominal_with, "k", lw=0.8, label="nominal, with DO")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|S| (dB)")
    ax.set_title("envelope of |S| over the population")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    files.append(outdir / "population_sensitivity.png")
    fig.savefig(files[-1], dpi=90, metadata=PNG_META)
    return files



# ---------------------------------------------------------------------------
# the command


def is_design_json(path: str | Path) -> bool:
    """Whether ``path`` names a JSON file (a design.json) rather than a TOML spec."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        return True
    try:
        with open(p, "rb") as f:
            return f.read(64).lstrip().startswith(b"{")
    except OSError:
        return False


def run_verify(target: str, spec_path: str | None = None, population: str | None = None,
               samples: int | None = None, limit: int | None = None, simulate: bool = True) -> PopulationReport:
    """``dobgen verify``: TARGET is a spec (designed here) or a design.json (with ``spec_path``,
    the spec it was made from, for the plant sections and the population)."""
    from dobgen.spec.parse import load_spec
    if is_design_json(target):
        if spec_path is None:
            raise SpecError("--spec", "a design.json holds the plant matrices but not the plant's sections: "
                            "give --spec SPEC.toml, the spec it was designed from (with its [population])")
        sp = load_spec(spec_path)
    else:
        if spec_path is not None:
            raise SpecError("--spec", "--spec is for a design.json target; TARGET is already a spec")
        sp = load_spec(target)
    if population is not None:
        sp = with_population_file(sp, population)
    sp = with_samples(sp, samples)
    if sp.population is None:
        raise SpecError("population", "the spec has no [population] table: add one, or give --population FILE")
    if is_design_json(target):
        return verify_json(target, sp, limit, simulate)
    from dobgen.pipeline.design import design
    d = design(sp, population_check=False)    # robust search if population.design = "robust"
    return verify_design(d, sp, limit, simulate)


def write_outputs(rep: PopulationReport, outdir: Path) -> None:
    """Write population.json, population.md and the plots into ``outdir`` (a staging directory)."""
    import json

    from dobgen.pipeline.design_json import _clean
    outdir = Path(outdir)
    (outdir / "population.json").write_text(json.dumps(_clean(rep.as_dict()), indent=1, sort_keys=True) + "\n")
    (outdir / "population.md").write_text(render(rep))
    make_plots(rep, outdir)


def headline(rep: PopulationReport) -> str:
    """The one-line summary the CLI prints on stderr."""
    s = rep.summary()
    n = s["members"]
    head = (f"dobgen: population of {n}: stable with the DO {s['with']['stable']}/{n} (outer loop alone "
            f"{s['without']['stable']}/{n})")
    if not s["all_stable_with_do"] or s["without"]["stable"] != n:
        # no worst case over the population: Ms of an unstable loop is unbounded (the report's tables
        # give the figures over the stable members, labelled as such)
        bad = s["with"]["unstable_members"]
        return head + (f"; unstable with the DO: {', '.join(bad[:5])}{' ...' if len(bad) > 5 else ''}" if bad else
                       "") + "; no worst-case figures (an unstable member's Ms is unbounded)"
    return (head + f"; worst-case Ms {_g(s['with']['ms_db'].get('max'), '{:.2f}')} dB vs "
            f"{_g(s['without']['ms_db'].get('max'), '{:.2f}')} dB alone ({_g(s['worst_ms_increase_db'], '{:+.2f}')} dB); "
            f"worst-case PES variance {_g(s['worst_pes_change_pct'], '{:+.1f}')} %")
