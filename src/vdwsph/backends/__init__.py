"""Interchangeable compute backends: objects that run every pass of a step.

A backend is an instance of a :class:`~vdwsph.backends.base.Backend` class
holding its thread count and its work arrays (docs/engine.md); make one
with :func:`create`.  ``numpy`` is the readable reference and needs no
compiled code; ``fortran`` (f2py) and ``cython`` are the fast ones.  Two
instances, of one kind or two, with different thread counts, live side by
side in one process and in threads of one process.
"""

from __future__ import annotations

import importlib

from vdwsph import choices
from vdwsph.backends.base import Backend, Densities, Shifts

__all__ = ["NAMES", "Backend", "Densities", "Shifts", "available", "create"]

NAMES: tuple[str, ...] = choices.BACKENDS

# Where each backend's class lives: (module, class name).
_CLASSES = {
    "numpy": ("vdwsph.backends.numpy_backend", "NumpyBackend"),
    "fortran": ("vdwsph.backends.fortran_backend", "FortranBackend"),
    "cython": ("vdwsph.backends.cython_backend", "CythonBackend"),
}


def _backend_class(name: str) -> type[Backend]:
    """The class of backend ``name``; ``ValueError`` for an unknown or missing one."""
    if name not in _CLASSES:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(NAMES)}")
    module_name, class_name = _CLASSES[name]
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"backend {name!r} is not importable in this install: {exc}") from exc
    return getattr(module, class_name)


def create(name: str | Backend, threads: int = choices.DEFAULTS["threads"]) -> Backend:
    """A new instance of backend ``name`` running on ``threads`` threads.

    ``name`` is one of :data:`NAMES`; an instance given instead is returned
    as it is (its own thread count kept).  ``ValueError`` for an unknown name
    or a backend this install cannot import.
    """
    if isinstance(name, Backend):
        return name
    return _backend_class(name)(threads)


def available() -> list[str]:
    """Names of the backends that import in this installation, in preference order."""
    names = []
    for name in NAMES:
        try:
            _backend_class(name)
        except ValueError:
            continue
        names.append(name)
    return names
