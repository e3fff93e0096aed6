"""Validation cases "flow" and "layering": the liquid at the recommended settings.

The recommended settings for a flowing 3D liquid (:data:`RECOMMENDED`;
docs/kernels.md says how they were chosen) are checked twice:

- **flow**: the strain test of :mod:`validation.strain` run long after the
  stretch (2.6 Maxwell times eta / G_0), with and without particle shifting.
  A liquid's stress difference decays on the viscous time scale: the fit
  G(t) = G_r exp(-t / tau) + G_inf over the whole window gives tau and the
  residual modulus G_inf, and the 1/e time of the running mean is read off
  as in the strain case.  Checks (the recommended run): G_late below 470 at
  3D T = 0.7 (ten times below the issue's Lucy solid), the 1/e time within a
  factor 3 of eta / G_0, G_inf below the larger of 2 fit errors and 5% of G_0.
- **layering**: 3D planar slabs at the recommended settings, glass starts,
  started away from the answer on both sides (liquid 5% below and above
  the binodal with the vapour at half and at twice its binodal density),
  slab 3 H thick.  Checks: the core's mass density within 1% of the binodal
  (:func:`vdwsph.thermo.binodal`); no layering: the standard deviation of
  the time-averaged mass-density profile across the core (bins of 0.2,
  the slab re-centred in every frame, not folded), and the layer peak
  max S(k) of the core particles along the normal (:func:`layer_peak`),
  each within twice its noise.  The noise is the same measure on unlayered
  disordered arrangements of the same N: the slab's own glass start (no
  steps) for :data:`REFERENCE_SEEDS` seeds (:func:`glass_reference`).  The
  time-block error of the core bins is reported too ("time noise"): the
  particles carry no thermal motion, the arrangement hardly changes over
  the sampling, and that error is far below the static scatter of any
  disordered arrangement, layered or not, so it cannot serve as the noise.
  The full level runs the Lucy lattice start of the older settings as the
  control.  The vapour at fixed h is not resolved (its own issue):
  reported, not checked.

Scaled units (pressure 4438 Pa, time 1 ns, density 562 kg/m^3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from validation.record import CaseResult, Context, Table, saved_figure
from validation.slabs import (
    SlabFrames,
    SlabSetup,
    bulk_densities,
    make_simulation,
    run_frames,
    slab_centre,
)
from validation.strain import StrainRun, StrainSetup, run_strain
from vdwsph import thermo, water
from vdwsph.blocks import block_means

__all__ = ["RECOMMENDED", "flow", "layering", "layering_wide", "maxwell_fit", "core_profile",
           "Layering", "slab_runs", "wide_runs"]

RECOMMENDED = {"kernel": "wendland_c4", "h": 2.2, "H": 3.0, "glass": True, "hard": 0.6,
               "shifting": (0.2, 4)}
"""The recommended settings of a flowing 3D liquid (mass 0.4): numerics.kernel, h, H,
particles.glass, numerics.hard_collision, and particle shifting (strength, every: the
updater of :mod:`vdwsph.shifting`)."""

G_LATE_BOUND = 470.0
"""Issue 20: ten times below the 4400-4700 of the Lucy lattice start at h = 1.5, H = 3."""
TIME_FACTOR = 3.0
"""The 1/e time within this factor of eta / G_0 counts as the viscous time scale."""
LIQUID_TOLERANCE = 0.01
LAYERING_FACTOR = 2.0
BLOCKS = 5
BIN = 0.2
REFERENCE_SEEDS = 3
WIDE_RATIO = 2.0
"""H / h of the "layering_wide" slabs."""
LIGHT_MASS, LIGHT_HARD = 0.15, 0.35
"""Particle mass and hard-collision distance of the recommended settings' lighter
particles (2.7 times as many in a volume; the liquid's spacing (0.15 / 1.13)^(1/3) = 0.51
is below the recommended 0.6): the interface case's checked T = 0.9 slab, a flow row."""


# ------------------------------------------------------------------ flow: the long strain test


