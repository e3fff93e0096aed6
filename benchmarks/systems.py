"""The particle systems the benchmarks run: jittered lattices, the paper's scene, an ideal gas.

Scaled units throughout: length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns.  Mass densities are mass/length^3; with the paper's
particle mass 0.4 a mass density of 0.4 is one particle per unit volume.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vdwsph import Fluid, Model, State, lattice, load_scene, water
from vdwsph.controls import Thermostat
from vdwsph.integrate import Integrator
from vdwsph.scene import Scene

__all__ = [
    "PAPER_MASS",
    "EXAMPLES",
    "paper_fluid",
    "lattice_state",
    "set_temperature",
    "make_model",
    "run_steps",
    "total_energy",
    "pairs_within",
    "paper_scene",
]

PAPER_MASS = 0.4
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def paper_fluid(**changes: float) -> Fluid:
    """The water preset of the paper's scene, with optional changes (scaled units)."""
    return water().replace(**changes) if changes else water()


def lattice_state(
    n_side: int, density: float, mass: float = PAPER_MASS, jitter: float = 0.1, seed: int = 1
) -> State:
    """n_side^3 particles of ``mass`` on a jittered simple cubic lattice in a periodic cube.

    The lattice spacing (mass/density)^(1/3) gives the mean mass ``density``;
    each coordinate is jittered uniformly by +-``jitter`` (seeded).  Velocities
    and energies are zero: set u with :func:`set_temperature`.
    """
    return lattice.lattice_state((n_side,) * 3, lattice.spacing(mass, density, 3), mass,
                                 jitter, seed)


def set_temperature(state: State, model: Model, temperature: float) -> State:
    """Set u so that every particle is at ``temperature`` (u = c_v T - a rho_L); returns state."""
    rho_long = model.long_density(state)
    state.u[:] = model.internal_energy(np.full(state.n, temperature), rho_long)
    return state


def make_model(
    fluid: Fluid, backend: object, h: float = 2.0, H: float = 4.0, method: str = "cells",
    skin: float = 0.3, threads: int = 1, av_alpha: float = 0.0, av_beta: float = 0.0,
) -> Model:
    """A :class:`Model` with the given numerics and ``threads``.

    ``backend``: a name (the model makes its own instance), a backend
    instance, or an object with the backend's methods (a
    :class:`~benchmarks.timing.TimedBackend`); an instance's thread count is
    set to ``threads``.
    """
    return Model(fluid, h, H, backend=backend, neighbour_method=method, skin=skin,
                 av_alpha=av_alpha, av_beta=av_beta, threads=threads)


def run_steps(
    integrator: Integrator, state: State, dt: float, n: int,
    thermostat: Thermostat | None = None,
) -> None:
    """Advance ``n`` steps calling the integrator directly (no time-step check).

    :class:`vdwsph.Simulation` refuses a step above the model's stability
    estimate; the time-step benchmark needs to go beyond it.
    """
    for _ in range(n):
        if thermostat is not None:
            thermostat.dt = dt
        integrator.step(state, dt, thermostat)


def total_energy(state: State) -> float:
    """sum_i m_i (v_i^2/2 + u_i), the energy the pair sums conserve."""
    return float(np.dot(state.m, 0.5 * np.einsum("ij,ij->i", state.v, state.v) + state.u))


def pairs_within(
    state: State, offsets: NDArray[np.int64], nbrs: NDArray[np.int32], radius: float,
    chunk: int = 5_000_000,
) -> int:
    """Number of listed pairs with minimum-image distance below ``radius``."""
    counts = np.diff(offsets)
    rows = np.repeat(np.arange(state.n, dtype=np.int64), counts)
    box, per = state.box, state.periodic
    total = 0
    for start in range(0, len(rows), chunk):
        i = rows[start:start + chunk]
        j = nbrs[start:start + chunk]
        d = state.x[i] - state.x[j]
        d[:, per] -= box[per] * np.rint(d[:, per] / box[per])
        total += int(np.count_nonzero(np.einsum("ij,ij->i", d, d) < radius * radius))
    return total


def paper_scene(overrides: list[str] | tuple[str, ...] = ()) -> Scene:
    """examples/quench.toml (the paper's 3D quench) with scene-key overrides.

    At the scene's dt = 1e-4 fixed (``numerics.adaptive_dt = false`` unless the
    overrides say otherwise): the benchmarks count and time steps of that dt.
    """
    path = EXAMPLES / "quench.toml"
    return load_scene(path if path.exists() else "quench",
                      overrides=["numerics.adaptive_dt=false", *overrides])
