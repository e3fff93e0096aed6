"""Fortran against Cython: each pair pass and a full step, vapour- and liquid-like, 1 and 2 threads.

For every size, both backends get the same jittered lattice (particle mass
0.4, temperature 1.5, the paper's full water model: cohesion, square
gradient, viscosity, conduction; h = 2, H = 4, skin 0.3, cell list).  One
model evaluation records the arguments each pass receives; each pass is then
replayed and timed, alternating the backends.  A full step is one Heun step
(two evaluations, collision check, neighbour upkeep).

"Listed pairs per second" counts the pairs of the neighbour list a pass
visits (radius H + skin) per second of wall time; per core divides by the
thread count.  The liquid-like systems start at 13^3 particles: a periodic
box must be at least 2 (H + skin) = 8.6 long.
"""

from __future__ import annotations

import numpy as np

from benchmarks.record import Context, Result, save_figure
from benchmarks.systems import lattice_state, make_model, pairs_within, paper_fluid, set_temperature
from benchmarks.timing import TimedBackend, measure
from vdwsph import backends
from vdwsph.integrate import make_integrator

NAME = "fortran_cython"
TITLE = "Fortran against Cython: pair passes and full step"

SIZES = {
    "smoke": {"systems": [(0.4, 10)], "threads": [1]},
    "quick": {"systems": [(0.4, 10), (0.4, 20), (1.3, 13), (1.3, 20)], "threads": [1, 2]},
    "full": {"systems": [(0.4, 10), (0.4, 20), (0.4, 30), (0.4, 46),
                         (1.3, 13), (1.3, 20), (1.3, 30), (1.3, 46)], "threads": [1, 2]},
}
PASS_NAMES = ("neighbours", "densities", "gradients", "rates", "step")
TEMPERATURE = 1.5
DT = 1e-4


def _prepare(be_name: str, state, threads: int):
    tb = TimedBackend(backends.create(be_name, threads=threads), keep_args=True)
    model = make_model(paper_fluid(), tb, threads=threads)
    model.evaluate(state)
    integrator = make_integrator("heun", model, hard_collision=0.6)
    return tb, model, integrator


def _timers(tb: TimedBackend, integrator, state) -> dict:
    stepped = state.copy()
    return {
        "neighbours": tb.replay("neighbours"),
        "densities": tb.replay("densities"),
        "gradients": tb.replay("gradients"),
        "rates": tb.replay("rates"),
        "step": lambda: integrator.step(stepped, DT),
    }


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    names = [b for b in ("fortran", "cython") if b in backends.available()]
    res = Result(NAME, TITLE, parameters={
        "fluid": "water preset (a, b, k_b, M, eta, eta_v, conductivity)", "h": 2.0, "H": 4.0,
        "skin": 0.3, "method": "cells", "mass": 0.4, "temperature": TEMPERATURE,
        "integrator": "heun", "dt": DT, "backends": names, **cfg})
    if len(names) < 2:
        res.status = "skipped"
        res.notes.append(f"needs both compiled backends; available: {backends.available()}")
        return res
    table = res.table("Seconds per call (min of repeats) and listed pairs per second", [
        "rho", "N", "threads", "pass", "fortran ms", "cython ms", "fortran median ms",
        "cython median ms", "fortran/cython", "listed pairs", "fortran Mpairs/s/core",
        "cython Mpairs/s/core"])
    records = []
    for density, n_side in cfg["systems"]:
        state = lattice_state(n_side, density)
        first = make_model(paper_fluid(), names[0])
        set_temperature(state, first, TEMPERATURE)
        del first
        for threads in cfg["threads"]:
            ctx.log(f"{NAME}: rho {density}, N {state.n}, {threads} thread(s)")
            prepared = {b: _prepare(b, state, threads) for b in names}
            nl = prepared[names[0]][1].neighbours
            listed = nl.n_pairs
            within_h = pairs_within(state, nl.offsets, nl.nbrs, 2.0)
            timers = {b: _timers(p[0], p[2], state) for b, p in prepared.items()}
            for pname in PASS_NAMES:
                t = {}
                for b in names:
                    t[b] = measure(timers[b][pname], ctx.repeats, budget=25.0)
                rate = {b: listed / t[b].best / threads / 1e6 if pname != "step" else None
                        for b in names}
                ratio = t["fortran"].best / t["cython"].best
                table.add(density, state.n, threads, pname, 1e3 * t["fortran"].best,
                          1e3 * t["cython"].best, 1e3 * t["fortran"].median,
                          1e3 * t["cython"].median, ratio, listed, rate["fortran"],
                          rate["cython"])
                records.append({"rho": density, "n": state.n, "threads": threads,
                                "pass": pname, "ratio": ratio, "listed": listed,
                                "within_h": within_h,
                                **{f"{b}_s": t[b].best for b in names}})
            del prepared, timers
    _speedups(res, records, names)
    _headline(res, records)
    res.figures.append(_plot(ctx, records))
    return res


def _speedups(res: Result, records: list[dict], names: list[str]) -> None:
    one = {(r["rho"], r["n"], r["pass"]): r for r in records if r["threads"] == 1}
    rows = [(*key, *[one[key][f"{b}_s"] / r[f"{b}_s"] for b in names])
            for r in records if r["threads"] == 2
            and (key := (r["rho"], r["n"], r["pass"])) in one]
    if rows:
        table = res.table("Two-thread speed-up (1-thread time / 2-thread time)",
                          ["rho", "N", "pass"] + [f"{b} speed-up" for b in names])
        table.rows.extend(list(row) for row in rows)


def _headline(res: Result, records: list[dict]) -> None:
    passes = [r for r in records if r["pass"] != "step"]
    for threads in sorted({r["threads"] for r in records}):
        sel = [r["ratio"] for r in passes if r["threads"] == threads]
        steps = [r["ratio"] for r in records if r["pass"] == "step" and r["threads"] == threads]
        res.headline[f"fortran/cython, pair passes, geometric mean, {threads} thread(s)"] = (
            float(np.exp(np.mean(np.log(sel)))))
        res.headline[f"fortran/cython, full step, geometric mean, {threads} thread(s)"] = (
            float(np.exp(np.mean(np.log(steps)))))
    big = max(r["n"] for r in records)
    for r in records:
        if r["pass"] == "rates" and r["n"] == big and r["threads"] == 1:
            for b in ("fortran", "cython"):
                res.headline[f"{b} rates pass, rho {r['rho']}, N {big}: Mpairs/s per core"] = (
                    r["listed"] / r[f"{b}_s"] / 1e6)
                res.headline[f"{b} rates pass, rho {r['rho']}, N {big}: ns per pair within h"] = (
                    1e9 * r[f"{b}_s"] / r["within_h"])


def _plot(ctx: Context, records: list[dict]) -> str:
    def draw(ax):
        for pname, colour in zip(PASS_NAMES, ("C0", "C1", "C2", "C3", "k"), strict=True):
            for threads, style in ((1, "-"), (2, "--")):
                for rho, marker in ((0.4, "o"), (1.3, "s")):
                    sel = sorted((r["n"], r["ratio"]) for r in records if r["pass"] == pname
                                 and r["threads"] == threads and r["rho"] == rho)
                    if sel:
                        n, q = zip(*sel, strict=True)
                        ax.plot(n, q, style, marker=marker, color=colour,
                                label=f"{pname}, {threads}T, rho {rho}")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("particles N")
        ax.set_ylabel("Fortran time / Cython time")
        ax.set_title("< 1: Fortran faster")
        ax.legend(fontsize=6, ncol=2)
    return save_figure(ctx.out, NAME, draw, (7.5, 5.0))
