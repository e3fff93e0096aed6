"""The paper's scene at its fixed dt against adaptive dt: wall time and the answer, over seeds.

For each seed (``particles.seed``, the lattice jitter) the bundled quench
scene runs twice as a user would (``python -m vdwsph.cli quench``, a fresh
process, output into a temporary folder): at dt = 1e-4 fixed
(``numerics.adaptive_dt = false``, the paper's 3050 steps) and with
``numerics.adaptive_dt = true`` (first step 1e-4, then the cfl fraction of
each step's smallest stability limit; the protocol keeps its 0.305 of
simulated time; the bundled scene's setting since this measurement).  The
two runs of a seed follow each other, so a change of load on the shared
machine hits both alike.  The answer is read
from the last frame with :func:`vdwsph.analysis.analyse_run`: the liquid
peak density, the maximum density and the liquid's shape.  Target: the
adaptive answers inside the scatter between seeds of the fixed ones, in at
most a third of the time.

A second table measures what the limits of every step cost: the reduction
(:meth:`vdwsph.Model.time_step_limits`) against one evaluation, at N = 1000
and 8000 (the paper's density, full model).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.record import Context, Result
from benchmarks.systems import lattice_state, make_model, paper_fluid, set_temperature

NAME = "adaptive"
TITLE = "The paper's scene: fixed dt against adaptive dt over seeds"
THREADS = 1  # one core each: the machine is shared, and the ratio is what is measured

SIZES = {
    "smoke": {"seeds": [1], "quench": 20, "cost_sides": [10], "cost_repeats": 2},
    "quick": {"seeds": [1, 2], "quench": 600, "cost_sides": [10], "cost_repeats": 5},
    "full": {"seeds": [1, 2, 3, 4], "quench": 3000, "cost_sides": [10, 20], "cost_repeats": 9},
}
_DONE = re.compile(r"done\s+(\d+) steps in ([0-9.]+) s;.*density ([0-9.]+) - ([0-9.]+)")


def _run(seed: int, quench: int, adaptive: bool, out: Path) -> dict:
    path = out / f"quench_{seed}_{'adaptive' if adaptive else 'fixed'}.h5"
    cmd = [sys.executable, "-m", "vdwsph.cli", "quench", "--threads", str(THREADS), "-q",
           "--overwrite", "-o", str(path), "--set", f"particles.seed={seed}", "--set",
           f"stage.2.steps={quench}", "--set", "output.checkpoint_every=0"]
    cmd += ["--set", f"numerics.adaptive_dt={'true' if adaptive else 'false'}"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": str(THREADS)})
    wall = time.perf_counter() - t0
    match = _DONE.search(proc.stdout)
    if proc.returncode != 0 or match is None:
        raise RuntimeError(f"sph-run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    from vdwsph.analysis import analyse_run

    result = analyse_run(path)
    liquid = result.split.liquid
    return {"seed": seed, "adaptive": adaptive, "wall_s": wall,
            "steps": int(match.group(1)), "stepping_s": float(match.group(2)),
            "max_density": float(match.group(4)),
            "liquid_peak": liquid.peak if liquid is not None else float("nan"),
            "liquid_median": liquid.median if liquid is not None else float("nan"),
            "shape": result.shape.kind if result.shape is not None else "one phase",
            "time": result.time}


def _limits_cost(side: int, repeats: int) -> tuple[int, float, float]:
    """(N, one evaluation, the limits' reduction), best of ``repeats`` (seconds)."""
    model = make_model(paper_fluid(), "fortran", method="all_pairs", threads=THREADS)
    state = set_temperature(lattice_state(side, 0.4, mass=0.4), model, 1.5)
    fields = model.evaluate(state)
    evals, limits = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.evaluate(state)
        evals.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(100):
            model.time_step_limits(fields.sound_speed, state.v, fields.rho)
        limits.append((time.perf_counter() - t0) / 100)
    return state.n, min(evals), min(limits)


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    res = Result(NAME, TITLE, parameters={"scene": "quench (bundled)", "threads": THREADS,
                                          "backend": "fortran", **cfg})
    table = res.table("Per seed: wall time (s) and the answer of the last frame", [
        "seed", "dt", "steps", "wall s", "stepping s", "t end", "liquid peak",
        "liquid median", "max density", "shape"])
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in cfg["seeds"]:
            for adaptive in (False, True):
                r = _run(seed, cfg["quench"], adaptive, Path(tmp))
                rows.append(r)
                table.add(seed, "adaptive" if adaptive else "1e-4 fixed", r["steps"],
                          r["wall_s"], r["stepping_s"], r["time"], r["liquid_peak"],
                          r["liquid_median"], r["max_density"], r["shape"])
                ctx.log(f"{NAME}: seed {seed} {'adaptive' if adaptive else 'fixed'}: "
                        f"{r['steps']} steps, {r['wall_s']:.1f} s, liquid peak "
                        f"{r['liquid_peak']:.4f}, max {r['max_density']:.4f}, {r['shape']}")
    fixed = [r for r in rows if not r["adaptive"]]
    adapt = [r for r in rows if r["adaptive"]]
    summary = res.table("Fixed against adaptive over the seeds", [
        "quantity", "fixed min", "fixed max", "adaptive min", "adaptive max"])
    for key in ("liquid_peak", "liquid_median", "max_density"):
        f = [r[key] for r in fixed]
        a = [r[key] for r in adapt]
        summary.add(key.replace("_", " "), min(f), max(f), min(a), max(a))
    wall_ratio = sum(r["wall_s"] for r in adapt) / sum(r["wall_s"] for r in fixed)
    step_ratio = sum(r["stepping_s"] for r in adapt) / sum(r["stepping_s"] for r in fixed)
    res.headline["adaptive / fixed wall time (sum over seeds)"] = wall_ratio
    res.headline["adaptive / fixed stepping time"] = step_ratio
    res.headline["adaptive / fixed steps"] = (sum(r["steps"] for r in adapt)
                                              / sum(r["steps"] for r in fixed))
    res.headline["liquid peak fixed (min, max)"] = [min(r["liquid_peak"] for r in fixed),
                                                    max(r["liquid_peak"] for r in fixed)]
    res.headline["liquid peak adaptive (min, max)"] = [min(r["liquid_peak"] for r in adapt),
                                                       max(r["liquid_peak"] for r in adapt)]
    res.headline["shapes fixed / adaptive"] = (", ".join(r["shape"] for r in fixed) + " / "
                                              + ", ".join(r["shape"] for r in adapt))

    cost = res.table("Cost of the limits of every evaluation (one thread)", [
        "N", "one evaluation ms", "limits reduction us", "share of an evaluation"])
    for side in cfg["cost_sides"]:
        n, t_eval, t_lim = _limits_cost(side, cfg["cost_repeats"])
        cost.add(n, 1e3 * t_eval, 1e6 * t_lim, t_lim / t_eval)
        res.headline[f"limits share of an evaluation, N = {n}"] = t_lim / t_eval
    res.notes.append("The machine (2 cores) was shared with other work while this ran: "
                     "wall times are compared only within a seed's pair and as sums.")
    res.notes.append("The adaptive run's last frame is the first step at or after 3000 "
                     "reference steps of time (0.300), the fixed one's exactly at step 3000.")
    res.notes.append(f"Answer scatter: the fixed runs' liquid peaks span "
                     f"{np.ptp([r['liquid_peak'] for r in fixed]):.4f} between seeds.")
    return res
