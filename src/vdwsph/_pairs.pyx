# cython: language_level=3
"""Cython pair loops: the smoothing kernels and the SPH pair passes of docs/engine.md.

The formulas are those of docs/engine.md and vdwsph.kernels; the NumPy
backend is the reference these are tested against.  The interaction of one
pair (kernel factors, every term's pair formula) is written once, in
_pair_physics.pxd; this module holds the loop drivers, which gather the
pairs, call those functions and scatter the results.  The thread count is an
argument of every pass and the work arrays belong to the caller (``work``).

Every pass runs over the CSR half list: each listed pair (i, j) is visited
once, by the thread that owns row i, and its contribution is added to both
particles.  Each thread adds into its own accumulator slice (n, ncomp), zeroed
first; the slices are summed in thread order afterwards, so a fixed thread
count gives the same bits on every run.  Rows are dealt to threads in fixed
interleaved chunks (a static schedule) for the same reason.

Positions, velocities and vectors arrive with three components and tensors
with 3 x 3: a 2D system is passed in with zero z components (see
_geometry.pxd); ``dim`` only enters the kernel normalisation and the
Laplacian.  Kernel (Lucy's, the default), with q = r/h < 1 and C the
normalisation:

    W    = C (1 + 3q)(1 - q)^3
    F    = (dW/dr)/r = -12 C (1 - q)^2 / h^2          (grad_i W_ij = F dx_ij)
    lapW = -12 C (1 - q) [(1 - 3q) + (d - 1)(1 - q)] / h^2

The Wendland kernels C2, C4, C6 (``kernel`` = 1, 2, 3, the index in
vdwsph.kernels.KERNELS) have the formulas of vdwsph.kernels; every pass takes
the kernel id and evaluates its columns in a loop of its own, so the Lucy
loops are those of before the choice existed.

Pairs beyond a kernel's support are skipped by comparing r^2 with h^2 before
any square root.
"""

from cython.parallel cimport prange, threadid
from libc.math cimport sqrt
from libc.string cimport memcpy, memset

import numpy as np

from ._blocks cimport threads_for
from ._geometry cimport Box, make_box, separation, wrap
from ._pair_physics cimport (
    LUCY, PAIR_SLOTS, Coefficients, approach, density_gradient_pair, heat_conduction,
    kernel_gradient, kernel_norm, kernel_slope, kernel_sum_pair, long_pressure, long_tensor,
    lucy_f, lucy_lap, lucy_norm, lucy_w, monaghan_on, shift_factor, short_factor,
    short_pressure, short_tensor, temperature_gradient_pair, velocity_gradient_pair,
    wendland_f, wendland_lap, wendland_w,
)

cdef extern from *:
    """
    #ifdef _OPENMP
    #include <omp.h>
    static int vdwsph_max_threads(void) { return omp_get_max_threads(); }
    #else
    static int vdwsph_max_threads(void) { return 1; }
    #endif
    """
    int vdwsph_max_threads() noexcept nogil


def default_threads():
    """OpenMP's default thread count (OMP_NUM_THREADS or the cores); 1 without OpenMP."""
    return vdwsph_max_threads()


# Rows are handed to the threads in interleaved chunks, which balance them
# where the pair density varies along the particle order.  A chunk is at
# least MIN_CHUNK rows and about a sixteenth of a thread's share: the density
# pass writes each row's pairs and count to the store, and where two threads
# write next to each other at every chunk boundary they contend for the same
# cache lines (short chunks of 32 rows cost the 2-thread density pass a
# quarter of its time at 8000 particles).
cdef enum:
    MIN_CHUNK = 32
    CHUNKS_PER_THREAD = 16


cdef inline int chunk_rows(Py_ssize_t n, int nthreads) noexcept nogil:
    cdef Py_ssize_t rows = n // (CHUNKS_PER_THREAD * nthreads)
    return <int>(rows if rows > MIN_CHUNK else MIN_CHUNK)


# The O(n) work arrays of the passes (accumulator slices, per-particle
# factors) are kept from one call to the next, as in the Fortran passes
# (fortran/workspace.f90): allocated afresh, their memory goes back to the
# system between calls and faults again page by page.  They belong to the
# caller: every pass takes ``work``, a dict that holds them (a backend
# instance keeps one per Python thread, since the passes run without the
# GIL); without one a pass allocates its arrays for that call alone.


cdef object work_array(dict work, str slot, tuple shape, object dtype=np.float64):
    """Work array ``slot`` of ``work`` (float64 unless ``dtype``), of ``shape``, reused while large enough.

    The views of the last few shapes are kept too: a run asks for the same
    ones on every step.
    """
    cdef Py_ssize_t size = 1, k
    entry = work.get(slot)
    if entry is not None:
        view = entry[1].get(shape)
        if view is not None:
            return view
    for k in shape:
        size *= k
    if entry is None or entry[0].shape[0] < size:
        entry = work[slot] = (np.empty(max(size, 1), dtype=dtype), {})
    views = entry[1]
    if len(views) >= 8:
        views.clear()
    view = views[shape] = entry[0][:size].reshape(shape)
    return view


def kernel_values(const double[::1] r, double h, int dim, int kind):
    """W(r, h) and dW/dr of kernel ``kind`` (an id of vdwsph.kernels) for separations ``r``."""
    if kind == LUCY:
        return lucy_kernel(r, h, dim)
    cdef Py_ssize_t n = r.shape[0], k
    cdef double c = kernel_norm(h, dim, kind), fc = kernel_slope(kind) * c / (h * h), q
    w_arr = np.empty(n)
    dw_arr = np.empty(n)
    cdef double[::1] w = w_arr, dw = dw_arr
    with nogil:
        for k in range(n):
            q = r[k] / h
            if q < 1.0:
                w[k] = c * wendland_w(kind, q)
                dw[k] = fc * wendland_f(kind, q) * r[k]
            else:
                w[k] = 0.0
                dw[k] = 0.0
    return w_arr, dw_arr


def lucy_kernel(const double[::1] r, double h, int dim):
    """W(r, h) and dW/dr for an array of separations."""
    cdef Py_ssize_t n = r.shape[0], k
    cdef double c = lucy_norm(h, dim), q, omq
    w_arr = np.empty(n)
    dw_arr = np.empty(n)
    cdef double[::1] w = w_arr, dw = dw_arr
    with nogil:
        for k in range(n):
            q = r[k] / h
            if q < 1.0:
                omq = 1.0 - q
                w[k] = lucy_w(c, q)
                dw[k] = -12.0 * c * q * omq * omq / h
            else:
                w[k] = 0.0
                dw[k] = 0.0
    return w_arr, dw_arr


