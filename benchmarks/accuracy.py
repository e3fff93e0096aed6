"""Speed against accuracy: time step, integrator, skin, h and H, and N.

Two problems, each run with one setting changed at a time from the paper's
(Heun, dt = 1e-4, skin 0.3, h = 2, H = 4, N = 1000 at mean density 0.4):

1. Energy conservation: no thermostat, no viscosity, no hard collisions
   (the water model with eta = eta_v = 0, cohesion, M and conduction on),
   from a jittered lattice at T = 1.5 for a fixed simulated time.  Error:
   the largest |E(t) - E(0)| over the run relative to the initial thermal
   energy sum m c_v T; for the same discretisation (dt, integrator, skin)
   also the RMS particle displacement from a reference run at half the
   smallest dt.
2. The paper's quench (examples/quench.toml; equilibration and quench over
   the same simulated times as the scene, possibly shortened).  Error: the
   liquid density (the peak of the particle density histogram above the
   critical density, and its 95th percentile) against the binodal liquid
   density of ``thermo.binodal`` at T = 0.5, and the distance of the final
   density histogram from that of a reference run at dt = 5e-5.  Spinodal
   decomposition is chaotic: runs that differ in round-off separate
   differently, so only distributions are compared.

Wall time is that of the whole run (fortran backend, 2 threads).  A run
that trips the stability guard is reported as unstable.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.record import Context, Result
from benchmarks.systems import (
    lattice_state,
    make_model,
    paper_fluid,
    paper_scene,
    set_temperature,
    total_energy,
)
from vdwsph import StabilityError, simulation_from_scene, thermo
from vdwsph.integrate import make_integrator

NAME = "accuracy"
TITLE = "Speed against accuracy"
BACKEND = "fortran"
THREADS = 2
BASE = {"integrator": "heun", "dt": 1e-4, "skin": 0.3, "h": 2.0, "H": 4.0, "side": 10}

SIZES = {
    "smoke": {"t_energy": 5e-4, "energy_dts": [1e-4], "energy_extra": [],
              "equilibrate_steps": 2, "quench_steps": 4,
              "quench": [("heun", 1e-4, {}), ("verlet", 1e-4, {})]},
    "quick": {"t_energy": 5e-3, "energy_dts": [2e-4, 1e-4],
              "energy_extra": [{"skin": 0.6}, {"h": 1.5, "H": 3.0}],
              "equilibrate_steps": 50, "quench_steps": 200,
              "quench": [("heun", 1e-4, {}), ("heun", 2e-4, {}), ("verlet", 2e-4, {})]},
    "full": {"t_energy": 2e-2, "energy_dts": [4e-4, 2e-4, 1e-4, 5e-5],
             "energy_extra": [{"skin": 0.1}, {"skin": 0.6}, {"h": 1.5, "H": 3.0},
                              {"h": 2.0, "H": 4.5}, {"side": 20}],
             "equilibrate_steps": 50, "quench_steps": 3000,
             "quench": [("heun", 1e-4, {}), ("heun", 2e-4, {}), ("verlet", 1e-4, {}),
                        ("verlet", 2e-4, {}), ("heun", 1e-4, {"h": 1.5, "H": 3.0}),
                        ("heun", 2e-4, {"side": 20})]},
}
REFERENCE_QUENCH_DT = 5e-5
BIN = 0.02


def _label(s: dict) -> str:
    parts = [f"{s['integrator']} dt={s['dt']:g}"]
    parts += [f"{k}={s[k]:g}" for k in ("skin", "h", "H") if s[k] != BASE[k]]
    if s["side"] != BASE["side"]:
        parts.append(f"N={s['side'] ** 3}")
    return ", ".join(parts)


def _minimum_image_rms(a: np.ndarray, b: np.ndarray, box: np.ndarray) -> float:
    d = a - b
    d -= box * np.rint(d / box)
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", d, d))))


# ------------------------------------------------------------------ energy


def _energy_run(s: dict, t_end: float) -> dict:
    fluid = paper_fluid(eta=0.0, eta_v=0.0)
    method = "verlet" if s["side"] <= 10 else "cells"
    model = make_model(fluid, BACKEND, h=s["h"], H=s["H"], method=method, skin=s["skin"],
                       threads=THREADS)
    state = set_temperature(lattice_state(s["side"], 0.4), model, 1.5)
    thermal = float(fluid.c_v * 1.5 * state.m.sum())
    integrator = make_integrator(s["integrator"], model, hard_collision=0.0)
    n = round(t_end / s["dt"])
    e0 = total_energy(state)
    drift, stable = 0.0, True
    t0 = time.perf_counter()
    try:
        for _ in range(n):
            integrator.step(state, s["dt"])
            drift = max(drift, abs(total_energy(state) - e0))
    except StabilityError:
        stable = False
    wall = time.perf_counter() - t0
    return {"label": _label(s), "settings": s, "steps": n, "wall": wall, "stable": stable,
            "drift": drift / thermal if stable else None, "x": state.x.copy(),
            "box": state.box.copy()}


def _energy(ctx: Context, res: Result, cfg: dict) -> list[dict]:
    settings = [{**BASE, "integrator": i, "dt": dt}
                for i in ("heun", "verlet") for dt in cfg["energy_dts"]]
    settings += [{**BASE, **extra} for extra in cfg["energy_extra"]]
    ref_settings = {**BASE, "dt": min(cfg["energy_dts"]) / 2}
    ref = _energy_run(ref_settings, cfg["t_energy"])
    runs = []
    for s in settings:
        r = _energy_run(s, cfg["t_energy"])
        same_model = all(s[k] == BASE[k] for k in ("h", "H", "side"))
        r["rms"] = (_minimum_image_rms(r["x"], ref["x"], r["box"])
                    if same_model and r["stable"] and ref["stable"] else None)
        runs.append(r)
        ctx.log(f"{NAME}: energy {r['label']}: drift {r['drift']}, {r['wall']:.1f} s")
    table = res.table(
        f"Energy conservation over t = {cfg['t_energy']:g} (no thermostat, no viscosity)",
        ["setting", "steps", "stable", "wall s", "max |dE| / thermal energy",
         "RMS displacement from reference"])
    for r in runs:
        table.add(r["label"], r["steps"], r["stable"], r["wall"], r["drift"], r["rms"])
    table.add(f"reference: {ref['label']}", ref["steps"], ref["stable"], ref["wall"],
              ref["drift"], 0.0)
    return runs


# ------------------------------------------------------------------ quench


def _histogram(rho: np.ndarray, top: float) -> np.ndarray:
    counts, _ = np.histogram(rho, bins=np.arange(0.0, top + BIN, BIN))
    return counts / max(len(rho), 1)


def _liquid_peak(rho: np.ndarray, rho_c: float, top: float) -> float | None:
    dense = rho[rho > rho_c]
    if dense.size == 0:
        return None
    edges = np.arange(rho_c, top + BIN, BIN)
    counts, _ = np.histogram(dense, bins=edges)
    k = int(np.argmax(counts))
    return float(0.5 * (edges[k] + edges[k + 1]))


def _quench_run(integrator: str, dt: float, extra: dict, hot: int, steps: int) -> dict:
    s = {**BASE, "integrator": integrator, "dt": dt, **extra}
    scale = 1e-4 / dt
    overrides = [f"numerics.dt={dt}", "numerics.adaptive_dt=false",  # dt itself is measured
                 f'numerics.integrator="{integrator}"', f"stage.1.steps={round(hot * scale)}",
                 f"stage.2.steps={round(steps * scale)}",
                 f"numerics.h={s['h']}", f"numerics.H={s['H']}", f"numerics.skin={s['skin']}"]
    if s["side"] != BASE["side"]:
        overrides += [f"domain.box={float(s['side'])}", f"particles.count={s['side'] ** 3}",
                      'numerics.neighbours="cells"']
    sim = simulation_from_scene(paper_scene(overrides), backend=BACKEND, threads=THREADS)
    t0 = time.perf_counter()
    stable = True
    try:
        sim.run_protocol()
    except StabilityError:
        stable = False
    wall = time.perf_counter() - t0
    return {"label": _label(s), "settings": s, "steps": sim.total_steps, "wall": wall,
            "stable": stable, "rho": sim.fields().rho.copy() if stable else None}


def _quench(ctx: Context, res: Result, cfg: dict) -> list[dict]:
    fluid = paper_fluid()
    rho_liquid = float(thermo.binodal(fluid, 0.5)[1])
    rho_c, top = 1.0 / (3.0 * fluid.b), 1.0 / fluid.b
    steps = (cfg["equilibrate_steps"], cfg["quench_steps"])
    ref = _quench_run("heun", REFERENCE_QUENCH_DT, {}, *steps)
    runs = [_quench_run(i, dt, extra, *steps) for i, dt, extra in cfg["quench"]]
    for r in [ref, *runs]:
        rho = r["rho"]
        r["peak"] = _liquid_peak(rho, rho_c, top) if rho is not None else None
        r["q95"] = float(np.quantile(rho, 0.95)) if rho is not None else None
        r["max"] = float(rho.max()) if rho is not None else None
        ctx.log(f"{NAME}: quench {r['label']}: peak {r['peak']}, {r['wall']:.1f} s")
    for r in runs:
        ok = r["rho"] is not None and ref["rho"] is not None
        r["hist_distance"] = (float(np.abs(_histogram(r["rho"], top)
                                           - _histogram(ref["rho"], top)).sum())
                              if ok else None)
        r["peak_vs_ref"] = (abs(r["peak"] - ref["peak"])
                            if ok and r["peak"] is not None and ref["peak"] is not None
                            else None)
    table = res.table(
        f"The paper's quench ({cfg['quench_steps']} quench steps at dt = 1e-4 equivalent); "
        f"binodal liquid density {rho_liquid:.4f} at T = 0.5",
        ["setting", "steps", "stable", "wall s", "liquid peak", "95th percentile", "max",
         "|peak - binodal|", "|peak - reference peak|", "histogram L1 distance"])
    for r in [ref, *runs]:
        is_ref = r is ref
        table.add(("reference: " if is_ref else "") + r["label"], r["steps"], r["stable"],
                  r["wall"], r["peak"], r["q95"], r["max"],
                  abs(r["peak"] - rho_liquid) if r["peak"] is not None else None,
                  0.0 if is_ref else r["peak_vs_ref"], 0.0 if is_ref else r["hist_distance"])
    res.parameters["binodal_liquid_density"] = rho_liquid
    return [ref, *runs]


# ------------------------------------------------------------------ verdict


def _pareto(points: list[tuple[float, float]]) -> list[bool]:
    """Whether each (cost, error) point is not dominated by another."""
    return [not any(c2 <= c and e2 <= e and (c2, e2) != (c, e) for c2, e2 in points)
            for c, e in points]


def _recommend(res: Result, energy: list[dict], quench: list[dict]) -> None:
    drift = {(r["settings"]["integrator"], r["settings"]["dt"]): r["drift"] for r in energy
             if r["stable"] and r["settings"]["side"] == BASE["side"]}
    candidates = sorted((r for r in quench[1:] if r["stable"]), key=lambda r: r["wall"])

    def first(ok) -> str:
        for r in candidates:
            if ok(r):
                return r["label"]
        return "reference: " + quench[0]["label"]

    def close(r, tol) -> bool:
        return r["hist_distance"] is not None and r["hist_distance"] <= tol

    def drift_ok(r, tol) -> bool:
        d = drift.get((r["settings"]["integrator"], r["settings"]["dt"]))
        return d is not None and d <= tol

    table = res.table("Recommended settings (measured; criteria in the notes)",
                      ["use", "setting"])
    table.add("fast look", first(lambda r: close(r, 0.5)))
    table.add("default", first(lambda r: close(r, 0.25) and drift_ok(r, 1e-3)))
    table.add("accurate", first(lambda r: close(r, 0.1) and drift_ok(r, 1e-4)))
    res.notes.append(
        "Recommendation criteria: the cheapest stable quench setting whose final density "
        "histogram is within an L1 distance of 0.5 (fast look), 0.25 with an energy drift "
        "<= 1e-3 of the thermal energy in the conservation test (default), 0.1 with a drift "
        "<= 1e-4 (accurate) of the reference run; otherwise the reference setting.")
    for row in table.rows:
        res.headline[f"recommended for {row[0]}"] = row[1]


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    res = Result(NAME, TITLE, parameters={"backend": BACKEND, "threads": THREADS,
                                          "baseline": BASE,
                                          "reference_quench_dt": REFERENCE_QUENCH_DT, **cfg})
    energy = _energy(ctx, res, cfg)
    quench = _quench(ctx, res, cfg)
    _recommend(res, energy, quench)
    res.figures.append(_plot(ctx, energy, quench))
    for r in energy + quench:
        r.pop("x", None)
        r.pop("rho", None)
    return res


def _plot(ctx: Context, energy: list[dict], quench: list[dict]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, runs, key, ylabel in (
        (a, energy, "drift", "max |dE| / thermal energy"),
        (b, quench[1:], "hist_distance", "density histogram L1 distance from reference"),
    ):
        pts = [(r["wall"], r[key], r["label"]) for r in runs if r.get(key) is not None]
        if not pts:
            continue
        front = _pareto([(c, e) for c, e, _ in pts])
        for (c, e, label), on in zip(pts, front, strict=True):
            ax.plot(c, max(e, 1e-16), "o", color="C3" if on else "C0")
            ax.annotate(label, (c, max(e, 1e-16)), fontsize=6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time, s")
        ax.set_ylabel(ylabel)
    a.set_title("energy conservation (red: Pareto front)", fontsize=9)
    b.set_title("paper's quench (red: Pareto front)", fontsize=9)
    fig.tight_layout()
    fig.savefig(ctx.out / f"{NAME}.png", dpi=110)
    plt.close(fig)
    return f"{NAME}.png"
