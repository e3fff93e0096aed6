"""Coexistence as an attractor with a variable smoothing length (issue 19).

``python -m validation.variable_h [--T 0.9 0.7] [--steps N] [--out DIR]``

Planar slabs in 3D with ``numerics.smoothing = "adaptive"``, each started away
from the Maxwell binodal on both sides: the liquid 5% low with the vapour at
half the binodal density, and the liquid 5% high with the vapour at twice it
(where twice lies inside the spinodal, 1.5 times).  Each run is followed in
time; the far-field vapour is measured as mass per volume (particles beyond
the liquid's edge by more than w + H_v, w the square-gradient 10-90 width,
H_v the vapour's long smoothing length) beside the median SPH summation
density of the same particles, the liquid as the mass per volume of the
slab's inner half.  The cost of a step is measured against fixed h at the
same N (the fixed h and H of the liquid).  Writes ``variable_h.json`` and
``variable_h.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from benchmarks.machine import machine_info
from vdwsph import thermo
from vdwsph.fluid import water
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import parse_scene

SCENE = """
[domain]
dimension = 3
box = [{W}, {W}, {Lz}]
boundary = "periodic"

[fluid]
preset = "water"

[particles]
init = "slab"
axis = "z"
slab_width = {slab}
mass = 0.4
liquid_density = {liquid}
vapour_density = {vapour}
jitter = 0.05
seed = {seed}
temperature = {T}

[numerics]
h = {h}
H = {H}
dt = {dt}
adaptive_dt = true
cfl = 0.8
integrator = "kick_drift_kick"
backend = "cython"
threads = 1
hard_collision = 0.5
{smoothing}

[[stage]]
steps = {steps}
thermostat = "rescale"
temperature = {T}

