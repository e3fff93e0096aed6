"""Verlet neighbour list with a skin, rebuilt only when particles have moved.

The list holds every pair closer than ``cutoff + skin`` (the cutoff is the
longest kernel support in use).  It stays valid while no particle has moved
more than half the skin since the last build; the box changing also forces a
rebuild.  Pair passes skip listed pairs beyond their kernel's support, so
when the list is rebuilt does not change any result.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vdwsph import choices
from vdwsph.backends._checks import neighbour_inputs, trust_neighbour_list
from vdwsph.backends.base import Backend

__all__ = ["NeighbourList"]

METHODS = choices.NEIGHBOUR_METHODS


class NeighbourList:
    """CSR half neighbour list (see docs/engine.md) kept up to date for a backend.

    Args:
        backend: a backend instance (:func:`vdwsph.backends.create`).
        cutoff: longest kernel support radius (scaled length).
        skin: extra radius kept in the list (scaled length, >= 0).
        method: ``"all_pairs"`` (O(N^2)) or ``"cells"`` (cell list, O(N)); the old
            name ``"verlet"`` of ``"all_pairs"`` is accepted with a DeprecationWarning.
    """

    def __init__(self, backend: Backend, cutoff: float, skin: float,
                 method: str = choices.DEFAULTS["neighbour_method"]):
        method = choices.resolve("neighbour_method", method, "neighbour list")
        if cutoff <= 0 or skin < 0:
            raise ValueError(f"need cutoff > 0 and skin >= 0, got cutoff={cutoff}, skin={skin}")
        self.backend = backend
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.method = method
        self.offsets: NDArray[np.int64] | None = None
        self.nbrs: NDArray[np.int32] | None = None
        self.builds = 0
        self._x_ref: NDArray[np.float64] | None = None
        self._box_ref: NDArray[np.float64] | None = None
        self._box_key: bytes | None = None  # box and periodic flags of the last build
        self._sublists: dict[tuple[float, int], tuple[NDArray[np.int64], NDArray[np.int32]]] = {}

    @property
    def radius(self) -> float:
        """Radius the list is built with: cutoff plus skin."""
        return self.cutoff + self.skin

    def invalidate(self) -> None:
        """Force a rebuild at the next :meth:`update`."""
        self._x_ref = None

    def needs_rebuild(self, x: NDArray[np.float64], box: NDArray[np.float64],
                      periodic: NDArray[np.bool_] | None = None) -> bool:
        """Whether some particle moved more than half the skin, or the box changed.

        With ``periodic``, a change of the periodic axes also asks for a rebuild.
        """
        if self._x_ref is None or self._x_ref.shape != x.shape:
            return True
        if _box_key(box, self._periodic_ref if periodic is None else periodic) != self._box_key:
            return True
        # Displacements are measured unwrapped: a periodic wrap shows as a jump of L.
        moved2 = self.backend.max_displacement2(
            np.ascontiguousarray(x, dtype=np.float64), self._x_ref,
            np.ascontiguousarray(box, dtype=np.float64),
        )
        return bool(moved2 > (0.5 * self.skin) ** 2)

    def update(
        self, x: NDArray[np.float64], box: NDArray[np.float64], periodic: NDArray[np.bool_]
    ) -> bool:
        """Rebuild the list if needed; returns whether it was rebuilt."""
        if not self.needs_rebuild(x, box, periodic):
            return False
        # Let go of the old list and its sublists first: a backend may then build the
        # new one in their buffers (the Fortran backend does), instead of beside them.
        self.offsets = self.nbrs = None
        self._sublists = {}
        self._x_ref = None  # a build that raises leaves a list to rebuild
        self.offsets, self.nbrs = trust_neighbour_list(
            *self.backend.neighbours(neighbour_inputs(x, box, periodic, self.radius,
                                                      self.method))
        )
        self._x_ref = x.copy()
        self._box_ref = box.copy()
        self._periodic_ref = periodic.copy()
        self._box_key = _box_key(self._box_ref, self._periodic_ref)
        self.builds += 1
        return True

    def sublist(self, radius: float) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
        """Half list of the pairs within ``radius + skin`` at the last build.

        Valid as long as the main list is (no particle has moved half the
        skin), so it holds every pair now closer than ``radius``: passes of a
        shorter range (the h kernel, hard collisions) scan it instead of the
        whole list.  Built with the cell list, which is O(N), and cached until
        the next rebuild.
        """
        if self._x_ref is None:
            raise RuntimeError("the neighbour list has not been built yet")
        if radius >= self.cutoff:
            return self.offsets, self.nbrs
        key = (radius, self.builds)
        if key not in self._sublists:
            offsets, nbrs = trust_neighbour_list(*self.backend.neighbours(neighbour_inputs(
                self._x_ref, self._box_ref, self._periodic_ref, radius + self.skin, "cells"
            )))
            self._sublists = {k: v for k, v in self._sublists.items() if k[1] == self.builds}
            self._sublists[key] = (offsets, nbrs)
        return self._sublists[key]

    @property
    def n_pairs(self) -> int:
        """Number of listed pairs (0 before the first build)."""
        return 0 if self.nbrs is None else int(self.offsets[-1])


def _box_key(box: NDArray[np.float64], periodic: NDArray[np.bool_]) -> bytes:
    """The box lengths and periodic flags as bytes: a cheap test of "the same box"."""
    return np.asarray(box, dtype=np.float64).tobytes() + np.asarray(periodic, dtype=bool).tobytes()
