"""The vdwsph benchmark suite: speed, cost growth and speed against accuracy.

Run it from the repository root::

    python -m benchmarks                    # the full suite (about an hour on 2 cores)
    python -m benchmarks --quick            # smaller sizes, a few minutes
    python -m benchmarks --only peer,paper  # some benchmarks only
    python -m benchmarks --out DIR          # results elsewhere (default benchmarks/results)

Each benchmark is a module here with a ``run(ctx) -> Result`` function; the
suite writes ``<name>.json`` per benchmark, ``summary.md`` with every table,
and PNG plots.  Timings are wall-clock seconds, the minimum (and median) of
repeated measurements; speed is compared as ratios within one run.  See
benchmarks/README.md for what each benchmark measures.
"""

from __future__ import annotations

BENCHMARKS: dict[str, str] = {
    "paper": "benchmarks.paper_scene",
    "peer": "benchmarks.peer",
    "fortran_cython": "benchmarks.fortran_cython",
    "neighbours": "benchmarks.neighbour_search",
    "scaling": "benchmarks.scaling",
    "terms": "benchmarks.physics_terms",
    "overhead": "benchmarks.overhead",
    "timestep": "benchmarks.time_step",
    "adaptive": "benchmarks.adaptive_dt",
    "threads": "benchmarks.threads",
    "output": "benchmarks.output_scaling",
    "accuracy": "benchmarks.accuracy",
    "sweep": "benchmarks.sweep_throughput",
    "variable_h_cost": "benchmarks.variable_h_cost",
    "kernel_cost": "benchmarks.kernel_cost",
}
"""Benchmark name (as given to ``--only``) -> module, in the order the suite runs them."""
