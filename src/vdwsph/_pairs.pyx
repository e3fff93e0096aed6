# cython: language_level=3
"""Cython pair loops: Lucy kernel, neighbour search and the SPH pair passes.

The formulas are those of docs/engine.md and vdwsph.kernels; the NumPy
backend is the reference these are tested against.
"""

from libc.math cimport M_PI

import numpy as np

cimport numpy as cnp

cnp.import_array()


cdef inline double lucy_norm(double h, int dim) noexcept nogil:
    if dim == 1:
        return 5.0 / (4.0 * h)
    if dim == 2:
        return 5.0 / (M_PI * h * h)
    return 105.0 / (16.0 * M_PI * h * h * h)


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
                w[k] = c * (1.0 + 3.0 * q) * omq * omq * omq
                dw[k] = -12.0 * c * q * omq * omq / h
            else:
                w[k] = 0.0
                dw[k] = 0.0
    return w_arr, dw_arr