# ---------------------------------------------------------------------------
# Kernel constants, per-thread accumulators, and the staged treatment of a row

cdef struct Kernel:
    int kind          # kernel id (LUCY, WENDLAND_C2, ...)
    double h          # support radius
    double h2         # h^2
    double inv_h      # 1/h
    double w0         # C: W(0, h)
    double f0         # a C / h^2 (-12 C / h^2 for Lucy): F(0, h), also the prefactor of lapW
    double dim1       # d - 1


cdef Kernel make_kernel(double h, int dim, int kind) noexcept nogil:
    cdef Kernel k
    k.kind = kind
    k.h = h
    k.h2 = h * h
    k.inv_h = 1.0 / h
    k.w0 = kernel_norm(h, dim, kind)
    k.f0 = kernel_slope(kind) * k.w0 / (h * h)
    k.dim1 = dim - 1.0
    return k


cdef void zero_slices(double[:, :, ::1] acc, int nthreads) noexcept nogil:
    """Zero every thread's slice, each thread its own."""
    cdef Py_ssize_t t, size = acc.shape[1] * acc.shape[2] * sizeof(double)
    for t in prange(acc.shape[0], schedule="static", chunksize=1, num_threads=nthreads):
        memset(&acc[t, 0, 0], 0, size)


cdef void add_slices(double[:, :, ::1] acc, int nthreads) noexcept nogil:
    """acc[0] = acc[0] + acc[1] + ... in slice order, element by element, on nthreads threads.

    Afterwards acc[0, i, c] is component c of particle i summed over the
    slices, the same bits however the elements are shared among the threads.
    """
    cdef Py_ssize_t size = acc.shape[1] * acc.shape[2], k, t
    cdef double* first = &acc[0, 0, 0]
    cdef const double* other
    for t in range(1, acc.shape[0]):
        other = &acc[t, 0, 0]
        for k in prange(size, schedule="static", num_threads=nthreads):
            first[k] = first[k] + other[k]


# A row (particle i and its listed partners) is treated in three stages:
#   1. gather: separations of all listed partners, sorted without branches
#      into compacted sets of the pairs inside each support (r^2 < h^2);
#   2. kernel columns for a set: r, W, F, lapW, in loops the compiler
#      vectorises (square roots two at a time);
#   3. the pair sums over each set, adding to particle i and scattering to j.
# Skipping pairs by branching on r would mispredict often (a tenth of the
# listed pairs are inside h) and keeps the square roots from vectorising.

cdef enum:
    NCOLS = 8    # dx, dy, dz, r2, r, w, f, lap


cdef struct PairSet:
    Py_ssize_t count
    int* j
    double* dx
    double* dy
    double* dz
    double* r2
    double* r
    double* w
    double* f
    double* lap


cdef inline void bind_set(PairSet* s, double* cols, int* js, Py_ssize_t width) noexcept nogil:
    """Point the columns of ``s`` into scratch ``cols`` (NCOLS x width) and ``js`` (width)."""
    s.count = 0
    s.j = js
    s.dx = cols
    s.dy = cols + width
    s.dz = cols + 2 * width
    s.r2 = cols + 3 * width
    s.r = cols + 4 * width
    s.w = cols + 5 * width
    s.f = cols + 6 * width
    s.lap = cols + 7 * width


cdef void gather(const Box* box, const double* x, Py_ssize_t i, const int* nb, Py_ssize_t nrow,
                 PairSet* near, double near2, PairSet* far, double far2) noexcept nogil:
    """Separations dx = x_i - x_j of the listed partners nb[0:nrow] of particle i.

    Pairs with r^2 < near2 go to ``near``, those with r^2 < far2 to ``far``
    (which may be NULL), each keeping list order.  Every pair is written and
    only the accepted ones are kept, so each set needs nrow + 1 entries.
    """
    cdef double lx = box.length[0], ly = box.length[1], lz = box.length[2]
    cdef double ilx = box.inv_length[0], ily = box.inv_length[1], ilz = box.inv_length[2]
    cdef double xi = x[3 * i], yi = x[3 * i + 1], zi = x[3 * i + 2], d0, d1, d2, r2
    cdef Py_ssize_t k, cn = 0, cf = 0
    cdef int j
    for k in range(nrow):
        j = nb[k]
        d0 = wrap(xi - x[3 * j], lx, ilx)
        d1 = wrap(yi - x[3 * j + 1], ly, ily)
        d2 = wrap(zi - x[3 * j + 2], lz, ilz)
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        near.j[cn] = j
        near.dx[cn] = d0
        near.dy[cn] = d1
        near.dz[cn] = d2
        near.r2[cn] = r2
        cn += r2 < near2
        if far != NULL:
            far.j[cf] = j
            far.dx[cf] = d0
            far.dy[cf] = d1
            far.dz[cf] = d2
            far.r2[cf] = r2
            cf += r2 < far2
    near.count = cn
    if far != NULL:
        far.count = cf


cdef void kernel_columns(PairSet* s, const Kernel* kn, bint want_w, bint want_f,
                         bint want_lap) noexcept nogil:
    """Fill r and, as asked, W, F and lapW for the pairs of ``s`` (all inside the support)."""
    cdef Py_ssize_t k, count = s.count
    cdef double inv_h = kn.inv_h, w0 = kn.w0, f0 = kn.f0, dim1 = kn.dim1
    cdef double* r = s.r
    cdef double* r2 = s.r2
    cdef double* out
    for k in range(count):
        r[k] = sqrt(r2[k])
    if want_w:
        out = s.w
        for k in range(count):
            out[k] = lucy_w(w0, r[k] * inv_h)
    if want_f:
        out = s.f
        for k in range(count):
            out[k] = lucy_f(f0, r[k] * inv_h)
    if want_lap:
        out = s.lap
        for k in range(count):
            out[k] = lucy_lap(f0, r[k] * inv_h, dim1)


