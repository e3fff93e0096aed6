"""Validation case "stiffness": the planar interface on both sides of K(rho_l) = 0.

The model's continuum has the gradient coefficient K(rho) = M + M_H + K_h(rho)
(:func:`vdwsph.interface_theory.gradient_stiffness`): the cohesion smoothed over
H stiffens an interface, the repulsion smoothed over h softens it.  In the dense
liquid K(rho_l) < 0 when H / h is below
:func:`vdwsph.interface_theory.stiffness_ratio` (1.81 at T = 0.7 for water, whatever
the kernel's shape), and the continuum then has no smooth planar interface.

The case, at T = 0.7 with Wendland C4 at h = 2.2 (the recommended settings of a
flowing liquid, validation.liquid.RECOMMENDED, but for H):

- the planar mean field (period 30, the slab's mass) for H from 3 to 4.4:
  whether it has a solution, and its sigma;
- the 3D slab of the "interface" case (box 10 x 10 x 30, slab 12, mass 0.4, glass,
  shifting) at the recommended H = 3 (H/h = 1.36, K(rho_l) < 0) and at H = 4.4
  (H/h = 2, K(rho_l) > 0): the virial sigma, the h-smoothed 10-90 width and the
  liquid density.  Checked at H = 4.4 against the mean field (sigma and width within
  the "interface" case's 10%, the liquid within 1%); reported at H = 3, where there is
  nothing to check against; and at T = 0.9 with H = 4.4, where the "interface" case's
  slab at H = 3 is 22% below its mean field.  The slabs start at the binodal densities:
  the liquid check shows that it stays there, not that it is reached (for that,
  validation.attractor and validation.attractor_stiffness start on both sides).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from validation.interfaces import (
    SIGMA_TOL,
    WIDTH_TOL,
    SlabRun,
    _run_one,
    _three_d_recommended,
)
from validation.record import CaseResult, Context
from vdwsph import interface_theory, thermo, water

__all__ = ["LEVELS", "stiffness"]

TEMPERATURE = 0.7
LIQUID_TOL = 0.01
SCAN_H = (3.0, 3.2, 3.4, 3.5, 3.6, 3.8, 4.0, 4.4)
"""The long supports of the mean-field scan (h = 2.2)."""


def _slab(H: float, equilibrate: int, windows: int, threads: int,
          T: float = TEMPERATURE) -> SlabRun:
    run = _three_d_recommended(T, equilibrate, windows, threads)
    return replace(run, setup=replace(run.setup, H=H))


LEVELS: dict[str, list[SlabRun]] = {
    "test": [],
    "quick": [_slab(4.4, 1000, 5, 2)],
    "full": [_slab(3.0, 2000, 10, 2), _slab(4.4, 2000, 10, 2), _slab(4.4, 2000, 10, 2, T=0.9)],
}
"""The SPH slabs per level (the test level runs the mean-field scan only).  At T = 0.9 the
"interface" case's recommended slab (H = 3) is 22% below its mean field; the full level
runs it at H = 4.4 too."""


def stiffness(ctx: Context) -> CaseResult:
    """The mean field across K(rho_l) = 0, and SPH slabs on both sides of it."""
    result = CaseResult("stiffness", "Interface stiffness: the planar interface on both sides "
                                     "of K(rho_l) = 0")
    fluid, h = water(), 2.2
    kernel = "wendland_c4"
    rho_l = float(thermo.binodal(fluid, TEMPERATURE)[1])
    ratio = interface_theory.stiffness_ratio(fluid, TEMPERATURE, h, 3, kernel)
    scan = result.table(f"Planar mean field at T = {TEMPERATURE:g}, {kernel}, h = {h:g}, "
                        "period 30", ["H", "H / h", "K(rho_l) / M_total", "solution",
                                      "sigma", "p liquid", "p vapour"])
    for H in SCAN_H if ctx.level != "test" else (3.0, 4.4):
        k = float(interface_theory.gradient_stiffness(fluid, rho_l, TEMPERATURE, h, H, 3,
                                                      kernel))
        m_total = interface_theory.effective_gradient_coefficient(fluid, H, 3, kernel)
        try:
            mf = interface_theory.solve_planar(fluid, TEMPERATURE, h, H, 3, 30.0,
                                               kernel=kernel)
        except RuntimeError:
            scan.add(H, H / h, k / m_total, "none", float("nan"), float("nan"), float("nan"))
        else:
            scan.add(H, H / h, k / m_total, "smooth", mf.tension, mf.pressure,
                     mf.pressure_vapour)
    rows = {r[0]: r for r in scan.rows}
    result.check("no planar mean field at H = 3 (K(rho_l) < 0)",
                 float(rows[3.0][3] == "none"), 1.0, 0.0, relative=False,
                 detail=f"H/h = {3.0 / h:.3g} below stiffness_ratio = {ratio:.3g}")
    result.check("a planar mean field at H = 4.4 (K(rho_l) > 0)",
                 float(rows[4.4][3] == "smooth"), 1.0, 0.0, relative=False,
                 detail=f"H/h = {4.4 / h:.3g}")
    slabs = result.table("3D slabs (the recommended settings but H)",
                         ["slab", "T", "N", "K(rho_l) / M_total", "sigma (virial)", "+-",
                          "sigma mean field", "10-90 width h-smoothed", "mean field",
                          "liquid / binodal", "wall s"])
    for run in ctx.pick(LEVELS):
        t0 = time.perf_counter()
        s, t, sim = _run_one(run, ctx)
        wall = time.perf_counter() - t0
        m_total = interface_theory.effective_gradient_coefficient(fluid, run.setup.H, 3, kernel)
        T = run.setup.temperature
        slabs.add(run.label, T, sim.state.n, t.stiffness / m_total, s.tension, s.tension_err,
                  t.tension, s.width_short, t.width_short, s.rho_l / t.rho_l, wall)
        if t.profile is None:
            continue
        tag = f"T = {T:g}, H = {run.setup.H:g}"
        result.check(f"{tag}: sigma vs mean field", s.tension, t.tension,
                     SIGMA_TOL, unit="tension",
                     detail=f"virial sigma +- {s.tension_err:.3g} (block error); tolerance "
                            "as in the 'interface' case")
        result.check(f"{tag}: 10-90 width of the h-smoothed density",
                     s.width_short, t.width_short, WIDTH_TOL, unit="length")
        result.check(f"{tag}: liquid density vs binodal", s.rho_l, t.rho_l,
                     LIQUID_TOL, unit="density",
                     detail="mass per volume of the slab's core (validation.slabs)")
    result.parameters = {"temperature": TEMPERATURE, "kernel": kernel, "h": h,
                         "stiffness_ratio": ratio,
                         "slabs": [{"label": r.label, "T": r.setup.temperature, "H": r.setup.H,
                   "box": list(r.setup.box),
                                    "equilibrate": r.equilibrate, "windows": r.windows}
                                   for r in ctx.pick(LEVELS)]}
    result.headline = {"stiffness ratio (H/h at K(rho_l) = 0)": ratio}
    for r in slabs.rows:
        if np.isfinite(r[6]):
            result.headline[f"{r[0]}: sigma / mean field"] = r[4] / r[6]
    result.notes.append(
        "K(rho_l) < 0 does not end the mean field at once: with h = 2.2 it has smooth solutions "
        "from H of about 3.5 (K(rho_l) of about -0.3 M_total) at T = 0.7. Below, band-limited "
        "stationary profiles depend on the band of modes kept and their liquid's pressure "
        "misses the vapour's (docs/kernels.md).")
    return result
