"""Sweep throughput: 8 members of the paper's scene on Dask against the same runs one by one.

The paper's scene (``examples/quench.toml``: 1000 particles, 50 hot steps and
3000 quench steps, full model, HDF5 output) with eight seeds, run three ways
on this machine:

- as a sweep (``vdwsph.sweep.run_sweep``) on a LocalCluster of 2 worker
  processes of 1 OpenMP thread each;
- one after another with ``sph-run --threads 2`` (``python -m vdwsph.cli``,
  a fresh process each, as a user would);
- as a sweep on 1 worker process of 2 threads.

Each sweep's wall time includes starting the cluster; its ``members_s`` is
from the first submission to the last result.  Dask's cost per member
(scheduling, transfer of the task and its record, collecting) is measured on
the 1-worker sweep, where the worker runs the members back to back: the
members' phase minus the sum of the task times the worker measured (each
task: the run, its analysis and its files), divided by the number of
members, as a share of a member's run time.  The time a task spends outside
``run_main`` (the phase analysis of the last frame, record files) is
reported beside it: that is the sweep's own cost, not Dask's.

Targets (issue 16): the 2x1 sweep at least as fast as the serial runs;
Dask's cost under 2 % of a member's wall time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.record import Context, Result
from benchmarks.systems import EXAMPLES

NAME = "sweep"
TITLE = "Sweep throughput: 8 paper scenes on Dask against serial sph-run"

SIZES = {
    "smoke": {"members": 2, "hot": 2, "quench": 5},
    "quick": {"members": 8, "hot": 50, "quench": 300},
    "full": {"members": 8, "hot": 50, "quench": 3000},
}
CORES = 2


def _sweep(cfg: dict, out: Path, workers: int, threads: int):
    from vdwsph.sweep import make_sweep, run_sweep
    from vdwsph.sweep.results import read_json

    sweep = make_sweep(EXAMPLES / "quench.toml",
                       axes={"particles.seed": list(range(1, cfg["members"] + 1))},
                       common=[f"stage.1.steps={cfg['hot']}", f"stage.2.steps={cfg['quench']}"],
                       threads=threads, name=f"throughput_{workers}x{threads}")
    run = run_sweep(sweep, out / f"sweep_{workers}x{threads}", workers=workers, progress=None)
    if run.exit_status != 0:
        raise RuntimeError(f"sweep {workers}x{threads} failed: {run.failed}")
    records = [read_json(out / f"sweep_{workers}x{threads}" / "members" / k / "result.json")
               for k in run.table["key"]]
    return run, records


def _serial(cfg: dict, out: Path) -> tuple[float, list[float]]:
    walls = []
    t0 = time.perf_counter()
    for seed in range(1, cfg["members"] + 1):
        cmd = [sys.executable, "-m", "vdwsph.cli", str(EXAMPLES / "quench.toml"),
               "--threads", str(CORES), "-q", "-o", str(out / f"serial_{seed}.h5"),
               "--set", f"particles.seed={seed}", "--set", f"stage.1.steps={cfg['hot']}",
               "--set", f"stage.2.steps={cfg['quench']}"]
        t1 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True,
                              env={**os.environ, "OMP_NUM_THREADS": str(CORES)})
        walls.append(time.perf_counter() - t1)
        if proc.returncode != 0:
            raise RuntimeError(f"sph-run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return time.perf_counter() - t0, walls


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    res = Result(NAME, TITLE, parameters={"scene": "examples/quench.toml", "cores": CORES,
                                          **cfg})
    table = res.table("Wall time of the members, three ways", [
        "way", "workers x threads", "members", "wall s (all)", "cluster start s",
        "members phase s", "mean member run s", "members per minute", "speed vs serial"])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        ctx.log(f"{NAME}: serial sph-run --threads {CORES}")
        serial_wall, serial_runs = _serial(cfg, out)
        runs = {}
        for workers, threads in ((2, 1), (1, 2)):
            ctx.log(f"{NAME}: sweep on {workers} worker(s) x {threads} thread(s)")
            runs[workers, threads] = _sweep(cfg, out, workers, threads)
    n = cfg["members"]
    table.add("serial sph-run", f"1 x {CORES}", n, serial_wall, None, None,
              serial_wall / n, 60 * n / serial_wall, 1.0)
    for (workers, threads), (run_, records) in runs.items():
        mean_run = sum(r["wall_s"] for r in records) / n
        table.add("sweep (LocalCluster)", f"{workers} x {threads}", n, run_.wall_s,
                  run_.startup_s, run_.members_s, mean_run, 60 * n / run_.wall_s,
                  serial_wall / run_.wall_s)
        res.headline[f"sweep {workers}x{threads} / serial speed"] = serial_wall / run_.wall_s
    run1, rec1 = runs[1, 2]
    task_sum = sum(r["task_s"] for r in rec1)
    run_sum = sum(r["wall_s"] for r in rec1)
    dask_per_member = max(run1.members_s - task_sum, 0.0) / n
    own_per_member = (task_sum - run_sum) / n
    mean_member = run_sum / n
    cost = res.table("Cost per member on the 1-worker sweep", [
        "members", "members phase s", "sum of task s", "sum of run_main s",
        "Dask per member s", "Dask share of a member %", "analysis and files per member s",
        "their share %"])
    cost.add(n, run1.members_s, task_sum, run_sum, dask_per_member,
             100 * dask_per_member / mean_member, own_per_member,
             100 * own_per_member / mean_member)
    res.headline["Dask cost per member, % of its wall time"] = 100 * dask_per_member / mean_member
    res.headline["target: Dask cost %"] = 2.0
    res.notes.append(
        "The serial runs are fresh processes (start-up and imports included); sweep members "
        "run inside long-lived worker processes, the first member of each worker paying the "
        "imports. The three ways run one after another, so a change of the machine's load "
        "between them shows in their ratios: compare them only from a run on an idle machine "
        "(load_average_1min_at_start). The members-phase clock of the client polls every "
        "0.05 s, which bounds the resolution of the Dask cost.")
    return res