cdef void wendland_columns(PairSet* s, const Kernel* kn, bint want_w, bint want_f,
                           bint want_lap) noexcept nogil:
    """kernel_columns for the Wendland kernels."""
    cdef Py_ssize_t k, count = s.count
    cdef int kind = kn.kind
    cdef double inv_h = kn.inv_h, w0 = kn.w0, f0 = kn.f0, dim1 = kn.dim1
    cdef double* r = s.r
    cdef double* r2 = s.r2
    for k in range(count):
        r[k] = sqrt(r2[k])
    if want_w:
        for k in range(count):
            s.w[k] = w0 * wendland_w(kind, r[k] * inv_h)
    if want_f:
        for k in range(count):
            s.f[k] = f0 * wendland_f(kind, r[k] * inv_h)
    if want_lap:
        for k in range(count):
            s.lap[k] = f0 * wendland_lap(kind, r[k] * inv_h, dim1)


cdef inline void columns(PairSet* s, const Kernel* kn, bint want_w, bint want_f,
                         bint want_lap) noexcept nogil:
    """The kernel columns of ``s`` for its kernel (Lucy's loops or the Wendland ones)."""
    if kn.kind == LUCY:
        kernel_columns(s, kn, want_w, want_f, want_lap)
    else:
        wendland_columns(s, kn, want_w, want_f, want_lap)


cdef Py_ssize_t longest_row(const long long[::1] offsets) noexcept nogil:
    cdef Py_ssize_t i, longest = 0
    for i in range(offsets.shape[0] - 1):
        if offsets[i + 1] - offsets[i] > longest:
            longest = offsets[i + 1] - offsets[i]
    return longest


cdef struct Scratch:
    double* cols      # (nthreads, 2, NCOLS * width)
    int* js           # (nthreads, 2, width)
    Py_ssize_t width


cdef inline void thread_sets(const Scratch* s, int t, PairSet* near, PairSet* far) noexcept nogil:
    """Bind thread t's two pair sets (they must be locals of the thread's own frame)."""
    bind_set(near, s.cols + 2 * t * NCOLS * s.width, s.js + 2 * t * s.width, s.width)
    bind_set(far, s.cols + (2 * t + 1) * NCOLS * s.width, s.js + (2 * t + 1) * s.width, s.width)


def scratch_arrays(dict work, int nthreads, const long long[::1] offsets):
    """Storage for Scratch: per thread two sets as long as the longest row plus one.

    Work arrays (see :func:`work_array`) of ``work``.
    """
    cdef Py_ssize_t width = longest_row(offsets) + 1
    return (work_array(work, "scratch_cols", (nthreads, 2, NCOLS * width)),
            work_array(work, "scratch_js", (nthreads, 2, width), np.int32))


cdef Scratch make_scratch(double[:, :, ::1] cols, int[:, :, ::1] js) noexcept:
    cdef Scratch s
    s.cols = &cols[0, 0, 0]
    s.js = &js[0, 0, 0]
    s.width = js.shape[2]
    return s


# ---------------------------------------------------------------------------
# The pair store: the density pass keeps each row's compacted pairs inside the
# longest support in use (j, dx, dy, dz, r^2; at the row's list offset), and
# the rate pass at the same positions reads them instead of gathering the
# listed pairs again.  See vdwsph.backends.pair_store.

cdef struct PairStore:
    int* count        # (n,) pairs kept of each row; NULL: no store
    int* j            # (L,)
    double* dx        # the four columns of geometry (4, L)
    double* dy
    double* dz
    double* r2


cdef PairStore make_store(bint use, int[::1] count, int[::1] js,
                          double[:, ::1] geometry) noexcept:
    cdef PairStore st
    st.count = NULL
    if use and js.shape[0] > 0:
        st.count = &count[0]
        st.j = &js[0]
        st.dx = &geometry[0, 0]
        st.dy = &geometry[1, 0]
        st.dz = &geometry[2, 0]
        st.r2 = &geometry[3, 0]
    return st


cdef inline void bind_store(PairSet* s, const PairStore* st, Py_ssize_t lo) noexcept nogil:
    """Point the j, dx, dy, dz and r^2 columns of ``s`` at a row of the store."""
    s.j = st.j + lo
    s.dx = st.dx + lo
    s.dy = st.dy + lo
    s.dz = st.dz + lo
    s.r2 = st.r2 + lo


cdef inline void select_near(const PairSet* far, PairSet* near, double near2) noexcept nogil:
    """The pairs of ``far`` with r^2 < near2 into ``near``, in order (branch-free)."""
    cdef Py_ssize_t k, cn = 0
    for k in range(far.count):
        near.j[cn] = far.j[k]
        near.dx[cn] = far.dx[k]
        near.dy[cn] = far.dy[k]
        near.dz[cn] = far.dz[k]
        near.r2[cn] = far.r2[k]
        cn += far.r2[k] < near2
    near.count = cn


# ---------------------------------------------------------------------------
# Densities

cdef struct DensityPass:
    Box box
    const double* x
    const double* m
    const long long* offsets
    const int* nbrs
    Kernel ks              # short kernel (h)
    Kernel kl              # long kernel (H)
    int long_range         # rho_long wanted
    int square_gradient    # grad and lap of rho_long wanted
    Py_ssize_t ncomp       # accumulator components: rho [, rho_long] [, grad (3), lap]
    Py_ssize_t c_long, c_grad, c_lap
    PairStore store        # filled when store.count != NULL