[output]
frame_every = 0
log_every = 0
checkpoint_every = 0
"""


@dataclass
class Run:
    """One slab run: its start, its time series and its end (scaled units)."""

    T: float
    start: str
    rho_v: float
    rho_l: float
    n: int
    steps: int
    time: list[float]
    vapour_mass: list[float]
    vapour_sph: list[float]
    liquid_mass: list[float]
    seconds_per_step: float
    fixed_seconds_per_step: float

    def final(self, series: list[float], tail: float = 0.3) -> float:
        """Mean over the last ``tail`` of the samples."""
        k = max(1, int(round(tail * len(series))))
        return float(np.mean(series[-k:]))


def scene_text(T: float, factor_v: float, factor_l: float, steps: int, W: float, slab: float,
               vapour_length: float, eta: float, adaptive: bool, seed: int = 1) -> str:
    rho_v, rho_l, _ = thermo.binodal(water(), T)
    h_liquid = eta * (0.4 / rho_l) ** (1 / 3)
    smoothing = f'smoothing = "adaptive"\neta = {eta}\nh_min = 0.6' if adaptive else ""
    return SCENE.format(W=W, Lz=slab + vapour_length, slab=slab, liquid=factor_l * rho_l,
                        vapour=factor_v * rho_v, seed=seed, T=T, h=round(h_liquid, 3),
                        H=round(1.5 * h_liquid, 3), dt=2e-4, steps=steps,
                        smoothing=smoothing)


def measure(sim, T: float, slab: float) -> tuple[float, float, float]:
    """(far-field vapour mass density, its median SPH density, liquid core mass density)."""
    st, f = sim.state, sim.fields()
    fluid = sim.model.fluid
    rho_v, rho_l, _ = thermo.binodal(fluid, T)
    z, Lz = st.x[:, 2], st.box[2]
    dense = f.rho > 0.5 * (rho_v + rho_l)
    angle = 2 * np.pi * z[dense] / Lz
    centre = np.angle(np.sum(st.m[dense] * np.exp(1j * angle))) / (2 * np.pi) * Lz % Lz
    d = np.abs((z - centre + 0.5 * Lz) % Lz - 0.5 * Lz)
    edge = float(np.percentile(d[dense], 98))
    w = float(thermo.interface_width(fluid, T))
    vapour_H = float(np.median(f.H[d > edge + 1.0])) if np.any(d > edge + 1.0) else 0.0
    far = d > edge + w + vapour_H
    area = st.box[0] * st.box[1]
    far_volume = area * max(Lz - 2 * (edge + w + vapour_H), 1e-12)
    core = d < 0.5 * edge  # the slab's inner half: length edge along z
    sph = float(np.median(f.rho[far])) if far.any() else float("nan")
    return float(st.m[far].sum() / far_volume), sph, float(st.m[core].sum() / (area * edge))


def run(T: float, start: str, steps: int, every: int, log=print) -> Run:
    rho_v, rho_l, _ = thermo.binodal(water(), T)
    spinodal_v = thermo.spinodal(water(), T)[0]
    if start == "low":
        fv, fl = 0.5, 0.95
    else:
        fv, fl = (2.0 if 2.0 * rho_v < 0.95 * spinodal_v else 1.5), 1.05
    eta = 1.8
    vapour_h = eta * (0.4 / (0.5 * rho_v)) ** (1 / 3)  # the thinnest vapour's h
    W = float(np.ceil(2 * (1.5 * vapour_h * 1.05 + 0.3)))
    slab, vapour_length = 8.0, 16.0
    text = scene_text(T, fv, fl, steps, W, slab, vapour_length, eta, True)
    sim = simulation_from_scene(parse_scene(text, source=f"slab T={T} {start}"))
    series: dict[str, list[float]] = {"time": [], "vm": [], "vs": [], "lm": []}

    def sample() -> None:
        vm, vs, lm = measure(sim, T, slab)
        series["time"].append(sim.state.time)
        series["vm"].append(vm)
        series["vs"].append(vs)
        series["lm"].append(lm)
        log(f"  T={T} {start} step {sim.state.step}: vapour {vm / rho_v:.3f} (sph "
            f"{vs / rho_v:.3f}) x binodal, liquid {lm / rho_l:.4f} x binodal, dt {sim.dt:.2e}")

    sample()
    t0 = time.perf_counter()
    for _ in range(steps // every):
        sim.run(every)
        sample()
    per_step = (time.perf_counter() - t0) / steps
    fixed = simulation_from_scene(parse_scene(scene_text(T, fv, fl, 60, W, slab, vapour_length,
                                                         eta, False), source="fixed"))
    fixed.run(10)
    t1 = time.perf_counter()
    fixed.run(50)
    fixed_per_step = (time.perf_counter() - t1) / 50
    return Run(T, f"vapour {fv:g} x, liquid {fl:g} x binodal", rho_v, rho_l, sim.state.n,
               steps, series["time"], series["vm"], series["vs"], series["lm"], per_step,
               fixed_per_step)


def report(runs: list[Run], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    doc = {"machine": machine_info(), "runs": [asdict(r) for r in runs]}
    (out / "variable_h.json").write_text(json.dumps(doc, indent=1))
    lines = ["# Variable smoothing length: slabs from both sides of the binodal", "",
             "3D, water preset, eta = 1.8, H/h = 1.5, Cython loops on one thread; far-field "
             "vapour as mass per volume beyond the liquid edge + w + H_v, and the median SPH "
             "density there; means of the last 30% of the samples.", "",
             "| T | start | N | steps | time (ns) | vapour start | vapour end | SPH end | "
             "liquid start | liquid end | s/step | fixed s/step |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(
            f"| {r.T:g} | {r.start} | {r.n} | {r.steps} | {r.time[-1]:.3f} | "
            f"{r.vapour_mass[0] / r.rho_v:.3f} | {r.final(r.vapour_mass) / r.rho_v:.3f} | "
            f"{r.final(r.vapour_sph) / r.rho_v:.3f} | {r.liquid_mass[0] / r.rho_l:.4f} | "
            f"{r.final(r.liquid_mass) / r.rho_l:.4f} | {r.seconds_per_step:.3f} | "
            f"{r.fixed_seconds_per_step:.3f} |")
    lines += ["", "Densities in units of the Maxwell binodal (vdwsph.thermo.binodal)."]
    (out / "variable_h.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m validation.variable_h")
    p.add_argument("--T", type=float, nargs="+", default=[0.9])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--starts", nargs="+", default=["low", "high"])
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = p.parse_args(argv)
    runs = []
    for T in args.T:
        for start in args.starts:
            runs.append(run(T, start, args.steps, args.every))
            report(runs, Path(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