def flow_setups(level: str) -> list[StrainSetup]:
    """The strain runs of a level: the recommended settings and the alternatives measured."""
    r = RECOMMENDED
    if level == "test":
        return [StrainSetup("2D wendland_c4 test", dim=2, side=14, mass=0.832, h=2.6, H=4.0,
                            kernel="wendland_c4", glass=True, equilibrate=40, steps=160,
                            every=20, threads=1)]
    steps = {"quick": 1500, "full": 3000}[level]
    base = StrainSetup("3D recommended (wendland_c4 h = 2.2, H = 3, glass, shifting "
                       f"{r['shifting'][0]:g} every {r['shifting'][1]})", kernel=r["kernel"],
                       h=r["h"], H=r["H"], glass=r["glass"], hard=r["hard"],
                       shifting=r["shifting"], equilibrate=1000, steps=steps, every=25,
                       dt=2e-4)
    rows = [base, replace(base, label="3D wendland_c4 h = 2.2, H = 3, glass, no shifting",
                          shifting=None, equilibrate=2000, steps=2 * steps, every=40,
                          dt=1e-4),
            replace(base, label=f"3D recommended with particles of mass {LIGHT_MASS:g} "
                                f"(hard {LIGHT_HARD:g}, as the interface case's T = 0.9 slab)",
                    mass=LIGHT_MASS, hard=LIGHT_HARD, side=17)]
    return rows


def _maxwell(t, g_r, tau, g_inf):
    return g_r * np.exp(-t / tau) + g_inf


@dataclass(frozen=True)
class MaxwellFit:
    """G(t) = g_r exp(-t / tau) + g_inf by least squares, with the fit's standard errors."""

    g_r: float
    tau: float
    g_inf: float
    tau_err: float
    g_inf_err: float


def maxwell_fit(t: np.ndarray, g: np.ndarray, tau0: float) -> MaxwellFit:
    """Fit :func:`_maxwell` to the series; ``tau0`` the starting guess (NaN on failure)."""
    try:
        p, cov = curve_fit(_maxwell, t, g, p0=(g[0], tau0, 0.0), maxfev=20000,
                           bounds=([-np.inf, 1e-4, -np.inf], [np.inf, 10.0, np.inf]))
        err = np.sqrt(np.diag(cov))
    except (RuntimeError, ValueError):
        nan = float("nan")
        return MaxwellFit(nan, nan, nan, nan, nan)
    return MaxwellFit(float(p[0]), float(p[1]), float(p[2]), float(err[1]), float(err[2]))


def _flow_figure(out: Path, runs: list[StrainRun], fits: list[MaxwellFit]) -> str:
    name = "flow_relaxation.png"
    with saved_figure(out / name, 1, 1, figsize=(8.0, 5.5)) as (_, ax):
        for k, (run, fit) in enumerate(zip(runs, fits, strict=True)):
            c = f"C{k}"
            tm = run.eta / run.G0
            ax.plot(run.t / tm, run.G, color=c, lw=1.0, label=run.setup.label)
            ax.plot(run.t / tm, run.G0 * np.exp(-run.t / tm), color=c, lw=0.7, ls=":")
            if math.isfinite(fit.tau):
                ax.plot(run.t / tm, _maxwell(run.t, fit.g_r, fit.tau, fit.g_inf), color=c,
                        lw=0.8, ls="--")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.axhline(G_LATE_BOUND, color="0.3", lw=0.6, ls="-.", label="issue 20 bound 470")
        ax.set_xlabel("time since the 2% stretch / (eta / G_0)")
        ax.set_ylabel("apparent shear modulus G = -dN / (4 eps) (scaled pressure)")
        ax.set_title("3D liquid at the recommended settings: dotted Maxwell liquid "
                     "G_0 exp(-t G_0 / eta), dashed fit", fontsize=9)
        ax.legend(fontsize=7)
    return name


def flow(ctx: Context) -> CaseResult:
    """The long strain test at the recommended settings (module docstring)."""
    result = CaseResult("flow", "The liquid flows: stress relaxation after a 2% stretch at "
                                "the recommended settings")
    runs, fits = [], []
    for setup in flow_setups(ctx.level):
        ctx.log(f"flow: {setup.label}")
        run = run_strain(setup, log=ctx.log)
        runs.append(run)
        fits.append(maxwell_fit(run.t, run.G, run.eta / max(run.G0, 1e-300)))
    summarise_flow(ctx, result, runs, fits)
    return result