cdef void densities_row(const DensityPass* p, Py_ssize_t i, double* acc,
                        const Scratch* scratch, int t) noexcept nogil:
    cdef PairSet near_set, far_set
    cdef PairSet* near = &near_set
    cdef PairSet* far = &far_set
    thread_sets(scratch, t, near, far)
    cdef Py_ssize_t k, lo = p.offsets[i], c_long = p.c_long, c_grad = p.c_grad, c_lap = p.c_lap
    cdef Py_ssize_t ncomp = p.ncomp
    cdef double mi = p.m[i], mj, sum_i = 0.0, lap_i = 0.0
    cdef double grad_i[3]
    cdef double* accj
    cdef bint long_range = p.long_range
    cdef bint any_long = p.long_range or p.square_gradient
    grad_i[0] = grad_i[1] = grad_i[2] = 0.0
    if p.store.count != NULL:
        # Gathered straight into the store: the row's listed pairs fit in its
        # slots there (from its list offset on), and the kept ones come first.
        bind_store(far if any_long else near, &p.store, lo)
    gather(&p.box, p.x, i, p.nbrs + lo, p.offsets[i + 1] - lo, near, p.ks.h2,
           far if any_long else NULL, p.kl.h2)
    if p.store.count != NULL:
        p.store.count[i] = <int>(far.count if any_long else near.count)

    columns(near, &p.ks, True, False, False)
    for k in range(near.count):
        kernel_sum_pair(mi, p.m[near.j[k]], near.w[k], &sum_i, acc + near.j[k] * ncomp)
    acc[i * ncomp] += sum_i

    if not any_long:
        return
    columns(far, &p.kl, p.long_range, p.square_gradient, p.square_gradient)
    sum_i = 0.0
    if not p.square_gradient:
        for k in range(far.count):
            kernel_sum_pair(mi, p.m[far.j[k]], far.w[k], &sum_i,
                            acc + far.j[k] * ncomp + c_long)
    else:
        # rho_long (if wanted), grad and lap in one loop: j's record is touched once.
        for k in range(far.count):
            mj = p.m[far.j[k]]
            accj = acc + far.j[k] * ncomp
            if long_range:
                kernel_sum_pair(mi, mj, far.w[k], &sum_i, accj + c_long)
            density_gradient_pair(mi, mj, far.f[k], far.dx[k], far.dy[k], far.dz[k], grad_i,
                                  accj + c_grad)
            kernel_sum_pair(mi, mj, far.lap[k], &lap_i, accj + c_lap)
    accj = acc + i * ncomp
    if long_range:
        accj[c_long] += sum_i
    if p.square_gradient:
        accj[c_grad] += grad_i[0]
        accj[c_grad + 1] += grad_i[1]
        accj[c_grad + 2] += grad_i[2]
        accj[c_lap] += lap_i


def densities(const double[:, ::1] x, const double[::1] m, const double[::1] box,
              const int[::1] periodic, const long long[::1] offsets, const int[::1] nbrs,
              double h, double H, int dim, bint long_range, bint square_gradient,
              double[::1] rho, double[::1] rho_long, double[:, ::1] grad_rho_long,
              double[::1] lap_rho_long, int nthreads, bint fill_store=False,
              int[::1] store_count=None, int[::1] store_j=None,
              double[:, ::1] store_geometry=None, int kernel=0, dict work=None):
    """Fill rho (n,) and, if asked, rho_long (n,), grad_rho_long (n, 3), lap_rho_long (n,).

    Arrays not asked for may be dummies of any length; they are not touched.
    With ``fill_store`` the pairs inside the longest support in use are kept
    in the store arrays (counts (n,), j (L,), geometry (4, L), L listed pairs).
    ``work`` keeps the work arrays between calls (see :func:`work_array`).
    Units: m mass, lengths in scaled length; densities mass/length^d.
    """
    cdef Py_ssize_t n = x.shape[0], i
    cdef DensityPass p
    if work is None:
        work = {}
    make_box(&p.box, box, periodic)
    p.x = &x[0, 0]
    p.m = &m[0]
    p.offsets = &offsets[0]
    p.nbrs = &nbrs[0] if nbrs.shape[0] > 0 else NULL
    p.ks = make_kernel(h, dim, kernel)
    p.kl = make_kernel(H, dim, kernel)
    p.long_range = long_range
    p.square_gradient = square_gradient
    p.store = make_store(fill_store, store_count, store_j, store_geometry)
    p.ncomp = 1
    p.c_long = p.c_grad = p.c_lap = 0
    if long_range:
        p.c_long = p.ncomp
        p.ncomp += 1
    if square_gradient:
        p.c_grad = p.ncomp
        p.c_lap = p.ncomp + 3
        p.ncomp += 4
    cdef double[:, :, ::1] acc = work_array(work, "acc", (nthreads, n, p.ncomp))
    cols, js = scratch_arrays(work, nthreads, offsets)
    cdef Scratch scratch = make_scratch(cols, js)
    cdef int t
    cdef double lap0 = p.kl.f0 * dim  # lapW(0, H)
    cdef int chunk = chunk_rows(n, nthreads)
    with nogil:
        zero_slices(acc, nthreads)
        for i in prange(n, schedule="static", chunksize=chunk, num_threads=nthreads):
            t = threadid()
            densities_row(&p, i, &acc[t, 0, 0], &scratch, t)
        add_slices(acc, nthreads)
        for i in prange(n, schedule="static", num_threads=nthreads):
            rho[i] = m[i] * p.ks.w0 + acc[0, i, 0]
            if long_range:
                rho_long[i] = m[i] * p.kl.w0 + acc[0, i, p.c_long]
            if square_gradient:
                grad_rho_long[i, 0] = acc[0, i, p.c_grad]
                grad_rho_long[i, 1] = acc[0, i, p.c_grad + 1]
                grad_rho_long[i, 2] = acc[0, i, p.c_grad + 2]
                lap_rho_long[i] = m[i] * lap0 + acc[0, i, p.c_lap]


# ---------------------------------------------------------------------------
# Particle shifting (vdwsph.shifting; the reference is
# vdwsph.backends.numpy_backend.shifts_of_pairs): three sweeps of the rows over
# the pairs with r < h,
#   1. rho_i = m_i W(0) + sum_j m_j W_ij, g_i = grad rho_i = sum_j m_j F dx;
#   2. sum_j V_j W_ij g_j (V = m / rho) and the raw shift
#      s_i = -A h^2 sum_j m_j (2 F / (rho_i + rho_j)) dx;
#   3. sum_j V_j W_ij s_j;
# each followed by a per-particle pass (self terms, the switch, dr).

cdef enum:
    SHIFT_SLOTS = 6


cdef struct ShiftPass:
    Box box
    const double* x
    const double* m
    const long long* offsets
    const int* nbrs
    Kernel ks
    const double* rho      # (n,)  after sweep 1
    const double* vol      # (n,)  m / rho
    const double* g        # (n, 3) grad rho, after sweep 1
    const double* s        # (n, 3) raw shift, after sweep 2
    double cs              # -A h^2
    int stage              # 1, 2 or 3


