# cython: language_level=3
"""Cython neighbour search: all-pairs (Verlet) and cell-linked lists.

Both build the CSR half list of docs/engine.md: row i holds every j > i with
minimum-image r_ij < cutoff, in ascending j.  Each builder counts the pairs of
every row first (in parallel over rows), asks for a buffer of the exact total,
and then fills the rows (in parallel again), so no pair can be dropped.  Both
methods apply the same distance test to the same coordinates and therefore
return identical arrays.

Positions arrive as (N, 3); a 2D system has z = 0 on a wall axis (see
_geometry.pxd).
"""

from cython.parallel cimport prange, threadid
from libc.math cimport NAN, floor
from libc.string cimport memcpy

import numpy as np

from ._blocks cimport block_start, threads_for
from ._geometry cimport Box, make_box, nearest_integer, wrap

# Rows handed to a thread at a time.  Row lengths of a half list fall with i
# (steeply for the all-pairs list), so contiguous blocks would load the last
# thread lightly; interleaved chunks of this size balance them.
cdef enum:
    CHUNK = 32

# At most 3 distinct cells per axis, so at most 27 runs per row.
cdef enum:
    MAX_RUNS = 27


cdef struct Search:
    Box box
    const double* x         # (n, 3) positions
    Py_ssize_t n
    double cut2             # cutoff^2
    # Candidate coordinates, one array per axis (the loops stream through
    # them), in cell order for the cells search and in index order otherwise.
    const double* cx
    const double* cy
    const double* cz
    # cells search only:
    int ncell[3]            # cells per axis
    double cell_width[3]    # L / ncell
    double prune2           # a cell this far (squared) from a particle holds no partner
    const int* cell_of      # (n, 3) cell coordinates of each particle
    const long long* start  # (ncells + 1) first member of each cell
    const int* members      # particles ordered by cell, ascending within a cell


cdef inline Py_ssize_t scan(const Search* s, Py_ssize_t i, Py_ssize_t lo, Py_ssize_t hi,
                            const int* ids, int* out) noexcept nogil:
    """How many candidates lo <= k < hi are closer than the cutoff to particle i.

    Unless ``out`` is NULL their indices (ids[k], or k if ``ids`` is NULL) are
    written to out[0:count]; out needs one spare entry beyond the count, as
    every candidate is written and only the accepted ones are kept.  The tests
    are branch-free: about one candidate in eight is accepted, a branch on it
    would often mispredict.
    """
    cdef Py_ssize_t k, count = 0
    cdef double xi = s.x[3 * i], yi = s.x[3 * i + 1], zi = s.x[3 * i + 2], dx, dy, dz
    cdef double cut2 = s.cut2
    cdef double lx = s.box.length[0], ly = s.box.length[1], lz = s.box.length[2]
    cdef double ilx = s.box.inv_length[0], ily = s.box.inv_length[1], ilz = s.box.inv_length[2]
    cdef const double* cx = s.cx
    cdef const double* cy = s.cy
    cdef const double* cz = s.cz
    cdef double hits = 0.0
    if out == NULL:
        # A floating-point tally (exact far beyond any row length) lets the
        # compiler vectorise this loop with SSE2; an integer one does not.
        for k in range(lo, hi):
            dx = wrap(xi - cx[k], lx, ilx)
            dy = wrap(yi - cy[k], ly, ily)
            dz = wrap(zi - cz[k], lz, ilz)
            hits += 1.0 if dx * dx + dy * dy + dz * dz < cut2 else 0.0
        return <Py_ssize_t>hits
    else:
        for k in range(lo, hi):
            dx = wrap(xi - cx[k], lx, ilx)
            dy = wrap(yi - cy[k], ly, ily)
            dz = wrap(zi - cz[k], lz, ilz)
            out[count] = ids[k] if ids != NULL else <int>k
            count += dx * dx + dy * dy + dz * dz < cut2
    return count


cdef inline double cell_coordinate(double x, double length, int periodic) noexcept nogil:
    """The coordinate the cell grid sees: wrapped into [0, L) on a periodic axis.

    The grid and the search must wrap in exactly the same way (a particle at
    x = L belongs to the first cell), hence this one function for both.
    """
    if periodic:
        return x - length * floor(x / length)
    return x


cdef Py_ssize_t verlet_row(const Search* s, Py_ssize_t i, int* out) noexcept nogil:
    """Neighbours j > i of particle i by testing every j; written to ``out`` unless NULL."""
    return scan(s, i, i + 1, s.n, NULL, out)


