"""The machine and software a benchmark ran on: CPU, cores, versions, threads, date."""

from __future__ import annotations

import datetime
import os
import platform
import re
import subprocess
import sys

import numpy as np

__all__ = ["machine_info", "load_average"]


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _compiler_version(command: list[str]) -> str | None:
    try:
        out = subprocess.run(command, capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    first = out.strip().splitlines()[0] if out.strip() else ""
    return first or None


def load_average() -> float | None:
    """The 1-minute load average (None where the OS does not report it)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def machine_info() -> dict[str, object]:
    """CPU model, cores, load, versions of Python, NumPy, vdwsph and compilers, build, date."""
    import vdwsph
    from vdwsph import _build, backends

    cython_version = None
    try:
        import Cython

        cython_version = Cython.__version__
    except ImportError:
        pass
    gfortran = _compiler_version(["gfortran", "--version"])
    if gfortran:
        gfortran = re.sub(r"\s+", " ", gfortran)
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu_model": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "usable_cores": affinity,
        "load_average_1min_at_start": load_average(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "vdwsph": vdwsph.__version__,
        "backends": backends.available(),
        "gfortran": gfortran,
        "cython": cython_version,
        "cc": _compiler_version(["cc", "--version"]),
        "native_build": _build.NATIVE,
        "fortran_args": " ".join(_build.FORTRAN_ARGS),
        "c_args": " ".join(_build.C_ARGS),
        "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
