"""The lists of choices a scene, a model or a script names, each kept in one place.

Every layer (scene parser, :class:`vdwsph.model.Model`, the integrators, the
neighbour list, the command line) reads its list and its default from here,
so a name means one thing everywhere.  Old spellings that were renamed are
still accepted: :func:`resolve` maps them to the new name with a
:class:`DeprecationWarning` that says which name to use.
"""

from __future__ import annotations

import warnings

__all__ = [
    "BACKENDS",
    "NEIGHBOUR_METHODS",
    "INTEGRATORS",
    "DEFAULTS",
    "RENAMED",
    "resolve",
]

BACKENDS: tuple[str, ...] = ("numpy", "fortran", "cython")
"""Compute backends, the readable reference first."""

NEIGHBOUR_METHODS: tuple[str, ...] = ("all_pairs", "cells")
"""Neighbour searches: every pair, O(N^2), or a cell-linked list, O(N).

Both build the same Verlet list (the pairs within cutoff plus skin)."""

INTEGRATORS: tuple[str, ...] = ("heun", "kick_drift_kick")
"""Time steppers: the improved Euler predictor-corrector, or velocity Verlet."""

DEFAULTS: dict[str, object] = {
    "backend": "fortran",
    "neighbour_method": "all_pairs",
    "integrator": "heun",
    "threads": 2,
    "hard_collision": 0.6,
}
"""The default of each choice, the same in every layer that has one."""

RENAMED: dict[str, dict[str, str]] = {
    "neighbour_method": {"verlet": "all_pairs"},
    "integrator": {"verlet": "kick_drift_kick"},
}
"""Old spellings still accepted, per kind: old name -> new name."""

_LISTS = {"backend": BACKENDS, "neighbour_method": NEIGHBOUR_METHODS, "integrator": INTEGRATORS}


def resolve(kind: str, name: str, where: str = "") -> str:
    """The current name of choice ``name`` of ``kind`` (a key of :data:`DEFAULTS`).

    An old spelling gives its new name with a :class:`DeprecationWarning`;
    an unknown name raises ``ValueError`` listing the choices.  ``where``
    (e.g. ``"numerics.integrator"``) starts the messages.
    """
    choices = _LISTS[kind]
    prefix = f"{where}: " if where else ""
    if name in choices:
        return name
    new = RENAMED.get(kind, {}).get(name)
    if new is not None:
        what = kind.replace("_", " ")
        warnings.warn(f"{prefix}{what} {name!r} is now called {new!r}; the old name will be "
                      "removed in a later release", DeprecationWarning, stacklevel=3)
        return new
    raise ValueError(f"{prefix}unknown {kind.replace('_', ' ')} {name!r}; choose one of "
                     f"{', '.join(choices)}")
