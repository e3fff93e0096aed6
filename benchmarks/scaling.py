"""Scaling: time per particle-step and memory per particle from 10^3 to 10^6 particles; H/h.

Each size runs in a fresh Python process (so that the peak resident set
size belongs to that size alone): a jittered lattice at mean density 0.4
(one particle per unit volume, mass 0.4) at temperature 1.5, the paper's
full water model, h = 2, H = 4, skin 0.3, cell list, Heun steps of 1e-4.
The process reports the best and median step time, the bytes held by the
neighbour list, the state and one evaluation's fields, and how much its
peak RSS (``resource.getrusage``) grew from just after the imports.  The
target is under 2 KB per particle at 10^6 particles.

The second part keeps N fixed and h = 2 and raises H: the listed pairs
grow as (H + skin)^3, and with them every pass's loop, while the work of
the pairs inside h stays the same, so the step cost grows more slowly.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from benchmarks.record import Context, Result
from benchmarks.systems import lattice_state, make_model, paper_fluid, set_temperature
from benchmarks.timing import measure, peak_rss_bytes

NAME = "scaling"
TITLE = "Scaling with N (cell list) and with H/h"

SIZES = {
    "smoke": {"sides": [10], "ratio_side": 10, "H": [2.0, 4.0]},
    "quick": {"sides": [10, 20, 30, 40], "ratio_side": 20, "H": [2.0, 3.0, 4.0, 5.0, 6.0]},
    "full": {"sides": [10, 20, 30, 40, 63, 100], "ratio_side": 30,
             "H": [2.0, 3.0, 4.0, 5.0, 6.0]},
}
BACKEND = "fortran"
THREADS = 2
TARGET_BYTES = 2048
DT = 1e-4


def _array_bytes(obj: object) -> int:
    """Bytes of the NumPy arrays among an object's attributes."""
    return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray))


def measure_size(n_side: int, H: float, backend: str, threads: int, repeats: int) -> dict:
    """One size, in this process: step times (s), held bytes and peak-RSS growth (bytes)."""
    from vdwsph.integrate import make_integrator

    rss0 = peak_rss_bytes()
    state = lattice_state(n_side, 0.4)
    model = make_model(paper_fluid(), backend, H=H, threads=threads)
    set_temperature(state, model, 1.5)
    integrator = make_integrator("heun", model, hard_collision=0.6)
    t = measure(lambda: integrator.step(state, DT), repeats, min_sample=0.0, budget=60.0)
    nl = model.neighbours
    nbrs_bytes = (nl.nbrs.base if nl.nbrs.base is not None else nl.nbrs).nbytes
    list_bytes = nbrs_bytes + nl.offsets.nbytes + state.x.nbytes  # x: the reference copy
    fields = integrator.evaluate(state)
    held = {"neighbour_list": list_bytes, "state": _array_bytes(state),
            "fields": _array_bytes(fields)}
    return {"n": state.n, "H": H, "step_best": t.best, "step_median": t.median,
            "repeats": t.repeats, "listed_pairs": nl.n_pairs, "builds": nl.builds,
            "held": held, "rss_growth": peak_rss_bytes() - rss0}


