"""Cost of each physics term: the same system with the terms switched on one at a time.

A jittered lattice at mean density 0.4 and temperature 1.5 (mass 0.4,
h = 2, H = 4, skin 0.3), Heun steps of 1e-4, timed in blocks of three that
the variants take in turn (fifteen blocks each at the full level), for
these fluids:

- ideal gas: a = M = 0 (only the repulsive b term, one smoothing length);
- cohesive: water's a, b, k_b, no M, no transport (the bare vdW fluid);
- cohesive + one of: shear and bulk viscosity (eta, eta_v), heat conduction
  (lambda), the gradient term M, Monaghan artificial viscosity (alpha 1,
  beta 2);
- all: the paper's full model (M, eta, eta_v, lambda; no artificial viscosity).

Times are relative to the bare cohesive fluid and to the ideal gas; the
seconds each pass took inside the timed steps show where the cost goes.
"""

from __future__ import annotations

import statistics
import time

from benchmarks.record import Context, Result, save_figure
from benchmarks.systems import lattice_state, make_model, paper_fluid, set_temperature
from benchmarks.timing import PASSES, TimedBackend, Timing
from vdwsph import backends
from vdwsph.integrate import make_integrator

NAME = "terms"
TITLE = "Cost of each physics term"

SIZES = {
    "smoke": {"side": 10, "method": "all_pairs"},
    "quick": {"side": 10, "method": "all_pairs"},
    "full": {"side": 20, "method": "cells"},
}
BACKEND = "fortran"
THREADS = 2
DT = 1e-4
STEPS_PER_SAMPLE = 3
_BARE = {"M": 0.0, "eta": 0.0, "eta_v": 0.0, "conductivity": 0.0}


def variants() -> list[tuple[str, dict, float, float]]:
    """(label, fluid changes, av_alpha, av_beta) of each variant."""
    full = paper_fluid()
    return [
        ("ideal gas (a = M = 0)", {**_BARE, "a": 0.0}, 0.0, 0.0),
        ("cohesive (a, no M)", _BARE, 0.0, 0.0),
        ("+ viscosity", {**_BARE, "eta": full.eta, "eta_v": full.eta_v}, 0.0, 0.0),
        ("+ heat conduction", {**_BARE, "conductivity": full.conductivity}, 0.0, 0.0),
        ("+ gradient term M", {**_BARE, "M": full.M}, 0.0, 0.0),
        ("+ artificial viscosity", _BARE, 1.0, 2.0),
        ("all (paper's model)", {}, 0.0, 0.0),
    ]


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    state0 = lattice_state(cfg["side"], 0.4)
    res = Result(NAME, TITLE, parameters={"backend": BACKEND, "threads": THREADS,
                                          "n": state0.n, "density": 0.4, "temperature": 1.5,
                                          "h": 2.0, "H": 4.0, "dt": DT, **cfg})
    table = res.table(f"One Heun step, N = {state0.n} ({BACKEND}, {THREADS} threads)", [
        "variant", "step ms (min)", "step ms (median)", "/ cohesive", "/ ideal gas",
        *[f"{p} ms/step" for p in PASSES], "other ms/step"])
    runs = []
    for label, changes, alpha, beta in variants():
        fluid = paper_fluid(**changes)
        tb = TimedBackend(backends.create(BACKEND, threads=THREADS))
        model = make_model(fluid, tb, method=cfg["method"], threads=THREADS,
                           av_alpha=alpha, av_beta=beta)
        state = set_temperature(state0.copy(), model, 1.5)
        integrator = make_integrator("heun", model, hard_collision=0.6)
        integrator.step(state, DT)
        tb.reset()
        runs.append((label, tb, integrator, state, []))
    # The variants take turns, a block of steps each, so that a slow spell of
    # the (shared) machine falls on all of them alike.
    for _ in range(3 * ctx.repeats):
        for _, _, integrator, state, samples in runs:
            t0 = time.perf_counter()
            for _ in range(STEPS_PER_SAMPLE):
                integrator.step(state, DT)
            samples.append((time.perf_counter() - t0) / STEPS_PER_SAMPLE)
    rows = []
    for label, tb, _, _, samples in runs:
        t = Timing(min(samples), statistics.median(samples), len(samples), STEPS_PER_SAMPLE,
                   sum(samples) * STEPS_PER_SAMPLE)
        steps = t.repeats * t.loops
        per_pass = {p: tb.seconds[p] / steps for p in PASSES}
        rows.append((label, t, per_pass, t.total / steps - sum(per_pass.values())))
        ctx.log(f"{NAME}: {label}: {1e3 * t.best:.1f} ms")
    ideal, bare = rows[0][1].best, rows[1][1].best
    for label, t, per_pass, other in rows:
        table.add(label, 1e3 * t.best, 1e3 * t.median, t.best / bare, t.best / ideal,
                  *[1e3 * per_pass[p] for p in PASSES], 1e3 * other)
        res.headline[f"{label} / cohesive"] = t.best / bare
    res.notes.append("Per-pass times are means over the timed steps; 'other' is the mean step "
                     "time minus them (EOS, tensors, integrator, Python).")
    res.figures.append(save_figure(ctx.out, NAME, lambda ax: _draw(ax, rows, bare), (7, 4)))
    return res


def _draw(ax, rows, bare) -> None:
    labels = [r[0] for r in rows]
    ax.barh(range(len(rows)), [r[1].best / bare for r in rows], color="C0")
    ax.set_yticks(range(len(rows)), labels, fontsize=8)
    ax.axvline(1.0, color="grey", lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("step time / bare cohesive fluid")