cdef void shifts_row(const ShiftPass* p, Py_ssize_t i, double* acc, const Scratch* scratch,
                     int t) noexcept nogil:
    cdef PairSet near_set, far_set
    cdef PairSet* near = &near_set
    thread_sets(scratch, t, near, &far_set)
    cdef Py_ssize_t k, j, c, lo = p.offsets[i]
    cdef double si[SHIFT_SLOTS]
    cdef double mi = p.m[i], mj, vw, coef, cs = p.cs
    cdef double* accj
    cdef const double* q
    cdef const double* qi
    for c in range(SHIFT_SLOTS):
        si[c] = 0.0
    gather(&p.box, p.x, i, p.nbrs + lo, p.offsets[i + 1] - lo, near, p.ks.h2, NULL, 0.0)
    columns(near, &p.ks, True, p.stage < 3, False)
    if p.stage == 1:
        for k in range(near.count):
            j = near.j[k]
            accj = acc + j * SHIFT_SLOTS
            mj = p.m[j]
            kernel_sum_pair(mi, mj, near.w[k], &si[0], accj)
            density_gradient_pair(mi, mj, near.f[k], near.dx[k], near.dy[k], near.dz[k],
                                  &si[1], accj + 1)
    elif p.stage == 2:
        qi = p.g + 3 * i
        for k in range(near.count):
            j = near.j[k]
            accj = acc + j * SHIFT_SLOTS
            q = p.g + 3 * j
            vw = p.vol[j] * near.w[k]
            si[0] += vw * q[0]
            si[1] += vw * q[1]
            si[2] += vw * q[2]
            vw = p.vol[i] * near.w[k]
            accj[0] += vw * qi[0]
            accj[1] += vw * qi[1]
            accj[2] += vw * qi[2]
            coef = cs * shift_factor(p.rho[i], p.rho[j], near.f[k])
            mj = p.m[j]
            si[3] += mj * (coef * near.dx[k])
            si[4] += mj * (coef * near.dy[k])
            si[5] += mj * (coef * near.dz[k])
            accj[3] -= mi * (coef * near.dx[k])
            accj[4] -= mi * (coef * near.dy[k])
            accj[5] -= mi * (coef * near.dz[k])
    else:
        qi = p.s + 3 * i
        for k in range(near.count):
            j = near.j[k]
            accj = acc + j * SHIFT_SLOTS
            q = p.s + 3 * j
            vw = p.vol[j] * near.w[k]
            si[0] += vw * q[0]
            si[1] += vw * q[1]
            si[2] += vw * q[2]
            vw = p.vol[i] * near.w[k]
            accj[0] += vw * qi[0]
            accj[1] += vw * qi[1]
            accj[2] += vw * qi[2]
    accj = acc + i * SHIFT_SLOTS
    for c in range(SHIFT_SLOTS):
        accj[c] += si[c]


def shifts(const double[:, ::1] x, const double[::1] m, const double[::1] box,
           const int[::1] periodic, const long long[::1] offsets, const int[::1] nbrs,
           double h, int dim, double strength, double on, double off, double min_density,
           double[:, ::1] dr, double[::1] switch, int nthreads, int kernel=0,
           dict work=None):
    """One particle-shifting application: dr (n, 3) and the switch (n,), filled.

    Positions (n, 3) as the other passes take them (a 2D system with zero z);
    the z column of dr is then zero.  ``work`` keeps the work arrays between
    calls (see :func:`work_array`).  Units: lengths in scaled length, m mass.
    """
    cdef Py_ssize_t n = x.shape[0], i
    cdef ShiftPass p
    if work is None:
        work = {}
    make_box(&p.box, box, periodic)
    p.x = &x[0, 0]
    p.m = &m[0]
    p.offsets = &offsets[0]
    p.nbrs = &nbrs[0] if nbrs.shape[0] > 0 else NULL
    p.ks = make_kernel(h, dim, kernel)
    p.cs = -strength * h * h
    cdef double[:, :, ::1] acc = work_array(work, "acc", (nthreads, n, SHIFT_SLOTS))
    cdef double[::1] rho = work_array(work, "shift_rho", (n,))
    cdef double[::1] vol = work_array(work, "shift_vol", (n,))
    cdef double[:, ::1] g = work_array(work, "shift_g", (n, 3))
    cdef double[:, ::1] s = work_array(work, "shift_s", (n, 3))
    p.rho = &rho[0]
    p.vol = &vol[0]
    p.g = &g[0, 0]
    p.s = &s[0, 0]
    cols, js = scratch_arrays(work, nthreads, offsets)
    cdef Scratch scratch = make_scratch(cols, js)
    cdef int t, stage
    cdef double w0 = p.ks.w0, sm0, sm1, sm2, rel, sw, span = off - on
    cdef int chunk = chunk_rows(n, nthreads)
    with nogil:
        for stage in range(1, 4):
            p.stage = stage
            zero_slices(acc, nthreads)
            for i in prange(n, schedule="static", chunksize=chunk, num_threads=nthreads):
                t = threadid()
                shifts_row(&p, i, &acc[t, 0, 0], &scratch, t)
            add_slices(acc, nthreads)
            if stage == 1:  # densities (with the self term) and their gradients
                for i in prange(n, schedule="static", num_threads=nthreads):
                    rho[i] = m[i] * w0 + acc[0, i, 0]
                    vol[i] = m[i] / rho[i]
                    g[i, 0] = acc[0, i, 1]
                    g[i, 1] = acc[0, i, 2]
                    g[i, 2] = acc[0, i, 3]
            elif stage == 2:  # the switch from the smoothed gradient; the raw shift
                for i in prange(n, schedule="static", num_threads=nthreads):
                    sm0 = g[i, 0] * (vol[i] * w0) + acc[0, i, 0]
                    sm1 = g[i, 1] * (vol[i] * w0) + acc[0, i, 1]
                    sm2 = g[i, 2] * (vol[i] * w0) + acc[0, i, 2]
                    rel = h * sqrt(sm0 * sm0 + sm1 * sm1 + sm2 * sm2) / rho[i]
                    sw = (off - rel) / span
                    if sw < 0.0 or rho[i] < min_density:
                        sw = 0.0
                    elif sw > 1.0:
                        sw = 1.0
                    switch[i] = sw
                    s[i, 0] = acc[0, i, 3]
                    s[i, 1] = acc[0, i, 4]
                    s[i, 2] = acc[0, i, 5]
            else:  # the raw shift less its smoothed part, switched
                for i in prange(n, schedule="static", num_threads=nthreads):
                    dr[i, 0] = (s[i, 0] * (1.0 - vol[i] * w0) - acc[0, i, 0]) * switch[i]
                    dr[i, 1] = (s[i, 1] * (1.0 - vol[i] * w0) - acc[0, i, 1]) * switch[i]
                    dr[i, 2] = (s[i, 2] * (1.0 - vol[i] * w0) - acc[0, i, 2]) * switch[i]