cdef int axis_cells(double y, int c, int n, double width, int periodic, int* cells,
                    double* gaps) noexcept nogil:
    """The distinct cells among c-1, c, c+1 on one axis (wrapped or clipped); returns how many.

    y is the particle's coordinate (wrapped into [0, L) on a periodic axis),
    c its cell, width the cell side; gaps[k] is the distance from y to cell
    cells[k] along the axis.  With fewer than 3 cells a wrapped neighbour can
    be the cell itself or the other neighbour: it is listed once, with the
    smaller gap.
    """
    cdef int k = 0, off, cc, t, seen
    cdef double gap, below = y - c * width, above = (c + 1) * width - y
    for off in range(-1, 2):
        cc = c + off
        if periodic:
            cc = (cc + n) % n
        elif cc < 0 or cc >= n:
            continue
        gap = below if off < 0 else (above if off > 0 else 0.0)
        if gap < 0.0:  # round-off in the cell coordinate
            gap = 0.0
        seen = 0
        for t in range(k):
            if cells[t] == cc:
                seen = 1
                if gap < gaps[t]:
                    gaps[t] = gap
        if not seen:
            cells[k] = cc
            gaps[k] = gap
            k += 1
    return k


cdef inline Py_ssize_t first_after(const int* a, Py_ssize_t lo, Py_ssize_t hi,
                                   Py_ssize_t i) noexcept nogil:
    """First k in [lo, hi) with a[k] > i, for ascending a[lo:hi] (hi if none)."""
    cdef Py_ssize_t mid
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] <= i:
            lo = mid + 1
        else:
            hi = mid
    return lo


cdef void merge_runs(int* a, int* tmp, Py_ssize_t* bounds, int nruns) noexcept nogil:
    """Sort a[0:bounds[nruns]], made of ascending runs a[bounds[r]:bounds[r+1]], in place.

    Adjacent runs are merged pairwise until one is left (about log2(27) rounds);
    ``tmp`` holds at least bounds[nruns] entries.
    """
    cdef int* src = a
    cdef int* dst = tmp
    cdef int* swap
    cdef int r, m, take_q, u, w
    cdef Py_ssize_t lo, mid, hi, p, q, k
    while nruns > 1:
        m = 0
        r = 0
        while r < nruns:
            lo = bounds[r]
            if r + 1 < nruns:
                mid = bounds[r + 1]
                hi = bounds[r + 2]
                p = lo
                q = mid
                k = lo
                # Branch-free merge step: which side is taken is unpredictable.
                while p < mid and q < hi:
                    u = src[p]
                    w = src[q]
                    take_q = w < u
                    dst[k] = w if take_q else u
                    q += take_q
                    p += 1 - take_q
                    k += 1
                while p < mid:
                    dst[k] = src[p]
                    p += 1
                    k += 1
                while q < hi:
                    dst[k] = src[q]
                    q += 1
                    k += 1
            else:
                hi = bounds[r + 1]
                memcpy(dst + lo, src + lo, (hi - lo) * sizeof(int))
            bounds[m] = lo
            m += 1
            r += 2
        bounds[m] = bounds[nruns]
        nruns = m
        swap = src
        src = dst
        dst = swap
    if src != a:
        memcpy(a, src, bounds[1] * sizeof(int))


cdef Py_ssize_t cells_row(const Search* s, Py_ssize_t i, int* out, int* tmp) noexcept nogil:
    """Neighbours j > i of particle i from its own and the adjacent cells.

    Cells farther from the particle than the cutoff are skipped.  Written to
    ``out`` (sorted, with ``tmp`` as scratch) unless ``out`` is NULL; both need
    one spare entry beyond the count.
    """
    cdef int cells[3][3]
    cdef double gaps[3][3]
    cdef int ncells[3]
    cdef Py_ssize_t bounds[MAX_RUNS + 1]
    cdef int nruns = 0, a, b, c, cell
    cdef Py_ssize_t lo, hi, count = 0
    cdef double y, gx, gxy
    for a in range(3):
        y = cell_coordinate(s.x[3 * i + a], s.box.length[a], s.box.periodic[a])
        ncells[a] = axis_cells(y, s.cell_of[3 * i + a], s.ncell[a], s.cell_width[a],
                               s.box.periodic[a], cells[a], gaps[a])
    bounds[0] = 0
    for a in range(ncells[0]):
        gx = gaps[0][a] * gaps[0][a]
        for b in range(ncells[1]):
            gxy = gx + gaps[1][b] * gaps[1][b]
            for c in range(ncells[2]):
                if gxy + gaps[2][c] * gaps[2][c] >= s.prune2:
                    continue
                cell = (cells[0][a] * s.ncell[1] + cells[1][b]) * s.ncell[2] + cells[2][c]
                hi = s.start[cell + 1]
                # Members are ascending: skip the j <= i at once.
                lo = first_after(s.members, s.start[cell], hi, i)
                count += scan(s, i, lo, hi, s.members, out + count if out != NULL else NULL)
                if count > bounds[nruns]:  # an empty run costs the merge a pass for nothing
                    nruns += 1
                    bounds[nruns] = count
    if out != NULL and nruns > 1:
        merge_runs(out, tmp, bounds, nruns)
    return count


