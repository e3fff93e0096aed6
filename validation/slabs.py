"""Planar liquid slabs in coexistence with their vapour: set-up, equilibration, bulk densities.

A slab of liquid (normal along the last axis) sits in the middle of an
elongated periodic box, vapour on either side.  It starts from the binodal
densities on lattices (``init = "slab"``), is held at its temperature by the
rescale thermostat, and after an equilibration stretch is sampled every few
steps.  Each sample gives the mass-per-volume profile across the slab
(particle masses binned by distance from the slab's centre, so that the two
interfaces are averaged together) and the summation densities of the
particles.  Scaled units throughout (length 2.81 nm, density 562 kg/m^3).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np
from numpy.typing import NDArray

from vdwsph import thermo
from vdwsph.fluid import Fluid
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import Scene, parse_scene
from vdwsph.simulation import Simulation

__all__ = ["SlabSetup", "SlabSamples", "SlabDensities", "slab_scene", "run_slab", "densities"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SlabSetup:
    """Everything that defines one slab run (scaled units).

    ``thickness`` is the liquid slab's width along the normal, ``vapour`` the
    total length of vapour beside it (half on each side), ``transverse`` the
    periodic box length(s) across the slab, which the neighbour search needs
    >= 2 (H + skin).  ``M`` overrides the fluid's square-gradient coefficient
    (None keeps the water preset's).  Steps are at the fixed ``dt``.
    """

    T: float
    dim: int = 3
    thickness: float = 12.0
    vapour: float = 24.0
    transverse: float = 9.0
    mass: float = 0.4
    h: float = 2.0
    H: float = 4.0
    M: float | None = None
    dt: float = 1.5e-4
    equilibrate: int = 1500
    sample: int = 1500
    every: int = 50
    hard_collision: float = 0.6
    jitter: float = 0.05
    seed: int = 1
    backend: str = "cython"
    threads: int = 2

    @property
    def length(self) -> float:
        """Box length along the slab normal."""
        return self.thickness + self.vapour

    def with_(self, **changes: object) -> SlabSetup:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def describe(self) -> str:
        """A one-line summary of the numerics that matter."""
        ratio = self.thickness / self.H
        return (f"{self.dim}D, T = {self.T:g}, slab {self.thickness:g} (= {ratio:.2g} H), "
                f"m = {self.mass:g}, h = {self.h:g}, H = {self.H:g}, dt = {self.dt:g}")


def slab_scene(setup: SlabSetup) -> Scene:
    """The scene of a slab run: binodal slab at T, rescale thermostat at T throughout."""
    box = [setup.transverse] * (setup.dim - 1) + [setup.length]
    fluid_m = "" if setup.M is None else f"M = {setup.M!r}\n"
    steps = setup.equilibrate + setup.sample
    text = f"""
[domain]
dimension = {setup.dim}
box = {box!r}
boundary = "periodic"

[fluid]
preset = "water"
{fluid_m}
[particles]
init = "slab"
axis = "{'xyz'[setup.dim - 1]}"
slab_width = {setup.thickness!r}
mass = {setup.mass!r}
jitter = {setup.jitter!r}
seed = {setup.seed}
temperature = {setup.T!r}

[numerics]
h = {setup.h!r}
H = {setup.H!r}
dt = {setup.dt!r}
integrator = "verlet"
neighbours = "cells"
backend = "{setup.backend}"
threads = {setup.threads}
hard_collision = {setup.hard_collision!r}

[[stage]]
name = "coexist"
steps = {steps}
thermostat = "rescale"
temperature = {setup.T!r}

[output]
frame_every = 0
log_every = 0
checkpoint_every = 0
"""
    return parse_scene(text, source=f"slab T={setup.T:g}")


@dataclass
class SlabSamples:
    """Samples of an equilibrated slab: positions along the normal and densities per frame."""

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


def run_slab(setup: SlabSetup, log=None) -> SlabSamples:
    """Equilibrate the slab of ``setup`` and sample it; ``log(msg)`` reports progress."""
    sim = simulation_from_scene(slab_scene(setup))
    _fit_time_step(sim, setup.dt)
    t0 = time.perf_counter()
    sim.run(setup.equilibrate)
    p0 = sim.state.m @ sim.state.v
    zs, rhos, temps = [], [], []
    for _ in range(max(1, setup.sample // setup.every)):
        sim.run(setup.every)
        fields = sim.fields()
        zs.append(sim.state.x[:, -1].copy())
        rhos.append(fields.rho.copy())
        temps.append(sim.observables()["mean_temperature"])
    wall = time.perf_counter() - t0
    drift = float(np.abs(sim.state.m @ sim.state.v - p0).max() / max(_momentum_scale(sim), 1e-300))
    if log is not None:
        adaptive = f" (adaptive dt, {sim.dt_safety:g} of the limit)" if sim.adaptive else ""
        log(f"slab {setup.describe()}{adaptive}: N = {sim.state.n}, {sim.state.step} steps "
            f"in {wall:.1f} s")
    return SlabSamples(setup, sim.model.fluid, sim.state.box.copy(), sim.state.m.copy(), zs,
                       rhos, wall, sim.state.step, drift, float(np.mean(temps)))


def _fit_time_step(sim: Simulation, dt: float, safety: float = 0.8) -> None:
    """Step at ``dt``, or adaptively at ``safety`` times the stability limit where that is lower.

    Light particles thin the vapour's summation density and with it the
    conductive limit (0.125 h^2 rho_min c_v / lambda); a fixed dt above it
    would be refused.
    """
    limit = min(sim.model.stable_time_step(sim.state, sim.fields()).values())
    if dt > safety * limit:
        sim.adaptive, sim.dt_safety = True, safety


def _momentum_scale(sim: Simulation) -> float:
    s = sim.state
    return float(np.sum(s.m * np.linalg.norm(s.v, axis=1)))


def slab_centre(z: Array, mass: Array, rho: Array, length: float) -> float:
    """Centre of the liquid along the normal: circular mean of the dense particles."""
    dense = rho > 0.5 * (rho.min() + rho.max())
    angle = 2 * np.pi * z[dense] / length
    mean = np.angle(np.sum(mass[dense] * np.exp(1j * angle)))
    return float(mean / (2 * np.pi) * length % length)


def folded_profile(samples: SlabSamples, bin_width: float = 0.5) -> tuple[Array, Array, Array]:
    """Mass per volume against distance from the slab centre, per frame.

    Returns (distance bin centres, profile per frame (frames, bins), bin edges).
    Both halves of the box are folded onto one, so each bin at distance d
    collects the two layers at +-d.
    """
    length = samples.box[-1]
    area = float(np.prod(samples.box[:-1]))
    edges = np.arange(0.0, 0.5 * length + 1e-12, bin_width)
    if edges[-1] < 0.5 * length - 1e-9:
        edges = np.append(edges, 0.5 * length)
    volumes = 2.0 * area * np.diff(edges)
    profiles = []
    for z, rho in zip(samples.z, samples.rho, strict=True):
        c = slab_centre(z, samples.mass, rho, length)
        d = np.abs((z - c + 0.5 * length) % length - 0.5 * length)
        mass, _ = np.histogram(d, bins=edges, weights=samples.mass)
        profiles.append(mass / volumes)
    return 0.5 * (edges[1:] + edges[:-1]), np.array(profiles), edges


@dataclass(frozen=True)
class SlabDensities:
    """Bulk densities of a sampled slab, against the binodal at its temperature.

    ``liquid``/``vapour``: mass per volume in the slab's core (distance from
    the centre below ``core``) and in the far vapour (distance above
    ``far``); ``*_err`` their standard errors from block averages over frames.
    ``liquid_sph``/``vapour_sph``: median summation density of the particles in
    those regions.  ``*_theory``: the Maxwell binodal.
    """

    T: float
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

    def as_dict(self) -> dict[str, float]:
        return asdict(self) | {"liquid_error": self.liquid_error,
                               "vapour_error": self.vapour_error}


def block_error(values: Array, blocks: int = 5) -> float:
    """Standard error of the mean of correlated samples from ``blocks`` block means."""
    values = np.asarray(values, dtype=np.float64)
    n = len(values) // blocks
    if n < 1 or blocks < 2:
        return float("nan")
    means = values[: n * blocks].reshape(blocks, n).mean(axis=1)
    return float(means.std(ddof=1) / math.sqrt(blocks))


def window(d: Array, edge: float, taper: float, inside: bool) -> Array:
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
    """Mass per volume of the folded region selected by :func:`window`."""
    grid = np.linspace(0.0, half_length, 4001)
    volume = 2.0 * area * np.trapezoid(window(grid, edge, taper, inside), grid)
    return float(np.dot(mass, window(d, edge, taper, inside)) / volume)


def densities(samples: SlabSamples, taper: float = 1.0) -> SlabDensities:
    """Bulk liquid and vapour densities of ``samples``.

    The core is the inner third of the liquid, the far vapour the outer half of
    the vapour on each side (at least a third of the slab's or a quarter of the
    vapour's width from the nominal interfaces), with edges ramped over
    +-``taper``.
    """
    s = samples.setup
    length = samples.box[-1]
    area = float(np.prod(samples.box[:-1]))
    core = max(taper, s.thickness / 6)
    far = 0.5 * s.thickness + 0.25 * s.vapour
    liquid, vapour, core_rho, far_rho = [], [], [], []
    for z, rho in zip(samples.z, samples.rho, strict=True):
        c = slab_centre(z, samples.mass, rho, length)
        d = np.abs((z - c + 0.5 * length) % length - 0.5 * length)
        liquid.append(_region_density(d, samples.mass, area, core, taper, True, 0.5 * length))
        vapour.append(_region_density(d, samples.mass, area, far, taper, False, 0.5 * length))
        core_rho.append(rho[d < core])
        far_rho.append(rho[d > far])
    rho_v, rho_l, _ = thermo.binodal(samples.fluid, s.T)
    far_all = np.concatenate(far_rho)
    return SlabDensities(
        T=s.T,
        liquid=float(np.mean(liquid)), liquid_err=block_error(np.array(liquid)),
        vapour=float(np.mean(vapour)), vapour_err=block_error(np.array(vapour)),
        liquid_sph=float(np.median(np.concatenate(core_rho))),
        vapour_sph=float(np.median(far_all)) if len(far_all) else float("nan"),
        liquid_theory=float(rho_l), vapour_theory=float(rho_v),
        core=float(core), far=float(far), frames=samples.frames,
    )