# ---------------------------------------------------------------------------
# Gradients

cdef struct GradientPass:
    Box box
    const double* x
    const double* v
    const double* m
    const double* T
    const double* m_over_rho
    const long long* offsets
    const int* nbrs
    Kernel ks
    int velocity
    int temperature
    Py_ssize_t ncomp       # [sum m_j g_a dv_b (9)] [, grad_T (3)]
    Py_ssize_t c_T


cdef void gradients_row(const GradientPass* p, Py_ssize_t i, double* acc,
                        const Scratch* scratch, int t) noexcept nogil:
    cdef PairSet near_set, far_set
    cdef PairSet* near = &near_set
    thread_sets(scratch, t, near, &far_set)
    cdef double g[3]
    cdef double sv[9]
    cdef double st[3]
    cdef double mi = p.m[i]
    cdef double* accj
    cdef double* acci
    cdef Py_ssize_t k, j, a, lo = p.offsets[i], ncomp = p.ncomp, c_T = p.c_T
    gather(&p.box, p.x, i, p.nbrs + lo, p.offsets[i + 1] - lo, near, p.ks.h2, NULL, 0.0)
    columns(near, &p.ks, False, True, False)
    for a in range(9):
        sv[a] = 0.0
    for a in range(3):
        st[a] = 0.0
    for k in range(near.count):
        j = near.j[k]
        kernel_gradient(near.f[k], near.dx[k], near.dy[k], near.dz[k], g)
        accj = acc + j * ncomp
        if p.velocity:
            velocity_gradient_pair(mi, p.m[j], g, p.v + 3 * i, p.v + 3 * j, sv, accj)
        if p.temperature:
            temperature_gradient_pair(p.T[j] - p.T[i], p.m_over_rho[i], p.m_over_rho[j], g, st,
                                      accj + c_T)
    acci = acc + i * ncomp
    if p.velocity:
        for a in range(9):
            acci[a] += sv[a]
    if p.temperature:
        for a in range(3):
            acci[c_T + a] += st[a]


def gradients(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
              const double[::1] rho, const double[::1] T, const double[::1] box,
              const int[::1] periodic, const long long[::1] offsets, const int[::1] nbrs,
              double h, int dim, bint velocity, bint temperature,
              double[:, :, ::1] grad_v, double[:, ::1] grad_T, int nthreads, int kernel=0,
              dict work=None):
    """Fill grad_v (n, 3, 3), grad_v[i, a, b] = d v_b / d x_a, and grad_T (n, 3) if asked.

    Arrays not needed (v and grad_v without velocity, T and grad_T without
    temperature) may be dummies; they are not touched.  ``work`` keeps the
    work arrays between calls (see :func:`work_array`).
    Units: velocity gradient 1/time, temperature gradient temperature/length.
    """
    cdef Py_ssize_t n = x.shape[0], i, a, b
    cdef GradientPass p
    if work is None:
        work = {}
    make_box(&p.box, box, periodic)
    p.x = &x[0, 0]
    p.v = &v[0, 0]
    p.m = &m[0]
    p.T = &T[0]
    p.offsets = &offsets[0]
    p.nbrs = &nbrs[0] if nbrs.shape[0] > 0 else NULL
    p.ks = make_kernel(h, dim, kernel)
    p.velocity = velocity
    p.temperature = temperature
    p.ncomp = 9 if velocity else 0
    p.c_T = p.ncomp
    if temperature:
        p.ncomp += 3
    m_over_rho_arr = work_array(work, "m_over_rho", (n if temperature else 1,))
    cdef double[::1] m_over_rho = m_over_rho_arr
    p.m_over_rho = &m_over_rho[0]
    cdef double[:, :, ::1] acc = work_array(work, "acc", (nthreads, n, p.ncomp))
    cols, js = scratch_arrays(work, nthreads, offsets)
    cdef Scratch scratch = make_scratch(cols, js)
    cdef int t
    cdef int chunk = chunk_rows(n, nthreads)
    with nogil:
        if temperature:
            for i in range(n):
                m_over_rho[i] = m[i] / rho[i]
        zero_slices(acc, nthreads)
        for i in prange(n, schedule="static", chunksize=chunk, num_threads=nthreads):
            t = threadid()
            gradients_row(&p, i, &acc[t, 0, 0], &scratch, t)
        add_slices(acc, nthreads)
        for i in prange(n, schedule="static", num_threads=nthreads):
            if velocity:
                for a in range(3):
                    for b in range(3):
                        grad_v[i, a, b] = acc[0, i, 3 * a + b] / rho[i]
            if temperature:
                for a in range(3):
                    grad_T[i, a] = acc[0, i, p.c_T + a]


# ---------------------------------------------------------------------------
# Rates

cdef struct RatesPass:
    Box box
    const double* x
    const double* v
    const double* m
    const double* rho
    const double* c          # sound speed (read only with av_alpha > 0)
    const long long* offsets
    const int* nbrs
    const double* a_short    # p/rho^2 (n,)
    const double* b_short    # tau/rho^2 (n, 9)
    const double* j_heat     # J_q/rho^2 (n, 3)
    const double* a_long     # p_long/rho_long^2 (n,)
    const double* b_long     # w/rho_long (n, 3): tau_long/rho_long^2 = b b^T
    Kernel ks
    Kernel kl
    Coefficients coef        # the coefficient block (_pair_physics.pxd)
    int tau_short
    int tau_long
    int heat
    int viscosity
    int long_range
    PairStore store          # read instead of gathering when store.count != NULL


