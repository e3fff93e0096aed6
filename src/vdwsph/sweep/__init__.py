"""Sweeps: many scenes at once on dask.distributed, and their results as one table.

A sweep is a base scene and the scene keys to vary (the dotted keys of
``sph-run --set``), combined as a product, and/or explicit members.  Each
member runs through ``sph-run``'s own entry (:func:`vdwsph.cli.run_main`) on a
Dask worker, in a folder named by a short hash of its resolved scene; the
phase analysis of its last frame becomes one row of a pandas DataFrame.

    from vdwsph.sweep import make_sweep, run_sweep

    sweep = make_sweep("quench", axes={"stage.2.temperature": [0.5, 0.7],
                                       "particles.seed": [1, 2, 3]})
    run = run_sweep(sweep, "quench_sweep")      # a LocalCluster of cores // threads
    run.table                                   # one row per member
    run.exit_status                             # 0 all ok, 4 some failed

The engine knows nothing of Dask: this package only calls the command-line
entry and reads run files.  See :mod:`vdwsph.sweep.spec` for the sweep file,
:mod:`vdwsph.sweep.results` for the table's columns, ``sph-sweep --help``.
"""

from vdwsph.sweep.execute import ConnectError, SweepRun, connect, prepare, run_member, run_sweep
from vdwsph.sweep.results import collect, lever_shape, seed_groups
from vdwsph.sweep.spec import (
    Member,
    Sweep,
    SweepError,
    bundled_sweeps,
    find_sweep,
    load_sweep,
    make_sweep,
    parse_sweep,
)

__all__ = [
    "ConnectError",
    "Member",
    "Sweep",
    "SweepError",
    "SweepRun",
    "bundled_sweeps",
    "collect",
    "connect",
    "find_sweep",
    "lever_shape",
    "load_sweep",
    "make_sweep",
    "parse_sweep",
    "prepare",
    "run_member",
    "run_sweep",
    "seed_groups",
]
