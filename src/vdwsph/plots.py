"""The paper's theory figures: the phase diagram (fig. 1) and the pair force (fig. 2).

Figures are built on the Agg canvas directly (no pyplot, no display needed).
``main`` is the ``sph-figures`` command.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import quad
from scipy.optimize import brentq

from vdwsph import kernels, thermo, units
from vdwsph.fluid import Fluid, water

__all__ = ["phase_diagram", "pair_force", "pair_force_curve", "main"]

_K = units.unit("temperature")
_RHO_SI = units.unit("density")
_P_MPA = units.unit("pressure") / 1e6


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path | None) -> Figure:
    if path is not None:
        fig.savefig(path, dpi=150)
    return fig


def phase_diagram(fluid: Fluid, T_isotherm: float = 0.5, path: str | Path | None = None) -> Figure:
    """Figure 1: the phase diagram and the Maxwell construction of one isotherm.

    Left: temperature against density with the binodal, the spinodal and the
    critical point.  Right: the isotherm T_isotherm in the (specific volume,
    pressure) plane with its Maxwell tie line; the two shaded areas are equal.
    Saved to ``path`` when given.
    """
    t_c, rho_c, p_c = thermo.critical_point(fluid)
    temps = t_c * (1 - np.geomspace(1e-6, 1 - 0.2 / t_c, 200))[::-1]
    rho_v, rho_l, _ = thermo.binodal(fluid, temps)
    rho_sl, rho_sh = thermo.spinodal(fluid, temps)

    fig = _new_figure(12.0, 5.0)
    left, right = fig.subplots(1, 2)

    left.plot(np.r_[rho_v, rho_c, rho_l[::-1]], np.r_[temps, t_c, temps[::-1]],
              color="C0", lw=2, label="binodal (coexistence)")
    left.plot(np.r_[rho_sl, rho_c, rho_sh[::-1]], np.r_[temps, t_c, temps[::-1]],
              color="C3", lw=1.5, ls="--", label="spinodal (dp/d\u03c1 = 0)")
    left.plot([rho_c], [t_c], "ko", label=f"critical point (T_c = {t_c * _K:.0f} K)")
    left.axhline(T_isotherm, color="0.5", lw=0.8, ls=":",
                 label=f"isotherm T = {T_isotherm:g} ({T_isotherm * _K:.0f} K)")
    left.set_xlabel("density \u03c1 (scaled; 1 = 562 kg m\u207b\u00b3)")
    left.set_ylabel("temperature T (scaled; 1 = 562 K)")
    left.set_xlim(0, 1 / fluid.b)
    left.set_ylim(temps[0], 1.08 * t_c)
    left.set_title("Phase diagram")
    left.legend(loc="lower center", fontsize=9)
    top = left.secondary_xaxis("top", functions=(lambda r: r * _RHO_SI, lambda r: r / _RHO_SI))
    top.set_xlabel("density (kg m\u207b\u00b3)")
    side = left.secondary_yaxis("right", functions=(lambda t: t * _K, lambda t: t / _K))
    side.set_ylabel("temperature (K)")

    _maxwell_panel(right, fluid, T_isotherm)
    return _save(fig, path)


def _maxwell_panel(ax: Axes, fluid: Fluid, T: float) -> None:
    rho_v, rho_l, p_co = (float(x) for x in thermo.binodal(fluid, T))
    rho_sl, rho_sh = (float(x) for x in thermo.spinodal(fluid, T))
    v_min = 1.02 * fluid.b
    v = np.geomspace(v_min, 3 / rho_v, 2000)
    p = thermo.pressure(fluid, 1 / v, T)
    between = (v >= 1 / rho_l) & (v <= 1 / rho_v)

    def excess(x: float) -> float:
        return float(thermo.pressure(fluid, 1 / x, T)) - p_co

    v_mid = brentq(excess, 1 / rho_sh, 1 / rho_sl)
    below, _ = quad(excess, 1 / rho_l, v_mid, epsrel=1e-10, limit=200)
    above, _ = quad(excess, v_mid, 1 / rho_v, epsrel=1e-10, limit=200)

    ax.plot(v, p, color="k", lw=1.5, label=f"isotherm T = {T:g} ({T * _K:.0f} K)")
    ax.hlines(p_co, 1 / rho_l, 1 / rho_v, color="C0", lw=2,
              label=f"tie line p = {p_co:.4g} ({p_co * _P_MPA:.3g} MPa)")
    ax.fill_between(v, p, p_co, where=between & (p < p_co), color="C0", alpha=0.3,
                    label=f"area below tie line = {-below:.4g}")
    ax.fill_between(v, p, p_co, where=between & (p > p_co), color="C1", alpha=0.4,
                    label=f"area above tie line = {above:.4g}")
    ax.plot([1 / rho_l], [p_co], "s", color="C0", ms=7,
            label=f"liquid \u03c1 = {rho_l:.4g}")
    ax.plot([1 / rho_v], [p_co], "o", color="C1", ms=7,
            label=f"vapour \u03c1 = {rho_v:.4g}")
    ax.plot([1 / rho_sh, 1 / rho_sl],
            [float(thermo.pressure(fluid, rho_sh, T)), float(thermo.pressure(fluid, rho_sl, T))],
            "v", color="C3", ms=7, label=f"spinodal \u03c1 = {rho_sh:.3g}, {rho_sl:.3g}")
    ax.set_xscale("log")
    # Linear within +-2 p_coex, logarithmic beyond, so both lobes are visible.
    ax.set_yscale("symlog", linthresh=max(2 * p_co, 1e-3 * float(np.max(np.abs(p)))))
    ax.set_xlim(v[0], v[-1])
    ax.axhline(0, color="0.7", lw=0.6)
    ax.set_xlabel("specific volume 1/\u03c1 (scaled; 1 = 1.78e-3 m\u00b3 kg\u207b\u00b9)")
    ax.set_ylabel(f"pressure p (scaled; 1 = {units.unit('pressure'):.4g} Pa)")
    ax.set_title("Maxwell equal-area construction")
    ax.legend(loc="lower right", fontsize=8)


def pair_force_curve(
    fluid: Fluid,
    r: ArrayLike,
    rho: float,
    T: float,
    mass: float = 0.4,
    h: float = 2.0,
    H: float = 4.0,
    dim: int = 3,
    kernel: str = "lucy",
) -> NDArray[np.float64]:
    """Force between two particles of mass m at separations r, positive = repulsive.

    Both sit in a uniform background of density rho and temperature T, so they
    share p_rep = rho k_b T/(1 - rho b) and p_coh = -a rho^2.  The SPH pair force
    (docs/engine.md) along the line of centres is then

        F(r) = -m^2 [2 p_rep/rho^2 dW/dr(r, h) + 2 p_coh/rho^2 dW/dr(r, H)]

    (scaled force units, 1 = 3.50e-14 N).
    """
    p_total = float(thermo.pressure(fluid, rho, T))
    p_coh = -fluid.a * rho**2
    p_rep = p_total - p_coh
    radial = np.asarray(r, dtype=np.float64)
    return -(mass**2) * (2 * p_rep / rho**2 * kernels.dwdr(radial, h, dim, kernel)
                         + 2 * p_coh / rho**2 * kernels.dwdr(radial, H, dim, kernel))


def pair_force(
    fluid: Fluid,
    path: str | Path | None = None,
    mass: float = 0.4,
    temperatures: Sequence[float] = (0.5, 1.0, 1.5),
    densities: Sequence[float] = (0.2, 0.8, 1.4),
    dim: int = 3,
) -> Figure:
    """Figure 2: pair force against separation for (h, H) = (2, 4) and h = H = 2.

    Colours are temperatures, line styles densities.  Saved to ``path`` when given.
    """
    fig = _new_figure(12.0, 5.0)
    axes = fig.subplots(1, 2)
    styles = ["-", "--", ":", "-.", (0, (5, 1, 1, 1))]
    if len(densities) > len(styles):
        raise ValueError(f"at most {len(styles)} densities can be drawn, got {len(densities)}")
    for ax, (h, H) in zip(axes, ((2.0, 4.0), (2.0, 2.0)), strict=True):
        r = np.linspace(0.0, 1.02 * max(h, H), 400)
        views = [ax]
        if H > h:
            # The long-range attraction is weak beside the short-range repulsion: zoom on it.
            inset = ax.inset_axes((0.5, 0.42, 0.47, 0.5))
            inset.set_title("zoom on r > h: F = 2 a m\u00b2 dW/dr(r, H),\n"
                            "the same at every T and \u03c1", fontsize=8)
            inset.tick_params(labelsize=7)
            views.append(inset)
        for i, t in enumerate(temperatures):
            for style, rho in zip(styles, densities, strict=False):
                force = pair_force_curve(fluid, r, rho, t, mass, h, H, dim)
                for view in views:
                    view.plot(r, force, color=f"C{i}", ls=style, lw=1.5)
        for view in views:
            view.axhline(0, color="0.5", lw=0.6)
        if H > h:
            tail = r >= 0.9 * h
            lows = [pair_force_curve(fluid, r[tail], rho, t, mass, h, H, dim).min()
                    for t in temperatures for rho in densities]
            views[1].set_xlim(0.9 * h, r[-1])
            views[1].set_ylim(1.3 * min(lows), -0.3 * min(lows))
        ax.set_xlabel("separation r (scaled; 1 = 2.81 nm)")
        ax.set_ylabel(f"pair force F (scaled; 1 = {units.unit('force'):.3g} N)")
        ax.set_title(f"h = {h:g}, H = {H:g}   (F > 0 repulsive, m = {mass:g})")
        ax.set_xlim(0, r[-1])
    colour_keys = [Line2D([], [], color=f"C{i}", lw=2, label=f"T = {t:g} ({t * _K:.0f} K)")
                   for i, t in enumerate(temperatures)]
    style_keys = [Line2D([], [], color="k", ls=s, lw=1.5, label=f"\u03c1 = {rho:g}")
                  for s, rho in zip(styles, densities, strict=False)]
    axes[1].legend(handles=colour_keys + style_keys, loc="upper right", fontsize=9)
    return _save(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """``sph-figures [--outdir DIR] [--which phase,force]``: write the theory figures."""
    parser = argparse.ArgumentParser(
        prog="sph-figures",
        description="Write the phase diagram (phase_diagram.png) and the pair force "
        "(pair_force.png) of the van der Waals water model.",
    )
    parser.add_argument("--outdir", default=".", help="directory for the PNG files")
    parser.add_argument("--which", default="phase,force",
                        help="comma-separated figures to draw: phase, force")
    args = parser.parse_args(argv)
    which = [w.strip() for w in args.which.split(",") if w.strip()]
    unknown = sorted(set(which) - {"phase", "force"})
    if unknown or not which:
        parser.error(f"--which takes phase and/or force, got {args.which!r}")
    outdir = Path(args.outdir)
    outdir.mkdir(parents=True, exist_ok=True)

    fluid = water()
    t_c, rho_c, p_c = thermo.critical_point(fluid)
    rho_v, rho_l, p_co = thermo.binodal(fluid, 0.5)
    print(f"critical point: T_c = {t_c:.5g} ({t_c * _K:.1f} K), rho_c = {rho_c:.5g} "
          f"({rho_c * _RHO_SI:.1f} kg/m^3), p_c = {p_c:.5g} ({p_c * _P_MPA:.4g} MPa)")
    print(f"binodal at T = 0.5 ({0.5 * _K:.0f} K): rho_v = {rho_v:.5g}, rho_l = {rho_l:.5g}, "
          f"p = {p_co:.5g} ({p_co * _P_MPA:.4g} MPa)")
    if "phase" in which:
        path = outdir / "phase_diagram.png"
        phase_diagram(fluid, 0.5, path)
        print(f"wrote {path}")
    if "force" in which:
        path = outdir / "pair_force.png"
        pair_force(fluid, path)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
