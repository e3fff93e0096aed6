"""Peer problem: LAMMPS's ``sph/idealgas`` physics as a vdwsph system, against LAMMPS itself.

The system: a = b = M = 0, eta = eta_v = lambda = 0, c_v = k_b/0.4 (so
p = rho k_b T = 0.4 rho u), Monaghan viscosity alpha = 0.1, beta = 0, Lucy
kernel of support h, particle mass 0.4 on a jittered (+-0.1) simple cubic
lattice at one particle per unit volume, periodic, dt = 1e-4, kick-drift-kick
steps (one evaluation per step, as LAMMPS's ``fix sph``), cell list with
skin 0.3 rebuilt when a particle moved half the skin (LAMMPS: ``neighbor 0.3
bin``, ``neigh_modify check yes``).  u starts at c_v T with T = 1 and
k_b that of water (sound speed about 210, far inside the CFL limit).

The figure of merit is the wall time per step times the number of threads
(cores), divided by the number of unique pairs closer than h: ns per pair per
core for density, force and energy, neighbour upkeep included.  The blocks of
steps at 1 and at 2 threads take turns, and each count's best block is kept,
so that the speed-up compares the two in the same spells of the machine.
Blocks of 100 steps include the list rebuilds (at N = 8000, h = 2 one in
60-80 steps; the table counts them).
A case gets at least 10 blocks per thread count and more (at most 90) while
it has run less than 90 s, so a short case has as many chances at a quiet
spell as a long one (at N = 64,000 ten blocks left the best and median
1-thread block 19% apart, and with the 14 of a minute one slow spell still
put the best 1-thread Cython block 25% above its value in a quieter run);
LAMMPS runs as many blocks as vdwsph had on that case.
"""

from __future__ import annotations

import statistics
import time

from benchmarks.lammps_peer import (
    lammps_compiler,
    lammps_executable,
    lammps_version,
    run_lammps,
)
from benchmarks.record import Context, Result, save_figure
from benchmarks.systems import lattice_state, make_model, pairs_within, run_steps
from vdwsph import Fluid, backends, water
from vdwsph.integrate import make_integrator

NAME = "peer"
TITLE = "Peer problem: LAMMPS sph/idealgas as a vdwsph system"

SIZES = {
    "smoke": {"cases": [(10, 2.0)], "steps": 5, "threads": [1], "lammps": False,
              "budget_s": 0.0},
    "quick": {"cases": [(20, 2.0), (20, 4.0)], "steps": 50, "threads": [1, 2], "lammps": True,
              "budget_s": 5.0},
    "full": {"cases": [(20, 2.0), (40, 2.0), (20, 4.0)], "steps": 100, "threads": [1, 2],
             "lammps": True, "budget_s": 90.0},
}
MAX_BLOCKS = 90
DT = 1e-4
SKIN = 0.3
ALPHA = 0.1
TEMPERATURE = 1.0
REFERENCE_NS = {"LAMMPS 22 Jul 2025, h = 2": 56.0, "LAMMPS 22 Jul 2025, h = 4": 34.0,
                "PySPH 1.0b2": 150.0}
TARGET_NS = 25.0
TARGET_SPEEDUP = 1.8


def ideal_gas() -> Fluid:
    """LAMMPS's sph/idealgas fluid: p = 0.4 rho u (scaled units, k_b of water)."""
    k_b = water().k_b
    return Fluid(a=0.0, b=0.0, k_b=k_b, M=0.0, c_v=k_b / 0.4)


