"""Neighbour list with a cutoff per particle, for variable smoothing lengths.

A pair (i, j) is listed when, at the build, r_ij < max(R_i, R_j) with
``R_i = s_i + skin`` and ``s_i = min(growth * support_i, support_max)``: the
largest support particle i may take before the list must be rebuilt
(``growth`` > 1 leaves it room to grow).  The list stays valid while no
particle has moved more than half the skin and no particle's support exceeds
its ``s_i`` (a pair within max(support_i, support_j) now was then within
max(s_i, s_j) + skin).  The search is a gather with each particle's own
radius in scipy's k-d tree (periodic axes through its ``boxsize``; a wall axis
gets a span longer than the box by more than twice the largest radius, so no
pair is found through it), then symmetrised into the half list: its cost
follows sum_i R_i^d, not N R_max^d as a single-cutoff search would.

Each build also makes the full (gather) list (:func:`gather_list`): row i
holds the partners within its own radius R_i, those within its short-scale
radius (the short support's cap plus the skin) first.  The per-particle
loops (the smoothing-length solve, the gathers of the compiled passes) walk
a row, or its short part, without scattering.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from vdwsph.backends._checks import trust_neighbour_list
from vdwsph.backends.base import Backend

__all__ = ["AdaptiveNeighbourList", "gather_list", "per_particle_pairs"]

Array = NDArray[np.float64]


class AdaptiveNeighbourList:
    """CSR half list (docs/engine.md) with per-particle cutoffs.

    Args:
        backend: backend instance (its max_displacement2 and thread count are used).
        support_max: largest kernel support any particle may have (length).
        skin: extra radius (length, >= 0).
        growth: room each particle's support has to grow before a rebuild (> 1).
    """

    def __init__(self, backend: Backend, support_max: float, skin: float,
                 growth: float = 1.2):
        if support_max <= 0 or skin < 0 or growth < 1:
            raise ValueError(f"need support_max > 0, skin >= 0 and growth >= 1, got "
                             f"{support_max}, {skin}, {growth}")
        self.backend = backend
        self.support_max = float(support_max)
        self.skin = float(skin)
        self.growth = float(growth)
        self.offsets: NDArray[np.int64] | None = None
        self.nbrs: NDArray[np.int32] | None = None
        self.goffsets: NDArray[np.int64] | None = None
        self.gnbrs: NDArray[np.int32] | None = None
        self.gshort: NDArray[np.int64] | None = None
        self.short_caps: Array | None = None
        self.caps: Array | None = None
        self.builds = 0
        self._x_ref: Array | None = None
        self._box_key: bytes | None = None

    @property
    def cutoff(self) -> float:
        """The largest support the list can serve (the model's H_max)."""
        return self.support_max

    def invalidate(self) -> None:
        """Force a rebuild at the next :meth:`update`."""
        self._x_ref = None

    def needs_rebuild(self, x: Array, box: Array, periodic: NDArray[np.bool_],
                      support: Array | None = None, short_support: Array | None = None
                      ) -> bool:
        """Whether a particle moved more than half the skin, the box changed, or
        a particle's ``support`` (``short_support``) exceeds the largest its list
        row (the row's short part) serves."""
        if self._x_ref is None or self._x_ref.shape != x.shape:
            return True
        if _key(box, periodic) != self._box_key:
            return True
        if support is not None and np.any(support > self.caps):
            return True
        if short_support is not None and np.any(short_support > self.short_caps):
            return True
        moved2 = self.backend.max_displacement2(
            np.ascontiguousarray(x, dtype=np.float64), self._x_ref,
            np.ascontiguousarray(box, dtype=np.float64))
        return bool(moved2 > (0.5 * self.skin) ** 2)

    def update(self, x: Array, box: Array, periodic: NDArray[np.bool_],
               support: Array | None = None, short_support: Array | None = None) -> bool:
        """Rebuild if needed, for per-particle ``support`` (the last ones if None) and
        ``short_support`` (the short scale's, for the rows' short parts)."""
        if not self.needs_rebuild(x, box, periodic, support, short_support):
            return False
        self.build(x, box, periodic, self._last_support(x.shape[0]) if support is None
                   else support, short_support)
        return True

    def _last_support(self, n: int) -> Array:
        if self.caps is not None and self.caps.shape == (n,):
            return self.caps / self.growth
        return np.full(n, self.support_max)

    def build(self, x: Array, box: Array, periodic: NDArray[np.bool_], support: Array,
              short_support: Array | None = None) -> None:
        """Build the list for per-particle supports ``support`` (length, shape (N,)),
        the rows' short parts for ``short_support`` (``support`` if None)."""
        caps = np.minimum(self.growth * np.asarray(support, dtype=np.float64), self.support_max)
        short_caps = caps if short_support is None else np.minimum(
            self.growth * np.asarray(short_support, dtype=np.float64), caps)
        radius = caps + self.skin
        offsets, nbrs, r = per_particle_pairs(x, box, periodic, radius, self.backend.threads,
                                              distances=True)
        self.offsets, self.nbrs = trust_neighbour_list(offsets, nbrs)
        self.goffsets, self.gnbrs, self.gshort = gather_list(self.offsets, self.nbrs, r, radius,
                                                             short_caps + self.skin)
        self.caps, self.short_caps = caps, short_caps
        self._x_ref = np.array(x, dtype=np.float64)
        self._box_key = _key(box, periodic)
        self.builds += 1

    def sublist(self, radius: float) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
        """A list holding every pair now closer than ``radius`` (at most the smallest cap).

        Used by the hard collisions; the whole list serves, since every
        particle's row reaches at least its cap.
        """
        if self._x_ref is None:
            raise RuntimeError("the neighbour list has not been built yet")
        if radius > float(self.caps.min()):
            raise ValueError(f"radius {radius} exceeds the smallest listed support "
                             f"{float(self.caps.min()):.4g}")
        return self.offsets, self.nbrs

    @property
    def n_pairs(self) -> int:
        """Number of listed pairs (0 before the first build)."""
        return 0 if self.nbrs is None else int(self.offsets[-1])


def per_particle_pairs(x: Array, box: Array, periodic: NDArray[np.bool_], radius: Array,
                       threads: int = 1, distances: bool = False) -> tuple:
    """CSR half list of every pair with minimum-image r_ij < max(radius_i, radius_j).

    Rows hold j > i in ascending order (docs/engine.md).  A periodic axis
    shorter than twice the largest radius is an error naming the axis.
    With ``distances``, also each listed pair's r_ij, in list order.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    periodic = np.asarray(periodic, dtype=bool)
    radius = np.asarray(radius, dtype=np.float64)
    n, dim = x.shape
    rmax = float(radius.max()) if n else 0.0
    for a in range(dim):
        if periodic[a] and box[a] < 2.0 * rmax:
            raise ValueError(f"periodic axis {'xyz'[a]} has length {box[a]:.4g} < twice the "
                             f"largest neighbour radius {rmax:.4g}")
    span = np.where(periodic, box, box + 2.0 * rmax + 1.0)
    tree = cKDTree(x, boxsize=span)
    found = tree.query_ball_point(x, radius, workers=max(1, threads))
    counts = np.fromiter((len(f) for f in found), dtype=np.int64, count=n)
    own = np.repeat(np.arange(n, dtype=np.int64), counts)  # whose gather found the pair
    other = np.concatenate([np.asarray(f, dtype=np.int64) for f in found]) if n else own
    lo, hi = np.minimum(own, other), np.maximum(own, other)
    dx = x[lo] - x[hi]
    for a in np.flatnonzero(periodic):
        dx[:, a] -= box[a] * np.rint(dx[:, a] / box[a])
    r = np.sqrt(np.einsum("pa,pa->p", dx, dx))
    # A pair within both radii is found twice: keep lo's find, and hi's only when lo's
    # radius does not reach (the tree's test is r <= radius); then r < max(R_lo, R_hi).
    keep = (own != other) & ((own == lo) | (r > radius[lo]))
    keep &= r < np.maximum(radius[lo], radius[hi])
    key = lo[keep] * n + hi[keep]
    order = np.argsort(key)
    key = key[order]
    lo, hi = key // n, key % n
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(lo, minlength=n), out=offsets[1:])
    if distances:
        return offsets, np.ascontiguousarray(hi, dtype=np.int32), r[keep][order]
    return offsets, np.ascontiguousarray(hi, dtype=np.int32)


def gather_list(offsets: NDArray[np.int64], nbrs: NDArray[np.int32], r: Array | None = None,
                radius: Array | None = None, short_radius: Array | None = None
                ) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.int64]]:
    """The full CSR list of a half list: row i holds every partner j != i.

    With the pairs' build distances ``r`` and the build radii ``radius``, row
    i keeps only the partners within its own radius: while the list is valid
    no other partner comes within the support of i (a gather over i's row
    needs no more).  With ``short_radius`` too, each row holds first its
    partners within short_radius_i (count ``short[i]``), then the others;
    each part in ascending order.  Returns (goffsets, gnbrs, short).
    """
    n = offsets.shape[0] - 1
    npairs = int(offsets[-1])
    cols = np.asarray(nbrs[:npairs], dtype=np.int64)
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(offsets))
    # (row, partner) entries: the transposed halves (j, i), j < i, then the half rows.
    e_row = np.concatenate([cols, rows])
    e_par = np.concatenate([rows, cols])
    if r is not None and radius is not None:
        e_r = np.concatenate([np.asarray(r[:npairs])] * 2)
        keep = e_r < np.asarray(radius)[e_row]
        e_row, e_par, e_r = e_row[keep], e_par[keep], e_r[keep]
        far = (e_r >= np.asarray(short_radius)[e_row]) if short_radius is not None else None
    else:
        far = None
    key = 2 * e_row + far if far is not None else e_row
    order = np.argsort(key, kind="stable")  # by row (and part); partners ascending within
    goffsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(e_row, minlength=n), out=goffsets[1:])
    gnbrs = np.ascontiguousarray(e_par[order], dtype=np.int32)
    if far is None:
        short = np.diff(goffsets)
    else:
        short = np.bincount(e_row[~far], minlength=n).astype(np.int64)
    return goffsets, gnbrs, short


def _key(box: Array, periodic: NDArray[np.bool_]) -> bytes:
    return np.asarray(box, dtype=np.float64).tobytes() + np.asarray(periodic, dtype=bool).tobytes()
