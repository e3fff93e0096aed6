"""Running a sweep on dask.distributed: member folders, the task a worker runs, the driver.

:func:`prepare` writes the sweep folder: ``sweep.json`` (the members, their
hashes and values) and one folder per member under ``members/`` with its
resolved scene.  :func:`run_member` is the task a Dask worker runs for one
member: it calls ``vdwsph.cli.run_main`` -- the entry of ``sph-run`` -- in the
worker process, fresh (after removing stale partial files of that member) or
with ``--resume`` from the member's checkpoint, then analyses the last frame
and writes ``result.json``.  :func:`run_sweep` connects to (or starts) a
cluster, submits every member that has not finished, shows progress, records
members whose worker died (retried once by the scheduler first) and returns
the results table.

Threads: each member runs with ``--threads`` equal to the sweep's threads per
member; the local cluster starts ``cores // threads`` single-task worker
processes with ``OMP_NUM_THREADS`` set to that number, so no more OpenMP
threads run than there are cores.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from vdwsph.sweep.results import (
    MEMBER_FILE,
    RESULT_FILE,
    SWEEP_FILE,
    analysis_columns,
    collect,
    read_json,
    write_json,
    write_tables,
)
from vdwsph.sweep.spec import CHECKPOINT_FILE, RUN_FILE, Sweep

__all__ = ["prepare", "run_member", "run_sweep", "SweepRun", "ConnectError", "member_folders",
           "ALLOWED_FAILURES"]

ALLOWED_FAILURES = 1
"""Worker deaths a member may cause before it is recorded as failed (one retry)."""
SCENE_FILE = "scene.toml"
LOG_FILE = "member.log"
RUNNING_FILE = "running.json"
_STALE = (RUN_FILE, CHECKPOINT_FILE, "run.xdmf", RESULT_FILE, RUNNING_FILE)


class ConnectError(RuntimeError):
    """The scheduler could not be reached (or the cluster could not start)."""


def member_folders(out: str | os.PathLike[str], sweep: Sweep) -> list[Path]:
    """The folder of every member of ``sweep`` under the sweep folder ``out``."""
    return [Path(out) / "members" / m.key for m in sweep.members]


def _target_temperature(scene) -> float | None:
    for stage in reversed(scene.stages):
        if stage.temperature_end is not None:
            return float(stage.temperature_end)
    return None


def prepare(sweep: Sweep, out: str | os.PathLike[str]) -> list[Path]:
    """Write ``sweep.json`` and every member's folder, scene and ``member.json`` in ``out``."""
    out = Path(out).resolve()
    (out / "members").mkdir(parents=True, exist_ok=True)
    folders = member_folders(out, sweep)
    for member, folder in zip(sweep.members, folders, strict=True):
        folder.mkdir(exist_ok=True)
        text = sweep.member_scene_text(member, folder)
        scene_file = folder / SCENE_FILE
        if not scene_file.is_file() or scene_file.read_text(encoding="utf-8") != text:
            scene_file.write_text(text, encoding="utf-8")
        write_json(folder / MEMBER_FILE, {
            "index": member.index, "key": member.key, "values": member.values,
            "overrides": list(member.overrides), "T_target": _target_temperature(member.scene),
            "total_steps": member.scene.total_steps,
            "threads": sweep.threads, "backend": sweep.backend,
        })
    write_json(out / SWEEP_FILE, {
        "name": sweep.name, "source": sweep.source, "base_scene": sweep.base_source,
        "common": list(sweep.common), "axes": list(sweep.axes), "seed_key": sweep.seed_key,
        "reference": sweep.reference,
        "threads": sweep.threads, "backend": sweep.backend,
        "members": [{"index": m.index, "key": m.key, "values": m.values}
                    for m in sweep.members],
    })
    return folders


def _message(stderr: str, status: int) -> str:
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    ours = [ln for ln in lines if ln.startswith("sph-run:")]
    text = " ".join(ours or lines[-3:])
    return text or f"sph-run exited with status {status}"


def _steps(run_file: Path) -> int:
    from vdwsph.io import RunFile

    with RunFile(run_file) as run:
        return int(run.steps[-1]) if run.n_frames else 0


