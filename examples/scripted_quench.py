"""A temperature quench scripted with the Python API alone (no scene file).

A jittered lattice of water vapour at mean density 0.4 is held at T = 1.5,
then quenched to T = 0.5 by a declared step in the thermostat target, and
written to ``scripted_quench.h5``.  Run: ``python examples/scripted_quench.py [steps]``.
"""

from __future__ import annotations

import sys

import numpy as np

from vdwsph import thermo
from vdwsph.controls import RescaleThermostat, Steps
from vdwsph.fluid import water
from vdwsph.model import Model
from vdwsph.output import attach_output
from vdwsph.simulation import Simulation
from vdwsph.state import State


def jittered_lattice(n_side: int, box: float, mass: float, jitter: float, seed: int) -> State:
    """Particles on a cubic lattice filling a periodic box, each moved by up to +-jitter."""
    rng = np.random.default_rng(seed)
    sites = (np.arange(n_side) + 0.5) * box / n_side
    x = np.stack(np.meshgrid(sites, sites, sites, indexing="ij"), -1).reshape(-1, 3)
    x = (x + rng.uniform(-jitter, jitter, x.shape)) % box
    n = len(x)
    return State(x, np.zeros_like(x), np.zeros(n), np.full(n, mass), np.full(3, box),
                 np.ones(3, bool))


def main(quench_steps: int = 3000) -> None:
    fluid = water()
    state = jittered_lattice(n_side=10, box=10.0, mass=0.4, jitter=0.1, seed=1)
    model = Model(fluid, h=2.0, H=4.0, backend="fortran", threads=2)
    state.u[:] = model.internal_energy(1.5, model.long_density(state))

    sim = Simulation(state, model, dt=1e-4, integrator="heun", hard_collision=0.6)
    equilibrate = 50
    sim.thermostat = RescaleThermostat(fluid, Steps((0, equilibrate), (1.5, 0.5)))
    out = attach_output(sim, "scripted_quench.h5", scene_text="", frame_every=100, log_every=10)
    sim.run(equilibrate)
    sim.run(quench_steps)
    out.close()

    rho = sim.fields().rho
    rho_v, rho_l, _ = thermo.binodal(fluid, 0.5)
    counts, edges = np.histogram(rho, bins=40)
    peak = 0.5 * (edges[counts.argmax()] + edges[counts.argmax() + 1])
    print(f"{sim.state.step} steps in {sim.wall_time:.1f} s")
    print(f"particle densities {rho.min():.3f} - {rho.max():.3f}, histogram peak {peak:.3f}")
    print(f"binodal at T = 0.5: vapour {rho_v:.4f}, liquid {rho_l:.4f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3000)
