"""Validation case "interface": width and mechanical surface tension of a planar slab.

A liquid slab between two vapour layers (particles init "slab", rescale
thermostat) is equilibrated, and then the pressure tensor is sampled by the
virial route (:mod:`vdwsph.stress`, with the hard collisions' momentum flux):

    sigma = (L_z / 2) (P_zz - mean of the transverse P_aa)    (two interfaces)

and the mass density across the slab is binned (the slab re-centred in every
window).  Theory (:mod:`vdwsph.interface_theory`):

- square-gradient theory with M_total = M + M_H, M_H = a <r^2>_H / d the
  gradient coefficient of the H-smoothed cohesion (a pair potential):
  vdwsph.thermo.surface_tension and interface_width of fluid.replace(M=M_total);
- the same with the h-smoothed repulsion's coefficient K_h(rho) added
  (density dependent, negative);
- the model's own continuum mean field, solved without the gradient
  expansion for a slab of the same period and mass per area
  (interface_theory.solve_planar).  It is the reference the checks use.

Checks are made where theory is expected to hold (:data:`LEVELS` names them per
slab): in 2D from T = 0.95, where the vapour is resolved, all of them; at the
3D slab with the paper's mass (T = 0.7, vapour nearly empty) sigma and the
width; the 2D slab at T = 0.9 is a table row.  At the recommended settings of a
flowing liquid the 3D slabs at T = 0.7 and at T = 0.9 with mass 0.4 are table rows,
and the T = 0.9 slab with mass 0.15, whose vapour is resolved, is checked.  Also
checked: the virial pressure of uniform lattices (the EOS pressure, isotropic) and that the pair
forces reproduce the backend's accelerations.  Scaled units: tension
1.247e-5 N/m (3D) or energy/length (2D), pressure 4438 Pa (3D), lengths 2.81 nm.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from validation.record import CaseResult, Context, saved_figure
from validation.slabs import SlabSetup, SlabSummary, run_slab, summarise
from vdwsph import interface_theory, stress, thermo, water
from vdwsph.analysis import fit_slab
from vdwsph.lattice import lattice_state, spacing
from vdwsph.model import Model

__all__ = ["SlabRun", "LEVELS", "SlabTheory", "slab_theory", "interface"]


ALL_CHECKS = frozenset({"sigma", "sigma_local", "width", "flat", "pressure"})
"""Checks of a slab where both phases are resolved: sigma against the mean field and
against square-gradient theory with M_total, the width, P_N flat, P_N against p."""


@dataclass(frozen=True)
class SlabRun:
    """One slab of the case: set-up, steps, and the checks made on it (none: a table row)."""

    setup: SlabSetup
    equilibrate: int
    windows: int
    window_steps: int
    checks: frozenset[str] = frozenset()

    @property
    def label(self) -> str:
        s = self.setup
        base = f"{s.dim}D T={s.temperature:g} m={s.mass:g}"
        if s.kernel == "lucy":
            return base
        shift = "" if s.shifting is None else f" shifting {s.shifting[0]:g}/{s.shifting[1]}"
        return f"{base} {s.kernel} h={s.h:g} H={s.H:g}{' glass' if s.glass else ''}{shift}"


def _two_d(T: float, box: tuple[float, float], equilibrate: int, windows: int, threads: int,
           checks: frozenset[str] = ALL_CHECKS) -> SlabRun:
    """2D slab, particle mass 0.2 (the vapour resolved from T = 0.95), collisions at 0.3."""
    setup = SlabSetup(dim=2, temperature=T, box=box, slab_width=0.4 * box[1], mass=0.2,
                      hard_collision=0.3, threads=threads)
    return SlabRun(setup, equilibrate, windows, 100, checks)


def _three_d(T: float, equilibrate: int, windows: int, threads: int) -> SlabRun:
    """3D slab with the paper's mass 0.4, collisions at 0.6.

    At T = 0.7 the liquid is resolved and the vapour nearly empty (its binodal
    density 0.037 is a third of a lone particle's m W(0, h)): sigma and the
    width are checked, the vapour pressure is not.
    """
    setup = SlabSetup(dim=3, temperature=T, box=(10.0, 10.0, 30.0), slab_width=12.0,
                      mass=0.4, hard_collision=0.6, threads=threads)
    return SlabRun(setup, equilibrate, windows, 100, frozenset({"sigma", "width"}))


def recommended_slab(T: float, threads: int) -> SlabSetup:
    """The 3D slab of :func:`_three_d` at the recommended settings of a flowing liquid
    (validation.liquid.RECOMMENDED: Wendland C4, h = 2.2, H = 3, glass start, particle
    shifting), dt 2e-4.  The "drops" case measures sigma on it too."""
    from validation.liquid import RECOMMENDED as r

    return SlabSetup(dim=3, temperature=T, box=(10.0, 10.0, 30.0), slab_width=12.0,
                     mass=0.4, hard_collision=r["hard"], threads=threads, kernel=r["kernel"],
                     h=r["h"], H=r["H"], glass=r["glass"], dt=2e-4, shifting=r["shifting"])


def _three_d_recommended(T: float, equilibrate: int, windows: int, threads: int,
                         checks: frozenset[str] = frozenset({"sigma", "width"})) -> SlabRun:
    """:func:`recommended_slab` as a run of the case.  At T = 0.7 the model's continuum
    has no smooth planar interface for these numerics (H/h = 1.36 is below
    interface_theory.stiffness_ratio, 1.81 there): no mean field to check against, a
    table row; at T = 0.9 (ratio 1.41) the mean field exists."""
    return SlabRun(recommended_slab(T, threads), equilibrate, windows, 100, checks)


def _three_d_light(T: float, equilibrate: int, windows: int, threads: int) -> SlabRun:
    """:func:`recommended_slab` with particles of mass 0.15 (10658 at T = 0.9), dt 1e-4.

    With mass 0.4 the fixed-h vapour at T = 0.9 is not resolved (0.183 against the
    binodal's 0.123), the slab is not at coexistence (P_N 975 against p_coex 2800) and its
    sigma is 22% below the mean field; lighter particles resolve the vapour (as in the
    "vapour" case of validation.coexistence) and bring the slab to coexistence.
    """
    from validation.liquid import LIGHT_HARD, LIGHT_MASS

    run = _three_d_recommended(T, equilibrate, windows, threads)
    setup = replace(run.setup, mass=LIGHT_MASS, hard_collision=LIGHT_HARD, dt=1e-4)
    return replace(run, setup=setup)


LEVELS: dict[str, list[SlabRun]] = {
    "test": [_two_d(1.0, (9.0, 32.0), 2000, 10, 1)],
    "quick": [_two_d(1.0, (10.0, 40.0), 4000, 15, 2), _two_d(1.05, (10.0, 40.0), 5000, 15, 2)],
    "full": [_two_d(0.9, (12.0, 48.0), 5000, 20, 2, frozenset()),
             *[_two_d(T, (12.0, 48.0), 5000, 20, 2) for T in (0.95, 1.0, 1.05)],
             _three_d(0.7, 2000, 10, 2),
             _three_d_recommended(0.7, 2000, 10, 2, frozenset()),
             _three_d_recommended(0.9, 2000, 10, 2, frozenset()),
             _three_d_light(0.9, 2000, 10, 2)],
}
"""Slabs per level.  2D boxes 9x32 to 12x48 (the period must hold two interfaces and
some bulk; relaxation slows towards T_c, hence 5000 steps there).  At T = 0.9 the 2D
vapour spacing is 1.6 h: a table row.  The 3D slabs at the recommended settings of a
flowing liquid: at T = 0.7, where the mean field has no smooth solution for them, a table
row (its sigma is the "drops" case's reference for drops of the same numerics); at T = 0.9
with mass 0.4 a table row (its vapour is not resolved), with mass 0.15 sigma and the width
checked."""

SIGMA_TOL = 0.10
"""sigma against the mean field: the bulk phases of a particle arrangement at rest
hold a frozen shear stress of a few tens of pressure units (measured in the table),
which moves (L/2)(P_N - P_T) by a few percent at these box lengths; four seeds of the
test-size slab scatter by +-4% about +5%."""

SIGMA_LOCAL_TOL = 0.15
"""sigma against square-gradient theory with M_total: that theory leaves out the
repulsion's K_h, which lowers sigma by 9% at T_c and 10-12% at T = 0.95-1.05."""

WIDTH_TOL = 0.10
"""10-90 width of the h-smoothed mass density against the mean field's rho_h: the two
interfaces of one run differ by a few percent.  (The tanh fit of the binned mass
density is in the table, not checked: the arrangement's layering, frozen in from the
lattice start, scatters those bins by 10-20%.)"""

FLAT_TOL = 0.01
"""max |P_N(z) - P_N| / P_N: zero in mechanical equilibrium; window noise is 0.1-0.4%."""

PRESSURE_TOL = 0.03
"""P_N against the mean field's bulk pressure: the summation densities of a
particle arrangement differ from the continuum's by about a percent."""


@dataclass(frozen=True)
class SlabTheory:
    """Theory for one slab (scaled units); widths are 10-90 thicknesses."""

    tension: float
    tension_local: float
    tension_local_k: float
    width_fit: float
    width_short: float
    width_local: float
    width_local_k: float
    pressure: float
    p_coex: float
    rho_v: float
    rho_l: float
    stiffness: float  # K(rho_l) = M + M_H + K_h(rho_l), interface_theory.gradient_stiffness
    profile: interface_theory.PlanarProfile | None  # None: the mean field has no solution
    mean_field_error: str | None = None


def slab_theory(setup: SlabSetup, mass_per_area: float) -> SlabTheory:
    """Mean field for the slab's period and mass, and the local square-gradient values.

    Where the mean field has no solution for the slab's numerics (a negative gradient
    stiffness, see :func:`vdwsph.interface_theory.gradient_stiffness`), its values are
    NaN and ``mean_field_error`` says why."""
    fluid, T, dim = water(), setup.temperature, setup.dim
    length = float(setup.box[setup.axis])
    kernel = setup.kernel
    rho_v, rho_l, p_coex = (float(x) for x in thermo.binodal(fluid, T))
    total = fluid.replace(M=interface_theory.effective_gradient_coefficient(fluid, setup.H, dim,
                                                                             kernel))
    local = dict(
        tension_local=float(thermo.surface_tension(total, T)),
        tension_local_k=interface_theory.local_tension(fluid, T, setup.H, dim, setup.h, kernel),
        width_local=float(thermo.interface_width(total, T)),
        width_local_k=interface_theory.local_width(fluid, T, setup.H, dim, setup.h, kernel),
        p_coex=p_coex, rho_v=rho_v, rho_l=rho_l,
        stiffness=float(interface_theory.gradient_stiffness(fluid, rho_l, T, setup.h, setup.H,
                                                            dim, kernel)))
    try:
        mf = interface_theory.solve_planar(fluid, T, setup.h, setup.H, dim, length,
                                           mass_per_area=mass_per_area, kernel=kernel)
    except RuntimeError as exc:
        nan = float("nan")
        return SlabTheory(tension=nan, width_fit=nan, width_short=nan, pressure=nan,
                          profile=None, mean_field_error=str(exc), **local)
    half, mid = mf.z < 0.5 * length, len(mf.z) // 2
    return SlabTheory(
        tension=mf.tension,
        width_fit=fit_slab(mf.z, mf.rho, length, setup.axis).width_10_90,
        width_short=interface_theory.ten_ninety_width(
            mf.z[half], mf.rho_short[half], mf.rho_short[0], mf.rho_short[mid]),
        pressure=mf.pressure_vapour, profile=mf, **local,
    )


# ---------------------------------------------------------------- mechanics checks


def check_lattice_virial(result: CaseResult, dim: int, mass: float, n: int) -> None:
    """A uniform lattice at T = 1: the virial pressure is the EOS pressure and isotropic."""
    fluid = water()
    state = lattice_state((n,) * dim, spacing(mass, 1.0, dim), mass)
    model = Model(fluid, 2.0, 4.0, backend="cython", neighbour_method="cells")
    state.u[:] = model.internal_energy(np.full(state.n, 1.0), model.long_density(state))
    fields = model.evaluate(state)
    p = stress.pressure_tensor(state, stress.pair_forces(state, fields, model))
    scale = float(fields.p_rep.mean() + np.abs(fields.p_long).mean())
    eos = float(fields.pressure.mean())
    result.check(f"lattice {dim}D: (virial - EOS pressure) / (p_rep + |p_long|)",
                 (float(np.trace(p)) / dim - eos) / scale, 0.0, 0.02, relative=False,
                 detail=f"{state.n} particles of mass {mass} on a square/cubic lattice at "
                        f"density 1, T = 1: virial {np.trace(p) / dim:.5g}, EOS (p_short + "
                        f"p_long of the particles) {eos:.5g}. The total is a difference of "
                        "two pressures twenty times larger, each a lattice sum of its kernel "
                        "(h/dx = 2.7 in 3D, 4.5 in 2D): tolerance 2% of their sum.")
    result.check(f"lattice {dim}D: isotropic", float(np.ptp(np.diag(p))) / scale, 0.0, 1e-9,
                 relative=False,
                 detail="spread of the diagonal over p_rep + |p_long|; zero by the cubic "
                        "symmetry, to round-off")


def check_pair_forces(result: CaseResult, sim) -> None:
    """sum_j F_ij / m_i of :func:`vdwsph.stress.pair_forces` reproduces the backend's acc."""
    # A fresh evaluation: sim.fields() after a kick-drift-kick step holds the
    # rates at the predicted v and u, not those of the state itself.
    state = sim.state
    fields = sim.model.evaluate(state)
    acc = stress.pair_accelerations(state, stress.pair_forces(state, fields, sim.model))
    err = float(np.abs(acc - fields.acc).max() / np.abs(fields.acc).max())
    result.check("pair forces reproduce the backend's acceleration", err, 0.0, 1e-10,
                 relative=False,
                 detail="max |sum_j F_ij/m_i - acc_i| / max |acc| on an equilibrated slab "
                        "(viscosity and the square gradient on); round-off")


# ---------------------------------------------------------------- the case


def _run_one(run: SlabRun, ctx: Context) -> tuple[SlabSummary, SlabTheory, object]:
    setup = run.setup
    samples, sim = run_slab(setup, run.equilibrate, run.windows, run.window_steps)
    length = float(setup.box[setup.axis])
    mass_per_area = float(sim.state.m.sum()) / (float(np.prod(setup.box)) / length)
    theory = slab_theory(setup, mass_per_area)
    summary = summarise(samples, setup, margin=theory.width_local, blocks=5)
    ctx.log(f"{run.label}: sigma {summary.tension:.4g} +- {summary.tension_err:.2g} "
            f"(mean field {theory.tension:.4g}), width {summary.width_fit:.3g} "
            f"({theory.width_fit:.3g}), K(rho_l) {theory.stiffness:.3g}")
    return summary, theory, sim


def _checks(result: CaseResult, run: SlabRun, s: SlabSummary, t: SlabTheory) -> None:
    """The checks named in ``run.checks`` (a check against a mean field that has no solution
    fails, naming why)."""
    label, on = run.label, run.checks
    if t.profile is None and on & {"sigma", "width", "pressure"}:
        result.check(f"{label}: the planar mean field exists", 1.0, 0.0, 0.0, relative=False,
                     detail=t.mean_field_error or "")
    if "sigma" in on:
        result.check(f"{label}: sigma vs mean field", s.tension, t.tension, SIGMA_TOL,
                     unit="tension",
                     detail="theory: interface_theory.solve_planar for the same period and "
                            f"mass per area; measured +- {s.tension_err:.3g} (block standard "
                            "error). " + SIGMA_TOL_TEXT)
    if "sigma_local" in on:
        result.check(f"{label}: sigma vs square gradient (M_total)", s.tension,
                     t.tension_local, SIGMA_LOCAL_TOL, unit="tension",
                     detail="theory: thermo.surface_tension(fluid.replace(M=M + M_H)), "
                            "M_H = a <r^2>_H / d. " + SIGMA_LOCAL_TOL_TEXT)
    if "width" in on:
        result.check(f"{label}: 10-90 width, h-smoothed rho(z)", s.width_short, t.width_short,
                     WIDTH_TOL, unit="length",
                     detail="mass density smoothed with the projected h kernel (the "
                            "summation density's profile) against the mean field's rho_h. "
                            + WIDTH_TOL_TEXT.format(err=s.width_short_err))
    if "flat" in on:
        result.check(f"{label}: P_N flat across the interfaces", s.p_normal_spread, 0.0,
                     FLAT_TOL, relative=False,
                     detail="max |P_N(z) - P_N| / P_N of the Irving-Kirkwood profile with the "
                            "collisions' flux; mechanical equilibrium. " + FLAT_TOL_TEXT)
    if "pressure" in on:
        result.check(f"{label}: P_N vs mean-field pressure", s.p_normal, t.pressure,
                     PRESSURE_TOL, unit="pressure",
                     detail="the mean field's bulk pressure for this box. " + PRESSURE_TOL_TEXT)


SIGMA_TOL_TEXT = ("Tolerance 10%: bulk phases of a particle arrangement at rest hold a frozen "
                  "shear stress (the table's anisotropies); seeds of one slab scatter by "
                  "+-4% about +5%.")
SIGMA_LOCAL_TOL_TEXT = ("Tolerance 15%: the local theory omits the repulsion's K_h, -9% of sigma "
                        "at T_c and -10 to -12% at T = 0.95-1.05.")
WIDTH_TOL_TEXT = ("Tolerance 10%: the two interfaces of a run differ by a few percent "
                  "(this run: +- {err:.2g}).")
FLAT_TOL_TEXT = "Tolerance 1%: the noise of the window averages is 0.1-0.4%."
PRESSURE_TOL_TEXT = ("Tolerance 3%: summation densities of particles differ from the "
                     "continuum's by about a percent.")


def _tables(result: CaseResult):
    sig = result.table("Surface tension (virial route) against theory", [
        "slab", "N", "sigma", "+-", "sigma w/o collisions", "mean field",
        "square gradient M_total", "with K_h(rho)", "K(rho_l) / M_total", "checks"])
    width = result.table("Interface width (10-90) and bulk state", [
        "slab", "tanh fit of rho", "mean field (fit)", "h-smoothed rho", "mean field rho_h",
        "square gradient M_total", "with K_h(rho)", "rho_v", "rho_l", "binodal rho_v",
        "binodal rho_l"])
    mech = result.table("Mechanics", [
        "slab", "P_N", "mean-field p", "p_coex", "P_N spread", "P_N - P_T vapour",
        "P_N - P_T liquid", "collisions' part of P_N", "collisions per step"])
    return sig, width, mech


def _add_rows(tables, run: SlabRun, s: SlabSummary, t: SlabTheory, n: int,
              collisions_per_step: float) -> None:
    sig, width, mech = tables
    sig.add(run.label, n, s.tension, s.tension_err, s.tension_no_collisions,
            t.tension, t.tension_local, t.tension_local_k,
            t.stiffness / interface_theory.effective_gradient_coefficient(
                water(), run.setup.H, run.setup.dim, run.setup.kernel),
            ", ".join(sorted(run.checks)) or "no")
    width.add(run.label, s.width_fit, t.width_fit, s.width_short, t.width_short,
              t.width_local, t.width_local_k, s.rho_v, s.rho_l, t.rho_v, t.rho_l)
    mech.add(run.label, s.p_normal, t.pressure, t.p_coex, s.p_normal_spread,
             s.anisotropy_vapour, s.anisotropy_liquid, s.p_collisions, collisions_per_step)


def _profile_figure(out: Path, run: SlabRun, s: SlabSummary, t: SlabTheory) -> str:
    name = "interface_profile.png"
    with saved_figure(out / name, 2, 1, figsize=(7.5, 7), sharex=True) as (_, (top, bottom)):
        mf = t.profile
        length = float(run.setup.box[run.setup.axis])
        top.plot(s.z, s.density, ".", ms=4, color="0.5", label="SPH: mass per volume (bins)")
        top.plot(s.fine_z, s.density_short, "-", label="SPH: h-smoothed")
        top.plot(mf.z, mf.rho, "--", label="mean field rho")
        top.plot(mf.z, mf.rho_short, ":", label="mean field rho_h")
        total = water().replace(M=interface_theory.effective_gradient_coefficient(
            water(), run.setup.H, run.setup.dim))
        half = 0.5 * length - 0.5 * s.liquid_length
        z = mf.z
        local = np.where(z < 0.5 * length,
                         thermo.interface_profile(total, run.setup.temperature, z - half),
                         thermo.interface_profile(total, run.setup.temperature, length - half - z))
        top.plot(z, local, "-.", lw=0.8, label="square gradient M_total")
        top.set_ylabel("density")
        top.set_title(f"{run.label}: slab profile")
        top.legend(fontsize=8)
        bottom.plot(s.z, s.normal, "-", label="P_N (Irving-Kirkwood, with collisions)")
        bottom.plot(s.z, s.tangential, "-", lw=0.5, color="0.6", label="P_T")
        bottom.plot(s.z, _smooth_periodic(s.tangential, s.z, length, run.setup),
                    "-", label="P_T smoothed over h")
        bottom.axhline(t.pressure, color="k", ls=":", label="mean-field p")
        bottom.set_xlabel("z (2.81 nm)")
        bottom.set_ylabel("pressure")
        bottom.legend(fontsize=8)
    return name


def _smooth_periodic(values: np.ndarray, z: np.ndarray, length: float,
                     setup: SlabSetup) -> np.ndarray:
    """A profile convolved with the projected h kernel (display only)."""
    from validation.slabs import smoothed

    return smoothed(np.asarray(values), length, setup.h, setup.dim, setup.kernel)


def _tension_figure(out: Path, points: list[tuple[SlabRun, SlabSummary]], curve_t: np.ndarray,
                    ) -> str:
    fluid = water()
    name = "interface_tension.png"
    with saved_figure(out / name, figsize=(7, 4.5)) as (_, ax):
        for dim in sorted({run.setup.dim for run, _ in points}):
            h, H = points[0][0].setup.h, points[0][0].setup.H
            total = fluid.replace(M=interface_theory.effective_gradient_coefficient(fluid, H, dim))
            mean_field = [interface_theory.solve_planar(fluid, T, h, H, dim, 60.0).tension
                          for T in curve_t]
            ax.plot(curve_t, mean_field, "-", label=f"mean field ({dim}D)")
            ax.plot(curve_t, thermo.surface_tension(total, curve_t), "--",
                    label=f"square gradient M_total ({dim}D)")
            ax.plot(curve_t, [interface_theory.local_tension(fluid, T, H, dim, h) for T in curve_t],
                    ":", label=f"with K_h(rho) ({dim}D)")
            mine = [(run.setup.temperature, s) for run, s in points
                    if run.setup.dim == dim and run.setup.kernel == "lucy"]
            ax.errorbar([T for T, _ in mine], [s.tension for _, s in mine],
                        [s.tension_err for _, s in mine], fmt="o", label=f"SPH slabs ({dim}D)")
        ax.set_xlabel("T (562 K)")
        ax.set_ylabel("sigma")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    return name


NOTES = [
    "Cohesion is a pair potential (V = -a sum_ij m_i m_j W(r_ij, H)); its gradient expansion "
    "gives M_H = a <r^2>_H / d with <r^2>_H = H^2/4 (3D) and 5 H^2/28 (2D), by quadrature: "
    "M_H = 9.92e4 in 3D (119 M) and 1.06e5 in 2D for H = 4.",
    "The h-smoothed repulsion is not a small correction: at fixed T the SPH forces derive from "
    "sum_i m_i psi(rho_i), whose expansion adds K_h(rho) = -(<r^2>_h/d) k_b T b/(1 - rho b)^2. "
    "Relative to M_H that is (h/H)^2 k_b T b / (a (1 - rho b)^2): 1/6 at the critical point and "
    "0.3-0.8 in the liquid at T = 1-0.7, so square-gradient theory with M_total overestimates "
    "sigma by 10% near T_c and by 16% at T = 0.7. The mean field without the expansion (solved "
    "exactly, vdwsph.interface_theory.solve_planar) joins the K_h(rho) theory as T -> T_c "
    "(0.2% apart at T = 1.13) and is the reference of the checks.",
    "Which density: the mass per volume rho is narrower than the summation density rho_h = "
    "W_h * rho (3D, T = 1: 10-90 widths 5.81 and 6.01), and the tanh fit of the binned mass "
    "density sits between; each simulated width is compared with the same measure of the mean "
    "field.",
    "Lucy's kernel is positive definite only in 1D: in 2D and 3D its transform has negative "
    "lobes (first zero k h = 15.79 and 9.56), and there the model's continuum is unstable. A "
    "disordered liquid clusters at the hard-collision distance; the bounces then carry part of "
    "the pressure, which the virial includes here (the table gives their share: without it "
    "P_N is not flat in 3D).",
    "A particle arrangement at rest is not a fluid: it can hold a uniform shear stress, and the "
    "bulk phases' P_N - P_T (table) adds (L_phase/2) times itself to the mechanical tension. "
    "It is a few tens of pressure units in the resolved 2D slabs and limits the virial route "
    "near T_c, where 2 sigma / L is only a few percent of p.",
    "Resolution: a lone particle already has the density m W(0, h) (0.080 in 2D at m = 0.2, "
    "0.104 in 3D at m = 0.4). The 2D slab at T = 0.9 (vapour spacing 1.6 h) is a table row; "
    "the 3D slab at the paper's mass is checked at T = 0.7 for sigma and the width only: its "
    "liquid is resolved, its vapour nearly empty, so P_N is not the vapour pressure there.",
    "Collisions and the frozen structure relax slowly near T_c: at T = 1.05 the virial tension "
    "of a 2D slab falls from +17% to -2% of the mean field between 3000 and 6000 steps.",
    "The recommended settings of a flowing liquid (Wendland C4, h = 2.2, H = 3, glass, "
    "shifting) have H/h = 1.36. The liquid's gradient stiffness K(rho_l) = M + M_H + K_h(rho_l) "
    "(table) is negative below H/h = interface_theory.stiffness_ratio (1.81 at T = 0.7, 1.41 at "
    "0.9): the repulsion's smoothing over h outweighs the cohesion's over H, the continuum "
    "liquid gains free energy from density waves a kernel long, and at T = 0.7 the planar mean "
    "field has no smooth solution (its band-limited stationary profiles depend on the band, "
    "sigma 1.67e4 to 1.40e4 for k h < 7 to 12, with the liquid's pressure off the vapour's). "
    "The slab at T = 0.7 is then a table row, and its sigma the reference of the 'drops' case "
    "for drops of the same numerics; at T = 0.9 the mean field exists and is checked on the "
    "slab of mass 0.15, whose vapour is resolved (with mass 0.4 it is not: a table row).",
    "The block standard error is the noise of one arrangement, not the uncertainty: four "
    "seeds of the test-size slab (2D, T = 1, 9 x 32, 3000 steps) gave sigma +1.3, +8.0, +2.3 "
    "and +6.9% off the mean field, with block errors of 0.5%. The frozen arrangement differs "
    "from seed to seed; this scatter is what SIGMA_TOL allows for.",
]


def interface(ctx: Context) -> CaseResult:
    """Planar slabs: width and mechanical surface tension against theory."""
    result = CaseResult("interface", "Planar interface: width and mechanical surface tension")
    runs = ctx.pick(LEVELS)
    result.parameters = {
        "runs": [{"label": r.label, "box": list(r.setup.box), "mass": r.setup.mass,
                  "hard_collision": r.setup.hard_collision, "h": r.setup.h, "H": r.setup.H,
                  "dt": r.setup.dt, "equilibrate": r.equilibrate, "windows": r.windows,
                  "window_steps": r.window_steps, "threads": r.setup.threads,
                  "checks": sorted(r.checks)} for r in runs],
        "backend": "cython", "neighbours": "cells", "thermostat": "rescale",
        "integrator": "kick_drift_kick",
    }
    check_lattice_virial(result, 2, 0.2, 24)
    check_lattice_virial(result, 3, 0.4, 12)
    tables = _tables(result)
    points, reference = [], None
    for k, run in enumerate(runs):
        summary, theory, sim = _run_one(run, ctx)
        if k == 0:
            check_pair_forces(result, sim)
        _add_rows(tables, run, summary, theory, sim.state.n,
                  sim.integrator.collisions / max(sim.state.step, 1))
        _checks(result, run, summary, theory)
        points.append((run, summary))
        if theory.profile is not None and (reference is None or run.setup.temperature == 1.0):
            reference = (run, summary, theory)
    result.figures.append(_profile_figure(ctx.out, *reference))
    curve_t = np.linspace(0.7, 1.12, ctx.pick({"test": 4, "quick": 8, "full": 12}))
    result.figures.append(_tension_figure(ctx.out, points, curve_t))
    ref_run, ref_s, ref_t = reference
    result.headline = {
        "slab": ref_run.label,
        "sigma (virial)": ref_s.tension,
        "sigma mean field": ref_t.tension,
        "sigma square gradient M_total": ref_t.tension_local,
        "width h-smoothed": ref_s.width_short,
        "width mean field rho_h": ref_t.width_short,
    }
    result.notes.extend(NOTES)
    return result
