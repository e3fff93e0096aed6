"""Interchangeable compute backends for the neighbour search and pair passes.

Every backend module exposes the same functions (see ``docs/engine.md``):
``set_threads``, ``get_threads``, ``release_workspace``, ``kernel``,
``neighbours``, ``densities``, ``gradients``, ``rates`` and ``close_pairs``.
``numpy`` is the readable reference; ``fortran`` (f2py) and ``cython`` are
the fast ones.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["NAMES", "available", "get"]

NAMES: tuple[str, ...] = ("numpy", "fortran", "cython")

_MODULES = {
    "numpy": "vdwsph.backends.numpy_backend",
    "fortran": "vdwsph.backends.fortran_backend",
    "cython": "vdwsph.backends.cython_backend",
}


def get(name: str) -> ModuleType:
    """The backend module called ``name``; ``ValueError`` for an unknown or missing one."""
    if name not in _MODULES:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(NAMES)}")
    try:
        return importlib.import_module(_MODULES[name])
    except ImportError as exc:
        raise ValueError(f"backend {name!r} is not importable in this install: {exc}") from exc


def available() -> list[str]:
    """Names of the backends that import in this installation, in preference order."""
    names = []
    for name in NAMES:
        try:
            get(name)
        except ValueError:
            continue
        names.append(name)
    return names
