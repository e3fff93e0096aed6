"""Validation case "drops": the Laplace pressure jump of 3D drops against 2 sigma / R.

Drops of several radii (built and sampled as described below) at T = 0.7 with the paper's
numerics (m = 0.4, h = 2, H = 4, collisions at 0.6).  The pressure jump
Delta p = p_in - p_out is measured by the virial route: the Irving-Kirkwood
tensor (with the collisions' flux) averaged over a central sphere, and over
the box outside a larger sphere.  For a fluid drop in mechanical equilibrium
the sphere average is P_N at the sphere's radius, which falls from p_in to
p_out across an interface as wide as the density's 10-90 width w plus the
cohesion's range H: p_in is taken from the sphere (w + H)/2 inside the
equimolar radius R.  The particles' local EOS pressure gives a second,
non-mechanical estimate for the table.

Theory: Laplace's law Delta p = 2 sigma / R with sigma of the planar
interface from the model's continuum mean field
(:func:`vdwsph.interface_theory.solve_planar`, which the "interface" case
checks against a 3D slab with these numerics at the full level) and, as a
table column, square-gradient theory with M_total.  T = 0.7 keeps the
interface narrow (w = 2.4) so that R / w reaches 3-4 at affordable sizes;
its vapour is nearly empty (unresolved), which changes p_out, not Delta p.

Laplace's law is the R >> w limit; the first correction is -2 delta / R with
the Tolman length delta, a fraction of w.  It is checked only where the
sphere of p_in keeps a radius of 3 (smaller drops are table rows).  A check
that holds for any drop in mechanical equilibrium, solid or fluid: the
box-averaged virial pressure equals the pressure outside (the virial theorem
of a body in a uniform surrounding pressure).

Building and sampling (:func:`drop_state`, :class:`DropSampler`): the liquid
is the set of sites of a cubic lattice at the binodal liquid density nearest
the centre, as many as the sphere's mass needs; the vapour a cubic lattice at
the binodal vapour density outside it; rescale thermostat.  Each window
records the sphere-averaged virial pressures for a range of radii, p_out, the
particles' EOS pressures and the radial mass density about the drop's centre
(mass-weighted circular mean on each axis).

Scaled units: pressure 4438 Pa, tension 1.247e-5 N/m, length 2.81 nm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from validation.interfaces import recommended_slab
from validation.record import CaseResult, Context, saved_figure
from validation.slabs import SlabSetup, collision_window, make_simulation, run_slab, summarise
from vdwsph import interface_theory, lattice, stress, thermo, water
from vdwsph.blocks import block_average
from vdwsph.initial import lattice_positions
from vdwsph.model import Model
from vdwsph.simulation import Simulation
from vdwsph.state import State

__all__ = [
    "DropSetup",
    "drop_state",
    "drop_centre",
    "DropSamples",
    "DropSampler",
    "DropSummary",
    "equimolar_radius",
    "summarise_drop",
    "run_drop",
    "DropRun",
    "LEVELS",
    "drops",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DropSetup:
    """A drop of nominal radius ``radius`` in a periodic cube of side ``box`` (scaled units)."""

    radius: float
    box: float
    temperature: float = 0.7
    mass: float = 0.4
    h: float = 2.0
    H: float = 4.0
    dt: float = 1e-4
    hard_collision: float = 0.6
    jitter: float = 0.05
    seed: int = 1
    backend: str = "cython"
    threads: int = 1
    kernel: str = "lucy"
    glass: bool = False  # the liquid's particles from a glass instead of the jittered lattice
    shifting: tuple[float, int] | None = None  # (strength, every): vdwsph.shifting

    def numerics(self) -> SlabSetup:
        """The same numerics as a slab set-up (its scene builds the model)."""
        return SlabSetup(dim=3, temperature=self.temperature, box=(self.box,) * 3,
                         slab_width=0.5 * self.box, mass=self.mass, h=self.h, H=self.H,
                         dt=self.dt, hard_collision=self.hard_collision, jitter=self.jitter,
                         seed=self.seed, backend=self.backend, threads=self.threads,
                         kernel=self.kernel, shifting=self.shifting)

    @property
    def label(self) -> str:
        """The numerics in a few words."""
        start = "glass" if self.glass else "lattice"
        shift = ("" if self.shifting is None
                 else f", shifting {self.shifting[0]:g}/{self.shifting[1]}")
        return f"{self.kernel} h = {self.h:g}, H = {self.H:g}, {start}{shift}"


def _cubic_sites(side: float, density: float, mass: float) -> Array:
    """Sites of the cubic lattice of about ``density`` filling the cube of ``side``."""
    n = max(1, round(side / lattice.spacing(mass, density, 3)))
    return lattice_positions([side] * 3, (n, n, n))


def drop_state(setup: DropSetup, model: Model) -> State:
    """Initial drop: liquid sites inside the sphere, vapour sites outside, jittered.

    The liquid holds round((4/3) pi R^3 rho_l / m) particles (the sites of a
    liquid lattice nearest the centre); vapour sites closer than half their
    spacing to the sphere are left out.  u is set so that every particle is at
    T (u = c_v T - a rho_L).
    """
    rho_v, rho_l, _ = thermo.binodal(model.fluid, setup.temperature)
    side, centre = setup.box, np.full(3, 0.5 * setup.box)
    rng = np.random.default_rng(setup.seed)
    if setup.glass:  # a periodic glass cube 2 R + 2 across around the centre
        from vdwsph.glass import glass_positions

        cube = min(2 * setup.radius + 2.0, side)
        liquid = glass_positions([cube] * 3, round(cube**3 * rho_l / setup.mass), rng)
        liquid += centre - 0.5 * cube
    else:
        liquid = _cubic_sites(side, rho_l, setup.mass)
    count = round(4 / 3 * np.pi * setup.radius**3 * rho_l / setup.mass)
    order = np.argsort(np.linalg.norm(liquid - centre, axis=1), kind="stable")
    liquid = liquid[order[:count]]
    vapour = _cubic_sites(side, rho_v, setup.mass)
    spacing = side / round(side / lattice.spacing(setup.mass, rho_v, 3))
    vapour = vapour[np.linalg.norm(vapour - centre, axis=1) > setup.radius + 0.5 * spacing]
    if setup.glass:
        vapour = np.mod(vapour + rng.uniform(-setup.jitter, setup.jitter, vapour.shape), side)
        x = np.concatenate([liquid, vapour])
    else:
        x = np.concatenate([liquid, vapour])
        x = np.mod(x + rng.uniform(-setup.jitter, setup.jitter, x.shape), side)
    n = len(x)
    state = State(x, np.zeros_like(x), np.zeros(n), np.full(n, setup.mass), np.full(3, side),
                  np.ones(3, dtype=bool))
    state.u[:] = model.internal_energy(np.full(n, setup.temperature), model.long_density(state))
    return state


def drop_centre(state: State) -> Array:
    """Centre of the drop: the mass-weighted circular mean of each coordinate."""
    angle = 2 * np.pi * state.x / state.box
    z = np.einsum("i,ia->a", state.m, np.exp(1j * angle))
    return np.mod(np.angle(z) / (2 * np.pi) * state.box, state.box)


def _distances(state: State, centre: Array) -> Array:
    rel = state.x - centre
    rel -= state.box * np.rint(rel / state.box)
    return np.sqrt(np.einsum("ia,ia->i", rel, rel))


@dataclass
class DropSamples:
    """Per-window measurements (see the module docstring).

    ``sphere_p[w][k]`` is the trace pressure averaged over the sphere of radius
    ``radii[k]`` (for a fluid drop in mechanical equilibrium that is P_N there:
    p_in inside, p_out beyond the interface), ``eos_p[w][k]`` the mean local
    EOS pressure of the particles inside it; ``p_out`` and ``p_out_eos`` the
    same outside ``r_out``.
    """

    r_out: float
    shell_edges: Array
    radii: Array
    sphere_p: list[Array] = field(default_factory=list)
    eos_p: list[Array] = field(default_factory=list)
    p_out: list[float] = field(default_factory=list)
    p_out_eos: list[float] = field(default_factory=list)
    p_box: list[float] = field(default_factory=list)
    shells: list[Array] = field(default_factory=list)
    collisions: list[int] = field(default_factory=list)


class DropSampler:
    """Runs a drop simulation in windows, measuring pressures in and out and rho(r)."""

    def __init__(self, sim: Simulation, r_out: float, shell_width: float = 0.25,
                 radius_step: float = 0.5):
        side = float(sim.state.box.min())
        if not 0 < r_out < 0.5 * side:
            raise ValueError(f"need 0 < r_out < L/2, got {r_out}, L = {side}")
        self.sim = sim
        edges = np.arange(0.0, 0.5 * side + 1e-12, shell_width)
        radii = np.arange(1.0, r_out + 1e-12, radius_step)
        self.samples = DropSamples(r_out, edges, radii)

    def window(self, steps: int) -> None:
        """Run ``steps`` steps recording collisions, then measure the end state."""
        sim, s = self.sim, self.samples
        log, impulses = collision_window(sim, steps)
        state = sim.state
        fields = sim.fields()
        pairs = stress.pair_forces(state, fields, sim.model)
        centre = drop_centre(state)
        volume = float(np.prod(state.box))
        box_p = float(np.trace(stress.pressure_tensor(state, pairs, impulses))) / 3
        spheres = np.array([np.trace(stress.sphere_pressure(state, pairs, centre, radius,
                                                            impulses)) / 3
                            for radius in s.radii])
        outer_v = 4 / 3 * np.pi * s.r_out**3
        s.sphere_p.append(spheres)
        s.p_box.append(box_p)
        s.p_out.append((box_p * volume - spheres[-1] * outer_v) / (volume - outer_v))
        r = _distances(state, centre)
        local = fields.pressure
        s.eos_p.append(np.array([local[r < radius].mean() if np.any(r < radius) else np.nan
                                 for radius in s.radii]))
        s.p_out_eos.append(float(local[r > s.r_out].mean()))
        mass, _ = np.histogram(r, bins=s.shell_edges, weights=state.m)
        s.shells.append(mass / (4 / 3 * np.pi * np.diff(s.shell_edges**3)))
        s.collisions.append(len(log))


@dataclass(frozen=True)
class DropSummary:
    """Block-averaged drop results (scaled units).

    ``radius``: equimolar radius of the averaged rho(r), with ``rho_in`` the
    mean density (mass over volume) inside ``r_bulk`` and ``rho_out`` outside
    ``r_out``; ``r_in``: the sphere whose averaged pressure is p_in;
    ``dp``/``dp_err``: virial p_in - p_out and its standard error;
    ``dp_eos``/``dp_eos_err``: the EOS route; ``p_in``, ``p_out``, ``p_box``:
    virial pressures (inside, outside, whole box); ``radii``, ``sphere_p``:
    the sphere-averaged pressure against the sphere's radius.
    """

    radius: float
    r_in: float
    dp: float
    dp_err: float
    dp_eos: float
    dp_eos_err: float
    p_in: float
    p_out: float
    p_box: float
    rho_in: float
    rho_out: float
    samples: int
    r: Array
    density: Array
    radii: Array
    sphere_p: Array


def equimolar_radius(samples: DropSamples, state: State, r_bulk: float
                     ) -> tuple[float, float, float]:
    """(R_e, rho_in, rho_out): the equimolar radius from the mean radial density."""
    edges = samples.shell_edges
    rho = np.mean(samples.shells, axis=0)
    shell_v = 4 / 3 * np.pi * np.diff(edges**3)
    inner, outer = edges[1:] <= r_bulk, edges[:-1] >= samples.r_out
    rho_in = float(np.dot(rho[inner], shell_v[inner]) / shell_v[inner].sum())
    rho_out = float(np.dot(rho[outer], shell_v[outer]) / shell_v[outer].sum())
    volume, mass = float(np.prod(state.box)), float(state.m.sum())
    radius = (3 * (mass - rho_out * volume) / (4 * np.pi * (rho_in - rho_out))) ** (1 / 3)
    return radius, rho_in, rho_out


def summarise_drop(samples: DropSamples, state: State, r_bulk: float, depth: float,
                   blocks: int = 5) -> DropSummary:
    """Block averages, with p_in from the sphere ``depth`` inside the equimolar surface.

    ``r_bulk`` bounds the shells whose mean density is rho_in; the sphere of
    p_in is the largest sampled one within R_e - depth (at least the smallest).
    """
    radius, rho_in, rho_out = equimolar_radius(samples, state, r_bulk)
    k = max(0, int(np.searchsorted(samples.radii, radius - depth, side="right")) - 1)
    sphere = np.array(samples.sphere_p)
    eos = np.array(samples.eos_p)
    dp, dp_err = block_average(sphere[:, k] - np.array(samples.p_out), blocks)
    dpe, dpe_err = block_average(eos[:, k] - np.array(samples.p_out_eos), blocks)
    edges = samples.shell_edges
    return DropSummary(
        radius=radius, r_in=float(samples.radii[k]), dp=dp, dp_err=dp_err, dp_eos=dpe,
        dp_eos_err=dpe_err, p_in=float(sphere[:, k].mean()),
        p_out=float(np.mean(samples.p_out)), p_box=float(np.mean(samples.p_box)),
        rho_in=rho_in, rho_out=rho_out, samples=len(samples.p_out),
        r=0.5 * (edges[1:] + edges[:-1]), density=np.mean(samples.shells, axis=0),
        radii=samples.radii, sphere_p=sphere.mean(axis=0))


def run_drop(setup: DropSetup, equilibrate: int, windows: int, window_steps: int,
             r_out: float) -> tuple[DropSamples, Simulation]:
    """Build the drop, equilibrate, sample ``windows`` windows of ``window_steps`` steps."""
    total = equilibrate + windows * window_steps
    numerics = setup.numerics()
    sim = make_simulation(numerics, total)
    sim = make_simulation(numerics, total, drop_state(setup, sim.model))
    sim.run(equilibrate)
    sampler = DropSampler(sim, r_out)
    for _ in range(windows):
        sampler.window(window_steps)
    return sampler.samples, sim


# ---------------------------------------------------------------- the case

TEMPERATURE = 0.7


@dataclass(frozen=True)
class DropRun:
    """One drop of the case: set-up and steps."""

    setup: DropSetup
    equilibrate: int
    windows: int
    window_steps: int = 100


def _drop(radius: float, equilibrate: int, windows: int, threads: int, **numerics) -> DropRun:
    """A drop of nominal radius R in a cube of side 2R + 12 (3 H at H = 4; room for the
    vapour); ``numerics``: other DropSetup fields."""
    box = 2 * radius + 12.0
    return DropRun(DropSetup(radius=radius, box=box, temperature=TEMPERATURE, threads=threads,
                             **numerics), equilibrate, windows)


def _recommended(radius: float, equilibrate: int, windows: int, threads: int) -> DropRun:
    """A drop at the recommended settings of a flowing liquid (validation.liquid), dt 2e-4.

    The planar mean field has no solution for these numerics at T = 0.7 (a negative
    gradient stiffness, see validation.interfaces): its sigma is the 3D slab's of the same
    numerics (``slab`` of :data:`LEVELS`)."""
    from validation.liquid import RECOMMENDED as r

    return _drop(radius, equilibrate, windows, threads, kernel=r["kernel"], h=r["h"], H=r["H"],
                 glass=r["glass"], hard_collision=r["hard"], dt=2e-4, shifting=r["shifting"])


LEVELS: dict[str, dict] = {
    "test": {"drops": [_drop(4.0, 800, 5, 1)], "slab": None},
    "quick": {"drops": [_drop(6.5, 1200, 6, 2)], "slab": None},
    "full": {"drops": [*(_drop(R, 1200, 8, 2) for R in (5.0, 6.5, 7.5)),
                       *(_recommended(R, 1200, 8, 2) for R in (5.0, 6.5, 7.5))],
             "slab": (recommended_slab(TEMPERATURE, 2), 2000, 10)},
}
"""Drops per level (nominal radii; the drop takes up most of the sparse vapour and
grows by about 10%).  ``slab``: optionally (SlabSetup, equilibrate, windows) of a 3D
slab whose sigma the drops of the same numerics are compared with too (the "interface"
case runs that slab at the full level): the recommended settings of a flowing liquid,
for which the mean field has no solution at T = 0.7."""

LAPLACE_TOL = 0.15
"""Delta p against 2 sigma / R for R >= 2 w: the Tolman correction -2 delta/R is a few
percent for |delta| up to w/4, and the frozen stress of the clustered liquid
scatters Delta p by a few percent more (compare the seeds and radii in the table)."""

VIRIAL_TOL = 0.05
"""Box-averaged virial pressure against p_out, relative to Delta p: zero in mechanical
equilibrium; the window noise of p_out over Delta p is about a percent."""

MIN_INNER_RADIUS = 3.0
"""Laplace's law is checked where the sphere of p_in, (w + H)/2 inside the equimolar
surface (w the 10-90 width of the density, H the cohesion's range, over which the
pressure tensor's interface extends), still has this radius (about 370 particles)."""


def _measure(run: DropRun, width: float) -> tuple[DropSummary, object]:
    """Run one drop; p_in from the sphere (w + H)/2 inside its equimolar surface."""
    s = run.setup
    r_out = min(s.radius + 1.5 * width + 0.5 * s.H, 0.5 * s.box - 0.5)
    samples, sim = run_drop(s, run.equilibrate, run.windows, run.window_steps, r_out)
    summary = summarise_drop(samples, sim.state, r_bulk=max(1.5, s.radius - width),
                             depth=0.5 * (width + s.H))
    return summary, sim


def _figure(out: Path, rows: list[tuple[DropRun, DropSummary]], sigma: float,
            sigma_slab: float | None) -> str:
    name = "drops_laplace.png"
    with saved_figure(out / name, 1, 3, figsize=(14, 4)) as (_, (left, middle, right)):
        for _, s in rows:
            left.plot(s.r, s.density, "-", label=f"R = {s.radius:.2f}")
            middle.plot(s.radii, s.sphere_p, "o-", ms=3, label=f"R = {s.radius:.2f}")
            middle.axvline(s.r_in, color=middle.lines[-1].get_color(), ls=":", lw=0.8)
        left.set_xlabel("r (2.81 nm)")
        left.set_ylabel("mass density")
        left.legend(fontsize=8)
        middle.set_xlabel("sphere radius")
        middle.set_ylabel("sphere-averaged virial pressure")
        middle.legend(fontsize=8)
        inv = np.linspace(0.0, 1.1 / min(s.radius for _, s in rows), 50)
        right.plot(inv, 2 * sigma * inv, "-", label="2 sigma / R (mean field)")
        if sigma_slab is not None:
            right.plot(inv, 2 * sigma_slab * inv, "--", label="2 sigma / R (3D slab)")
        right.errorbar([1 / s.radius for _, s in rows], [s.dp for _, s in rows],
                       [s.dp_err for _, s in rows], fmt="o", label="virial Delta p")
        right.plot([1 / s.radius for _, s in rows], [s.dp_eos for _, s in rows], "s",
                   mfc="none", label="EOS Delta p")
        right.set_xlabel("1 / R")
        right.set_ylabel("Delta p")
        right.legend(fontsize=8)
    return name


def _numerics_key(setup: DropSetup | SlabSetup) -> tuple[str, float, float]:
    return (setup.kernel, setup.h, setup.H)


def drops(ctx: Context) -> CaseResult:
    """Laplace pressure jump of 3D drops against 2 sigma / R."""
    result = CaseResult("drops", "Drops: Laplace pressure jump against 2 sigma / R")
    level = ctx.pick(LEVELS)
    fluid = water()
    theories: dict[tuple[str, float, float], tuple[float, float, float]] = {}

    def theory(setup: DropSetup) -> tuple[float, float, float]:
        """(sigma of the planar mean field, its 10-90 width, square-gradient sigma) of the
        drop's numerics.  Where the mean field has no solution its sigma is NaN and the
        width is square-gradient theory's with M_total."""
        key = _numerics_key(setup)
        if key not in theories:
            total = fluid.replace(M=interface_theory.effective_gradient_coefficient(
                fluid, setup.H, 3, setup.kernel))
            try:
                mf = interface_theory.solve_planar(fluid, TEMPERATURE, setup.h, setup.H, 3,
                                                   40.0, kernel=setup.kernel)
            except RuntimeError as exc:
                ctx.log(f"{setup.label}: no planar mean field ({exc})")
                sigma = float("nan")
                w = interface_theory.local_width(fluid, TEMPERATURE, setup.H, 3,
                                                 kernel=setup.kernel)
            else:
                half = mf.z < 0.5 * mf.length
                sigma = mf.tension
                w = interface_theory.ten_ninety_width(mf.z[half], mf.rho[half], mf.rho[0],
                                                      mf.rho[len(mf.z) // 2])
            theories[key] = (sigma, w, float(thermo.surface_tension(total, TEMPERATURE)))
        return theories[key]

    sigma_mf, width, sigma_local = theory(level["drops"][0].setup)
    result.parameters = {
        "temperature": TEMPERATURE, "mass": 0.4, "h": 2.0, "H": 4.0, "hard_collision": 0.6,
        "dt": 1e-4, "backend": "cython", "neighbours": "cells",
        "drops": [{"radius": r.setup.radius, "box": r.setup.box, "settings": r.setup.label,
                   "equilibrate": r.equilibrate, "windows": r.windows,
                   "window_steps": r.window_steps, "threads": r.setup.threads}
                  for r in level["drops"]],
        "mean-field width (10-90, mass density)": width,
    }
    sigma_slab, slab_key = None, None
    if level["slab"] is not None:
        setup, equilibrate, windows = level["slab"]
        slab_key = _numerics_key(setup)
        samples, _ = run_slab(setup, equilibrate, windows, 100)
        slab = summarise(samples, setup, margin=interface_theory.local_width(
            fluid, TEMPERATURE, setup.H, 3, kernel=setup.kernel))
        sigma_slab = slab.tension
        label = f"{setup.kernel} h = {setup.h:g}, H = {setup.H:g}"
        result.headline[f"sigma 3D slab (virial), {label}"] = sigma_slab
        result.headline[f"sigma 3D slab block error, {label}"] = slab.tension_err
        ctx.log(f"3D slab at T = {TEMPERATURE}, {label}: sigma {sigma_slab:.4g} "
                f"+- {slab.tension_err:.2g}")
    table = result.table("Pressure jump of drops at T = 0.7", [
        "settings", "nominal R", "box", "N", "R (equimolar)", "R / w", "R_in",
        "Delta p (virial)", "+-",
        "Delta p (EOS)", "2 sigma/R mean field", "2 sigma/R M_total", "2 sigma/R 3D slab",
        "p_in", "p_out", "rho_in", "rho_out", "box virial p"])
    rows = []
    for run in level["drops"]:
        sigma_run, width_run, sigma_local_run = theory(run.setup)
        s, sim = _measure(run, width_run)
        p_box = s.p_box
        same_slab = sigma_slab is not None and _numerics_key(run.setup) == slab_key
        slab_laplace = 2 * sigma_slab / s.radius if same_slab else float("nan")
        if run.setup.kernel == "lucy":
            rows.append((run, s))
        else:
            reference = sigma_run if np.isfinite(sigma_run) else sigma_slab
            result.headline[f"{run.setup.label}, R {s.radius:.3g}: Delta p / (2 sigma / R)"] = (
                s.dp / (2 * reference / s.radius) if reference is not None else float("nan"))
        laplace = 2 * sigma_run / s.radius
        ctx.log(f"drop {run.setup.label} R = {s.radius:.3g}: Delta p {s.dp:.4g} "
                f"+- {s.dp_err:.2g}, 2 sigma / R = {laplace:.4g} (mean field), "
                f"{slab_laplace:.4g} (3D slab)")
        table.add(run.setup.label, run.setup.radius, run.setup.box, sim.state.n, s.radius,
                  s.radius / width_run, s.r_in, s.dp, s.dp_err, s.dp_eos, laplace,
                  2 * sigma_local_run / s.radius, slab_laplace,
                  s.p_in, s.p_out, s.rho_in, s.rho_out, p_box)
        tag = f"R = {s.radius:.2f}"
        if run.setup.kernel != "lucy":
            tag = f"{run.setup.label}, {tag}"
        result.check(f"{tag}: box virial pressure = p_out", (p_box - s.p_out) / s.dp, 0.0,
                     VIRIAL_TOL, relative=False,
                     detail="(box-averaged virial pressure - pressure outside R_out) / Delta "
                            "p; the virial theorem of a body at rest in a uniform pressure "
                            "(any drop in mechanical equilibrium). Tolerance 5%: window noise.")
        if s.r_in >= MIN_INNER_RADIUS and np.isfinite(laplace):
            result.check(f"{tag}: Laplace, Delta p vs 2 sigma/R (mean field)", s.dp, laplace,
                         LAPLACE_TOL, unit="pressure",
                         detail="sigma of the planar mean field at T = 0.7 (3D kernels), R the "
                                f"equimolar radius, R / w = {s.radius / width_run:.2f}, p_in over "
                                f"the sphere of radius {s.r_in:g}. Tolerance 15%: Tolman's "
                                "-2 delta/R at R of 3-4 w, the clustered liquid's frozen "
                                "stress (seeds scatter by 5%) and the mean field's 3% "
                                "dependence on its band of modes at this T.")
        if s.r_in >= MIN_INNER_RADIUS and same_slab:
            result.check(f"{tag}: Laplace, Delta p vs 2 sigma/R (3D slab)", s.dp,
                         slab_laplace, LAPLACE_TOL, unit="pressure",
                         detail="sigma measured on a 3D slab with the same numerics "
                                f"({sigma_slab:.4g}; the planar mean field has no solution "
                                "for them at T = 0.7). Tolerance 15% as above.")
    result.figures.append(_figure(ctx.out, rows, sigma_mf, None))
    largest = rows[-1][1]
    result.headline.update({
        "largest drop R": largest.radius,
        "Delta p (virial)": largest.dp,
        "2 sigma / R (mean field)": 2 * sigma_mf / largest.radius,
        "sigma mean field": sigma_mf,
        "sigma square gradient M_total": sigma_local,
    })
    result.notes.extend([
        "Laplace's law is the R >> w limit: here R / w is 2-3 (w = 10-90 width of the mean "
        "field's mass density, 2.4 at T = 0.7), so corrections of order 2 delta / R (Tolman) "
        "are a few percent and lie inside the tolerance, not resolved by it.",
        "The EOS route (mean p_short + p_long of the particles) overestimates Delta p: the "
        "liquid clusters at the hard-collision distance (Lucy's kernel is not positive "
        "definite in 3D), and the particles' local EOS pressure then is not the mechanical "
        "pressure, which includes the bounces.",
        "Square-gradient theory with M_total overestimates sigma at T = 0.7 by 16% (the "
        "repulsion's K_h and the gradient expansion at w ~ H); the mean field does not.",
        "The sphere-averaged pressure falls from the centre on: the pressure tensor's "
        "interface is about w + H wide, so a drop needs R of about 6 before a sphere of radius "
        "3 lies inside it. Small drops carry a large frozen stress (at R = 3.9 the virial "
        "Delta p was 60% below 2 sigma / R in trial runs); four seeds of an R = 5.5 drop "
        "gave Delta p 2-10% below 2 sigma / R.",
    ])
    return result
