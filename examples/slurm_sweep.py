"""Run a vdwsph sweep on a Slurm cluster through dask-jobqueue.

    pip install dask-jobqueue          # not a vdwsph dependency
    python examples/slurm_sweep.py phase_diagram --jobs 6 --out /scratch/$USER/pd

Each Slurm job is one Dask worker process running one member at a time with
THREADS OpenMP threads on as many cores (so no more OpenMP threads run than
the job holds).  The sweep folder must be on a file system every node sees:
members write their run files there.  Running the script again skips the
members that finished and resumes those that stopped.  Adapt the SLURMCluster
arguments (queue, account, walltime, memory, modules) to your site.
"""

from __future__ import annotations

import argparse
import sys

THREADS = 2


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep", help="sweep file or bundled sweep name")
    p.add_argument("--out", required=True, help="sweep folder on a shared file system")
    p.add_argument("--jobs", type=int, default=4, help="Slurm jobs (one worker each)")
    p.add_argument("--queue", default=None, help="Slurm partition")
    p.add_argument("--account", default=None, help="Slurm account")
    p.add_argument("--walltime", default="02:00:00", help="per job")
    p.add_argument("--quick", action="store_true", help="the sweep's quick variant")
    args = p.parse_args()

    import dask
    from dask.distributed import Client
    from dask_jobqueue import SLURMCluster

    from vdwsph.sweep import load_sweep, run_sweep
    from vdwsph.sweep.execute import ALLOWED_FAILURES

    sweep = load_sweep(args.sweep, quick=args.quick, threads=THREADS)
    # A member whose worker dies is retried once, then recorded as failed.
    dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                     "distributed.scheduler.worker-saturation": 1.0})
    cluster = SLURMCluster(
        queue=args.queue, account=args.account, walltime=args.walltime,
        cores=THREADS, processes=1, memory="4GB",
        job_script_prologue=[f"export OMP_NUM_THREADS={THREADS}"],
        worker_extra_args=["--nthreads", "1"],  # one member at a time per worker
    )
    cluster.scale(jobs=args.jobs)
    print(f"dashboard: {cluster.dashboard_link}", file=sys.stderr)
    with Client(cluster) as client:
        run = run_sweep(sweep, args.out, scheduler=client.scheduler.address)
    cluster.close()
    print(f"{len(run.table)} members, {len(run.failed)} failed; tables in {run.out}")
    for line in run.failed:
        print(f"  {line}", file=sys.stderr)
    return run.exit_status


if __name__ == "__main__":
    sys.exit(main())
