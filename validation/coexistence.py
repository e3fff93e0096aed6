"""Case ``coexistence``: liquid and vapour densities of planar slabs against the binodal.

Planar slabs (see :mod:`validation.slabs`) at temperatures from 0.5 to 1.05,
in 3D and in 2D, each held at its temperature until the bulk phases settle,
give the coexisting densities: mass per volume in the slab's core and in the
far vapour.  They are compared with the Maxwell binodal of the same
equation of state (:func:`vdwsph.thermo.binodal`).  Then, one setting changed
at a time, how the liquid density depends on the slab's thickness relative
to H, on h and H, and on the particle mass; and the paper's own scene (a
1000-particle quench whose liquid is a thin cylinder) for comparison with
the authors' code.

Why a thin film is too dilute: the cohesive pressure -a rho_L^2 uses the
density smoothed over H.  Inside a film thinner than about 2H the smoothing
reaches the vapour, rho_L < rho, the cohesion that holds the liquid together
is weaker, and the film expands until the repulsion balances what is left.
A slab several H thick has a core where rho_L = rho, and there the bulk
equation of state, hence the binodal, holds.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from validation.record import CaseResult, Context, Table
from validation.slabs import SlabDensities, SlabSetup, bulk_densities, run_frames
from vdwsph import thermo, water
from vdwsph.analysis import phase_split
from vdwsph.kernels import lucy
from vdwsph.model import StabilityError
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import load_scene

__all__ = [
    "coexistence", "DensityRun", "recommended", "measure", "smoothing_gradient_coefficient",
    "cohesion_fraction", "film_density_estimate",
]

LIQUID_TOLERANCE = 0.01
"""Liquid density within 1% of the binodal (the issue's target)."""
VAPOUR_TOLERANCE = 0.20
"""Vapour density within 20% of the binodal where it is resolved (T >= 0.7)."""
VAPOUR_RESOLVED_T = 0.7


def smoothing_gradient_coefficient(a: float, H: float, dim: int) -> float:
    """a <r^2>_H / d: the square-gradient coefficient of cohesion smoothed over H.

    -a int int rho rho' W_H = -a int rho^2 + (a <r^2>_H / (2d)) int |grad rho|^2 + ...,
    i.e. (M_H / 2) |grad rho|^2 with M_H = a <r^2>_H / d.  Used here only to
    size slabs from the expected interface width.
    """
    r = np.linspace(0.0, H, 20001)
    shell = 2 * np.pi * r if dim == 2 else 4 * np.pi * r * r
    second_moment = np.trapezoid(r * r * lucy(r, H, dim) * shell, r)
    return float(a * second_moment / dim)


def projected_kernel(s: np.ndarray, H: float, dim: int) -> np.ndarray:
    """Lucy's kernel integrated over the plane (line) at normal distance ``s`` (1/length)."""
    s = np.abs(np.atleast_1d(np.asarray(s, dtype=np.float64)))
    out = np.zeros_like(s)
    for k, z in enumerate(s):
        if z >= H:
            continue
        if dim == 3:  # 2 pi int_z^H W(r) r dr
            r = np.linspace(z, H, 2001)
            out[k] = 2 * np.pi * np.trapezoid(lucy(r, H, 3) * r, r)
        else:  # 2 int_0^sqrt(H^2 - z^2) W(sqrt(z^2 + y^2)) dy
            y = np.linspace(0.0, np.sqrt(H * H - z * z), 2001)
            out[k] = 2 * np.trapezoid(lucy(np.hypot(z, y), H, 2), y)
    return out


def cohesion_fraction(thickness: float, H: float, dim: int) -> float:
    """Fraction of the bulk cohesive pressure a aho^2 acting across a uniform film's mid-plane.

    For the pair potential -2 a m_i m_j W_H the attraction across a plane is
    rho^2 int_0^inf s F(s) ds in bulk, F(s) = -2a dW_1/ds with W_1 the projected
    kernel; within a film of thickness t only pairs inside it count, with weight
    min(s, t - s): g(t) = int_0^t min(s, t - s) W_1'(s) ds / int_0^H s W_1'(s) ds,
    1 for t >= 2H.
    """
    s = np.linspace(0.0, H, 4001)
    slope = np.gradient(projected_kernel(s, H, dim), s)
    bulk = np.trapezoid(s * slope, s)
    film = np.trapezoid(np.clip(np.minimum(s, thickness - s), 0.0, None) * slope, s)
    return float(film / bulk)


def film_density_estimate(T: float, thickness: float, H: float, dim: int) -> float:
    """Liquid density of a uniform film at mechanical balance across its mid-plane.

    Solves rho k_b T / (1 - rho b) - g(t) a rho^2 = p_sat(T) on the liquid branch,
    g(t) = :func:`cohesion_fraction`: a thin film keeps its repulsion whole but
    loses the cohesion of the pairs that would reach beyond it.
    """
    from scipy.optimize import brentq

    fluid = water()
    g = cohesion_fraction(thickness, H, dim)
    p_sat = float(thermo.binodal(fluid, T)[2])

    def balance(rho: float) -> float:
        return rho * fluid.k_b * T / (1 - rho * fluid.b) - g * fluid.a * rho * rho - p_sat

    weak = fluid.replace(a=g * fluid.a)
    if g <= 0 or T >= thermo.critical_point(weak)[0]:
        return float("nan")  # too thin to hold a liquid at all
    rho_spin = float(thermo.spinodal(weak, T)[1])
    if balance(rho_spin) > 0:
        return float("nan")
    return float(brentq(balance, rho_spin, (1 - 1e-9) / fluid.b))


NEAR_CRITICAL_T = 0.95
"""From here to T_c, 3D slabs need lighter particles (see :func:`recommended`)."""


@dataclass(frozen=True)
class DensityRun:
    """One slab of the case: its set-up and its steps (equilibrate, then a frame every
    ``every`` steps for ``sample`` steps)."""

    setup: SlabSetup
    equilibrate: int
    sample: int
    every: int

    def with_(self, **changes) -> DensityRun:
        """The same steps, the set-up changed (:meth:`validation.slabs.SlabSetup.with_`)."""
        return replace(self, setup=self.setup.with_(**changes))


def recommended(T: float, dim: int, level: str = "full") -> DensityRun:
    """The settings that reach the binodal: a slab >= 3 H and >= 5 interface widths thick.

    h = 1.5, H = 3; 2D uses mass 0.25 (liquid spacing 0.41, hard collisions at
    0.3), 3D the paper's 0.4 (spacing 0.65, collisions at 0.6).  Near T_c the
    isotherms flatten and a small bias of the summation pressure moves the
    coexisting densities a lot: 3D slabs at T >= 0.95 use mass 0.15 (2.8
    liquid spacings per h instead of 2; hard collisions at 0.35).  The interfaces widen (width from
    square-gradient theory with M + M_H) and the slab and the vapour grow with
    them.  The transverse box is the smallest the neighbour search allows,
    2 (H + skin), rounded up.
    """
    fluid = water()
    h, H, transverse = 1.5, 3.0, 7.0
    m_total = fluid.M + smoothing_gradient_coefficient(fluid.a, H, dim)
    width = float(thermo.interface_width(fluid.replace(M=m_total), T))
    thickness = float(max(3 * H, round(5 * width)))
    base = SlabSetup.centred(T, dim, thickness, 2 * thickness, transverse, h=h, H=H,
                             dt=1.5e-4, threads=2)
    if dim == 2:
        base = base.with_(mass=0.25, hard_collision=0.3)
    elif T >= NEAR_CRITICAL_T:
        base = base.with_(mass=0.15, hard_collision=0.35)
    steps = {"test": (500, 300, 50), "quick": (1000, 1000, 50), "full": (2000, 2000, 50)}
    if dim == 3 and level == "full":
        steps["full"] = (1500, 1500, 50)  # 3D slabs settle as fast; they cost 10-100x more
    eq, sample, every = steps[level]
    return DensityRun(base, eq, sample, every)


_MEASURED: dict[DensityRun, SlabDensities] = {}


def measure(run: DensityRun, ctx: Context) -> SlabDensities:
    """Run one slab and return its bulk densities (a run measured before is not rerun)."""
    if run not in _MEASURED:
        _MEASURED[run] = bulk_densities(run_frames(run.setup, run.equilibrate, run.sample,
                                                   run.every, log=ctx.log))
    return _MEASURED[run]


def _row(setup: SlabSetup, d: SlabDensities) -> list[object]:
    return [setup.dim, setup.temperature, setup.slab_width, setup.slab_width / setup.H,
            setup.mass,
            setup.h, setup.H, d.liquid, d.liquid_err, d.liquid_sph, d.liquid_theory,
            100 * d.liquid_error, d.vapour, d.vapour_err, d.vapour_sph, d.vapour_theory,
            100 * d.vapour_error]


_COLUMNS = ["dim", "T", "slab", "slab/H", "mass", "h", "H", "rho_l", "+-", "rho_l (SPH)",
            "binodal rho_l", "rho_l error %", "rho_v", "+-", "rho_v (SPH)", "binodal rho_v",
            "rho_v error %"]


def _series(result: CaseResult, ctx: Context, title: str,
            runs: Iterable[DensityRun]) -> list[tuple[SlabSetup, SlabDensities]]:
    table = result.table(title, _COLUMNS)
    out = []
    for run in runs:
        setup = run.setup
        try:
            d = measure(run, ctx)
        except StabilityError as err:  # a setting outside the envelope is a result, not a crash
            result.notes.append(f"{title}: {setup.describe()} stopped: {err}")
            ctx.log(f"stopped: {err}")
            continue
        table.add(*_row(setup, d))
        out.append((setup, d))
    return out


NEAR_CRITICAL_LIQUID_TOLERANCE = 0.02
"""Liquid tolerance from NEAR_CRITICAL_T up: the isotherm is flat there and the error falls
with the particle mass (the resolution table), not below 1% at affordable masses."""


def _check_binodal(result: CaseResult, runs: list[tuple[SlabSetup, SlabDensities]]) -> None:
    for setup, d in runs:
        tag = f"{setup.dim}D T={setup.temperature:g}"
        near = setup.temperature >= NEAR_CRITICAL_T
        result.check(f"{tag} liquid density", d.liquid, d.liquid_theory,
                     NEAR_CRITICAL_LIQUID_TOLERANCE if near else LIQUID_TOLERANCE,
                     detail="Maxwell binodal of the vdW EOS (vdwsph.thermo.binodal)"
                     + ("; 2% near T_c" if near else ""))
        if setup.temperature >= VAPOUR_RESOLVED_T:
            result.check(f"{tag} vapour density", d.vapour, d.vapour_theory, VAPOUR_TOLERANCE,
                         detail="Maxwell binodal; mass per volume of the far vapour")


def _paper_scene(result: CaseResult, ctx: Context, variants: dict[str, list[str]]) -> Table:
    """The paper's quench with a few settings changed: its density-histogram liquid peak."""
    table = result.table(
        "The paper's scene (examples/quench.toml: 1000 particles, box 10, quench to T = 0.5)",
        ["variant", "overrides", "liquid peak", "+-", "median", "max rho", "peak error %"])
    rho_l = float(thermo.binodal(water(), 0.5)[1])
    for name, overrides in variants.items():
        # At the scene's fixed dt unless a variant says otherwise (its recorded results).
        scene = load_scene("quench", overrides=["numerics.backend=cython",
                                                "numerics.adaptive_dt=false", *overrides])
        sim = simulation_from_scene(scene)
        sim.run_protocol()
        fields = sim.fields()
        split = phase_split(fields.rho, sim.state.m)
        liquid = split.liquid if split.two_phase else split.single
        table.add(name, " ".join(overrides) or "-", liquid.peak, liquid.peak_se, liquid.median,
                  float(fields.rho.max()), 100 * (liquid.peak / rho_l - 1))
        ctx.log(f"paper scene {name}: liquid peak {liquid.peak:.4f} ({sim.wall_time:.1f} s)")
    return table


def _plot_binodal(ctx: Context, runs: list[tuple[SlabSetup, SlabDensities]]) -> str:
    from validation.record import save_figure

    fluid = water()
    t_c = thermo.critical_point(fluid)[0]
    temps = np.linspace(0.45, 0.999 * t_c, 200)
    rho_v, rho_l, _ = thermo.binodal(fluid, temps)

    def draw(ax) -> None:
        ax.plot(rho_v, temps, "k-", lw=1, label="binodal (Maxwell)")
        ax.plot(rho_l, temps, "k-", lw=1)
        for dim, marker in ((2, "s"), (3, "o")):
            pts = [(s, d) for s, d in runs if s.dim == dim]
            if not pts:
                continue
            t = [s.temperature for s, _ in pts]
            ax.errorbar([d.liquid for _, d in pts], t, xerr=[d.liquid_err for _, d in pts],
                        fmt=marker, mfc="none", color="C0" if dim == 3 else "C1",
                        label=f"{dim}D slab, liquid")
            ax.errorbar([d.vapour for _, d in pts], t, xerr=[d.vapour_err for _, d in pts],
                        fmt=marker, color="C0" if dim == 3 else "C1", label=f"{dim}D slab, vapour")
        ax.set_xscale("log")
        ax.set_xlabel("density (scaled, 562 kg/m^3)")
        ax.set_ylabel("T (scaled, 562 K)")
        ax.set_title("Coexisting densities of planar slabs against the binodal")
        ax.legend(fontsize=7)

    return save_figure(ctx.out, "coexistence_binodal", draw)


def _plot_thickness(ctx: Context, runs: list[tuple[SlabSetup, SlabDensities]]) -> str:
    from validation.record import save_figure

    def draw(ax) -> None:
        for dim, marker in ((2, "s-"), (3, "o-")):
            pts = sorted(((s.slab_width / s.H, d) for s, d in runs if s.dim == dim),
                         key=lambda p: p[0])
            if pts:
                ax.errorbar([p[0] for p in pts], [100 * p[1].liquid_error for p in pts],
                            yerr=[100 * p[1].liquid_err / p[1].liquid_theory for p in pts],
                            fmt=marker, label=f"{dim}D slabs, T = {runs[0][0].temperature:g}")
        T, H = runs[0][0].temperature, runs[0][0].H
        ratios = np.linspace(0.7, max(s.slab_width / s.H for s, _ in runs), 60)
        rho_l = float(thermo.binodal(water(), T)[1])
        for dim, style in ((2, "C1--"), (3, "C0:")):
            if any(s.dim == dim for s, _ in runs):
                est = [film_density_estimate(T, r * H, H, dim) / rho_l - 1 for r in ratios]
                ax.plot(ratios, 100 * np.array(est), style, lw=1,
                        label=f"{dim}D uniform-film estimate (mid-plane balance)")
        ax.axhspan(-100 * LIQUID_TOLERANCE, 100 * LIQUID_TOLERANCE, color="0.9")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel("slab thickness / H")
        ax.set_ylabel("liquid density error vs binodal (%)")
        ax.set_ylim(-25, 5)
        ax.set_title("Thin films are too dilute: the cohesion is smoothed over H")
        ax.legend()

    return save_figure(ctx.out, "coexistence_thickness", draw)


def coexistence(ctx: Context) -> CaseResult:
    """Coexisting densities of slabs against the binodal; thickness, h, H and mass studies."""
    result = CaseResult("coexistence", "Coexistence curve: planar slabs against the binodal")
    temps2 = ctx.pick({"test": (0.7,), "quick": (0.5, 0.7, 0.9, 1.0),
                       "full": (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.05)})
    temps3 = ctx.pick({"test": (), "quick": (0.7,), "full": (0.5, 0.7, 0.9)})
    level = ctx.level
    series = [recommended(T, 2, level) for T in temps2] + [recommended(T, 3, level) for T in temps3]
    runs = _series(result, ctx, "Temperature series at the recommended settings", series)
    _check_binodal(result, runs)

    if level != "test":
        t_thin = 0.5
        dims = (2,) if level == "quick" else (2, 3)
        factors = {"quick": (0.5, 1.0, 2.0, 3.0), "full": (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)}[level]
        thin = []
        for dim in dims:
            base = recommended(t_thin, dim, level)
            H = base.setup.H
            thin += [base.with_(slab_width=f * H, vapour=max(2 * f * H, 2 * H))
                     for f in factors if dim == 2 or f <= 3.0]
        thin_runs = _series(result, ctx, f"Slab thickness relative to H (T = {t_thin:g})", thin)
        result.figures.append(_plot_thickness(ctx, thin_runs))

        base = recommended(0.7, 2, level)
        numerics = [base.with_(h=2.0, H=4.0, transverse=9.0, slab_width=12.0, vapour=24.0),
                    base.with_(h=1.5, H=2.5), base.with_(H=4.0, transverse=9.0),
                    base.with_(mass=0.1, hard_collision=0.2), base.with_(mass=0.4)]
        if level == "full":
            numerics += [base.with_(h=1.0, H=2.0, mass=0.1, hard_collision=0.2)]
        _series(result, ctx, "Numerics one at a time (2D, T = 0.7; base: m 0.25, h 1.5, H 3)",
                numerics)
        if level == "full":
            # Near T_c in 3D: the paper's mass against the lighter particles recommended there,
            # at the quick level's length (light 3D slabs cost ~100x a 2D one).
            near = recommended(1.0, 3, "quick")
            near_runs = _series(result, ctx, "Resolution near T_c (3D, T = 1.0)",
                                [near.with_(mass=0.4, hard_collision=0.6), near])
            _check_binodal(result, near_runs[1:])
            runs += near_runs[1:]

        variants = {"as bundled (h = 2, H = 4)": [],
                    "h = 1.5, H = 3": ["numerics.h=1.5", "numerics.H=3.0"]}
        if level == "full":
            variants["M = 0 (the authors' 3D setting)"] = ["fluid.M=0"]
            variants["h = 1.5, H = 3, 6000 quench steps"] = [
                "numerics.h=1.5", "numerics.H=3.0", "stage.2.steps=6000"]
        _paper_scene(result, ctx, variants)

    result.figures.insert(0, _plot_binodal(ctx, runs))
    result.parameters = {"levels": level, "temperatures_2d": temps2, "temperatures_3d": temps3}
    result.notes.append(
        "Densities are mass per volume: the liquid in the slab's core (the inner third), the "
        "vapour in the outer half of the vapour on each side, both with region edges ramped over "
        "+-1 length unit so that whole lattice layers are not counted in or out. 'SPH' columns "
        "are the median summation densities of the particles there; in the vapour a lone "
        "particle's own kernel, m W(0, h), sets a floor (0.104 in 3D at m = 0.4, h = 2), so the "
        "SPH vapour density is not a measure of the vapour below T ~ 0.9.")
    return result


def vapour_resolution(ctx: Context) -> CaseResult:
    """Vapour at T = 0.9, where m W(0, h) of the recommended mass is about twice rho_v.

    Lighter particles bring a lone particle's own kernel below the vapour
    density: 2D mass 0.1 (m W(0, h) = 0.071 against rho_v = 0.12), 3D mass
    0.15 (0.093).
    """
    result = CaseResult("vapour", "Vapour resolution at T = 0.9: lighter particles")
    level = "test" if ctx.level == "test" else "quick"
    setups = [recommended(0.9, 2, level).with_(mass=0.1, hard_collision=0.2)]
    if ctx.level != "test":
        setups.append(recommended(0.9, 3, level).with_(mass=0.15, hard_collision=0.35))
    runs = _series(result, ctx, "T = 0.9 with lighter particles", setups)
    _check_binodal(result, runs)
    result.notes.append(
        "At the recommended masses (0.25 in 2D, 0.4 in 3D) a lone particle's own kernel "
        "m W(0, h) is 0.18 and 0.25, above the binodal vapour density 0.12: the vapour "
        "particles then count themselves as a denser fluid and the vapour density is off by "
        "35-68% (the coexistence case). These runs use the quick level's length.")
    return result