def summarise_flow(ctx: Context, result: CaseResult, runs: list[StrainRun],
                   fits: list[MaxwellFit]) -> None:
    """Table, checks and figure of the flow runs (the first is the recommended 3D T = 0.7)."""
    table = result.table(
        "Stress relaxation after a 2% stretch, run for several eta / G_0",
        ["case", "dim", "T", "kernel", "h", "H", "mass", "particles", "equilibration steps",
         "steps after",
         "window / (eta / G_0)", "neighbours within h", "G_0", "G_late", "G_late error",
         "1/e time (ns)", "fit tau (ns)", "fit tau error", "fit G_inf", "fit G_inf error",
         "eta / G_0 (ns)", "1/e time / (eta / G_0)", "bounces"])
    for run, fit in zip(runs, fits, strict=True):
        s = run.setup
        g_late, err = run.late()
        tm = run.eta / run.G0 if run.G0 > 0 else float("nan")
        table.add(s.label, s.dim, s.T, s.kernel, s.h, s.H, s.mass, s.side**s.dim,
                  s.equilibrate, s.steps,
                  float(run.t[-1]) / tm, run.neighbours, run.G0, g_late, err,
                  run.relaxation_time(), fit.tau, fit.tau_err, fit.g_inf, fit.g_inf_err, tm,
                  run.relaxation_time() / tm, run.collisions)
    series = result.table("G(t) = -dN / (4 eps) of each run (time since the stretch, ns)",
                          ["case", "t", "G"])
    for run in runs:
        for t, g in zip(run.t, run.G, strict=True):
            series.add(run.setup.label, float(t), float(g))
    result.parameters = {"level": ctx.level, "recommended": RECOMMENDED,
                         "strain": runs[0].setup.strain}
    if ctx.level != "test":
        run, fit = runs[0], fits[0]
        g_late, err = run.late()
        tm = run.eta / run.G0
        result.headline = {"G_late": g_late, "1/e time / (eta/G_0)": run.relaxation_time() / tm}
        result.check("3D T = 0.7 recommended: |G_late| below 470", abs(g_late), 0.0,
                     G_LATE_BOUND, relative=False, unit="scaled pressure",
                     detail=f"mean over the second half of {float(run.t[-1]):.2g} ns after the "
                            f"stretch, +- {err:.2g} (5 block means); issue 20's target")
        result.check(f"3D T = 0.7 recommended: log(1/e time / (eta / G_0)) within log "
                     f"{TIME_FACTOR:g}", math.log(run.relaxation_time() / tm), 0.0,
                     math.log(TIME_FACTOR), relative=False,
                     detail=f"1/e time {run.relaxation_time():.3g} ns, Maxwell time eta / G_0 "
                            f"= {tm:.3g} ns (eta = {run.eta:g}, G_0 = {run.G0:.4g} the first "
                            "sample)")
        result.check("3D T = 0.7 recommended: residual modulus G_inf of the fit",
                     abs(fit.g_inf), 0.0, max(2 * fit.g_inf_err, 0.05 * run.G0),
                     relative=False, unit="scaled pressure",
                     detail=f"fit G(t) = G_r exp(-t / tau) + G_inf, tau = {fit.tau:.3g} +- "
                            f"{fit.tau_err:.2g} ns; tolerance the larger of 2 fit errors and "
                            "5% of G_0")
    result.figures.append(_flow_figure(ctx.out, runs, fits))


# ------------------------------------------------------------------ layering: slabs


def slab_setup(T: float, start: str, level: str, *, kernel: str | None = None,
               h: float | None = None, H: float | None = None, glass: bool | None = None,
               hard: float | None = None, shifting: object = "recommended") -> SlabSetup:
    """A 3D slab 3 H thick at the recommended settings, started ``start`` ("low": liquid 5%
    below the binodal, vapour at half of it; "high": 5% above, vapour twice; "binodal")."""
    r = RECOMMENDED
    kernel = r["kernel"] if kernel is None else kernel
    h = r["h"] if h is None else h
    H = r["H"] if H is None else H
    glass = r["glass"] if glass is None else glass
    hard = r["hard"] if hard is None else hard
    shifting = r["shifting"] if shifting == "recommended" else shifting
    rho_v, rho_l, _ = (float(x) for x in thermo.binodal(water(), T))
    factor = {"low": (0.95, 0.5), "high": (1.05, 2.0), "binodal": (1.0, 1.0)}[start]
    width = 3 * H
    transverse = float(math.ceil(2 * (H + 0.3) + 0.2))
    return SlabSetup.centred(T, 3, width, 2 * width, transverse, h=h, H=H, kernel=kernel,
                             glass=glass, hard_collision=hard, mass=0.4,
                             dt=2e-4 if kernel != "lucy" else 1.5e-4, threads=2,
                             liquid_density=factor[0] * rho_l,
                             vapour_density=factor[1] * rho_v, shifting=shifting)