def _run_logged(run_main: Callable[[list[str]], int], argv: list[str], mode: str,
                log_file: Path) -> tuple[int, float, str, float]:
    """(exit status, wall seconds, stderr, CPU seconds) of ``run_main(argv)``; its output
    appended to ``log_file``.  An exception is a status -1 with its traceback in the log.
    The CPU seconds are the worker process's (all its threads) over the run: a member's
    cost that does not depend on what else the machine runs."""
    out, err = io.StringIO(), io.StringIO()
    c0 = time.process_time()
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = run_main(argv)
    except BaseException as exc:  # noqa: BLE001 -- a member's failure must not stop others
        if isinstance(exc, KeyboardInterrupt):
            raise
        status = -1
        err.write(f"sph-run: {type(exc).__name__}: {exc}\n{traceback.format_exc()}")
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    with open(log_file, "a", encoding="utf-8") as log:
        log.write(f"--- {mode} run: sph-run {' '.join(argv)}\n{out.getvalue()}{err.getvalue()}"
                  f"--- exit status {status} after {wall:.2f} s\n")
    return status, wall, err.getvalue(), cpu


def run_member(folder: str, threads: int, backend: str) -> dict[str, Any]:
    """Run (or resume) the member in ``folder`` with ``sph-run``'s entry; the task a
    worker runs.  Returns the record also written to ``result.json``; never raises
    for a failing run (its status and message are in the record)."""
    t_task = time.perf_counter()
    from vdwsph.cli import run_main

    path = Path(folder)
    info = read_json(path / MEMBER_FILE) or {}
    done = read_json(path / RESULT_FILE)
    if done is not None and done.get("status") == "ok":
        return done
    checkpoint = path / CHECKPOINT_FILE
    write_json(path / RUNNING_FILE, {"pid": os.getpid(), "host": socket.gethostname(),
                                     "started": time.time()})
    common = ["--threads", str(threads), "--backend", backend, "-q"]
    mode = "resumed" if checkpoint.is_file() else "fresh"
    while True:
        if mode == "resumed":
            argv = ["--resume", str(checkpoint), *common]
        else:
            for name in _STALE[:-1]:
                (path / name).unlink(missing_ok=True)
            argv = [str(path / SCENE_FILE), "-o", str(path / RUN_FILE), *common]
        status, wall, err, cpu = _run_logged(run_main, argv, mode, path / LOG_FILE)
        if mode == "resumed" and status == 2:  # an unreadable checkpoint: start afresh
            mode = "fresh"
            continue
        break
    record: dict[str, Any] = {"status": "ok" if status == 0 else "failed",
                              "exit_status": status, "mode": mode, "wall_s": wall,
                              "cpu_s": cpu,
                              "message": "" if status == 0 else _message(err, status),
                              "worker": f"{socket.gethostname()}:{os.getpid()}",
                              "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    run_file = path / RUN_FILE
    try:
        # A finished protocol ran all its steps; a stopped one up to its last frame.
        record["steps"] = (int(info["total_steps"]) if status == 0 and "total_steps" in info
                           else _steps(run_file) if run_file.is_file() else 0)
        if status == 0:
            record["analysis"] = analysis_columns(run_file, info.get("T_target"))
    except Exception as exc:  # noqa: BLE001 -- a broken analysis is a failed member
        record.update(status="failed", exit_status=-1,
                      message=f"analysis of {run_file} failed: {type(exc).__name__}: {exc}")
    record["task_s"] = time.perf_counter() - t_task
    write_json(path / RESULT_FILE, record)
    (path / RUNNING_FILE).unlink(missing_ok=True)
    return record


@dataclass
class SweepRun:
    """What :func:`run_sweep` did: the table, the members it skipped, ran and lost.

    Wall seconds: ``wall_s`` in all; ``startup_s`` to connect (or start the
    local cluster); ``members_s`` from the first submission to the last result.
    """

    out: Path
    table: Any
    skipped: list[int] = field(default_factory=list)
    ran: list[int] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    dashboard: str | None = None
    wall_s: float = 0.0
    startup_s: float = 0.0
    members_s: float = 0.0

    @property
    def exit_status(self) -> int:
        """0 when every member succeeded, 4 when some failed."""
        return 4 if self.failed else 0


def _local_cluster(workers: int, threads: int, dashboard: bool):
    import dask
    from distributed import LocalCluster

    env = {"OMP_NUM_THREADS": str(threads), "OMP_THREAD_LIMIT": str(threads),
           "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    # The nannies set their pre-spawn environment from this process's environment
    # (which takes precedence over Dask's configuration), so it holds these values
    # while the cluster starts; `env` sets them again in each worker process.
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        # One task per worker thread at a time (no task queued behind a running one,
        # so a worker's death concerns only the member it was running).
        with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                              "distributed.scheduler.worker-saturation": 1.0,
                              "distributed.nanny.pre-spawn-environ": env}):
            return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                dashboard_address=":0" if dashboard else None,
                                host="127.0.0.1", silence_logs=40, env=env)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _have_dashboard() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def connect(scheduler: str | None = None, scheduler_file: str | None = None,
            workers: int | None = None, threads: int = 1, timeout: float = 5.0):
    """A dask Client: to ``scheduler`` (address) or ``scheduler_file``, or to a new
    LocalCluster of ``workers`` processes (default: cores // threads).  Raises
    :class:`ConnectError` within about ``timeout`` seconds when unreachable."""
    import dask
    from distributed import Client

    try:
        with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s"}):
            if scheduler is not None:
                return Client(scheduler, timeout=timeout), None
            if scheduler_file is not None:
                if not Path(scheduler_file).is_file():
                    raise ConnectError(f"{scheduler_file}: scheduler file not found")
                return Client(scheduler_file=scheduler_file, timeout=timeout), None
            n = workers or max(1, (os.cpu_count() or 1) // threads)
            cluster = _local_cluster(n, threads, _have_dashboard())
            return Client(cluster, timeout=timeout), cluster
    except ConnectError:
        raise
    except (OSError, TimeoutError, ValueError) as exc:
        where = scheduler or scheduler_file or "a local cluster"
        raise ConnectError(f"cannot connect to the Dask scheduler at {where} within "
                           f"{timeout:g} s: {exc}") from None


class _Progress:
    """``members 3/8 done, 2 running, 1 failed, 2 waiting; about 40 s left``."""

    def __init__(self, total: int, workers: int, stream: TextIO | None) -> None:
        self.total, self.workers, self.stream = total, max(workers, 1), stream
        self.t0 = time.perf_counter()
        self.tty = bool(stream is not None and stream.isatty())
        self.last, self.shown = "", -1e9

    def show(self, done: int, failed: int, running: int, walls: list[float],
             final: bool = False) -> None:
        if self.stream is None:
            return
        left = self.total - done - failed
        waiting = max(left - running, 0)
        eta = ""
        if walls and left:
            eta = f"; about {sum(walls) / len(walls) * left / self.workers:.0f} s left"
        line = (f"sweep: {done}/{self.total} done, {running} running, {failed} failed, "
                f"{waiting} waiting{eta} ({time.perf_counter() - self.t0:.0f} s)")
        now = time.perf_counter()
        unchanged = line.split(" (")[0] == self.last.split(" (")[0]
        if not final and ((self.tty and now - self.shown < 0.5)
                          or (not self.tty and unchanged and now - self.shown < 30.0)):
            return
        self.last, self.shown = line, now
        end = "\r" if self.tty and not final else "\n"
        self.stream.write(line.ljust(78) + end if self.tty else line + end)
        self.stream.flush()


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    scheduler_file: str | None = None,
    workers: int | None = None,
    timeout: float = 5.0,
    progress: TextIO | None = sys.stderr,
    on_submit: Callable[[Any], None] | None = None,
    check: bool = True,
) -> SweepRun:
    """Run every unfinished member of ``sweep`` in the folder ``out`` on Dask.

    Members with an "ok" ``result.json`` are skipped, members with a checkpoint
    resume from it, the rest run fresh.  Returns a :class:`SweepRun` whose
    ``table`` (a pandas DataFrame, one row per member) is also written as
    ``results.parquet`` / ``results.csv`` with the seed groups in ``groups.*``.
    Raises :class:`ConnectError` when the scheduler cannot be reached, and
    (``check``) :class:`~vdwsph.sweep.spec.SweepError` before anything runs when
    a member to run has a fixed dt above the stability limits of its initial
    state (:func:`vdwsph.sweep.stability.check_limits`).
    """
    from distributed import as_completed

    t_start = time.perf_counter()
    out = Path(out).resolve()
    folders = member_folders(out, sweep)
    todo, skipped = [], []
    for member, folder in zip(sweep.members, folders, strict=True):
        done = read_json(folder / RESULT_FILE)
        (skipped if done is not None and done.get("status") == "ok" else todo).append(
            (member, folder))
    result = SweepRun(out, None, skipped=[m.index for m, _ in skipped])
    if todo and check:
        from vdwsph.sweep.stability import check_limits

        check_limits(sweep, [m for m, _ in todo])
    if todo:
        client, cluster = connect(scheduler, scheduler_file, workers, sweep.threads, timeout)
        result.startup_s = time.perf_counter() - t_start
        try:
            prepare(sweep, out)
            result.dashboard = getattr(client, "dashboard_link", None) if (
                cluster is None or _have_dashboard()) else None
            info = client.scheduler_info().get("workers", {})
            n_workers = max(len(info), 1)
            slots = max(sum(int(w.get("nthreads", 1)) for w in info.values()), 1)
            if progress is not None:
                where = scheduler or scheduler_file or f"a local cluster of {n_workers} workers"
                progress.write(f"sweep {sweep.name}: {len(todo)} of {len(sweep.members)} "
                               f"members to run on {where}, {sweep.threads} thread(s) each"
                               + (f"; dashboard {result.dashboard}" if result.dashboard
                                  else "") + "\n")
            futures = {}
            t_submit = time.perf_counter()
            for member, folder in todo:
                fut = client.submit(run_member, str(folder), sweep.threads, sweep.backend,
                                    key=f"vdwsph-member-{member.key}-{time.time_ns()}",
                                    pure=False)
                futures[fut] = (member, folder)
            if on_submit is not None:
                on_submit(futures)
            show = _Progress(len(todo), n_workers, progress)
            done = failed = 0
            walls: list[float] = []
            pending = as_completed(list(futures), with_results=False)
            remaining = set(futures)
            while remaining:
                batch = []
                try:
                    for fut in pending.next_batch(block=False):
                        batch.append(fut)
                except StopIteration:
                    pass
                for fut in batch:
                    remaining.discard(fut)
                    member, folder = futures[fut]
                    result.ran.append(member.index)
                    record = _record_of(fut, folder)
                    if record.get("status") == "ok":
                        done += 1
                        walls.append(float(record.get("wall_s", 0.0)))
                    else:
                        failed += 1
                        result.failed.append(f"{member.label()}: {record.get('message', '')}")
                running = sum(len(v) for v in client.processing().values()) if remaining else 0
                show.show(done, failed, min(running, len(remaining), slots), walls,
                          final=not remaining)
                if remaining and not batch:
                    time.sleep(0.05)
            result.members_s = time.perf_counter() - t_submit
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        prepare(sweep, out)
    rows = collect(out, analyse=False, write=False)
    write_tables(rows, out, list(sweep.axes), sweep.seed_key, sweep.reference)
    result.table = rows
    result.wall_s = time.perf_counter() - t_start
    return result


def _record_of(fut: Any, folder: Path) -> dict[str, Any]:
    """The member's record; a task lost with its worker is written as failed."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 -- KilledWorker and what the cluster raises
        from distributed import KilledWorker

        if isinstance(exc, KilledWorker):
            message = (f"its worker process died while running it, {ALLOWED_FAILURES + 1} "
                       f"times (retried once elsewhere): {exc}")
        else:
            message = f"{type(exc).__name__}: {exc}"
        record = {"status": "failed", "exit_status": -1, "mode": "", "wall_s": float("nan"),
                  "steps": -1, "message": message}
        write_json(folder / RESULT_FILE, record)
        (folder / RUNNING_FILE).unlink(missing_ok=True)
        return record