def _child(n_side: int, H: float, ctx: Context) -> dict:
    code = ("import json, sys; from benchmarks.scaling import measure_size; "
            f"print(json.dumps(measure_size({n_side}, {H}, {BACKEND!r}, {THREADS}, "
            f"{ctx.repeats})))")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    res = Result(NAME, TITLE, parameters={
        "backend": BACKEND, "threads": THREADS, "density": 0.4, "mass": 0.4, "h": 2.0,
        "skin": 0.3, "method": "cells", "integrator": "heun", "dt": DT,
        "target_bytes_per_particle": TARGET_BYTES, **cfg})
    table = res.table("Cost and memory against N (H = 4)", [
        "N", "step s (min)", "step s (median)", "us per particle-step", "listed pairs/particle",
        "list B/particle", "state+fields B/particle", "peak RSS growth B/particle"])
    records = []
    for n_side in cfg["sides"]:
        ctx.log(f"{NAME}: N = {n_side ** 3} in a fresh process")
        r = _child(n_side, 4.0, ctx)
        records.append(r)
        n = r["n"]
        table.add(n, r["step_best"], r["step_median"], 1e6 * r["step_best"] / n,
                  r["listed_pairs"] / n, r["held"]["neighbour_list"] / n,
                  (r["held"]["state"] + r["held"]["fields"]) / n, r["rss_growth"] / n)
    big = records[-1]
    res.headline[f"step time at N = {big['n']}, s"] = big["step_best"]
    res.headline[f"us per particle-step at N = {big['n']}"] = 1e6 * big["step_best"] / big["n"]
    res.headline[f"peak RSS growth per particle at N = {big['n']}, bytes"] = (
        big["rss_growth"] / big["n"])
    res.headline[f"held arrays per particle at N = {big['n']}, bytes"] = (
        sum(big["held"].values()) / big["n"])
    res.headline["target bytes per particle at 10^6"] = TARGET_BYTES
    ratio = _h_ratio(ctx, res, cfg)
    res.figures.append(_plot(ctx, records, ratio))
    return res


def _h_ratio(ctx: Context, res: Result, cfg: dict) -> list[dict]:
    from vdwsph.integrate import make_integrator

    state0 = lattice_state(cfg["ratio_side"], 0.4)
    table = res.table(f"Cost against H/h at N = {state0.n} (h = 2)", [
        "H", "H/h", "step s (min)", "step s (median)", "us per particle-step",
        "listed pairs/particle", "relative to H = 4"])
    records = []
    for H in cfg["H"]:
        state = state0.copy()
        model = make_model(paper_fluid(), BACKEND, H=H, threads=THREADS)
        set_temperature(state, model, 1.5)
        integrator = make_integrator("heun", model, hard_collision=0.6)
        t = measure(lambda integrator=integrator, state=state: integrator.step(state, DT),
                    ctx.repeats, min_sample=0.0, budget=30.0)
        records.append({"H": H, "step": t.best, "median": t.median,
                        "pairs": model.neighbours.n_pairs / state.n})
    ref = next((r["step"] for r in records if r["H"] == 4.0), records[-1]["step"])
    for r in records:
        table.add(r["H"], r["H"] / 2.0, r["step"], r["median"], 1e6 * r["step"] / state0.n,
                  r["pairs"], r["step"] / ref)
    return records


def _plot(ctx: Context, records: list[dict], ratio: list[dict]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    n = np.array([r["n"] for r in records])
    a.loglog(n, [1e6 * r["step_best"] / r["n"] for r in records], "o-",
             label="us per particle-step")
    a.loglog(n, [r["rss_growth"] / r["n"] / 1024 for r in records], "s--",
             label="peak RSS growth, KiB/particle")
    a.loglog(n, [sum(r["held"].values()) / r["n"] / 1024 for r in records], "^:",
             label="held arrays, KiB/particle")
    a.axhline(TARGET_BYTES / 1024, color="grey", lw=0.8)
    a.set_xlabel("particles N")
    a.set_ylabel("per particle (grey: 2 KiB target)")
    a.legend(fontsize=7)
    h = np.array([r["H"] for r in ratio])
    b.plot(h / 2.0, [r["step"] / ratio[0]["step"] for r in ratio], "o-", label="step time")
    b.plot(h / 2.0, [r["pairs"] / ratio[0]["pairs"] for r in ratio], "k:", label="listed pairs")
    b.set_xlabel("H/h (h = 2)")
    b.set_ylabel("relative to the smallest H")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ctx.out / f"{NAME}.png", dpi=110)
    plt.close(fig)
    return f"{NAME}.png"
