"""Neighbour search: the O(N^2) all-pairs build against the cell list, and the skin.

Part 1 times one list build (radius H + skin = 4.3, mean density 0.4 =
one particle per unit volume) with both methods, both compiled backends,
1 and 2 threads, and finds the particle number where the cell list becomes
faster.  Below 2197 particles (box < 3 x 4.3 = 12.9) no box axis holds three
cells, where the cell search is meant to scan all pairs.

Part 2 runs the paper's quench (after its 50-step hot start, shared by all
runs) for a fixed number of steps with several skins and splits the wall
time per step into list builds, pair passes and the rest: a larger skin
means fewer rebuilds but more listed pairs for every pass to skip.
"""

from __future__ import annotations

import math
import time

import numpy as np

from benchmarks.record import Context, Result, save_figure
from benchmarks.systems import lattice_state, paper_scene
from benchmarks.timing import TimedBackend, measure
from vdwsph import backends, simulation_from_scene
from vdwsph.backends import _checks as chk

NAME = "neighbours"
TITLE = "Neighbour search: all pairs against cells; cost of the skin"

SIZES = {
    "smoke": {"sides": [10], "threads": [1],
              "skin_cases": [("N=1000 all_pairs", ["stage.1.steps=2"], [0.0, 0.3], 4)]},
    "quick": {"sides": [9, 12, 13, 16, 20], "threads": [1, 2],
              "skin_cases": [("N=1000 all_pairs", [], [0.0, 0.1, 0.3, 0.6, 1.0], 60)]},
    "full": {"sides": [9, 10, 12, 13, 14, 16, 20, 25, 30], "threads": [1, 2],
             "skin_cases": [
                 ("N=1000 all_pairs", [], [0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0], 300),
                 ("N=8000 cells", ["domain.box=20", "particles.count=8000",
                                   'numerics.neighbours="cells"'],
                  [0.0, 0.1, 0.3, 0.6, 1.0, 1.5], 100)]},
}
RADIUS = 4.3
SKIN_BACKEND = "fortran"
SKIN_THREADS = 2


def _crossover(sizes: list[int], ratio: list[float]) -> float | str | None:
    """N beyond which the cell list stays faster (all_pairs/cells > 1), log-log interpolated.

    None when the cell list is not faster at the largest size; "<= N0" when
    it is faster at every size from the smallest, N0.
    """
    k = len(ratio)
    while k > 0 and ratio[k - 1] > 1.0:
        k -= 1
    if k == len(ratio):
        return None
    if k == 0:
        return f"<= {sizes[0]}"
    a, b = math.log(ratio[k - 1]), math.log(ratio[k])
    f = -a / (b - a) if b != a else 0.0
    return float(math.exp(math.log(sizes[k - 1]) + f * math.log(sizes[k] / sizes[k - 1])))


def _builds(ctx: Context, res: Result, cfg: dict, names: list[str]) -> list[dict]:
    table = res.table("One list build (radius 4.3), ms: min of repeats (median)", [
        "N", "backend", "threads", "all_pairs ms", "all_pairs median", "cells ms",
        "cells median", "all_pairs/cells", "pairs"])
    records = []
    for n_side in cfg["sides"]:
        state = lattice_state(n_side, 0.4)
        for name in names:
            for threads in cfg["threads"]:
                be = backends.create(name, threads=threads)
                # A build as the model's list makes it: the checked inputs, then the search.
                t = {m: measure(lambda m=m, be=be, s=state: be.neighbours(chk.neighbour_inputs(
                    s.x, s.box, s.periodic, RADIUS, m)), ctx.repeats, budget=15.0)
                     for m in ("all_pairs", "cells")}
                pairs = len(be.neighbours(chk.neighbour_inputs(
                    state.x, state.box, state.periodic, RADIUS, "cells"))[1])
                ratio = t["all_pairs"].best / t["cells"].best
                table.add(state.n, name, threads, 1e3 * t["all_pairs"].best,
                          1e3 * t["all_pairs"].median, 1e3 * t["cells"].best,
                          1e3 * t["cells"].median, ratio, pairs)
                records.append({"n": state.n, "backend": name, "threads": threads,
                                "all_pairs": t["all_pairs"].best, "cells": t["cells"].best,
                                "ratio": ratio})
        ctx.log(f"{NAME}: builds at N = {state.n} done")
    cross = res.table("Where the cell list becomes faster", ["backend", "threads", "crossover N"])
    for name in names:
        for threads in cfg["threads"]:
            sel = sorted((r["n"], r["ratio"]) for r in records
                         if r["backend"] == name and r["threads"] == threads)
            n_cross = _crossover([s[0] for s in sel], [s[1] for s in sel])
            cross.add(name, threads, n_cross)
            res.headline[f"all_pairs/cells crossover N, {name}, {threads} thread(s)"] = n_cross
    return records