@dataclass(frozen=True)
class SlabRun:
    """A slab of the layering case: set-up, steps, start label, whether it is checked."""

    setup: SlabSetup
    start: str
    equilibrate: int
    sample: int
    every: int
    checked: bool = True

    @property
    def label(self) -> str:
        s = self.setup
        shift = "" if s.shifting is None else f", shifting {s.shifting[0]:g}/{s.shifting[1]}"
        mass = "" if s.mass == 0.4 else f", mass {s.mass:g}"
        return (f"{s.kernel} h = {s.h:g}, H = {s.H:g}, {'glass' if s.glass else 'lattice'}"
                f"{shift}{mass}, T = {s.temperature:g}, start {self.start}")


def slab_runs(level: str) -> list[SlabRun]:
    """The slabs of a level (the Lucy lattice control at the full level)."""
    if level == "test":
        setup = slab_setup(0.7, "low", level).with_(dim=2, box=(9.0, 24.0), mass=0.832,
                                                    h=2.6, H=3.0, slab_width=9.0, threads=1)
        return [SlabRun(setup, "low", 200, 200, 20)]
    temps = {"quick": (0.7,), "full": (0.6, 0.7, 0.8)}[level]
    eq, sample, every = {"quick": (1500, 1500, 25), "full": (2000, 2000, 25)}[level]
    runs = [SlabRun(slab_setup(T, start, level), start, eq, sample, every)
            for T in temps for start in ("low", "high")]
    if level == "full":
        control = slab_setup(0.7, "binodal", level, kernel="lucy", h=1.5, H=3.0, glass=False,
                             shifting=None)
        runs.append(SlabRun(control, "binodal (control: the older settings)", eq, sample,
                            every, checked=False))
        runs += [SlabRun(slab_setup(0.8, start, level).with_(mass=LIGHT_MASS,
                                                             hard_collision=LIGHT_HARD),
                         start, eq, sample, every, checked=False) for start in ("low", "high")]
    return runs


@dataclass(frozen=True)
class Layering:
    """The core's time-averaged mass-density profile, its noise, and its layer peak.

    ``z``: bin centres relative to the slab centre (core only); ``profile``
    the time average per bin; ``bin_error`` each bin's standard error from
    block means in time; ``spread`` the standard deviation of ``profile``
    across the core; ``time_noise`` the rms of ``bin_error``; ``peak`` the
    layer peak max_k S(k) of the core particles along the normal (see
    :func:`layer_peak`), averaged over frames.
    """

    z: np.ndarray
    profile: np.ndarray
    bin_error: np.ndarray
    spread: float
    time_noise: float
    peak: float


def _centred(z: np.ndarray, mass: np.ndarray, rho: np.ndarray, length: float) -> np.ndarray:
    c = slab_centre(z, mass, rho, length)
    return (z - c + 0.5 * length) % length - 0.5 * length


def layer_peak(d: np.ndarray, core: float, spacing: float) -> float:
    """max over k of S(k) = |sum_j w_j exp(i k d_j)|^2 / sum_j w_j^2 of the core particles.

    ``d``: distances from the slab centre along the normal; w_j = cos^2(pi d_j /
    (2 core)) inside the core (a window without sharp edges), k from 0.6 to 1.6
    times 2 pi / ``spacing`` (the layers of a liquid at mean spacing s are near
    k = 2 pi / s; a simple cubic lattice's at exactly that).  A disordered
    arrangement gives S of order 1, layers of relative amplitude a about
    N_core a^2 / 4 more.
    """
    inside = np.abs(d) < core
    w = np.cos(0.5 * np.pi * d[inside] / core) ** 2
    k = np.linspace(0.6, 1.6, 101) * 2 * np.pi / spacing
    amp = np.exp(1j * np.outer(k, d[inside])) @ w
    return float(np.max(np.abs(amp) ** 2) / np.sum(w * w))