def _ours(be_name: str, state0, h: float, thread_counts: list[int], steps: int,
          repeats: int, budget_s: float = 0.0) -> dict[int, dict]:
    """Time blocks of ``steps`` steps at each thread count, the counts taking turns.

    Each thread count runs its own copy of the system on its own backend
    instance (holding that count); the blocks alternate between them, so a
    slow spell of the (shared) machine falls on all of them alike, and the
    ratio of their best blocks is the thread speed-up.
    At least ``repeats`` blocks each, and more (up to MAX_BLOCKS) while the
    blocks so far took less than ``budget_s``: a short case gets as many
    chances at a quiet spell of the second core as a long one.
    """
    fluid = ideal_gas()
    runs = {}
    for threads in thread_counts:
        model = make_model(fluid, be_name, h=h, H=h, skin=SKIN, threads=threads,
                           av_alpha=ALPHA)
        state = state0.copy()
        state.u[:] = fluid.c_v * TEMPERATURE
        integrator = make_integrator("kick_drift_kick", model, hard_collision=0.0)
        integrator.step(state, DT)
        runs[threads] = (model, state, integrator, model.neighbours.builds, [])
    start = time.perf_counter()
    blocks = 0
    while blocks < repeats or (time.perf_counter() - start < budget_s and blocks < MAX_BLOCKS):
        blocks += 1
        for _, state, integrator, _, samples in runs.values():
            t0 = time.perf_counter()
            run_steps(integrator, state, DT, steps)
            samples.append((time.perf_counter() - t0) / steps)
    out = {}
    for threads, (model, state, _, builds0, samples) in runs.items():
        out[threads] = {
            "best": min(samples), "median": statistics.median(samples),
            "builds": model.neighbours.builds - builds0, "steps": blocks * steps,
            "blocks": blocks,
            "pairs_h": pairs_within(state, model.neighbours.offsets, model.neighbours.nbrs, h),
        }
    return out


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    names = [b for b in ("fortran", "cython") if b in backends.available()]
    # Each repeat is a block of steps; at least twice the suite's repeats (at
    # most 10), and more within the level's time budget, as the 2-thread
    # blocks need a quiet spell of the second core.
    repeats = min(2 * ctx.repeats, 10)
    lmp = lammps_executable() if cfg["lammps"] else None
    res = Result(NAME, TITLE, parameters={
        "dt": DT, "skin": SKIN, "av_alpha": ALPHA, "av_beta": 0.0, "mass": 0.4,
        "number_density": 1.0, "temperature": TEMPERATURE, "integrator": "kick_drift_kick",
        "method": "cells", "reference_ns_per_pair": REFERENCE_NS,
        "target_ns_per_pair": TARGET_NS, "target_two_thread_speedup": TARGET_SPEEDUP, **cfg,
        "lammps_version": lammps_version(lmp) if lmp else None,
        "lammps_compiler": lammps_compiler(lmp) if lmp else None})
    if lmp:
        res.notes.append(
            f"Compilers: LAMMPS {res.parameters['lammps_version']}, the PyPI wheel (a manylinux "
            f"build, which must run on any x86-64), compiled with "
            f"{res.parameters['lammps_compiler']}; vdwsph built here "
            "(flags in the machine lines: fortran_args, c_args; -march=native unless "
            "-Dnative=false).")
    if cfg["lammps"] and lmp is None:
        res.notes.append("LAMMPS is not installed here (no working `lmp` with sph/idealgas); "
                         "its runs are skipped.")
    table = res.table("ns per pair closer than h per core (density + force + energy, "
                      "neighbour upkeep included)", [
                          "N", "h", "code", "threads", "ms/step (min)", "ms/step (median)",
                          "pairs < h", "ns/pair/core", "2-thread speed-up", "/ LAMMPS",
                          "list builds", "blocks"])
    records = []
    for side, h in cfg["cases"]:
        state = lattice_state(side, 0.4)
        for code in [*names, *(["LAMMPS"] if lmp else [])]:
            ctx.log(f"{NAME}: N {state.n}, h {h}, {code}, {cfg['threads']} thread(s)")
            if code == "LAMMPS":
                timed = {}
                # As many blocks as our codes had on this case.
                blocks = max(x["blocks"] for x in records if x["n"] == state.n and x["h"] == h)
                for threads in cfg["threads"]:
                    r = run_lammps(lmp, state, h, SKIN, DT, ideal_gas().c_v * TEMPERATURE,
                                   ALPHA, cfg["steps"], blocks, threads)
                    r["blocks"] = r["repeats"]
                    r["pairs_h"] = next(x["pairs_h"] for x in records
                                        if x["n"] == state.n and x["h"] == h)
                    r["builds"] = None
                    timed[threads] = r
            else:
                timed = _ours(code, state, h, cfg["threads"], cfg["steps"], repeats,
                              cfg["budget_s"])
            for threads, r in timed.items():
                r.update(n=state.n, h=h, code=code, threads=threads,
                         ns=1e9 * r["best"] * threads / r["pairs_h"])
                records.append(r)
    for r in records:
        one = next(x for x in records if x["n"] == r["n"] and x["h"] == r["h"]
                   and x["code"] == r["code"] and x["threads"] == cfg["threads"][0])
        lam = next((x for x in records if x["n"] == r["n"] and x["h"] == r["h"]
                    and x["code"] == "LAMMPS" and x["threads"] == r["threads"]), None)
        speedup = one["best"] / r["best"] if r["threads"] == 2 else None
        r["speedup"] = speedup
        table.add(r["n"], r["h"], r["code"], r["threads"], 1e3 * r["best"], 1e3 * r["median"],
                  r["pairs_h"], r["ns"], speedup,
                  r["best"] / lam["best"] if lam and r["code"] != "LAMMPS" else None,
                  r["builds"], r["blocks"])
    ref = res.table("Reference figures (from the issue; same kind of machine)",
                    ["code", "ns/pair/core"])
    for label, ns in REFERENCE_NS.items():
        ref.add(label, ns)
    ref.add("target for vdwsph", TARGET_NS)
    for r in records:
        key = f"{r['code']}, N {r['n']}, h {r['h']:g}, {r['threads']} thread(s)"
        res.headline[f"ns/pair/core, {key}"] = r["ns"]
        if r["speedup"] is not None:
            res.headline[f"2-thread speed-up, {r['code']}, N {r['n']}, h {r['h']:g}"] = (
                r["speedup"])
    res.figures.append(save_figure(ctx.out, NAME, lambda ax: _draw(ax, records), (7.5, 4.5)))
    return res


def _draw(ax, records: list[dict]) -> None:
    labels = [f"N={r['n']} h={r['h']:g}\n{r['code']} {r['threads']}T" for r in records]
    ax.bar(range(len(records)), [r["ns"] for r in records],
           color=["C2" if r["code"] == "LAMMPS" else "C0" for r in records])
    ax.axhline(TARGET_NS, color="k", ls="--", lw=0.8, label=f"target {TARGET_NS:g} ns")
    for k, (label, ns) in enumerate(REFERENCE_NS.items()):
        ax.axhline(ns, color=f"C{k + 3}", ls=":", lw=0.8, label=f"{label}: {ns:g} ns")
    ax.set_xticks(range(len(records)), labels, fontsize=5, rotation=90)
    ax.set_ylabel("ns per pair < h per core")
    ax.legend(fontsize=6)