def _skin_runs(ctx: Context, res: Result, cfg: dict) -> list[dict]:
    table = res.table(
        f"Quench steps 50 onwards ({SKIN_BACKEND}, {SKIN_THREADS} threads): cost against skin",
        ["case", "skin", "steps", "builds", "steps per build", "ms per build",
         "pair passes ms/step", "builds ms/step", "other ms/step", "wall ms/step",
         "listed pairs"])
    records = []
    for case, overrides, skins, steps in cfg["skin_cases"]:
        warm = simulation_from_scene(paper_scene(overrides), backend=SKIN_BACKEND,
                                     threads=SKIN_THREADS)
        warm.run(warm.stages[0].end)  # the hot start, once for every skin
        start = warm.state
        for skin in skins:
            sim = simulation_from_scene(paper_scene([*overrides, f"numerics.skin={skin}"]),
                                        backend=SKIN_BACKEND, threads=SKIN_THREADS,
                                        state=start.copy())
            tb = TimedBackend(sim.model.backend)
            sim.model.backend = tb
            sim.model.neighbours.backend = tb
            sim.fields()
            tb.reset()
            builds0 = sim.model.neighbours.builds
            t0 = time.perf_counter()
            sim.run(steps)
            wall = (time.perf_counter() - t0) / steps
            builds = sim.model.neighbours.builds - builds0
            build_s = tb.seconds["neighbours"]
            passes = (tb.total - build_s) / steps
            rec = {"case": case, "skin": skin, "wall": wall, "builds": builds,
                   "build_per_step": build_s / steps, "passes": passes}
            records.append(rec)
            table.add(case, skin, steps, builds, steps / builds if builds else None,
                      1e3 * build_s / builds if builds else None, 1e3 * passes,
                      1e3 * build_s / steps, 1e3 * (wall - passes - build_s / steps),
                      1e3 * wall, sim.model.neighbours.n_pairs)
        best = min((r for r in records if r["case"] == case), key=lambda r: r["wall"])
        res.headline[f"fastest skin, {case}"] = best["skin"]
        res.headline[f"wall ms per step at that skin, {case}"] = 1e3 * best["wall"]
        ctx.log(f"{NAME}: skins of {case} done")
    return records


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    names = [b for b in ("fortran", "cython") if b in backends.available()]
    res = Result(NAME, TITLE, parameters={"radius": RADIUS, "density": 0.4, "mass": 0.4,
                                          "backends": names, "skin_backend": SKIN_BACKEND,
                                          "skin_threads": SKIN_THREADS, **cfg})
    builds = _builds(ctx, res, cfg, names)
    skins = _skin_runs(ctx, res, cfg)
    res.figures.append(_plot_builds(ctx, builds))
    res.figures.append(_plot_skins(ctx, skins))
    res.notes.append("Below N = 2197 (box < 12.9) no box axis holds three cells of the list "
                     "radius 4.3, where the cell search is meant to scan all pairs.")
    return res


def _plot_builds(ctx: Context, records: list[dict]) -> str:
    def draw(ax):
        for k, (name, threads) in enumerate(sorted({(r["backend"], r["threads"])
                                                    for r in records})):
            sel = sorted((r["n"], r["all_pairs"], r["cells"]) for r in records
                         if r["backend"] == name and r["threads"] == threads)
            n, tv, tc = (np.array(c) for c in zip(*sel, strict=True))
            ax.loglog(n, 1e3 * tv, "o-", color=f"C{k}", label=f"all_pairs {name} {threads}T")
            ax.loglog(n, 1e3 * tc, "s--", color=f"C{k}", label=f"cells {name} {threads}T")
        ax.set_xlabel("particles N")
        ax.set_ylabel("one build, ms")
        ax.legend(fontsize=7)
    return save_figure(ctx.out, f"{NAME}_builds", draw)


def _plot_skins(ctx: Context, records: list[dict]) -> str:
    def draw(ax):
        for k, case in enumerate(dict.fromkeys(r["case"] for r in records)):
            sel = [r for r in records if r["case"] == case]
            s = [r["skin"] for r in sel]
            ax.plot(s, [1e3 * r["wall"] for r in sel], "o-", color=f"C{k}", label=f"{case} wall")
            ax.plot(s, [1e3 * r["passes"] for r in sel], "s--", color=f"C{k}",
                    label=f"{case} pair passes")
            ax.plot(s, [1e3 * r["build_per_step"] for r in sel], "^:", color=f"C{k}",
                    label=f"{case} builds")
        ax.set_yscale("log")
        ax.set_xlabel("skin")
        ax.set_ylabel("ms per step")
        ax.legend(fontsize=7)
    return save_figure(ctx.out, f"{NAME}_skin", draw)
