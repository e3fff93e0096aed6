"""OpenMP threads: how many, and how idle threads wait (docs/threads.md).

How many (:func:`resolve_threads`), first match wins:

1. an explicit count: ``sph-run --threads N``, or ``threads=`` given to
   :func:`vdwsph.simulation_from_scene` / :class:`vdwsph.Model` (the sweeps);
2. the environment variable ``OMP_NUM_THREADS`` (its first entry);
3. the scene's ``numerics.threads`` (default 2), a default only: it is lowered
   to the usable cores (``os.sched_getaffinity``) when there are fewer.

An explicit count or ``OMP_NUM_THREADS`` above the usable cores is kept, with a
warning (:class:`ThreadsWarning`): more threads than cores only wait for each other.

How idle threads wait (:func:`configure_wait_policy`, run when ``vdwsph`` is
imported, before the compiled modules load libgomp, which reads these
variables once when it starts): unless ``OMP_WAIT_POLICY`` or
``GOMP_SPINCOUNT`` is already set, ``GOMP_SPINCOUNT`` is set to
:data:`SPIN_COUNT`, so a thread that reaches a barrier spins a short while and
then sleeps.  libgomp's default spins up to 300,000 times (about 0.1-1 ms)
before it sleeps; on a machine whose other cores are busy, a 2-thread run
then spends much of its time spinning for a partner that is not running
(measured twice as slow as 1 thread with one busy process beside it, five
times under heavier load).  When the 1-minute load average leaves fewer than
two cores free (load > cores - 1.5), ``OMP_WAIT_POLICY=passive`` is set
instead (sleep at once): under load a short spin still loses (1.5-1.9 x
1 thread, benchmarks/results/threads.json), passive waiting does not.  Neither changes
the numbers a run computes, only how long it takes.
"""

from __future__ import annotations

import os
import warnings

__all__ = ["SPIN_COUNT", "ThreadsWarning", "configure_wait_policy", "resolve_threads",
           "usable_cores", "wait_policy"]

SPIN_COUNT = 10000
"""GOMP_SPINCOUNT set at import when the environment sets no wait policy (benchmarks/threads)."""

_CHOSEN: dict[str, str] = {}


class ThreadsWarning(UserWarning):
    """More OpenMP threads were asked for than there are usable cores."""


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _env_threads(environ: dict[str, str] | os._Environ[str]) -> int | None:
    raw = environ.get("OMP_NUM_THREADS", "").split(",")[0].strip()
    if not raw:
        return None
    try:
        value = int(raw)
    except ValueError:
        return None
    return value if value >= 1 else None


def resolve_threads(explicit: int | None, scene: int,
                    environ: dict[str, str] | os._Environ[str] | None = None,
                    cores: int | None = None) -> tuple[int, str]:
    """The thread count and where it came from: ``"explicit"``, ``"OMP_NUM_THREADS"`` or
    ``"scene"`` (see the module docstring for the order)."""
    environ = os.environ if environ is None else environ
    cores = usable_cores() if cores is None else cores
    if explicit is not None:
        count, source = int(explicit), "explicit"
    elif (env := _env_threads(environ)) is not None:
        count, source = env, "OMP_NUM_THREADS"
    else:
        return max(1, min(int(scene), cores)), "scene"
    if count > cores:
        where = "--threads / threads=" if source == "explicit" else "OMP_NUM_THREADS"
        warnings.warn(f"{count} OpenMP threads asked for ({where}) on {cores} usable "
                      f"core(s): the threads will wait for each other; use at most {cores}",
                      ThreadsWarning, stacklevel=2)
    return count, source


def configure_wait_policy(environ: dict[str, str] | os._Environ[str] | None = None,
                          load: float | None = None, cores: int | None = None) -> dict[str, str]:
    """Set the OpenMP wait policy in ``environ`` (default ``os.environ``) unless it has one.

    Returns what was set (empty when the environment already chose).  Must run
    before libgomp starts, that is before the compiled modules are imported.
    """
    environ = os.environ if environ is None else environ
    if "OMP_WAIT_POLICY" in environ or "GOMP_SPINCOUNT" in environ:
        return {}
    cores = usable_cores() if cores is None else cores
    if load is None:
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):
            load = 0.0
    if cores > 1 and load > cores - 1.5:
        chosen = {"OMP_WAIT_POLICY": "passive"}  # fewer than two cores free
    else:
        chosen = {"GOMP_SPINCOUNT": str(SPIN_COUNT)}
    environ.update(chosen)
    return chosen


def wait_policy() -> str:
    """The wait policy in force, as the environment gives it (for run descriptions)."""
    for key in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT"):
        if key in os.environ:
            set_by = " (set by vdwsph)" if key in _CHOSEN else ""
            return f"{key}={os.environ[key]}{set_by}"
    return "libgomp default"


def _configure_at_import() -> None:
    if os.environ.get("VDWSPH_KEEP_OMP_ENV"):
        return
    _CHOSEN.update(configure_wait_policy())