cdef int cells_per_axis(double length, double cutoff) noexcept nogil:
    # The relative margin keeps a pair just inside the cutoff from landing two
    # cells apart through round-off in the cell coordinates when L is a
    # multiple of the cutoff.
    cdef int n = <int>floor(length / cutoff * (1.0 - 1e-12))
    return n if n > 1 else 1


def _cell_grid(const double[:, ::1] x, const double[::1] box, const int[::1] periodic,
               double cutoff):
    """The cell list of positions x (n, 3): serial, O(n).

    Returns cell coordinates (n, 3), cells per axis (3,), cell starts
    (ncells + 1,), members (n,) and the members' coordinates (3, n).
    Cells have a side >= cutoff on every axis.  Periodic coordinates are
    wrapped into [0, L); wall coordinates are clamped into the grid.  The grid
    is coarsened (cells merged along the longest axis) if it would have many
    more cells than particles, which a wide, dilute box could otherwise make.
    """
    cdef Py_ssize_t n = x.shape[0], i, k, total
    cdef int a, c, cell
    ncell_arr = np.empty(3, dtype=np.int32)
    cdef int[::1] ncell = ncell_arr
    for a in range(3):
        ncell[a] = cells_per_axis(box[a], cutoff)
    while <Py_ssize_t>ncell[0] * ncell[1] * ncell[2] > 4 * n + 64:
        a = int(np.argmax(ncell_arr))
        ncell[a] = max(1, ncell[a] // 2)
    total = <Py_ssize_t>ncell[0] * ncell[1] * ncell[2]

    cell_of_arr = np.empty((n, 3), dtype=np.int32)
    start_arr = np.zeros(total + 1, dtype=np.int64)
    members_arr = np.empty(n, dtype=np.int32)
    flat_arr = np.empty(n, dtype=np.int32)
    coords_arr = np.empty((3, n))
    cdef int[:, ::1] cell_of = cell_of_arr
    cdef long long[::1] start = start_arr
    cdef int[::1] members = members_arr, flat = flat_arr
    cdef double[:, ::1] coords = coords_arr
    cdef double y
    with nogil:
        for i in range(n):
            for a in range(3):
                y = cell_coordinate(x[i, a], box[a], periodic[a])
                c = <int>(y / box[a] * ncell[a])
                if c < 0:
                    c = 0
                elif c >= ncell[a]:
                    c = ncell[a] - 1
                cell_of[i, a] = c
            cell = (cell_of[i, 0] * ncell[1] + cell_of[i, 1]) * ncell[2] + cell_of[i, 2]
            flat[i] = cell
            start[cell + 1] += 1
        for cell in range(total):
            start[cell + 1] += start[cell]
        # Counting sort, stable: members of a cell stay in ascending index order.
        for i in range(n):
            k = start[flat[i]]
            members[k] = <int>i
            for a in range(3):
                coords[a, k] = x[i, a]
            start[flat[i]] += 1
        for cell in range(total, 0, -1):
            start[cell] = start[cell - 1]
        start[0] = 0
    return cell_of_arr, ncell_arr, start_arr, members_arr, coords_arr


def build(const double[:, ::1] x, const double[::1] box, const int[::1] periodic,
          double cutoff, bint use_cells, int nthreads, get_buffer):
    """The CSR half list ``(offsets, nbrs)`` of all pairs closer than ``cutoff``.

    x: (n, 3) positions; box: (3,) lengths; periodic: (3,) 0/1 flags.
    use_cells: cell-linked list if true, all-pairs search otherwise.
    get_buffer(size): returns an int32 array of at least ``size`` entries to
    fill; ``nbrs`` is its first offsets[n] entries.
    """
    cdef Py_ssize_t n = x.shape[0], i, total = 0, longest = 0, count
    cdef Search s
    make_box(&s.box, box, periodic)
    s.n = n
    s.cut2 = cutoff * cutoff
    if n == 0:
        return np.zeros(1, dtype=np.int64), get_buffer(0)[:0]
    s.x = &x[0, 0]

    cdef const int[:, ::1] cell_of
    cdef const long long[::1] start
    cdef const int[::1] members
    cdef const int[::1] ncell
    cdef const double[:, ::1] coords
    if use_cells:
        cell_of, ncell, start, members, coords = _cell_grid(x, box, periodic, cutoff)
        # With fewer than 3 cells on every axis each particle would visit
        # every cell: the all-pairs scan finds the same pairs faster.
        use_cells = ncell[0] >= 3 or ncell[1] >= 3 or ncell[2] >= 3
    if use_cells:
        for i in range(3):
            s.ncell[i] = ncell[i]
            s.cell_width[i] = box[i] / ncell[i]
        # Far above round-off in the cell coordinates, far below any gap that matters.
        s.prune2 = s.cut2 * (1.0 + 1e-9)
        s.cell_of = &cell_of[0, 0]
        s.start = &start[0]
        s.members = &members[0]
    else:
        coords = np.ascontiguousarray(np.asarray(x).T)
    s.cx = &coords[0, 0]
    s.cy = &coords[1, 0]
    s.cz = &coords[2, 0]

    offsets_arr = np.empty(n + 1, dtype=np.int64)
    cdef long long[::1] offsets = offsets_arr
    offsets[0] = 0
    with nogil:
        for i in prange(n, schedule="static", chunksize=CHUNK, num_threads=nthreads):
            if use_cells:
                offsets[i + 1] = cells_row(&s, i, NULL, NULL)
            else:
                offsets[i + 1] = verlet_row(&s, i, NULL)
        for i in range(n):
            count = offsets[i + 1]
            if count > longest:
                longest = count
            total = total + count
            offsets[i + 1] = total

    nbrs_arr = get_buffer(total)
    cdef int[::1] nbrs = nbrs_arr
    # Rows are assembled in per-thread scratch (the scan writes one entry past
    # the row, which must not land in the next row) and then copied.
    scratch_arr = np.empty((nthreads, 2, longest + 1), dtype=np.int32)
    cdef int[:, :, ::1] scratch = scratch_arr
    cdef int* row
    if total > 0:
        with nogil:
            for i in prange(n, schedule="static", chunksize=CHUNK, num_threads=nthreads):
                row = &scratch[threadid(), 0, 0]
                if use_cells:
                    count = cells_row(&s, i, row, &scratch[threadid(), 1, 0])
                else:
                    count = verlet_row(&s, i, row)
                memcpy(&nbrs[0] + offsets[i], row, count * sizeof(int))
    return offsets_arr, nbrs_arr[:total]


cdef double worst_move2(const double* x, const double* x_ref, const double* length,
                        const double* inv_length, Py_ssize_t dim, Py_ssize_t lo,
                        Py_ssize_t hi) noexcept nogil:
    """Largest squared displacement over particles [lo, hi) (NaN if one is NaN)."""
    cdef Py_ssize_t i, a
    cdef double worst = 0.0, s, d
    cdef double lx[3]
    cdef double il[3]
    cdef int nan = 0
    for a in range(dim):
        lx[a] = length[a]
        il[a] = inv_length[a]
    for i in range(lo, hi):
        s = 0.0
        for a in range(dim):
            d = x[i * dim + a] - x_ref[i * dim + a]
            d = d - lx[a] * nearest_integer(d * il[a])
            s = s + d * d
        # Branch-free: a maximum and a NaN flag.
        worst = s if s > worst else worst
        nan = nan | (s != s)
    return NAN if nan else worst


def max_displacement2(const double[:, ::1] x, const double[:, ::1] x_ref,
                      const double[::1] box, int nthreads=1):
    """Largest squared displacement |x_i - x_ref_i|^2 over the particles (length^2).

    x, x_ref: (n, d) positions; box: (d,) lengths.  Each component is taken
    modulo the box length to the nearest image, so a periodic wrap (a jump of
    L) counts as no move; 0 for n = 0, NaN if a position is NaN.  One pass
    without temporaries, on ``nthreads`` threads for large systems: the
    neighbour list's rebuild test at every evaluation.
    """
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], a, k
    cdef int nt = threads_for(n, nthreads)
    cdef double length[3]
    cdef double inv_length[3]
    cdef double worst = 0.0
    if n == 0:
        return 0.0
    for a in range(dim):
        length[a] = box[a]
        inv_length[a] = 1.0 / box[a]
    if nt == 1:
        return worst_move2(&x[0, 0], &x_ref[0, 0], length, inv_length, dim, 0, n)
    worst_arr = np.empty(nt)
    cdef double[::1] block_worst = worst_arr
    for k in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        block_worst[k] = worst_move2(&x[0, 0], &x_ref[0, 0], length, inv_length, dim,
                                     block_start(n, nt, k), block_start(n, nt, k + 1))
    for k in range(nt):
        if block_worst[k] > worst or block_worst[k] != block_worst[k]:
            worst = block_worst[k]
            if worst != worst:
                break
    return worst
