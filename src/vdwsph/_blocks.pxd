# cython: language_level=3
# Splitting the per-particle loops of a step into one block per thread.
#
# The loops over particles (kicks, boundaries, the EOS, the rebuild test) are
# a few nanoseconds per particle: below a few thousand particles a second
# thread costs more to wake than it saves.  Loops that find something (the
# first bad particle, the largest displacement) run each block serially in
# index order and combine the blocks in block order, so the answer does not
# depend on the thread count.

cdef enum:
    PARALLEL_MIN = 2048  # particles below which the loops stay on one thread


cdef inline int threads_for(Py_ssize_t n, int nthreads) noexcept nogil:
    """Threads for a loop over n particles: 1 below PARALLEL_MIN, else nthreads (>= 1)."""
    if nthreads < 1 or n < PARALLEL_MIN:
        return 1
    return nthreads


cdef inline Py_ssize_t block_start(Py_ssize_t n, int nblocks, Py_ssize_t b) noexcept nogil:
    """First particle of block b of nblocks nearly equal blocks of 0..n-1 (n for b = nblocks)."""
    return (n * b) // nblocks


cdef inline Py_ssize_t first_found(const Py_ssize_t[::1] found) noexcept nogil:
    """The first non-negative entry of the per-block results (blocks in index order), or -1."""
    cdef Py_ssize_t b
    for b in range(found.shape[0]):
        if found[b] >= 0:
            return found[b]
    return -1
