"""The paper's scene end to end: ``sph-run examples/quench.toml`` per backend on 2 threads.

The full scene is 50 hot steps and 3000 quench steps of 1000 particles with
the full model and HDF5 output (frames, log, checkpoints).  Each backend
runs it as a user would, in a fresh process (``python -m vdwsph.cli``,
output into a temporary folder); the wall time of that process includes
start-up, imports, the initial state and the writers.  The time stepping
alone is the "done ... in X s" the command prints.  At the full level each
backend runs four times, in turn with the other, and its fastest run is
kept.  Each backend runs as the environment sets the OpenMP threads and with
them pinned to cores (OMP_PROC_BIND=true).  The NumPy reference is timed
over a few steps in this process and extrapolated.  Target: under 10 s
for the whole scene.  Shorter levels run fewer quench steps and also give
the time extrapolated to 3050 steps.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.record import Context, Result
from benchmarks.systems import EXAMPLES, paper_scene
from vdwsph import backends, simulation_from_scene

NAME = "paper"
TITLE = "The paper's scene end to end (examples/quench.toml)"

SIZES = {
    "smoke": {"hot": 2, "quench": 5, "numpy_steps": 0, "runs": 1},
    "quick": {"hot": 50, "quench": 300, "numpy_steps": 2, "runs": 1},
    "full": {"hot": 50, "quench": 3000, "numpy_steps": 5, "runs": 4},
}
THREADS = 2
FULL_STEPS = 3050
TARGET_S = 10.0
_DONE = re.compile(r"done\s+(\d+) steps in ([0-9.]+) s;.*density ([0-9.]+) - ([0-9.]+)")


# The environment of each variant: as inherited, and with the OpenMP threads
# pinned to cores (OMP_PROC_BIND=true, read when the OpenMP runtime starts).
PINNING = {"as set": {}, "OMP_PROC_BIND=true": {"OMP_PROC_BIND": "true"}}


def _sph_run(backend: str, overrides: list[str], out: Path, env: dict[str, str]) -> dict:
    scene = EXAMPLES / "quench.toml"
    cmd = [sys.executable, "-m", "vdwsph.cli", str(scene), "--backend", backend,
           "--threads", str(THREADS), "-q", "--overwrite", "-o",
           str(out / f"quench_{backend}.h5")]
    # The scene's 3050 steps of dt = 1e-4 (its adaptive stepping: the adaptive benchmark).
    for o in ["numerics.adaptive_dt=false", *overrides]:
        cmd += ["--set", o]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True,
                          env={**os.environ, **env})
    wall = time.perf_counter() - t0
    match = _DONE.search(proc.stdout)
    if proc.returncode != 0 or match is None:
        raise RuntimeError(f"sph-run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return {"wall": wall, "steps": int(match.group(1)), "stepping": float(match.group(2)),
            "max_density": float(match.group(4))}


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    overrides = [f"stage.1.steps={cfg['hot']}", f"stage.2.steps={cfg['quench']}"]
    res = Result(NAME, TITLE, parameters={"threads": THREADS, "scene": "examples/quench.toml",
                                          "overrides": overrides, "target_s": TARGET_S, **cfg})
    table = res.table("Wall time of the scene, 2 threads", [
        "backend", "threads", "steps", "process wall s", "time stepping s", "ms per step",
        f"extrapolated to {FULL_STEPS} steps, s", "max density at the end"])
    compiled = [b for b in ("fortran", "cython") if b in backends.available()]
    inherited = os.environ.get("OMP_PROC_BIND")
    variants = [(b, pin) for pin in PINNING for b in compiled]
    with tempfile.TemporaryDirectory() as tmp:
        # The variants take turns, cfg["runs"] times each; the fastest run of each
        # is kept (a shared machine has slow spells).
        runs: dict[tuple[str, str], list[dict]] = {v: [] for v in variants}
        for _ in range(cfg["runs"]):
            for backend, pin in variants:
                ctx.log(f"{NAME}: sph-run with {backend}, threads {pin}")
                runs[backend, pin].append(_sph_run(backend, overrides, Path(tmp), PINNING[pin]))
        for backend, pin in variants:
            r = min(runs[backend, pin], key=lambda run: run["wall"])
            per_step = r["stepping"] / r["steps"]
            overhead = r["wall"] - r["stepping"]
            extrapolated = overhead + per_step * FULL_STEPS
            label = pin if pin != "as set" else f"OMP_PROC_BIND {inherited or 'unset'}"
            table.add(backend, label, r["steps"], r["wall"], r["stepping"], 1e3 * per_step,
                      extrapolated, r["max_density"])
            key = "wall s" if r["steps"] == FULL_STEPS else "extrapolated wall s"
            name = backend if pin == "as set" else f"{backend} ({pin})"
            res.headline[f"{name}: {key} for {FULL_STEPS} steps"] = (
                r["wall"] if r["steps"] == FULL_STEPS else extrapolated)
    if cfg["numpy_steps"]:
        sim = simulation_from_scene(paper_scene(overrides), backend="numpy", threads=1)
        sim.run(1)
        t0 = time.perf_counter()
        sim.run(cfg["numpy_steps"])
        per_step = (time.perf_counter() - t0) / cfg["numpy_steps"]
        table.add("numpy (in process)", 1, cfg["numpy_steps"], None, None, 1e3 * per_step,
                  per_step * FULL_STEPS, None)
        res.headline[f"numpy: extrapolated s for {FULL_STEPS} steps"] = per_step * FULL_STEPS
    res.headline["target s"] = TARGET_S
    return res
