"""What a variable-h (grad-h) step costs against a fixed-h step at the same N.

Planar slabs at T = 0.9 (water preset; vapour at half, liquid at 0.95 of the
binodal densities, the start of validation/variable_h.py), in 3D (the
validation's 11 x 11 x 24 box, 3539 particles) and in 2D.  Each run is a
fresh process that builds the fixed-h and the variable-h scene, takes
``warm`` steps of each (the first neighbour list, the first solves from the
scene's h) and times ``blocks`` runs of ``steps`` more of each, in turn (so
that a change of the machine's load hits both): the time per step is the
best block's, including the list rebuilds as they come.  The
fixed-h run has h = the liquid's eta (m / rho_l)^(1/d) and H = 1.5 h (the
variable-h run's values in the liquid).  Both backends, 1 and 2 threads.

With ``/work/venv-old`` present (an install of the tree before the compiled
per-particle solve) every variable-h run is repeated with it, in the same
way, right after, as the "before" column.  The result is the ratio
variable / fixed at the same backend and threads (the target: at most 3),
measured in one run; times are on the machine and load the summary names.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.record import Context, Result

NAME = "variable_h_cost"
TITLE = "Cost of a variable-h step against a fixed-h step at the same N"
OLD_PYTHON = Path("/work/venv-old/bin/python")

SIZES = {
    "smoke": {"dims": [2], "backends": ["fortran"], "threads": [1], "warm": 2, "steps": 3,
              "blocks": 1},
    "quick": {"dims": [2, 3], "backends": ["fortran", "cython"], "threads": [1, 2], "warm": 3,
              "steps": 10, "blocks": 2},
    "full": {"dims": [2, 3], "backends": ["fortran", "cython"], "threads": [1, 2], "warm": 5,
             "steps": 20, "blocks": 3},
}

T = 0.9
ETA = 1.8
MASS = 0.4

SCENE = """
[domain]
dimension = {dim}
box = {box}
boundary = "periodic"

[fluid]
preset = "water"

[particles]
init = "slab"
axis = "{axis}"
slab_width = {slab}
mass = {mass}
liquid_density = {liquid}
vapour_density = {vapour}
jitter = 0.05
seed = 1
temperature = {T}

[numerics]
h = {h}
H = {H}
dt = 2e-4
adaptive_dt = true
cfl = 0.8
integrator = "@KDK@"
backend = "{backend}"
threads = {threads}
hard_collision = 0.5
{smoothing}

[[stage]]
steps = 100000
thermostat = "rescale"
temperature = {T}

[output]
frame_every = 0
log_every = 0
checkpoint_every = 0
"""

# Run in a fresh interpreter (the current install or the old one): the scene
# text on stdin, one JSON line out.
WORKER = r"""
import json, sys, time
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import parse_scene
from vdwsph import integrate
job = json.loads(sys.stdin.read())
# kick-drift-kick by the name the install gives it (older installs named it otherwise)
kdk = next((k for k, c in getattr(integrate, "INTEGRATORS", {}).items()
            if c.__name__ == "KickDriftKick"), "kick_drift_kick")
sims = [simulation_from_scene(parse_scene(text.replace("@KDK@", kdk), source="variable_h_cost"))
        for text in job["texts"]]
for sim in sims:
    sim.run(job["warm"])
best = [float("inf")] * len(sims)
for _ in range(job["blocks"]):  # the scenes' blocks in turn, so that a change of load hits all
    for k, sim in enumerate(sims):
        t0 = time.perf_counter()
        sim.run(job["steps"])
        best[k] = min(best[k], (time.perf_counter() - t0) / job["steps"])
out = []
for sim, b in zip(sims, best):
    model = sim.model
    nl = getattr(model, "neighbours", None)
    out.append({"n": int(sim.state.n), "s_per_step": b,
                "builds": int(getattr(nl, "builds", 0))})
