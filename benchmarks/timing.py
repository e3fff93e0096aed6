"""Repeated wall-clock timings, and a backend wrapper that times each pass of a real run.

The machine is shared and noisy, so every timing is repeated: the minimum is
the best estimate of the cost, the median shows the spread.  Fast calls are
looped inside each repeat so that one sample lasts at least ``min_sample``
seconds.
"""

from __future__ import annotations

import resource
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from vdwsph.backends.base import Backend

__all__ = ["Timing", "measure", "TimedBackend", "PASSES", "peak_rss_bytes"]

PASSES = ("neighbours", "densities", "gradients", "rates", "close_pairs")


@dataclass(frozen=True)
class Timing:
    """Seconds per call: ``best`` (minimum over repeats) and ``median``; ``total`` timed seconds."""

    best: float
    median: float
    repeats: int
    loops: int
    total: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def measure(
    fn: Callable[[], Any],
    repeats: int = 5,
    min_sample: float = 0.05,
    budget: float = 30.0,
    warmup: bool = True,
) -> Timing:
    """Time ``fn()``: ``repeats`` samples of ``loops`` calls each, in seconds per call.

    One warm-up call calibrates the loop count and cuts the number of repeats
    (to no fewer than 2) when they would take more than ``budget`` seconds;
    without ``warmup`` every sample is a single call.
    """
    loops = 1
    if warmup:
        t0 = time.perf_counter()
        fn()
        first = time.perf_counter() - t0
        loops = max(1, int(min_sample / first)) if first > 0 else 1
        if first * loops * repeats > budget:
            repeats = max(2, int(budget / (first * loops)))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        samples.append((time.perf_counter() - t0) / loops)
    return Timing(min(samples), statistics.median(samples), repeats, loops, sum(samples) * loops)


class TimedBackend:
    """A backend instance whose pass methods add their wall time and calls to counters.

    Give it to :class:`vdwsph.model.Model` in place of the instance
    (``Model(..., backend=TimedBackend(backends.create("fortran", threads=2)))``):
    the model only calls the backend's methods.  Everything else, the thread
    count included, is the wrapped instance's: ``tb.threads = 2`` sets the
    instance's count; its methods are looked up once, so that a call through
    the wrapper costs what a call of the instance does.  With ``keep_args``
    the arguments of the last call of each pass are kept, so that a pass can
    be replayed exactly as the model called it.
    """

    def __init__(self, backend: Backend, keep_args: bool = False):
        self.backend = backend
        self.keep_args = keep_args
        self.seconds = dict.fromkeys(PASSES, 0.0)
        self.calls = dict.fromkeys(PASSES, 0)
        self.last_args: dict[str, tuple[tuple, dict]] = {}
        self._wrapped: dict[str, Callable] = {}

    def __repr__(self) -> str:
        return f"TimedBackend({self.backend!r})"

    @property
    def name(self) -> str:
        """The wrapped backend's name."""
        return self.backend.name

    @property
    def threads(self) -> int:
        """Threads of the wrapped instance; settable."""
        return self.backend.threads

    @threads.setter
    def threads(self, n: int) -> None:
        self.backend.threads = n

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("backend", "_wrapped"):
            raise AttributeError(name)  # not set yet (copy, pickle): no recursion
        target = getattr(self.backend, name)
        if name not in PASSES:
            if callable(target):  # a method: found directly from now on
                self.__dict__[name] = target
            return target
        if name not in self._wrapped:
            def timed(*args: Any, **kwargs: Any) -> Any:
                t0 = time.perf_counter()
                out = target(*args, **kwargs)
                self.seconds[name] += time.perf_counter() - t0
                self.calls[name] += 1
                if self.keep_args:
                    self.last_args[name] = (args, kwargs)
                return out

            self._wrapped[name] = timed
            self.__dict__[name] = timed
        return self._wrapped[name]

    def reset(self) -> None:
        """Zero the counters."""
        for name in PASSES:
            self.seconds[name] = 0.0
            self.calls[name] = 0

    def replay(self, name: str) -> Callable[[], Any]:
        """A call of the raw pass ``name`` with the arguments it last received."""
        args, kwargs = self.last_args[name]
        fn = getattr(self.backend, name)
        return lambda: fn(*args, **kwargs)

    @property
    def total(self) -> float:
        """Seconds spent in all passes."""
        return sum(self.seconds.values())


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far, in bytes.

    ``resource.getrusage`` gives it, but on Linux its ``ru_maxrss`` survives
    ``exec``: a process started from a large parent inherits the parent's
    peak.  The kernel's per-address-space high-water mark (VmHWM in
    /proc/self/status) starts afresh, so it is used where it exists.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux
