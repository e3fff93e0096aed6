"""The compiled per-particle passes (Cython), shared by the Fortran and Cython backends.

The per-particle work of a step (EOS, pressure parts, kicks and drift,
boundaries, hard collisions) is Cython whatever backend runs the pair
loops; a backend class takes these methods by inheriting
:class:`CompiledParticlePasses`, which runs them on the instance's own
thread count.  The NumPy reference of each is in
:class:`vdwsph.backends.numpy_backend.NumpyBackend`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vdwsph import _advance, _collide, _neighbours, eos

__all__ = ["CompiledParticlePasses"]

Array = NDArray[np.float64]


def _u8(periodic: NDArray[np.bool_]) -> NDArray[np.uint8]:
    return np.ascontiguousarray(periodic, dtype=bool).view(np.uint8)


class CompiledParticlePasses:
    """Per-particle passes of :class:`vdwsph.backends.base.Backend` in Cython.

    Mixed into a backend class before :class:`~vdwsph.backends.base.Backend`;
    reads ``self.threads``.
    """

    threads: int

    def max_displacement2(self, x: Array, x_ref: Array, box: Array) -> float:
        return float(_neighbours.max_displacement2(
            np.ascontiguousarray(x, dtype=np.float64), x_ref,
            np.ascontiguousarray(box, dtype=np.float64), self.threads))

    def eos(self, rho: Array, rho_long: Array, u: Array, a: float, b: float, k_b: float,
            c_v: float) -> eos.EOSState:
        return eos.update(rho, rho_long, u, a, b, k_b, c_v, threads=self.threads)

    def pressure_parts(self, p_rep: Array, p_coh: Array | None, rho_long: Array,
                       grad_v: Array | None, grad_long: Array | None,
                       lap_long: Array | None, eta: float, eta_v: float, M: float,
                       long_range: bool
                       ) -> tuple[Array, Array | None, Array | None, Array | None]:
        return eos.pressure_parts(p_rep, p_coh, rho_long, grad_v, grad_long, lap_long,
                                  eta, eta_v, M, long_range)

    def boundaries(self, x: Array, v: Array, box: Array, periodic: NDArray[np.bool_]) -> int:
        return _advance.boundaries(x, v, box, _u8(periodic), self.threads)

    def first_nonfinite(self, acc: Array, dudt: Array) -> int:
        return _advance.first_nonfinite(np.ascontiguousarray(acc, dtype=np.float64),
                                        np.ascontiguousarray(dudt, dtype=np.float64),
                                        self.threads)

    def drift_step(self, x: Array, v: Array, u: Array, acc: Array, dudt: Array, dt: float,
                   box: Array, periodic: NDArray[np.bool_], x_new: Array, v_new: Array,
                   u_new: Array, v_pred: Array, u_pred: Array) -> int:
        return _advance.drift_step(x, v, u, acc, dudt, dt, box, _u8(periodic), x_new, v_new,
                                   u_new, v_pred, u_pred, self.threads)

    def kick(self, v: Array, u: Array, acc: Array, dudt: Array, dt: float,
             v_out: Array, u_out: Array) -> None:
        _advance.kick(v, u, acc, dudt, dt, v_out, u_out, self.threads)

    def end_step(self, x_new: Array, v_new: Array, u_new: Array, acc: Array, dudt: Array,
                 half: float, x: Array, v: Array, u: Array) -> None:
        _advance.end_step(x_new, v_new, u_new, acc, dudt, half, x, v, u, self.threads)

    def bounce(self, x: Array, v: Array, m: Array, box: Array, periodic: NDArray[np.bool_],
               i: NDArray[np.int32], j: NDArray[np.int32]
               ) -> tuple[NDArray[np.int32], Array, Array]:
        applied = np.empty(len(i), np.int32)
        d = np.empty((len(i), x.shape[1]))
        dp = np.empty_like(d)
        count = _collide.bounce(x, v, m, box, np.asarray(periodic).astype(np.int32), i, j,
                                applied, d, dp)
        return applied[:count], d[:count], dp[:count]
