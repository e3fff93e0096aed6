"""The pair store: the pairs one density pass found, kept for the rate pass that follows.

Both passes of an evaluation scan the same listed pairs at the same
positions.  The density pass already computes every separation and keeps,
for each row, the pairs inside the longest support in use (H with cohesion,
h without); with a store it writes them down (j, dx, dy, dz, r^2), and the
rate pass reads them instead of gathering the listed pairs again: no
minimum-image separations and no pairs in the skin.  The results are the
same bits either way.

A store holds 36 bytes per listed pair, which is why :class:`vdwsph.Model`
only keeps one while that is within its ``pair_store_bytes`` budget (large
systems do without).  The compiled backends use it; the NumPy reference
accepts and ignores it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["PairStore", "BYTES_PER_PAIR"]

BYTES_PER_PAIR = 4 + 4 * 8
"""Storage per listed pair: the partner index and dx, dy, dz, r^2."""


@dataclass
class PairStore:
    """Pairs kept by a density pass: row i's at ``j[offsets[i]:offsets[i] + counts[i]]``.

    ``geometry`` is (4, L): dx, dy, dz (three slots, z = 0 in 2D) and r^2
    (scaled length, length^2) of each kept pair, L the number of listed
    pairs.  ``filled_for`` is what the store was filled with: the positions
    and neighbour array (the objects themselves), h, H and whether the
    long support was in use; a rate pass uses the store only with all of them
    the same.
    """

    counts: NDArray[np.int32]
    j: NDArray[np.int32]
    geometry: NDArray[np.float64]
    filled_for: tuple[object, object, float, float, bool] | None = field(default=None,
                                                                         repr=False)

    @classmethod
    def for_list(cls, n: int, listed: int) -> PairStore:
        """An empty store for ``n`` particles and ``listed`` listed pairs."""
        return cls(np.zeros(n, np.int32), np.empty(max(listed, 1), np.int32),
                   np.empty((4, max(listed, 1))))

    def fits(self, n: int, listed: int) -> bool:
        """Whether the store can hold a list of ``listed`` pairs of ``n`` particles."""
        return self.counts.shape[0] == n and self.j.shape[0] >= listed

    def begin_fill(self, n: int, listed: int) -> bool:
        """Forget what the store held; whether a density pass can fill it with this list."""
        self.filled_for = None
        return n > 0 and self.fits(n, listed)

    def record(self, x: object, nbrs: object, h: float, H: float, long: bool) -> None:
        """Note what the store was just filled with (see :meth:`holds`)."""
        self.filled_for = (x, nbrs, float(h), float(H), bool(long))

    def holds(self, x: object, nbrs: object, h: float, H: float, long: bool) -> bool:
        """Whether the store was filled with these positions, list, supports and scale."""
        f = self.filled_for
        return (f is not None and f[0] is x and f[1] is nbrs
                and f[2:] == (float(h), float(H), bool(long)))

    @property
    def nbytes(self) -> int:
        """Bytes held."""
        return self.counts.nbytes + self.j.nbytes + self.geometry.nbytes