def core_profile(frames: SlabFrames, core: float, bin_width: float = BIN,
                 blocks: int = BLOCKS) -> Layering:
    """Mass density in bins across |z - centre| < ``core``, per frame, then averaged; and the
    layer peak per frame (:func:`layer_peak`), averaged.

    Each frame is re-centred on its slab centre (:func:`validation.slabs.slab_centre`);
    the profile is not folded about the centre.
    """
    length = float(frames.box[-1])
    area = float(np.prod(frames.box[:-1]))
    n = max(2, int(round(2 * core / bin_width)))
    edges = np.linspace(-core, core, n + 1)
    spacing = _spacing(frames)
    per_frame, peaks = [], []
    for z, rho in zip(frames.z, frames.rho, strict=True):
        d = _centred(z, frames.mass, rho, length)
        mass, _ = np.histogram(d, bins=edges, weights=frames.mass)
        per_frame.append(mass / (area * np.diff(edges)))
        peaks.append(layer_peak(d, core, spacing))
    per_frame = np.array(per_frame)
    profile = per_frame.mean(axis=0)
    means = np.array([block_means(per_frame[:, k], blocks) for k in range(n)])  # (n, B)
    bin_error = means.std(axis=1, ddof=1) / math.sqrt(means.shape[1])
    return Layering(0.5 * (edges[1:] + edges[:-1]), profile, bin_error,
                    float(profile.std(ddof=1)), float(np.sqrt(np.mean(bin_error**2))),
                    float(np.mean(peaks)))


def _spacing(frames: SlabFrames) -> float:
    """Mean spacing (m / rho_l)^(1/d) of the binodal liquid at the slab's temperature."""
    rho_l = float(thermo.binodal(frames.fluid, frames.setup.temperature)[1])
    return float((np.mean(frames.mass) / rho_l) ** (1 / len(frames.box)))


@dataclass(frozen=True)
class Reference:
    """The same core measures on unlayered disordered arrangements at the same N: the slab's
    own glass start (no steps) for several seeds.  ``spread``: rms over the seeds of the
    one-frame core profile's spread; ``peak``: mean layer peak."""

    spread: float
    peak: float
    seeds: int


def glass_reference(setup: SlabSetup, core: float, seeds: int = REFERENCE_SEEDS,
                    bin_width: float = BIN) -> Reference:
    """:class:`Reference` of ``setup`` (its glass start, seeds 101, 102, ...)."""
    spreads, peaks = [], []
    for k in range(seeds):
        s = setup.with_(glass=True, seed=101 + k, shifting=None)
        sim = make_simulation(s, 1)
        st = sim.state
        d = _centred(st.x[:, -1], st.m, sim.fields().rho, float(st.box[-1]))
        n = max(2, int(round(2 * core / bin_width)))
        edges = np.linspace(-core, core, n + 1)
        mass, _ = np.histogram(d, bins=edges, weights=st.m)
        spreads.append(float((mass / (float(np.prod(st.box[:-1])) * np.diff(edges))).std(
            ddof=1)))
        rho_l = float(thermo.binodal(sim.model.fluid, s.temperature)[1])
        peaks.append(layer_peak(d, core, float((np.mean(st.m) / rho_l) ** (1 / st.dim))))
    return Reference(float(np.sqrt(np.mean(np.square(spreads)))), float(np.mean(peaks)), seeds)


def _layering_figure(out: Path, rows: list[tuple[SlabRun, object, Layering, Reference]],
                     stem: str = "layering_profiles") -> str:
    name = f"{stem}.png"
    with saved_figure(out / name, 1, 1, figsize=(8.0, 5.5)) as (_, ax):
        for k, (run, d, lay, ref) in enumerate(rows):
            ax.errorbar(lay.z, lay.profile / d.liquid_theory - 1, yerr=lay.bin_error
                        / d.liquid_theory, color=f"C{k % 10}", lw=0.9, capsize=1.5,
                        label=f"{run.label} (spread / glass spread {lay.spread / ref.spread:.2g})")
        ax.axhspan(-LIQUID_TOLERANCE, LIQUID_TOLERANCE, color="0.9")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("distance from the slab centre (scaled length, 2.81 nm)")
        ax.set_ylabel("core mass density / binodal - 1")
        ax.set_title(f"Slab cores: time-averaged mass density in {BIN:g}-wide bins", fontsize=9)
        ax.legend(fontsize=6.5)
    return name


def layering(ctx: Context) -> CaseResult:
    """3D slabs at the recommended settings from both sides (module docstring)."""
    result = CaseResult("layering", "Slabs at the recommended settings: liquid density and "
                                    "no lattice layering")
    return _layering(ctx, result, slab_runs(ctx.level), "layering_profiles")


def wide_runs(level: str) -> list[SlabRun]:
    """The slabs of "layering_wide": from both sides with H = 2 h, T = 0.7 (quick) or
    0.6-0.8 (full), 1500 + 1500 steps (the quick level's of "layering")."""
    if level == "test":
        return []
    H = WIDE_RATIO * RECOMMENDED["h"]
    temps = {"quick": (0.7,), "full": (0.6, 0.7, 0.8)}[level]
    return [SlabRun(slab_setup(T, start, level, H=H), start, 1500, 1500, 25)
            for T in temps for start in ("low", "high")]


