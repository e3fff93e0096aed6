# cython: language_level=3
# Box geometry shared by the Cython neighbour search and pair passes.
#
# Every compiled loop works on three components: a 2D system is passed in with
# z = 0 on a wall axis, so every z term is an exact zero and the x and y sums
# are those of a 2D computation bit for bit.

cdef struct Box:
    double length[3]
    double inv_length[3]    # 1/L on periodic axes, 0 on walls (no image shift)
    int periodic[3]


cdef inline void make_box(Box* box, const double[::1] length,
                          const int[::1] periodic) noexcept nogil:
    """Fill ``box`` from lengths (3,) and periodic flags (3,)."""
    cdef int a
    for a in range(3):
        box.length[a] = length[a]
        box.inv_length[a] = 1.0 / length[a] if periodic[a] else 0.0
        box.periodic[a] = periodic[a]


cdef inline double nearest_integer(double y) noexcept nogil:
    # Round to nearest, ties to even, as np.rint, for |y| < 2^51: adding and
    # subtracting 1.5 * 2^52 leaves no fraction bits.  Branch-free and inline
    # on any x86-64 (rint() is a library call there without SSE4.1, and a
    # sign test mispredicts on every other pair).
    return (y + 6755399441055744.0) - 6755399441055744.0


cdef inline double wrap(double d, double length, double inv_length) noexcept nogil:
    """Minimum image of a coordinate difference d (unchanged when inv_length is 0: a wall)."""
    return d - length * nearest_integer(d * inv_length)


cdef inline double separation(const double* xi, const double* xj, const Box* box,
                              double* dx) noexcept nogil:
    """dx = x_i - x_j, minimum image on periodic axes; returns |dx|^2."""
    cdef int a
    cdef double d, r2 = 0.0
    for a in range(3):
        d = wrap(xi[a] - xj[a], box.length[a], box.inv_length[a])
        dx[a] = d
        r2 += d * d
    return r2
