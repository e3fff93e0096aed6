"""Cost of the liquid's options: Lucy against Wendland C2 and C4, and the glass start.

Each kernel runs at the smoothing length that gives it the neighbour count
it has at the settings compared (docs/kernels.md): Lucy h = 1.5 (the older
recommended settings, about 47 neighbours within h in the T = 0.7 liquid),
Wendland C2 h = 1.93 (C4's rms width at 2.2, about 100) and Wendland C4
h = 2.2 (the recommended settings, about 148); H = 3 for all.

- **peer problem** (benchmarks.peer's system: LAMMPS's sph/idealgas physics,
  8000 particles on a lattice at one particle per unit volume, h = H): each
  kernel's h scaled to the same neighbour count as in the liquid, i.e. by
  (n_peer / n_liquid)^(-1/3).  Blocks of steps per kernel take turns; the
  best block of each is kept; ratios to Lucy.
- **paper's scene** (examples/quench.toml, 1000 particles, quench to T = 0.5,
  at its fixed dt) with numerics.kernel, h and H overridden (and the scene as
  bundled, Lucy h = 2, H = 4): wall time of the time stepping of the same
  number of steps per variant, variants in turn, best of the repeats.
- **glass start**: the time :func:`vdwsph.glass` takes to relax the 1728
  particles of the strain test's liquid box and a 3 H slab, against the time
  of 1000 steps of the same system at the recommended settings (without
  shifting).
- **particle shifting**: the recommended updater (0.2 every 4 steps, the run's backend)
  on the strain box, steps with and without it in turn.

Ratios measured in one run, on the shared machine (the JSON records its load).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.peer import ALPHA, DT, SKIN, TEMPERATURE, ideal_gas
from benchmarks.record import Context, Result
from benchmarks.systems import lattice_state, paper_scene, run_steps
from vdwsph import backends, thermo, water
from vdwsph.integrate import make_integrator
from vdwsph.model import Model
from vdwsph.runner import simulation_from_scene

NAME = "kernel_cost"
TITLE = "Cost of the liquid's options: kernel and neighbour count, glass start"

OPTIONS = [("lucy", 1.5), ("wendland_c2", 1.93), ("wendland_c4", 2.2)]
"""(kernel, h in the T = 0.7 liquid at mass 0.4), H = 3."""
LIQUID_NUMBER_DENSITY_T = 0.7

SIZES = {
    "smoke": {"peer_side": 8, "peer_steps": 3, "peer_blocks": 1, "paper_steps": 3,
              "paper_runs": 1, "glass": False, "liquid_steps": 3},
    "quick": {"peer_side": 16, "peer_steps": 20, "peer_blocks": 6, "paper_steps": 200,
              "paper_runs": 4, "glass": True, "liquid_steps": 100},
    "full": {"peer_side": 20, "peer_steps": 50, "peer_blocks": 6, "paper_steps": 1000,
             "paper_runs": 3, "glass": True, "liquid_steps": 300},
}
THREADS = 2


def _liquid_number_density() -> float:
    return float(thermo.binodal(water(), LIQUID_NUMBER_DENSITY_T)[1]) / 0.4


def _peer(cfg: dict, backend: str) -> list[dict]:
    """Blocks of steps of the peer problem per kernel, in turn; best block each."""
    fluid = ideal_gas()
    state0 = lattice_state(cfg["peer_side"], 0.4)
    scale = (_liquid_number_density() / (state0.n / float(np.prod(state0.box)))) ** (1 / 3)
    runs = []
    for kernel, h in OPTIONS:
        hp = h * scale
        model = Model(fluid, hp, hp, backend=backend, skin=SKIN, av_alpha=ALPHA,
                      threads=THREADS, kernel=kernel)
        state = state0.copy()
        state.u[:] = fluid.c_v * TEMPERATURE
        integrator = make_integrator("kick_drift_kick", model, hard_collision=0.0)
        integrator.step(state, DT)
        runs.append({"kernel": kernel, "h": hp, "model": model, "state": state,
                     "integrator": integrator, "samples": []})
    for _ in range(cfg["peer_blocks"]):
        for r in runs:
            t0 = time.perf_counter()
            run_steps(r["integrator"], r["state"], DT, cfg["peer_steps"])
            r["samples"].append((time.perf_counter() - t0) / cfg["peer_steps"])
    return runs


def _paper(cfg: dict, backend: str) -> list[dict]:
    steps = cfg["paper_steps"]
    variants = [("lucy (as bundled)", ["numerics.h=2.0", "numerics.H=4.0"])]
    variants += [(k, [f"numerics.kernel={k}", f"numerics.h={h}", "numerics.H=3.0"])
                 for k, h in OPTIONS]
    out = [{"name": n, "overrides": o, "samples": []} for n, o in variants]
    for _ in range(cfg["paper_runs"]):
        for v in out:
            scene = paper_scene([f"numerics.backend={backend}", f"numerics.threads={THREADS}",
                                 "stage.1.steps=50", f"stage.2.steps={steps}", *v["overrides"]])
            sim = simulation_from_scene(scene)
            sim.run(50)
            t0 = time.perf_counter()
            sim.run(steps)
            v["samples"].append((time.perf_counter() - t0) / steps)
    return out


def _glass(cfg: dict) -> list[tuple[str, float, float, int]]:
    """(system, glass set-up s, 1000 steps s, N) for the strain box and a slab, without
    particle shifting."""
    from validation.liquid import slab_setup
    from validation.slabs import make_simulation
    from validation.strain import StrainSetup
    from vdwsph.scene import parse_scene

    rows = []
    setup = StrainSetup("cost", kernel="wendland_c4", h=2.2, glass=True)
    systems = [("strain box (1728 particles)",
                lambda glass: simulation_from_scene(parse_scene(
                    setup.scene_text() if glass else setup.scene_text().replace(
                        "glass = true", "jitter = 0.1")))),
               ("3D slab 3 H thick, T = 0.7",
                lambda glass: make_simulation(slab_setup(0.7, "binodal", "full", shifting=None)
                                              .with_(glass=glass), 10))]
    for name, build in systems:
        t0 = time.perf_counter()
        build(False)
        lattice_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        sim = build(True)
        glass_s = time.perf_counter() - t0 - lattice_s
        sim.run(5)
        t0 = time.perf_counter()
        sim.run(cfg["liquid_steps"])
        per_1000 = (time.perf_counter() - t0) / cfg["liquid_steps"] * 1000
        rows.append((name, glass_s, per_1000, sim.state.n))
    return rows


def _shifting(cfg: dict) -> tuple[float, float]:
    """Seconds per step of the strain box without and with the recommended shifting,
    the two in turn (best of 3 blocks each)."""
    from validation.liquid import RECOMMENDED
    from validation.strain import StrainSetup, _with_shifting
    from vdwsph.scene import parse_scene

    sims = []
    for shifting in (None, RECOMMENDED["shifting"]):
        setup = StrainSetup("cost", kernel="wendland_c4", h=2.2, glass=True, dt=2e-4,
                            shifting=shifting)
        sim = _with_shifting(simulation_from_scene(parse_scene(setup.scene_text())), setup)
        sim.run(4)
        sims.append((sim, []))
    for _ in range(3):
        for sim, samples in sims:
            t0 = time.perf_counter()
            sim.run(cfg["liquid_steps"])
            samples.append((time.perf_counter() - t0) / cfg["liquid_steps"])
    return min(sims[0][1]), min(sims[1][1])


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    backend = "fortran" if "fortran" in backends.available() else "cython"
    res = Result(NAME, TITLE, parameters={"options": OPTIONS, "H": 3.0, "threads": THREADS,
                                          "backend": backend, **cfg})
    ctx.log(f"{NAME}: peer problem")
    peer = _peer(cfg, backend)
    t = res.table(f"Peer problem ({peer[0]['state'].n} particles, h = H scaled to the "
                  "liquid's neighbour count), best block", [
                      "kernel", "h in the liquid", "h here", "ms/step", "ratio to lucy"])
    base = min(peer[0]["samples"])
    for (kernel, h), r in zip(OPTIONS, peer, strict=True):
        best = min(r["samples"])
        t.add(kernel, h, r["h"], 1e3 * best, best / base)
        res.headline[f"peer: {kernel} h {h:g} / lucy h 1.5"] = best / base
    ctx.log(f"{NAME}: paper's scene")
    paper = _paper(cfg, backend)
    t = res.table(f"The paper's scene, {cfg['paper_steps']} quench steps, best run", [
        "variant", "overrides", "ms/step", "ratio to lucy h = 1.5, H = 3",
        "ratio to the scene as bundled"])
    bundled = min(paper[0]["samples"])
    lucy = min(paper[1]["samples"])
    for v in paper:
        best = min(v["samples"])
        t.add(v["name"], " ".join(v["overrides"]), 1e3 * best, best / lucy, best / bundled)
        res.headline[f"paper: {v['name']} / lucy h 1.5"] = best / lucy
    if cfg["glass"]:
        ctx.log(f"{NAME}: glass start")
        t = res.table("Glass start (vdwsph.glass) against 1000 steps at the recommended "
                      "settings", ["system", "N", "glass set-up s", "1000 steps s",
                                   "glass / 1000 steps"])
        for name, glass_s, steps_s, n in _glass(cfg):
            t.add(name, n, glass_s, steps_s, glass_s / steps_s)
            res.headline[f"glass / 1000 steps, {name}"] = glass_s / steps_s
        ctx.log(f"{NAME}: particle shifting")
        plain, shifted = _shifting(cfg)
        t = res.table("Particle shifting (NumPy updater, strength 0.2 every 4 steps) on the "
                      "strain box (1728 particles, C4 h = 2.2), best of 3 blocks in turn",
                      ["variant", "ms/step", "ratio"])
        t.add("no shifting", 1e3 * plain, 1.0)
        t.add("shifting 0.2 every 4", 1e3 * shifted, shifted / plain)
        res.headline["shifting / no shifting, strain box"] = shifted / plain
    return res