def layering_wide(ctx: Context) -> CaseResult:
    """The layering slabs with H = 2 h: the candidate for the recommended H.

    H / h = 2 is above :func:`vdwsph.interface_theory.stiffness_ratio` at T >= 0.7
    (1.81 there; 2.06 at T = 0.6), where the planar interface has a smooth mean
    field and the slab's sigma matches it (the "stiffness" case).  Same checks as
    "layering"; the slab is 3 H = 13.2 thick, the quick level's steps at every level.
    """
    result = CaseResult("layering_wide", f"Slabs at H = {WIDE_RATIO:g} h: liquid density and "
                                         "no lattice layering")
    return _layering(ctx, result, wide_runs(ctx.level), "layering_wide_profiles")


def _layering(ctx: Context, result: CaseResult, runs: list[SlabRun], figure: str
              ) -> CaseResult:
    table = Table("Slabs started away from the answer (liquid 5% low / high, vapour half / "
                  "twice the binodal)",
                  ["case", "T", "slab", "slab/H", "N", "start liquid", "start vapour",
                   "rho_l", "+-", "binodal rho_l", "rho_l error %", "rho_v", "+-",
                   "binodal rho_v", "core spread", "glass spread", "spread / glass",
                   "time noise", "layer peak S", "glass S", "S / glass", "frames", "wall s"])
    result.tables.append(table)
    rows = []
    for run in runs:
        s = run.setup
        frames = run_frames(s, run.equilibrate, run.sample, run.every, log=ctx.log)
        d = bulk_densities(frames)
        lay = core_profile(frames, d.core)
        ref = glass_reference(s, d.core, 1 if ctx.level == "test" else REFERENCE_SEEDS)
        rows.append((run, d, lay, ref))
        table.add(run.label, s.temperature, s.slab_width, s.slab_width / s.H, len(frames.mass),
                  s.liquid_density, s.vapour_density, d.liquid, d.liquid_err, d.liquid_theory,
                  100 * d.liquid_error, d.vapour, d.vapour_err, d.vapour_theory, lay.spread,
                  ref.spread, lay.spread / ref.spread, lay.time_noise, lay.peak, ref.peak,
                  lay.peak / ref.peak, frames.frames, frames.wall_time)
        if ctx.level == "test" or not run.checked:
            continue
        tag = f"3D T = {s.temperature:g}, start {run.start}"
        result.check(f"{tag}: liquid density", d.liquid, d.liquid_theory, LIQUID_TOLERANCE,
                     detail="mass per volume of the core (inner third) against the Maxwell "
                            f"binodal (vdwsph.thermo.binodal); +- {d.liquid_err:.2g} "
                            f"(block error); started at {s.liquid_density:.4g}")
        result.check(f"{tag}: core profile spread / its noise below {LAYERING_FACTOR:g}",
                     lay.spread / ref.spread, 0.0, LAYERING_FACTOR, relative=False,
                     detail=f"std across {len(lay.z)} bins of {BIN:g} of the time-averaged "
                            f"core profile ({lay.spread:.3g}) over the noise: the rms spread of "
                            f"the same profile of the slab's glass start (no steps, "
                            f"{ref.seeds} seeds, same N; {ref.spread:.3g})")
        result.check(f"{tag}: layer peak S(k) / the glass's below {LAYERING_FACTOR:g}",
                     lay.peak / ref.peak, 0.0, LAYERING_FACTOR, relative=False,
                     detail=f"max S(k) of the core particles along the normal, k within "
                            f"0.6-1.6 x 2 pi / spacing, frame mean {lay.peak:.3g}, glass "
                            f"start {ref.peak:.3g}")
    result.parameters = {"level": ctx.level, "recommended": RECOMMENDED, "bin": BIN,
                         "blocks": BLOCKS, "reference_seeds": REFERENCE_SEEDS}
    result.notes.append(
        "The vapour density at fixed h is not resolved at these temperatures (a lone "
        "particle's own kernel, m W(0, h), is above the binodal vapour density); its column "
        "is reported, not checked.")
    result.notes.append(
        "'time noise' is the rms of the core bins' standard errors from block means in time. "
        "It is far below the spread because the particle arrangement hardly changes over the "
        "sampling (the particles carry no thermal motion); the noise of the check is "
        "therefore the static one of an unlayered disordered arrangement at the same N.")
    result.figures.append(_layering_figure(ctx.out, rows, figure))
    return result
