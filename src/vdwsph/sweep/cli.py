"""``sph-sweep``: run many scenes at once on Dask, collect their phase analyses, plot them.

Exit status: 0 when every member succeeded (or for --dry-run, --collect,
--plot), 2 for an invalid sweep file or command line, a member whose fixed dt
is above the stability limits of its initial state (checked before anything
runs, and by --dry-run; :mod:`vdwsph.sweep.stability`) or an unreachable
scheduler, 4 when some members failed (they are listed), 130 when
interrupted (finished members are kept; run the sweep again to continue).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from vdwsph import backends
from vdwsph.sweep.spec import Sweep, SweepError, bundled_sweeps, load_sweep

__all__ = ["main"]

EPILOG = """\
examples:
  sph-sweep phase_diagram --quick           a bundled sweep, its few-minute variant
  sph-sweep my_sweep.toml --dry-run         validate, list the members, estimate the time
  sph-sweep my_sweep.toml -o runs/ --workers 2 --threads 1
  sph-sweep my_sweep.toml --scheduler tcp://10.0.0.5:8786     on an existing cluster
  sph-sweep --collect runs/                 rebuild results.parquet/.csv from the run files
  sph-sweep --plot runs/                    phase diagram, morphology map, numerics plots

Running a sweep again skips its finished members and resumes stopped ones.
The sweep file format is documented in vdwsph.sweep.spec (python -m pydoc
vdwsph.sweep.spec) and docs/sweeps.md.  Bundled sweeps: {sweeps}.
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sph-sweep",
        description="Run a sweep of vdwsph scenes (a base scene and the keys to vary) on "
        "dask.distributed: a local cluster by default, an existing scheduler by address.",
        epilog=EPILOG.format(sweeps=", ".join(bundled_sweeps())),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("sweep", nargs="?", help="sweep file (TOML) or the name of a bundled sweep")
    p.add_argument("-o", "--output", help="sweep folder (default: ./<sweep name>)")
    p.add_argument("--quick", action="store_true", help="the sweep's [quick] variant")
    p.add_argument("--dry-run", action="store_true",
                   help="validate, list the members with what they compute and a time "
                   "estimate, and exit")
    p.add_argument("--threads", type=int, help="OpenMP threads per member (default: the "
                   "sweep's, else 1)")
    p.add_argument("--backend", choices=backends.NAMES, help="compute backend of every member")
    p.add_argument("--workers", type=int,
                   help="worker processes of the local cluster (default: cores // threads)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler, e.g. tcp://host:8786")
    g.add_argument("--scheduler-file", metavar="FILE",
                   help="scheduler file written by `dask scheduler --scheduler-file`")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="seconds to wait for the scheduler (default 5)")
    p.add_argument("--collect", metavar="DIR",
                   help="rebuild the results tables of the sweep folder DIR from its run files")
    p.add_argument("--plot", metavar="DIR", help="write the PNG plots of the sweep folder DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    return p


def _dry_run(sweep: Sweep, workers: int) -> int:
    """The members, the terms of the first one, each one's initial stability limits
    against its dt, and a time estimate; 2 when a member's fixed dt is above its
    limits (or its initial state cannot be evaluated), else 0."""
    from vdwsph.cli import _describe
    from vdwsph.runner import simulation_from_scene
    from vdwsph.sweep.stability import check_limits, member_limits

    print(f"sweep      {sweep.name} ({sweep.source}): {len(sweep.members)} members, "
          f"{sweep.threads} thread(s) each, backend {sweep.backend}")
    print(f"base scene {sweep.base_source}" + (f"; for all: {' '.join(sweep.common)}"
                                               if sweep.common else ""))
    total = 0.0
    found = []
    for i, member in enumerate(sweep.members):
        sim = simulation_from_scene(member.scene, sweep.backend, sweep.threads)
        if i == 0:
            print(_describe(sim, member.scene, Path("members") / member.key / "run.h5"))
        limits = member_limits(member, sim)
        found.append(limits)
        estimate = ""
        if not limits.error:
            t0 = time.perf_counter()
            sim.integrator.evaluate(sim.state)
            per_eval = time.perf_counter() - t0
            steps = sim.total_steps
            if sim.adaptive_dt:  # steps at the initial limit (more as it falls)
                step = min(sim.cfl * limits.limit, sim.dt_max)
                steps = int(steps * sim.dt_reference / step) + 1
            seconds = per_eval * steps * (2 if sim.integrator.name == "heun" else 1)
            total += seconds
            estimate = f", about {seconds:.1f} s"
        print(f"{member.label()}: {member.key}, {sim.state.n} particles, "
              f"{sim.total_steps} steps{estimate}")
        print(f"    {limits.summary()}")
    print(f"estimate   {total:.1f} s of member time; about {total / max(workers, 1):.1f} s "
          f"on {workers} worker(s) of {sweep.threads} thread(s)")
    try:
        check_limits(sweep, found=found)
    except SweepError as exc:
        _print_errors(exc)
        return 2
    return 0


def _print_errors(exc: SweepError) -> None:
    print(f"sph-sweep: {len(exc.errors)} error(s) in the sweep:", file=sys.stderr)
    for line in exc.errors:
        print(f"  {line}", file=sys.stderr)


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sph-sweep``; returns the exit status."""
    import os

    args = _parser().parse_args(argv)
    if args.threads is not None and args.threads < 1:
        print(f"sph-sweep: --threads must be at least 1, got {args.threads}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"sph-sweep: --workers must be at least 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.collect or args.plot:
        folder = Path(args.collect or args.plot)
        try:
            if args.collect:
                from vdwsph.sweep.results import collect

                table = collect(folder)
                print(f"collected {len(table)} members: {folder / 'results.parquet'}, "
                      f"{folder / 'results.csv'}, {folder / 'groups.csv'}")
            if args.plot:
                from vdwsph.sweep.plots import plot_sweep

                for path in plot_sweep(folder):
                    print(f"wrote {path}")
        except (FileNotFoundError, ValueError) as exc:
            print(f"sph-sweep: {exc}", file=sys.stderr)
            return 2
        return 0
    if not args.sweep:
        print("sph-sweep: give a sweep (file or bundled name), --collect DIR or --plot DIR; "
              f"bundled sweeps: {', '.join(bundled_sweeps())}", file=sys.stderr)
        return 2
    try:
        sweep = load_sweep(args.sweep, quick=args.quick, threads=args.threads,
                           backend=args.backend)
    except SweepError as exc:
        _print_errors(exc)
        return 2
    workers = args.workers or max(1, (os.cpu_count() or 1) // sweep.threads)
    if args.dry_run:
        return _dry_run(sweep, workers)
    from vdwsph.sweep.execute import ConnectError, run_sweep

    out = Path(args.output or sweep.name)
    # A batch system stops a job with SIGTERM: shut the cluster down as for Ctrl-C.
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        run = run_sweep(sweep, out, scheduler=args.scheduler,
                        scheduler_file=args.scheduler_file, workers=args.workers,
                        timeout=args.timeout, progress=None if args.quiet else sys.stderr)
    except ConnectError as exc:
        print(f"sph-sweep: {exc}", file=sys.stderr)
        return 2
    except SweepError as exc:  # a member's dt above its initial stability limits
        _print_errors(exc)
        return 2
    except KeyboardInterrupt:
        print(f"\nsph-sweep: interrupted; finished members are kept in {out}; run the "
              "sweep again to continue", file=sys.stderr)
        return 130
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    print(f"sweep {sweep.name}: {len(sweep.members) - len(run.failed)} of "
          f"{len(sweep.members)} members ok ({len(run.skipped)} already done, "
          f"{len(run.ran)} run) in {run.wall_s:.1f} s; tables in {run.out}")
    if run.failed:
        print(f"sph-sweep: {len(run.failed)} member(s) failed:", file=sys.stderr)
        for line in run.failed:
            print(f"  {line}", file=sys.stderr)
    return run.exit_status


if __name__ == "__main__":
    sys.exit(main())