cdef void rates_row(const RatesPass* p, Py_ssize_t i, double* acc,
                    const Scratch* scratch, int t) noexcept nogil:
    cdef PairSet near_set, far_set
    cdef PairSet* near = &near_set
    cdef PairSet* far = &far_set
    thread_sets(scratch, t, near, far)
    cdef double vij[3]
    cdef double g[3]
    cdef double f[3]
    cdef double bg[3]  # the short tensor part's (B_i + B_j).g (see _pair_physics.pxd)
    cdef double fi[3]
    cdef double mi = p.m[i], mj, e, s, vdx, du_i = 0.0
    cdef double h = p.ks.h, eps2 = 0.01 * p.ks.h2
    cdef Coefficients coef = p.coef
    cdef double* accj
    cdef Py_ssize_t k, j, a, lo = p.offsets[i]
    # Particle i's values and the flags, held in locals: the scatter stores
    # through accj could alias p's arrays, so the compiler would reload them.
    cdef const double* v = p.v
    cdef const double* m = p.m
    cdef const double* rho = p.rho
    cdef const double* c = p.c
    cdef const double* a_short = p.a_short
    cdef double vi0 = v[3 * i], vi1 = v[3 * i + 1], vi2 = v[3 * i + 2]
    cdef double a_i = a_short[i], rho_i = rho[i]
    cdef double c_i = c[i] if coef.av_alpha > 0.0 else 0.0
    cdef bint viscosity = p.viscosity, tau_short = p.tau_short, heat = p.heat
    cdef double b_short_i[9]
    cdef double j_heat_i[3]
    if tau_short:
        for a in range(9):
            b_short_i[a] = p.b_short[9 * i + a]
    if heat:
        for a in range(3):
            j_heat_i[a] = p.j_heat[3 * i + a]
    if p.store.count != NULL:  # the density pass kept this row's pairs
        if p.long_range:
            bind_store(far, &p.store, lo)
            far.count = p.store.count[i]
            select_near(far, near, p.ks.h2)
        else:
            bind_store(near, &p.store, lo)
            near.count = p.store.count[i]
    else:
        gather(&p.box, p.x, i, p.nbrs + lo, p.offsets[i + 1] - lo, near, p.ks.h2,
               far if p.long_range else NULL, p.kl.h2)
    for a in range(3):
        fi[a] = 0.0

    # Short scale: pressure, tensor part, heat flux and viscosity, kernel h.
    # First the scalar factor A of each pair (short_factor: p/rho^2 of both
    # and Monaghan's Pi) and v_ij.dx, into free columns (w, lap): a loop
    # without stores to the accumulators, whose pairs the CPU overlaps; then
    # the forces.  The pair formulas are those of _pair_physics.pxd.
    columns(near, &p.ks, False, True, False)
    cdef double* col_a = near.w
    cdef double* col_vdx = near.lap
    for k in range(near.count):
        j = near.j[k]
        vdx = approach(vi0, vi1, vi2, v + 3 * j, near.dx[k], near.dy[k], near.dz[k])
        col_vdx[k] = vdx
        col_a[k] = short_factor(coef, viscosity, a_i + a_short[j], vdx, near.r2[k], h, eps2,
                                c_i, c, j, rho_i, rho[j])
    for k in range(near.count):
        j = near.j[k]
        kernel_gradient(near.f[k], near.dx[k], near.dy[k], near.dz[k], g)
        e = short_pressure(col_a[k], near.f[k], col_vdx[k], g, f)
        if tau_short:
            vij[0] = vi0 - v[3 * j]
            vij[1] = vi1 - v[3 * j + 1]
            vij[2] = vi2 - v[3 * j + 2]
            e += short_tensor(b_short_i, p.b_short + 9 * j, g, vij, f, bg)
        s = heat_conduction(j_heat_i, p.j_heat + 3 * j, g) if heat else 0.0
        mj = m[j]
        accj = acc + 4 * j
        for a in range(3):
            fi[a] -= mj * f[a]
            accj[a] += mi * f[a]
        du_i += mj * (e - s)
        accj[3] += mi * (e + s)

    # Long scale: pressure and the rank-one tensor part, kernel H.
    cdef double a_long_i
    cdef double b_long_i[3]  # particle i's tensor factor, in locals (see above)
    cdef bint tau_long = p.tau_long
    if p.long_range:
        a_long_i = p.a_long[i]
        if tau_long:
            for a in range(3):
                b_long_i[a] = p.b_long[3 * i + a]
        columns(far, &p.kl, False, True, False)
        for k in range(far.count):
            j = far.j[k]
            vij[0] = vi0 - v[3 * j]
            vij[1] = vi1 - v[3 * j + 1]
            vij[2] = vi2 - v[3 * j + 2]
            kernel_gradient(far.f[k], far.dx[k], far.dy[k], far.dz[k], g)
            e = long_pressure(a_long_i + p.a_long[j], g, vij, f)
            if tau_long:
                e += long_tensor(b_long_i, p.b_long + 3 * j, g, vij, f)
            mj = m[j]
            accj = acc + 4 * j
            for a in range(3):
                fi[a] -= mj * f[a]
                accj[a] += mi * f[a]
            du_i += mj * e
            accj[3] += mi * e

    accj = acc + 4 * i
    for a in range(3):
        accj[a] += fi[a]
    accj[3] += du_i