print(json.dumps(out))
"""


def scene_text(dim: int, backend: str, threads: int, adaptive: bool) -> str:
    """The slab of the module's docstring in ``dim`` dimensions."""
    from vdwsph import thermo
    from vdwsph.fluid import water

    rho_v, rho_l, _ = thermo.binodal(water(), T)
    vapour_h = ETA * (MASS / (0.5 * rho_v)) ** (1 / dim)  # the thinnest vapour's h
    W = float(int(2 * (1.5 * vapour_h * 1.05 + 0.3)) + 1)
    slab, length = (8.0, 24.0) if dim == 3 else (12.0, 36.0)
    box = [W] * (dim - 1) + [length]
    h_liquid = ETA * (MASS / rho_l) ** (1 / dim)
    smoothing = f'smoothing = "adaptive"\neta = {ETA}\nh_min = 0.6' if adaptive else ""
    return SCENE.format(dim=dim, box=json.dumps(box), axis="xyz"[dim - 1], slab=slab, mass=MASS,
                        liquid=0.95 * rho_l, vapour=0.5 * rho_v, T=T, h=round(h_liquid, 3),
                        H=round(1.5 * h_liquid, 3), backend=backend, threads=threads,
                        smoothing=smoothing)


def _measure(python: str, texts: list[str], threads: int, warm: int, steps: int,
             blocks: int) -> list[dict]:
    """Per scene of ``texts``, run in one process with their blocks in turn: N, the best
    block's seconds per step and the list builds."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    with tempfile.TemporaryDirectory() as tmp:  # away from any source tree
        proc = subprocess.run([python, "-c", WORKER], input=json.dumps(
            {"texts": texts, "warm": warm, "steps": steps, "blocks": blocks}),
            capture_output=True, text=True, cwd=tmp, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"{python} failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    old = OLD_PYTHON.exists()
    res = Result(NAME, TITLE, parameters={"T": T, "eta": ETA, "H/h": 1.5, **cfg,
                                          "before": str(OLD_PYTHON) if old else "none"})
    table = res.table("Seconds per step, and variable-h over fixed-h at the same N and threads", [
        "dim", "N", "backend", "threads", "fixed s", "variable s", "variable / fixed",
        "variable list builds", "before: variable s", "before: variable / fixed", "speed-up"])
    ratios = []
    for dim in cfg["dims"]:
        for backend in cfg["backends"]:
            for threads in cfg["threads"]:
                timing = (threads, cfg["warm"], cfg["steps"], cfg["blocks"])
                fixed, var = _measure(sys.executable, [scene_text(dim, backend, threads, False),
                                                       scene_text(dim, backend, threads, True)],
                                      *timing)
                before = (_measure(str(OLD_PYTHON), [scene_text(dim, backend, threads, True)],
                                   *timing)[0] if old else None)
                ratio = var["s_per_step"] / fixed["s_per_step"]
                ratios.append(ratio)
                b = before["s_per_step"] if before else float("nan")
                table.add(dim, var["n"], backend, threads, fixed["s_per_step"],
                          var["s_per_step"], ratio, var["builds"], b, b / fixed["s_per_step"],
                          b / var["s_per_step"])
                ctx.log(f"{NAME}: {dim}D N={var['n']} {backend} x{threads}: fixed "
                        f"{fixed['s_per_step'] * 1e3:.1f} ms, variable "
                        f"{var['s_per_step'] * 1e3:.1f} ms ({ratio:.2f}x), before "
                        f"{b * 1e3:.1f} ms")
    res.headline = {"largest variable/fixed": max(ratios), "smallest variable/fixed": min(ratios)}
    res.notes.append("Each time is the best of `blocks` runs of `steps` steps after `warm` "
                     "steps; the fixed and variable scenes of a row run in one fresh process, "
                     "their blocks in turn; the before runs in another, right after. "
                     "'variable list builds' counts the per-particle list's builds over the "
                     "whole variable-h run (warm-up included).")
    return res
