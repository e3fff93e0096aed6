"""OpenMP on a busy machine: the paper's scene on 2 threads beside a busy process, against 1.

The bundled quench scene, shortened (``stage.2.steps``), runs as a user would
(``python -m vdwsph.cli quench --threads N``, a fresh process) under each
OpenMP wait policy: libgomp's default (long spinning; vdwsph told to leave
the environment alone), ``GOMP_SPINCOUNT=10000`` and ``OMP_WAIT_POLICY=passive``
(the two that :mod:`vdwsph.threads` chooses from), and what vdwsph chooses by
itself.  Three blocks, in turn: no other process started by the benchmark
("idle", before), one busy process (``python -c 'while 1: pass'``, started
and killed here), and "idle" again after.  Each run's time stepping (the
"done ... in X s" it prints) is kept; the minimum over the repeats is
shown, with 1 thread under vdwsph's own policy as the reference of each
block.  Targets: loaded, 2 threads no slower than 1; idle, the chosen policy
within 5% of libgomp's default.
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

NAME = "threads"
TITLE = "OpenMP wait policy: 2 threads against 1 beside a busy process"

SIZES = {  # smoke: the loaded block alone, vdwsph's own policy against 1 thread
    "smoke": {"quench": 2, "repeats": 1, "policies": ["vdwsph's choice"], "idle": False},
    "quick": {"quench": 300, "repeats": 2, "policies": None, "idle": True},
    "full": {"quench": 600, "repeats": 3, "policies": None, "idle": True},
}
POLICIES = {
    "libgomp default": {"VDWSPH_KEEP_OMP_ENV": "1"},
    "GOMP_SPINCOUNT=10000": {"GOMP_SPINCOUNT": "10000"},
    "OMP_WAIT_POLICY=passive": {"OMP_WAIT_POLICY": "passive"},
    "vdwsph's choice": {},
}
_DONE = re.compile(r"done\s+(\d+) steps in ([0-9.]+) s")
_CLEAN = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "OMP_NUM_THREADS", "VDWSPH_KEEP_OMP_ENV")


def _run(threads: int, quench: int, env: dict[str, str], out: Path) -> float:
    cmd = [sys.executable, "-m", "vdwsph.cli", "quench", "--threads", str(threads), "-q",
           "--overwrite", "-o", str(out / "threads.h5"), "--set", f"stage.2.steps={quench}",
           "--set", "output.checkpoint_every=0", "--set", "output.frame_every=0",
           "--set", "numerics.adaptive_dt=false"]  # the 50 + 600 steps of 1e-4
    base = {k: v for k, v in os.environ.items() if k not in _CLEAN}
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True, env={**base, **env})
    match = _DONE.search(proc.stdout)
    if proc.returncode != 0 or match is None:
        raise RuntimeError(f"sph-run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return float(match.group(2))


def _block(cfg: dict, out: Path, ctx: Context, label: str) -> dict[str, float]:
    times: dict[str, list[float]] = {}
    for _ in range(cfg["repeats"]):
        times.setdefault("1 thread", []).append(_run(1, cfg["quench"], {}, out))
        for policy, env in POLICIES.items():
            if cfg["policies"] is not None and policy not in cfg["policies"]:
                continue
            times.setdefault(f"2 threads, {policy}", []).append(
                _run(2, cfg["quench"], env, out))
    best = {k: min(v) for k, v in times.items()}
    ctx.log(f"{NAME}: {label}: " + ", ".join(f"{k} {v:.2f} s" for k, v in best.items()))
    return best


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    res = Result(NAME, TITLE, parameters={"scene": "quench (bundled)", "backend": "fortran",
                                          **cfg, "policies": list(POLICIES)})
    blocks: dict[str, dict[str, float]] = {}
    loads: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if cfg["idle"]:
            loads["idle before"] = os.getloadavg()[0]
            blocks["idle before"] = _block(cfg, out, ctx, "idle before")
        busy = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
        try:
            time.sleep(1.0)
            loads["one busy process"] = os.getloadavg()[0]
            blocks["one busy process"] = _block(cfg, out, ctx, "one busy process")
        finally:
            busy.kill()
            busy.wait()
        if cfg["idle"]:
            loads["idle after"] = os.getloadavg()[0]
            blocks["idle after"] = _block(cfg, out, ctx, "idle after")
    table = res.table("Time stepping (s, minimum of the repeats) and ratio to 1 thread", [
        "block", "1-min load at start", "variant", "stepping s", "/ 1 thread"])
    for block, best in blocks.items():
        ref = best["1 thread"]
        for variant, t in best.items():
            table.add(block, loads[block], variant, t, t / ref)
    loaded = blocks["one busy process"]
    res.headline["loaded: 2 threads (vdwsph's choice) / 1 thread"] = (
        loaded["2 threads, vdwsph's choice"] / loaded["1 thread"])
    if "2 threads, libgomp default" in loaded:
        res.headline["loaded: 2 threads (libgomp default) / 1 thread"] = (
            loaded["2 threads, libgomp default"] / loaded["1 thread"])
    for block in ("idle before", "idle after"):
        if block not in blocks:
            continue
        b = blocks[block]
        res.headline[f"{block}: vdwsph's choice / libgomp default, 2 threads"] = (
            b["2 threads, vdwsph's choice"] / b["2 threads, libgomp default"])
        res.headline[f"{block}: GOMP_SPINCOUNT=10000 / libgomp default, 2 threads"] = (
            b["2 threads, GOMP_SPINCOUNT=10000"] / b["2 threads, libgomp default"])
    res.notes.append("The machine (2 cores) was shared with other developers' work while this "
                     "ran, so the 'idle' blocks are only idle of this benchmark's own busy "
                     "process; the 1-minute load average at the start of each block is shown.")
    res.notes.append("vdwsph's choice: OMP_WAIT_POLICY=passive when the 1-minute load leaves "
                     "fewer than two cores free (load > cores - 1.5), else "
                     "GOMP_SPINCOUNT=10000 (vdwsph.threads).")
    return res
