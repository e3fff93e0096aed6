"""Limits checked before a run allocates anything: memory, threads, step counts.

:func:`memory_estimate` is a rough upper estimate (bytes) of what a scene needs:
per particle the state, the fields, the integrator's copies and work arrays
(:data:`BYTES_PER_PARTICLE`), plus the neighbour pairs within the long
smoothing length H and the skin (:data:`BYTES_PER_PAIR` each).  It is compared
with the machine's memory (:func:`machine_memory`) by :func:`check_scene`.
"""

from __future__ import annotations

import math
import os

from vdwsph.scene import Scene

__all__ = ["BYTES_PER_PARTICLE", "BYTES_PER_PAIR", "MAX_STEPS", "memory_estimate",
           "machine_memory", "check_scene", "LimitError", "format_bytes"]

BYTES_PER_PARTICLE = 800
"""State, fields, integrator copies and work arrays of one particle (about 100 float64)."""
BYTES_PER_PAIR = 96
"""One listed pair: two indices and the pair's distances and kernel values."""
MAX_STEPS = 10**9
"""Most steps a protocol may have: days of wall time even for the smallest scenes."""


class LimitError(ValueError):
    """A scene beyond what this machine (or any) can run; the message says which limit."""


def format_bytes(n: float) -> str:
    """``n`` bytes in the largest binary unit that keeps a number >= 1."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    raise AssertionError  # pragma: no cover


def _pairs_per_particle(scene: Scene, count: int) -> float:
    d = scene.domain.dimension
    volume = math.prod(scene.domain.box)
    reach = scene.numerics.H + scene.numerics.skin
    ball = math.pi * reach**2 if d == 2 else 4.0 / 3.0 * math.pi * reach**3
    # Each pair is listed once; at most every other particle is a neighbour.
    return min(count / volume * ball / 2.0, count / 2.0)


def memory_estimate(scene: Scene) -> int | None:
    """Bytes the scene's run needs, roughly; None if the particle count is not in the scene."""
    count = scene.particles.count
    if count is None:
        return None
    per = BYTES_PER_PARTICLE + BYTES_PER_PAIR * _pairs_per_particle(scene, count)
    return int(count * per)


def machine_memory() -> tuple[int | None, int | None]:
    """(total, available) memory of this machine in bytes; None where unknown."""
    total = available = None
    try:
        with open("/proc/meminfo") as fh:
            info = {line.split(":")[0]: line.split()[1:] for line in fh}
        total = int(info["MemTotal"][0]) * 1024
        available = int(info["MemAvailable"][0]) * 1024
    except (OSError, KeyError, IndexError, ValueError):
        try:
            total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (OSError, ValueError, AttributeError):
            pass
    return total, available


def check_scene(scene: Scene, threads: int | None = None) -> list[str]:
    """Refuse (:class:`LimitError`) a scene beyond the limits; returns warnings.

    Refused: more steps than :data:`MAX_STEPS`, a memory estimate above the
    machine's total memory.  Warned: an estimate above the memory available
    now, more threads than cores.
    """
    warnings = []
    if scene.total_steps > MAX_STEPS:
        raise LimitError(f"stage steps: the protocol has {scene.total_steps} steps, more "
                         f"than the {MAX_STEPS} a run may have")
    need = memory_estimate(scene)
    total, available = machine_memory()
    if need is not None and total is not None and need > total:
        raise LimitError(
            f"particles.count: {scene.particles.count} particles need about "
            f"{format_bytes(need)} of memory, more than this machine has "
            f"({format_bytes(total)}); use fewer particles"
        )
    if need is not None and available is not None and need > available:
        warnings.append(f"the run needs about {format_bytes(need)} of memory, more than the "
                        f"{format_bytes(available)} available now")
    n_threads = threads if threads is not None else scene.numerics.threads
    cores = os.cpu_count()
    if cores is not None and n_threads > cores:
        warnings.append(f"{n_threads} threads on a machine with {cores} cores: the threads "
                        "will share cores and the run will be slower, not faster")
    return warnings
