"""The largest stable time step of the paper's scene against particle mass and temperature.

For each (mass, T): a jittered lattice at the paper's mean density 0.4 in a
box of side about 10 (mass 0.4: the paper's 1000 particles), the full water
model, Heun steps, hard collisions at 0.6 and the rescale thermostat
holding T (as in the scene).  A trial time step is stable when a run over a
fixed simulated time (at least ``min_steps`` steps) neither trips the
stability guard (:class:`vdwsph.StabilityError`, non-finite rates) nor lets
the kinetic energy exceed the thermal energy sum m c_v T (velocities are not
thermostatted, so a numerical instability shows there).  The step is found
by doubling or halving from the model's estimate, then by geometric
bisection, and is shown beside ``Model.stable_time_step``.

The integrator is called directly: :meth:`vdwsph.Simulation.run` refuses a
step above the model's estimate.
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.record import Context, Result, save_figure
from benchmarks.systems import lattice_state, make_model, paper_fluid, set_temperature
from vdwsph import StabilityError
from vdwsph.controls import RescaleThermostat
from vdwsph.integrate import make_integrator

NAME = "timestep"
TITLE = "Largest stable time step against mass and temperature"
BACKEND = "fortran"
THREADS = 2

SIZES = {
    "smoke": {"masses": [0.4], "temperatures": [1.5], "t_run": 5e-4, "bisections": 1,
              "min_steps": 3},
    "quick": {"masses": [0.4, 0.8], "temperatures": [0.5, 1.5], "t_run": 5e-3,
              "bisections": 2, "min_steps": 10},
    "full": {"masses": [0.2, 0.4, 0.8], "temperatures": [0.5, 1.0, 1.5, 3.0], "t_run": 1e-2,
             "bisections": 4, "min_steps": 20},
}
MAX_FACTOR = 64.0


def _stable(model, state0, temperature: float, dt: float, cfg: dict) -> bool:
    state = state0.copy()
    model.neighbours.invalidate()
    integrator = make_integrator("heun", model, hard_collision=0.6)
    thermostat = RescaleThermostat(model.fluid, temperature)
    bound = model.fluid.c_v * temperature * float(state.m.sum())
    steps = max(math.ceil(cfg["t_run"] / dt), cfg["min_steps"])
    try:
        for _ in range(steps):
            thermostat.dt = dt
            integrator.step(state, dt, thermostat)
            kinetic = 0.5 * float(np.dot(state.m, np.einsum("ij,ij->i", state.v, state.v)))
            if not kinetic <= bound:
                return False
    except StabilityError:
        return False
    return True


def largest_step(model, state, temperature: float, start: float, cfg: dict) -> tuple[float, int]:
    """Largest stable step found (scaled time) and the number of trial runs."""
    trials = 1
    if _stable(model, state, temperature, start, cfg):
        lo, hi = start, None
        while hi is None and lo * 2 <= start * MAX_FACTOR:
            trials += 1
            if _stable(model, state, temperature, lo * 2, cfg):
                lo *= 2
            else:
                hi = lo * 2
        if hi is None:
            return lo, trials
    else:
        lo, hi = None, start
        while lo is None and hi / 2 >= start / MAX_FACTOR:
            trials += 1
            if _stable(model, state, temperature, hi / 2, cfg):
                lo = hi / 2
            else:
                hi /= 2
        if lo is None:
            return 0.0, trials
    for _ in range(cfg["bisections"]):
        mid = math.sqrt(lo * hi)
        trials += 1
        if _stable(model, state, temperature, mid, cfg):
            lo = mid
        else:
            hi = mid
    return lo, trials


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    res = Result(NAME, TITLE, parameters={"backend": BACKEND, "threads": THREADS,
                                          "density": 0.4, "h": 2.0, "H": 4.0,
                                          "integrator": "heun", "hard_collision": 0.6, **cfg})
    table = res.table("Largest stable dt (scaled time) and the model's estimate", [
        "mass", "N", "T", "largest stable dt", "Model.stable_time_step", "limiting cause",
        "ratio", "trial runs"])
    records = []
    for mass in cfg["masses"]:
        n_side = round(10.0 * (0.4 / mass) ** (1.0 / 3.0))
        for temperature in cfg["temperatures"]:
            model = make_model(paper_fluid(), BACKEND, method="all_pairs", threads=THREADS)
            state = set_temperature(lattice_state(n_side, 0.4, mass=mass), model, temperature)
            limits = model.stable_time_step(state, model.evaluate(state))
            cause, estimate = min(limits.items(), key=lambda kv: kv[1])
            dt_max, trials = largest_step(model, state, temperature, estimate, cfg)
            records.append({"mass": mass, "T": temperature, "dt": dt_max, "estimate": estimate})
            table.add(mass, state.n, temperature, dt_max, estimate, cause, dt_max / estimate,
                      trials)
            ctx.log(f"{NAME}: m {mass}, T {temperature}: {dt_max:.3g} (estimate {estimate:.3g})")
    paper = [r for r in records if r["mass"] == 0.4]
    if paper:
        res.headline["largest stable dt, mass 0.4"] = ", ".join(
            f"T = {r['T']:g}: {r['dt']:.3g}" for r in paper)
    res.headline["largest stable dt / estimate, range"] = [
        min(r["dt"] / r["estimate"] for r in records),
        max(r["dt"] / r["estimate"] for r in records)]
    res.notes.append("The scene's dt = 1e-4 is compared against these; stability is judged over "
                     f"t = {cfg['t_run']:g} only, so slowly growing instabilities can pass.")
    res.figures.append(save_figure(ctx.out, NAME, lambda ax: _draw(ax, records)))
    return res


def _draw(ax, records: list[dict]) -> None:
    for k, mass in enumerate(sorted({r["mass"] for r in records})):
        sel = sorted((r["T"], r["dt"], r["estimate"]) for r in records if r["mass"] == mass)
        t, dt, est = zip(*sel, strict=True)
        ax.plot(t, dt, "o-", color=f"C{k}", label=f"largest stable, m = {mass}")
        ax.plot(t, est, "s--", color=f"C{k}", label=f"Model.stable_time_step, m = {mass}")
    ax.axhline(1e-4, color="grey", lw=0.8, label="scene dt 1e-4")
    ax.set_yscale("log")
    ax.set_xlabel("temperature T")
    ax.set_ylabel("time step")
    ax.legend(fontsize=7)