def rates(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
          const double[::1] rho, const double[::1] rho_long,
          const double[::1] p_short, const double[:, :, ::1] tau_short,
          const double[::1] p_long, const double[:, ::1] tau_long_root,
          const double[:, ::1] heat_flux, const double[::1] sound_speed,
          const double[::1] box, const int[::1] periodic,
          const long long[::1] offsets, const int[::1] nbrs,
          double h, double H, int dim, const double[::1] coefficients,
          bint long_range, bint use_tau_short, bint use_tau_long, bint use_heat,
          double[:, ::1] acc_out, double[::1] dudt, int nthreads, bint read_store=False,
          int[::1] store_count=None, int[::1] store_j=None,
          double[:, ::1] store_geometry=None, int kernel=0, dict work=None):
    """Fill acc_out (n, 3) (acceleration) and dudt (n,) (specific energy rate).

    ``tau_long_root`` (n, 3) holds w with tau_long = w w^T.  Optional inputs
    that are switched off (rho_long, p_long, tau_long_root without
    long_range; tau_short, tau_long_root, heat_flux without their flags;
    sound_speed with av_alpha = 0) may be dummies; they are not touched.
    ``coefficients`` is the coefficient block (vdwsph.terms.pair_coefficients,
    PAIR_SLOTS long); Monaghan's viscosity is on when av_alpha or av_beta is
    positive.  With ``read_store``
    the pairs come from a store that ``densities`` filled at the same
    positions, with the same list and the same kernels.  ``work`` keeps the
    work arrays between calls (see :func:`work_array`).
    """
    cdef Py_ssize_t n = x.shape[0], i, a
    cdef RatesPass p
    if work is None:
        work = {}
    make_box(&p.box, box, periodic)
    p.x = &x[0, 0]
    p.v = &v[0, 0]
    p.m = &m[0]
    p.rho = &rho[0]
    p.c = &sound_speed[0]
    p.offsets = &offsets[0]
    p.nbrs = &nbrs[0] if nbrs.shape[0] > 0 else NULL
    p.ks = make_kernel(h, dim, kernel)
    p.kl = make_kernel(H, dim, kernel)
    p.long_range = long_range
    p.tau_short = use_tau_short
    p.tau_long = use_tau_long and long_range
    p.heat = use_heat
    if coefficients.shape[0] != PAIR_SLOTS or sizeof(Coefficients) != PAIR_SLOTS * sizeof(double):
        raise ValueError(f"the coefficient block has {coefficients.shape[0]} slots, the "
                         f"compiled pair terms read {PAIR_SLOTS}")
    memcpy(&p.coef, &coefficients[0], PAIR_SLOTS * sizeof(double))
    p.viscosity = monaghan_on(p.coef)
    p.store = make_store(read_store, store_count, store_j, store_geometry)

    # Per-particle factors of the pair terms, formed once.
    a_short_arr = work_array(work, "a_short", (n,))
    a_long_arr = work_array(work, "a_long", (n if long_range else 1,))
    b_short_arr = work_array(work, "b_short", (n if p.tau_short else 1, 9))
    b_long_arr = work_array(work, "b_long", (n if p.tau_long else 1, 3))
    j_heat_arr = work_array(work, "j_heat", (n if use_heat else 1, 3))
    cdef double[::1] a_short = a_short_arr, a_long = a_long_arr
    cdef double[:, ::1] b_short = b_short_arr, b_long = b_long_arr, j_heat = j_heat_arr
    cdef double ir2, il2, il
    with nogil:
        for i in prange(n, schedule="static", num_threads=threads_for(n, nthreads)):
            ir2 = 1.0 / (rho[i] * rho[i])
            a_short[i] = p_short[i] * ir2
            if p.tau_short:
                for a in range(9):
                    b_short[i, a] = tau_short[i, a // 3, a % 3] * ir2
            if use_heat:
                for a in range(3):
                    j_heat[i, a] = heat_flux[i, a] * ir2
            if long_range:
                il2 = 1.0 / (rho_long[i] * rho_long[i])
                a_long[i] = p_long[i] * il2
                if p.tau_long:
                    il = 1.0 / rho_long[i]
                    for a in range(3):
                        b_long[i, a] = tau_long_root[i, a] * il
    p.a_short = &a_short[0]
    p.a_long = &a_long[0]
    p.b_short = &b_short[0, 0]
    p.b_long = &b_long[0, 0]
    p.j_heat = &j_heat[0, 0]

    cdef double[:, :, ::1] acc = work_array(work, "acc", (nthreads, n, 4))
    cols, js = scratch_arrays(work, nthreads, offsets)
    cdef Scratch scratch = make_scratch(cols, js)
    cdef int t
    cdef int chunk = chunk_rows(n, nthreads)
    with nogil:
        zero_slices(acc, nthreads)
        for i in prange(n, schedule="static", chunksize=chunk, num_threads=nthreads):
            t = threadid()
            rates_row(&p, i, &acc[t, 0, 0], &scratch, t)
        add_slices(acc, nthreads)
        for i in prange(n, schedule="static", num_threads=nthreads):
            for a in range(3):
                acc_out[i, a] = acc[0, i, a]
            dudt[i] = acc[0, i, 3]


# ---------------------------------------------------------------------------
# Close pairs

cdef Py_ssize_t close_block(const double* x, const double* v, const Box* box,
                            const long long* offsets, const int* nbrs, Py_ssize_t first,
                            Py_ssize_t last, double d2, int* out_i, int* out_j,
                            Py_ssize_t capacity) noexcept nogil:
    """Close approaching pairs of rows first <= i < last, in list order; returns their number.

    Up to ``capacity`` of them are written to out_i, out_j.
    """
    cdef Py_ssize_t count = 0, i, j, k
    cdef double dx[3]
    cdef double vdx
    for i in range(first, last):
        for k in range(offsets[i], offsets[i + 1]):
            j = nbrs[k]
            if separation(x + 3 * i, x + 3 * j, box, dx) >= d2:
                continue
            vdx = ((v[3 * i] - v[3 * j]) * dx[0] + (v[3 * i + 1] - v[3 * j + 1]) * dx[1]
                   + (v[3 * i + 2] - v[3 * j + 2]) * dx[2])
            if vdx < 0.0:
                if count < capacity:
                    out_i[count] = <int>i
                    out_j[count] = <int>j
                count += 1
    return count


def close_pairs(const double[:, ::1] x, const double[:, ::1] v, const double[::1] box,
                const int[::1] periodic, const long long[::1] offsets, const int[::1] nbrs,
                double distance, int[:, ::1] out_i, int[:, ::1] out_j, long long[::1] counts):
    """Listed pairs closer than ``distance`` that approach (v_ij . dx < 0).

    The rows are cut into len(counts) consecutive blocks of about equal
    numbers of listed pairs, one per thread.  Block t's pairs, in list order,
    go to out_i[t], out_j[t] (as many as fit) and their number to counts[t];
    the blocks in turn are the pairs in list order.  The caller enlarges the
    buffers and repeats if a count exceeds their length.
    """
    cdef Py_ssize_t n = x.shape[0], nblocks = counts.shape[0], t
    cdef Py_ssize_t capacity = out_i.shape[1], total = offsets[n]
    cdef Box b
    make_box(&b, box, periodic)
    bounds_arr = np.searchsorted(np.asarray(offsets), np.arange(nblocks + 1) * total // nblocks)
    bounds_arr[0] = 0
    bounds_arr[nblocks] = n
    cdef const long long[::1] bounds = bounds_arr.astype(np.int64)
    cdef const int* pairs = &nbrs[0] if total > 0 else NULL
    with nogil:
        for t in prange(nblocks, schedule="static", chunksize=1, num_threads=nblocks):
            counts[t] = close_block(&x[0, 0], &v[0, 0], &b, &offsets[0], pairs, bounds[t],
                                    bounds[t + 1], distance * distance, &out_i[t, 0],
                                    &out_j[t, 0], capacity)
