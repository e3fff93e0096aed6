"""Planar liquid slabs in coexistence with their vapour: set-up, runs, and what they measure.

A slab is the bundled scene's set-up (particles init "slab": a liquid lattice
at the binodal density between two vapour lattices, normal to the last axis,
in the middle of an elongated periodic box) written as a scene here
(:func:`scene_text`), held at its temperature by the rescale thermostat.
After an equilibration stretch it is sampled in one of two ways:

- **frames** (:func:`run_frames`, the coexistence case): every few steps the
  particles' positions along the normal and their summation densities.
  :func:`bulk_densities` turns them into the mass per volume of the slab's
  core and of the far vapour (the two interfaces folded together about the
  slab's centre), with block errors over the frames, against the binodal.
- **windows** (:func:`run_slab` and :class:`SlabSampler`, the interface and
  drop cases): the pressure tensor of the box by the virial route
  (:mod:`vdwsph.stress`), pair forces at the end of each window plus the
  momentum flux of the hard collisions during it, and the Irving-Kirkwood
  profiles P_N(z), P_T(z) and rho(z), the slab re-centred at L/2 in every
  window.  :func:`summarise` gives the mechanical surface tension
  (L/2)(P_N - P_T) with a standard error, the bulk phases' own stress
  anisotropy (a frozen particle arrangement can hold shear stress; see
  :func:`bulk_anisotropy`), the normal pressure and how flat it is, the
  coexisting densities and the 10-90 width of the density profile.

Errors are block errors (:func:`vdwsph.blocks.block_average`).  Scaled units
throughout (length 2.81 nm, time 1 ns, temperature 562 K, density 562 kg/m^3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from vdwsph import interface_theory, kernels, stress, thermo
from vdwsph.analysis import fit_slab
from vdwsph.blocks import block_average
from vdwsph.fluid import Fluid
from vdwsph.model import Model
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import parse_scene
from vdwsph.simulation import Simulation
from vdwsph.state import State

__all__ = [
    "SlabSetup",
    "scene_text",
    "make_simulation",
    "profile_state",
    "circular_mean",
    "centre_shift",
    "SlabFrames",
    "run_frames",
    "slab_centre",
    "SlabDensities",
    "region_weights",
    "bulk_densities",
    "SlabSamples",
    "SlabSampler",
    "collision_window",
    "smoothed",
    "SlabSummary",
    "bulk_anisotropy",
    "summarise",
    "run_slab",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SlabSetup:
    """Geometry and numerics of a slab run (scaled units); the normal is the last axis.

    ``box`` holds the periodic box lengths (the transverse ones >= 2 (H + skin)
    for the neighbour search), ``slab_width`` the liquid's width along the
    normal; :meth:`centred` builds them from a slab width, the vapour's total
    length beside it (half on each side) and a transverse length.  ``fluid``
    holds [fluid] keys of the scene (default: the water preset's values).
    Steps are at the fixed ``dt`` (:func:`run_frames` may go adaptive, see there).
    ``kernel`` is ``numerics.kernel``; ``glass`` a glass start instead of the
    jittered lattice (``jitter`` then unused); ``liquid_density`` and
    ``vapour_density`` the starting densities (None: the binodal's).
    """

    temperature: float = 1.0
    dim: int = 3
    box: tuple[float, ...] = (10.0, 10.0, 40.0)
    slab_width: float = 16.0
    mass: float = 0.4
    h: float = 2.0
    H: float = 4.0
    dt: float = 1e-4
    hard_collision: float = 0.6
    jitter: float = 0.05
    seed: int = 1
    backend: str = "cython"
    threads: int = 1
    fluid: tuple[tuple[str, float], ...] = ()
    kernel: str = "lucy"
    glass: bool = False
    liquid_density: float | None = None  # None: the binodal's
    vapour_density: float | None = None
    shifting: tuple[float, int] | None = None  # (strength, every): vdwsph.shifting

    @classmethod
    def centred(cls, temperature: float, dim: int, slab_width: float, vapour: float,
                transverse: float, **numerics: object) -> SlabSetup:
        """A slab ``slab_width`` wide with ``vapour`` of vapour beside it, boxes ``transverse``
        across (each transverse axis); other fields by keyword."""
        return cls(temperature=temperature, dim=dim, slab_width=slab_width,
                   box=_box(dim, slab_width, vapour, transverse), **numerics)

    @property
    def axis(self) -> int:
        """The slab normal (the last axis)."""
        return self.dim - 1

    @property
    def length(self) -> float:
        """Box length along the slab normal."""
        return self.box[self.axis]

    @property
    def vapour(self) -> float:
        """Total length of vapour along the normal (half on each side of the slab)."""
        return self.length - self.slab_width

    def with_(self, **changes) -> SlabSetup:
        """A copy with some fields changed.

        Besides the fields, ``vapour`` and ``transverse`` (with or without
        ``slab_width``) rebuild the box as :meth:`centred` does.
        """
        vapour, transverse = changes.pop("vapour", None), changes.pop("transverse", None)
        if vapour is not None or transverse is not None:
            width = changes.get("slab_width", self.slab_width)
            changes["box"] = _box(self.dim, width,
                                  self.vapour if vapour is None else vapour,
                                  self.box[0] if transverse is None else transverse)
        return replace(self, **changes)

    def describe(self) -> str:
        """A one-line summary of the numerics that matter."""
        ratio = self.slab_width / self.H
        return (f"{self.dim}D, T = {self.temperature:g}, slab {self.slab_width:g} "
                f"(= {ratio:.2g} H), m = {self.mass:g}, h = {self.h:g}, H = {self.H:g}, "
                f"dt = {self.dt:g}")


def _box(dim: int, slab_width: float, vapour: float, transverse: float) -> tuple[float, ...]:
    return (float(transverse),) * (dim - 1) + (slab_width + vapour,)


def scene_text(setup: SlabSetup, steps: int) -> str:
    """The scene of a slab run of ``steps`` steps under the rescale thermostat."""
    fluid = "".join(f"{key} = {value!r}\n" for key, value in setup.fluid)
    box = ", ".join(f"{length!r}" for length in setup.box)
    start = "glass = true" if setup.glass else f"jitter = {setup.jitter!r}"
    for key in ("liquid_density", "vapour_density"):
        if getattr(setup, key) is not None:
            start += f"\n{key} = {getattr(setup, key)!r}"
    kernel = "" if setup.kernel == "lucy" else f'kernel = "{setup.kernel}"\n'
    return f"""
[domain]
dimension = {setup.dim}
box = [{box}]
boundary = "periodic"

[fluid]
preset = "water"
{fluid}
[particles]
init = "slab"
axis = "{'xyz'[setup.axis]}"
slab_width = {setup.slab_width!r}
mass = {setup.mass!r}
{start}
seed = {setup.seed}
temperature = {setup.temperature!r}

[numerics]
h = {setup.h!r}
H = {setup.H!r}
{kernel}dt = {setup.dt!r}
integrator = "kick_drift_kick"
hard_collision = {setup.hard_collision!r}
backend = "{setup.backend}"
threads = {setup.threads}
neighbours = "cells"

[[stage]]
name = "coexist"
steps = {max(steps, 1)}
thermostat = "rescale"
temperature = {setup.temperature!r}

[output]
frame_every = 0
log_every = 0
checkpoint_every = 0
"""


def make_simulation(setup: SlabSetup, steps: int = 1, state: State | None = None) -> Simulation:
    """The slab simulation (its own initial state, or ``state``), protocol ``steps`` long."""
    scene = parse_scene(scene_text(setup, steps), source=f"slab T={setup.temperature:g}")
    sim = simulation_from_scene(scene, state=state)
    if setup.shifting is not None:
        from vdwsph.shifting import shifting_updater

        strength, every = setup.shifting
        rho_v, rho_l, _ = thermo.binodal(sim.model.fluid, setup.temperature)
        sim.operations.add(shifting_updater(sim, strength, every,
                                            min_density=0.5 * float(rho_v + rho_l)))
    return sim


def profile_state(setup: SlabSetup, z: Array, rho: Array, model: Model) -> State:
    """Particles distributed as the mass-density profile rho(z), disordered across it.

    The normal coordinates are the quantiles (k + 1/2)/N of the profile's
    mass (so the binned profile is rho(z) to the particle mass), the
    transverse ones uniform random (``setup.seed``): a statistically isotropic
    start without a lattice, which a frozen arrangement would otherwise
    remember as a bulk shear stress.  ``z`` are cell centres of a periodic
    grid over the box; u is set so that every particle is at T (u = c_v T - a rho_L).
    """
    box = np.array(setup.box, dtype=np.float64)
    axis, dim = setup.axis, setup.dim
    length = float(box[axis])
    area = float(np.prod(box)) / length
    dz = length / len(z)
    cumulative = np.concatenate([[0.0], np.cumsum(rho) * dz * area])
    n = round(cumulative[-1] / setup.mass)
    edges = np.concatenate([[0.0], z + 0.5 * dz])
    targets = (np.arange(n) + 0.5) * (cumulative[-1] / n)
    x = np.empty((n, dim))
    x[:, axis] = np.interp(targets, cumulative, edges)
    rng = np.random.default_rng(setup.seed)
    for a in range(dim):
        if a != axis:
            x[:, a] = rng.uniform(0.0, box[a], n)
    state = State(x, np.zeros_like(x), np.zeros(n), np.full(n, setup.mass), box,
                  np.ones(dim, dtype=bool))
    rho_long = model.long_density(state)
    state.u[:] = model.internal_energy(np.full(n, setup.temperature), rho_long)
    return state


def circular_mean(z: Array, weights: Array, length: float) -> float:
    """Weighted circular mean of periodic coordinates ``z`` in [0, ``length``)."""
    angle = 2 * np.pi * z / length
    return float(np.angle(np.sum(weights * np.exp(1j * angle))) / (2 * np.pi) * length % length)


def centre_shift(state: State, axis: int) -> float:
    """Shift along ``axis`` that puts the mass's circular mean (the liquid) at L/2."""
    length = float(state.box[axis])
    return 0.5 * length - circular_mean(state.x[:, axis], state.m, length)


# ------------------------------------------------------------------ frames: bulk densities


@dataclass
class SlabFrames:
    """Frames of an equilibrated slab: positions along the normal and densities per frame."""

    setup: SlabSetup
    fluid: Fluid
    box: Array
    mass: Array
    z: list[Array]
    rho: list[Array]
    wall_time: float
    steps: int
    momentum_drift: float
    temperature: float

    @property
    def frames(self) -> int:
        return len(self.z)


def run_frames(setup: SlabSetup, equilibrate: int, sample: int, every: int,
               log=None) -> SlabFrames:
    """Equilibrate ``equilibrate`` steps, then take a frame every ``every`` steps for ``sample``
    steps (at least one frame); ``log(msg)`` reports progress.

    Steps are at ``setup.dt``, or adaptive where that is above 0.8 of the
    start's stability limit (:func:`_fit_time_step`).
    """
    frames = max(1, sample // every)
    sim = make_simulation(setup, equilibrate + sample)
    _fit_time_step(sim, setup.dt)
    t0 = time.perf_counter()
    sim.run(equilibrate)
    p0 = sim.state.m @ sim.state.v
    zs, rhos, temps = [], [], []
    for _ in range(frames):
        sim.run(every)
        fields = sim.fields()
        zs.append(sim.state.x[:, -1].copy())
        rhos.append(fields.rho.copy())
        temps.append(sim.observables()["mean_temperature"])
    wall = time.perf_counter() - t0
    drift = float(np.abs(sim.state.m @ sim.state.v - p0).max() / max(_momentum_scale(sim), 1e-300))
    if log is not None:
        adaptive = f" (adaptive dt, {sim.cfl:g} of the limit)" if sim.adaptive_dt else ""
        log(f"slab {setup.describe()}{adaptive}: N = {sim.state.n}, {sim.state.step} steps "
            f"in {wall:.1f} s")
    return SlabFrames(setup, sim.model.fluid, sim.state.box.copy(), sim.state.m.copy(), zs,
                      rhos, wall, sim.state.step, drift, float(np.mean(temps)))


def _fit_time_step(sim: Simulation, dt: float, safety: float = 0.8) -> None:
    """Step at ``dt``, or adaptively at ``safety`` times the stability limit where that is lower.

    Light particles thin the vapour's summation density and with it the
    conductive limit (0.125 h^2 rho_min c_v / lambda); a fixed dt above it
    would be refused.
    """
    limit = min(sim.model.stable_time_step(sim.state, sim.fields()).values())
    if dt > safety * limit:
        sim.adaptive_dt, sim.cfl = True, safety


def _momentum_scale(sim: Simulation) -> float:
    s = sim.state
    return float(np.sum(s.m * np.linalg.norm(s.v, axis=1)))


def slab_centre(z: Array, mass: Array, rho: Array, length: float) -> float:
    """Centre of the liquid along the normal: circular mean of the dense particles."""
    dense = rho > 0.5 * (rho.min() + rho.max())
    return circular_mean(z[dense], mass[dense], length)


@dataclass(frozen=True)
class SlabDensities:
    """Bulk densities of a sampled slab, against the binodal at its temperature.

    ``liquid``/``vapour``: mass per volume in the slab's core (distance from
    the centre below ``core``) and in the far vapour (distance above
    ``far``); ``*_err`` their standard errors from block averages over frames.
    ``liquid_sph``/``vapour_sph``: median summation density of the particles in
    those regions.  ``*_theory``: the Maxwell binodal.
    """

    temperature: float
    liquid: float
    liquid_err: float
    vapour: float
    vapour_err: float
    liquid_sph: float
    vapour_sph: float
    liquid_theory: float
    vapour_theory: float
    core: float
    far: float
    frames: int

    @property
    def liquid_error(self) -> float:
        """(liquid - binodal) / binodal."""
        return self.liquid / self.liquid_theory - 1.0

    @property
    def vapour_error(self) -> float:
        """(vapour - binodal) / binodal."""
        return self.vapour / self.vapour_theory - 1.0


def region_weights(d: Array, edge: float, taper: float, inside: bool) -> Array:
    """Smooth region weights: 1 well inside, 0 well outside, a cosine ramp of half-width
    ``taper`` around ``edge``.  ``inside`` selects d < edge (else d > edge).

    A sharp region edge counts whole lattice layers in or out and biases the
    mass per volume by up to a layer; a ramp wider than the layer spacing
    averages that away.
    """
    t = np.clip((d - (edge - taper)) / (2 * taper), 0.0, 1.0)
    w_in = 0.5 * (1.0 + np.cos(np.pi * t))
    return w_in if inside else 1.0 - w_in


def _region_density(d: Array, mass: Array, area: float, edge: float, taper: float,
                    inside: bool, half_length: float) -> float:
    """Mass per volume of the folded region selected by :func:`region_weights`."""
    grid = np.linspace(0.0, half_length, 4001)
    volume = 2.0 * area * np.trapezoid(region_weights(grid, edge, taper, inside), grid)
    return float(np.dot(mass, region_weights(d, edge, taper, inside)) / volume)


def bulk_densities(samples: SlabFrames, taper: float = 1.0) -> SlabDensities:
    """Bulk liquid and vapour densities of ``samples``.

    The core is the inner third of the liquid, the far vapour the outer half of
    the vapour on each side (at least a third of the slab's or a quarter of the
    vapour's width from the nominal interfaces), with edges ramped over
    +-``taper``.
    """
    s = samples.setup
    length = samples.box[-1]
    area = float(np.prod(samples.box[:-1]))
    core = max(taper, s.slab_width / 6)
    far = 0.5 * s.slab_width + 0.25 * s.vapour
    liquid, vapour, core_rho, far_rho = [], [], [], []
    for z, rho in zip(samples.z, samples.rho, strict=True):
        c = slab_centre(z, samples.mass, rho, length)
        d = np.abs((z - c + 0.5 * length) % length - 0.5 * length)
        liquid.append(_region_density(d, samples.mass, area, core, taper, True, 0.5 * length))
        vapour.append(_region_density(d, samples.mass, area, far, taper, False, 0.5 * length))
        core_rho.append(rho[d < core])
        far_rho.append(rho[d > far])
    rho_v, rho_l, _ = thermo.binodal(samples.fluid, s.temperature)
    far_all = np.concatenate(far_rho)
    liquid_mean, vapour_mean = block_average(liquid), block_average(vapour)
    return SlabDensities(
        temperature=s.temperature,
        liquid=liquid_mean.mean, liquid_err=liquid_mean.error,
        vapour=vapour_mean.mean, vapour_err=vapour_mean.error,
        liquid_sph=float(np.median(np.concatenate(core_rho))),
        vapour_sph=float(np.median(far_all)) if len(far_all) else float("nan"),
        liquid_theory=float(rho_l), vapour_theory=float(rho_v),
        core=float(core), far=float(far), frames=samples.frames,
    )


# ------------------------------------------------------------------ windows: pressure and profiles


@dataclass
class SlabSamples:
    """What :class:`SlabSampler` recorded, one row per window.

    Attributes:
        pressure: box pressure tensors with collisions, (W, d, d).
        pressure_no_collisions: the same without the collisions' flux.
        normal, tangential, density: profiles per window, (W, bins).
        collisions: bounces per window.
        fine_density: mass density in fine bins (``fine_edges``), per window.
        edges: bin edges along the normal (pressure and density profiles).
        box: box lengths.
        window_steps, dt: window length in steps and the time step.
    """

    edges: Array
    fine_edges: Array
    box: Array
    window_steps: int
    dt: float
    pressure: list[Array] = field(default_factory=list)
    pressure_no_collisions: list[Array] = field(default_factory=list)
    normal: list[Array] = field(default_factory=list)
    tangential: list[Array] = field(default_factory=list)
    density: list[Array] = field(default_factory=list)
    collisions: list[int] = field(default_factory=list)
    fine_density: list[Array] = field(default_factory=list)


def collision_window(sim: Simulation, steps: int) -> tuple[list, stress.Impulses]:
    """Run ``steps`` steps recording the hard collisions: their log and their momentum flux.

    The flux (:class:`vdwsph.stress.Impulses`) is averaged over the window's time.
    """
    sim.integrator.collision_log = []
    sim.run(steps)
    log, sim.integrator.collision_log = sim.integrator.collision_log, None
    return log, stress.Impulses.from_log(log, sim.state.dim, steps * sim.dt)


class SlabSampler:
    """Runs a slab simulation in windows and records pressure and density profiles."""

    def __init__(self, sim: Simulation, axis: int, bin_width: float = 0.5,
                 fine_width: float = 0.05):
        self.sim = sim
        self.axis = axis
        length = float(sim.state.box[axis])
        self.bins = max(8, round(length / bin_width))
        self.fine_bins = 2 * max(8, round(length / fine_width / 2))
        self.samples = SlabSamples(np.linspace(0.0, length, self.bins + 1),
                                   np.linspace(0.0, length, self.fine_bins + 1),
                                   sim.state.box.copy(), 0, sim.dt)

    def window(self, steps: int) -> None:
        """Run ``steps`` steps recording collisions, then sample the end state."""
        sim, s = self.sim, self.samples
        log, impulses = collision_window(sim, steps)
        state = sim.state
        pairs = stress.pair_forces(state, sim.fields(), sim.model)
        s.window_steps = steps
        s.pressure.append(stress.pressure_tensor(state, pairs, impulses))
        s.pressure_no_collisions.append(stress.pressure_tensor(state, pairs))
        s.collisions.append(len(log))
        shift = centre_shift(state, self.axis)
        moved = state.copy()
        moved.x[:, self.axis] = np.mod(moved.x[:, self.axis] + shift, state.box[self.axis])
        impulses.x[:, self.axis] += shift
        profile = stress.pressure_profile(moved, pairs, self.axis, self.bins, impulses)
        s.normal.append(profile.normal)
        s.tangential.append(profile.tangential)
        s.density.append(profile.density)
        fine, _ = np.histogram(moved.x[:, self.axis], bins=s.fine_edges, weights=moved.m)
        s.fine_density.append(fine / (float(np.prod(state.box)) / self.fine_bins))

    def run(self, windows: int, steps: int) -> SlabSamples:
        """``windows`` windows of ``steps`` steps each; returns the samples so far."""
        for _ in range(windows):
            self.window(steps)
        return self.samples


def smoothed(density: Array, length: float, support: float, dim: int,
             kernel: str = "lucy") -> Array:
    """A periodic profile convolved with the kernel of ``support`` projected on the axis.

    For a mass density this is the profile of the SPH summation density with
    that kernel (the mean field's ``rho_short`` for h, ``rho_long`` for H).
    """
    k = 2 * np.pi * np.fft.rfftfreq(len(density), length / len(density))
    w = kernels.fourier_transform(k, support, dim, kernel)
    return np.fft.irfft(np.fft.rfft(density) * w, n=len(density))


@dataclass(frozen=True)
class SlabSummary:
    """Block-averaged results of a slab run (scaled units).

    Attributes:
        tension, tension_err: mechanical sigma = (L/2)(P_N - P_T) of the box, with
            the collisions' flux, and its standard error.
        tension_no_collisions: the same without the collisions.
        tension_corrected: sigma less the bulk phases' own anisotropy (see
            :func:`bulk_anisotropy`), with ``tension_corrected_err``; a diagnostic
            only: bulk regions a few layers wide give noisy anisotropies.
        anisotropy_vapour, anisotropy_liquid: P_N - P_T in the bulk phases.
        p_normal, p_normal_err: P_N of the box.
        p_normal_spread: max |P_N(z) - P_N| of the averaged profile over P_N.
        rho_v, rho_l: plateau densities of the averaged mass-density profile.
        width_fit, width_fit_err: 10-90 width of the tanh fit of the binned
            profile (vdwsph.analysis.fit_slab) and its fit error.
        width_short, width_short_err: 10-90 width of the profile smoothed with
            the h kernel (the summation density's profile, from fine bins):
            the mean of the two interfaces and half their difference.
        liquid_length: Gibbs (equimolar) length of the liquid.
        p_collisions: the collisions' part of P_N (pressure).
        samples: number of windows.
        z, normal, tangential, density: averaged profiles (re-centred).
        fine_z, density_short: the h-smoothed mass density on the fine bins.
    """

    tension: float
    tension_err: float
    tension_no_collisions: float
    tension_corrected: float
    tension_corrected_err: float
    anisotropy_vapour: float
    anisotropy_liquid: float
    p_normal: float
    p_normal_err: float
    p_normal_spread: float
    rho_v: float
    rho_l: float
    width_fit: float
    width_fit_err: float
    width_short: float
    width_short_err: float
    liquid_length: float
    p_collisions: float
    samples: int
    z: Array
    normal: Array
    tangential: Array
    density: Array
    fine_z: Array
    density_short: Array


def _plateaus(z: Array, rho: Array, length: float, margin: float) -> tuple[Array, Array]:
    """Masks of the bulk vapour and liquid, ``margin`` away from the 50% crossings."""
    mid = 0.5 * (rho.min() + rho.max())
    liquid = rho > mid
    inside = z[liquid]
    lo, hi = float(inside.min()), float(inside.max())
    bulk_l = (z > lo + margin) & (z < hi - margin)
    bulk_v = (z < lo - margin) | (z > hi + margin)
    return bulk_v, bulk_l


def bulk_anisotropy(z: Array, normal: Array, tangential: Array, rho: Array, length: float,
                    margin: float) -> tuple[float, float, float]:
    """P_N - P_T in the bulk vapour and liquid, and the Gibbs length of the liquid.

    A fluid at rest has an isotropic bulk.  A particle arrangement that cannot
    flow can hold a uniform shear stress in each phase, which adds
    (L_phase / 2) times its anisotropy to (L/2)(P_N - P_T).  The phases are
    the bins further than ``margin`` from the 50% crossings; the liquid length
    is the equimolar one.  NaN where a phase has no bulk bins.
    """
    bulk_v, bulk_l = _plateaus(z, rho, length, margin)
    diff = normal - tangential
    d_v = float(diff[bulk_v].mean()) if bulk_v.any() else float("nan")
    d_l = float(diff[bulk_l].mean()) if bulk_l.any() else float("nan")
    rho_v = float(rho[bulk_v].mean()) if bulk_v.any() else float(rho.min())
    rho_l = float(rho[bulk_l].mean()) if bulk_l.any() else float(rho.max())
    mass = float(rho.mean()) * length
    liquid_length = (mass - rho_v * length) / (rho_l - rho_v)
    return d_v, d_l, liquid_length


def _plateau_values(z: Array, rho: Array, length: float, margin: float) -> tuple[float, float]:
    """Mean densities of the bulk phases; the tanh fit's where a phase has no bulk bins."""
    bulk_v, bulk_l = _plateaus(z, rho, length, margin)
    if not (bulk_v.any() and bulk_l.any()):
        fit = fit_slab(z, rho, length)
    rho_v = float(rho[bulk_v].mean()) if bulk_v.any() else fit.rho_v
    rho_l = float(rho[bulk_l].mean()) if bulk_l.any() else fit.rho_l
    return rho_v, rho_l


def _interface_widths(z: Array, rho: Array, rho_v: float, rho_l: float) -> tuple[float, float]:
    """10-90 widths of the rising (left) and falling (right) interfaces of a centred slab."""
    half = len(z) // 2
    left = interface_theory.ten_ninety_width(z[:half], rho[:half], rho_v, rho_l)
    right = interface_theory.ten_ninety_width(-z[half:][::-1], rho[half:][::-1], rho_v, rho_l)
    return left, right


def summarise(samples: SlabSamples, setup: SlabSetup, margin: float,
              blocks: int = 5) -> SlabSummary:
    """Block averages of the samples; ``margin``: distance of the bulk from the interfaces."""
    axis = setup.axis
    box, length = samples.box, float(samples.box[axis])
    p = np.array(samples.pressure)
    p0 = np.array(samples.pressure_no_collisions)
    sig = np.array([stress.slab_tension(x, box, axis) for x in p])
    sig0 = np.array([stress.slab_tension(x, box, axis) for x in p0])
    tension, tension_err = block_average(sig, blocks)
    p_n, p_n_err = block_average(p[:, axis, axis], blocks)
    z = 0.5 * (samples.edges[1:] + samples.edges[:-1])
    normal = np.mean(samples.normal, axis=0)
    tangential = np.mean(samples.tangential, axis=0)
    density = np.mean(samples.density, axis=0)
    d_v, d_l, l_liq = bulk_anisotropy(z, normal, tangential, density, length, margin)
    correction = 0.5 * (d_v * (length - l_liq) + d_l * l_liq)
    # per window, for the error of the corrected tension
    corrected = []
    for k in range(len(sig)):
        dv, dl, ll = bulk_anisotropy(z, samples.normal[k], samples.tangential[k], density,
                                     length, margin)
        corrected.append(sig[k] - 0.5 * (dv * (length - ll) + dl * ll))
    t_corr, t_corr_err = block_average(np.array(corrected), blocks)
    rho_v, rho_l = _plateau_values(z, density, length, margin)
    fit = fit_slab(z, density, length, axis)
    fit_err = 2 * float(np.arctanh(0.8)) * fit.w_err
    fine_z = 0.5 * (samples.fine_edges[1:] + samples.fine_edges[:-1])
    fine_h = smoothed(np.mean(samples.fine_density, axis=0), length, setup.h, setup.dim,
                      setup.kernel)
    short_v, short_l = _plateau_values(fine_z, fine_h, length, margin)
    left, right = _interface_widths(fine_z, fine_h, short_v, short_l)
    p_collisions = float(np.mean(p[:, axis, axis] - p0[:, axis, axis]))
    return SlabSummary(
        tension=tension, tension_err=tension_err, tension_no_collisions=float(sig0.mean()),
        tension_corrected=t_corr if np.isfinite(correction) else float("nan"),
        tension_corrected_err=t_corr_err,
        anisotropy_vapour=d_v, anisotropy_liquid=d_l, p_normal=p_n, p_normal_err=p_n_err,
        p_normal_spread=float(np.abs(normal - p_n).max() / abs(p_n)),
        rho_v=rho_v, rho_l=rho_l, width_fit=fit.width_10_90, width_fit_err=fit_err,
        width_short=0.5 * (left + right), width_short_err=0.5 * abs(left - right),
        liquid_length=l_liq,
        p_collisions=p_collisions,
        samples=len(sig), z=z, normal=normal, tangential=tangential, density=density,
        fine_z=fine_z, density_short=fine_h,
    )


def run_slab(setup: SlabSetup, equilibrate: int, windows: int, window_steps: int,
             bin_width: float = 0.5, profile: tuple[Array, Array] | None = None,
             ) -> tuple[SlabSamples, Simulation]:
    """Equilibrate ``equilibrate`` steps, then sample ``windows`` windows.

    The start is the scene's lattice slab, or with ``profile = (z, rho)`` a
    disordered slab with that mass-density profile (:func:`profile_state`).
    """
    total = equilibrate + windows * window_steps
    sim = make_simulation(setup, total)
    if profile is not None:
        sim = make_simulation(setup, total, profile_state(setup, *profile, sim.model))
    sim.run(equilibrate)
    sampler = SlabSampler(sim, setup.axis, bin_width)
    return sampler.run(windows, window_steps), sim
