"""The variable-h passes behind one interface: NumPy reference or Cython loops.

A pass set works on a :class:`Geometry` (positions, box and the CSR half list
of the per-particle neighbour list) and offers ``sums`` (the smoothing-length
solve's kernel sums), ``long_derivatives``, ``gradients`` and ``rates`` with
the arguments of :mod:`vdwsph.adaptive`.  ``NumpyPasses`` is the reference;
``CythonPasses`` runs the loops of ``vdwsph._adaptive`` and agrees with it to
round-off (tests/test_adaptive_backends.py), and ``FortranPasses`` those of
``fortran/adaptive.f90`` (module ``adaptive`` of ``vdwsph._fortran``); the
Fortran arrays are views of the C-ordered ones (x (N, d) is x(d, N)).
A backend gives its own set (:func:`passes_for`, ``backend.variable_h_passes()``);
the compiled modules are imported only when a compiled set runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vdwsph import adaptive

__all__ = ["Geometry", "NumpyPasses", "CythonPasses", "FortranPasses", "PASSES", "passes_for"]

Array = NDArray[np.float64]


@dataclass
class Geometry:
    """Positions (N, d), box (d,), periodic flags (d,) and a CSR half list."""

    x: Array
    box: Array
    periodic: NDArray[np.bool_]
    offsets: NDArray[np.int64]
    nbrs: NDArray[np.int32]
    _pairs: object = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.x = np.ascontiguousarray(self.x, dtype=np.float64)
        self.box = np.ascontiguousarray(self.box, dtype=np.float64)
        self.periodic = np.ascontiguousarray(self.periodic, dtype=bool)
        self.per32 = self.periodic.astype(np.int32)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]

    @property
    def pairs(self) -> adaptive._Pairs:
        """The listed pairs with separations (NumPy passes), computed once."""
        if self._pairs is None:
            self._pairs = adaptive.listed_pairs(self.x, self.box, self.periodic, self.offsets,
                                                self.nbrs)
        return self._pairs


class NumpyPasses:
    """The NumPy reference passes (:mod:`vdwsph.adaptive`)."""

    name = "numpy"

    @staticmethod
    def sums(g: Geometry, m: Array, h: Array, derivative: bool = True, kernel: int = 0
             ) -> tuple[Array, Array | None]:
        return adaptive._sums(g.pairs, m, h, g.dim, derivative, kernel)

    @staticmethod
    def long_derivatives(g: Geometry, m: Array, H: Array, kernel: int = 0
                         ) -> tuple[Array, Array]:
        return adaptive.long_derivatives(adaptive.pairs_within(g.pairs, H), m, H, g.dim, kernel)

    @staticmethod
    def gradients(g: Geometry, v: Array | None, m: Array, rho: Array, omega: Array,
                  T: Array | None, h: Array, velocity: bool, temperature: bool,
                  kernel: int = 0) -> tuple[Array | None, Array | None]:
        return adaptive.gradients(adaptive.pairs_within(g.pairs, h), v, m, rho, omega, T, h,
                                  g.dim, velocity, temperature, kernel)

    @staticmethod
    def rates(g: Geometry, v: Array, m: Array, rho: Array, omega: Array, h: Array,
              p_short: Array, tau_short: Array | None, rho_long: Array | None = None,
              omega_long: Array | None = None, H: Array | None = None,
              p_long: Array | None = None, tau_long_root: Array | None = None,
              heat_flux: Array | None = None, sound_speed: Array | None = None,
              av_alpha: float = 0.0, av_beta: float = 0.0, kernel: int = 0
              ) -> tuple[Array, Array]:
        return adaptive.rates(g.pairs, v, m, g.dim, rho, omega, h, p_short, tau_short,
                              rho_long, omega_long, H, p_long, tau_long_root, heat_flux,
                              sound_speed, av_alpha, av_beta, kernel)


def _f64(a: Array | None, shape: tuple[int, ...]) -> Array:
    if a is None:
        return np.zeros(shape)
    return np.ascontiguousarray(a, dtype=np.float64)


def _rate_factors(width: int, omega: Array, rho: Array, p_short: Array,
                  tau_short: Array | None, heat_flux: Array | None, p_long: Array | None,
                  omega_long: Array | None, rho_long: Array | None,
                  tau_long_root: Array | None) -> tuple[Array, Array, Array, Array, Array]:
    """The per-particle factors the compiled rate loops take, C-ordered.

    ``A_s = p_short / (Omega rho^2)``, ``B_s = tau_short / (Omega rho^2)``,
    ``jq = J_q / (Omega rho^2)``, ``A_l = p_long / (Omega_L rho_L^2)`` and
    ``b_l = w / rho_L``; a part that is off is a zero stand-in of one particle
    and ``width`` components (the loops are told not to read it).
    """
    scale = 1.0 / (omega * rho**2)
    A_s = np.ascontiguousarray(p_short * scale)
    B_s = (np.ascontiguousarray(tau_short * scale[:, None, None])
           if tau_short is not None else np.zeros((1, width, width)))
    jq = (np.ascontiguousarray(heat_flux * scale[:, None]) if heat_flux is not None
          else np.zeros((1, width)))
    if p_long is None:
        return A_s, B_s, jq, np.zeros(1), np.zeros((1, width))
    A_l = np.ascontiguousarray(p_long / (omega_long * rho_long**2))
    b_l = (np.ascontiguousarray(tau_long_root / rho_long[:, None])
           if tau_long_root is not None else np.zeros((1, width)))
    return A_s, B_s, jq, A_l, b_l


def _cy():
    from vdwsph import _adaptive

    return _adaptive


class CythonPasses:
    """The same passes in Cython loops (one thread)."""

    name = "cython"

    @staticmethod
    def sums(g: Geometry, m: Array, h: Array, derivative: bool = True, kernel: int = 0
             ) -> tuple[Array, Array | None]:
        rho, drho = np.empty(g.n), np.empty(g.n)
        _cy().sums(g.x, _f64(m, ()), g.box, g.per32, g.offsets, g.nbrs, _f64(h, ()),
                       g.dim, rho, drho, derivative, int(kernel))
        return rho, (drho if derivative else None)

    @staticmethod
    def long_derivatives(g: Geometry, m: Array, H: Array, kernel: int = 0
                         ) -> tuple[Array, Array]:
        grad, lap = np.empty((g.n, g.dim)), np.empty(g.n)
        _cy().long_derivatives(g.x, _f64(m, ()), g.box, g.per32, g.offsets, g.nbrs,
                                   _f64(H, ()), g.dim, grad, lap, int(kernel))
        return grad, lap

    @staticmethod
    def gradients(g: Geometry, v: Array | None, m: Array, rho: Array, omega: Array,
                  T: Array | None, h: Array, velocity: bool, temperature: bool,
                  kernel: int = 0) -> tuple[Array | None, Array | None]:
        if not (velocity or temperature):
            return None, None
        n, d = g.n, g.dim
        grad_v = np.empty((n, d, d)) if velocity else np.zeros((1, 1, 1))
        grad_T = np.empty((n, d)) if temperature else np.zeros((1, 1))
        _cy().gradients(g.x, _f64(v, (1, 1)) if velocity else np.zeros((1, 1)),
                            _f64(m, ()), _f64(rho, ()), _f64(omega, ()),
                            _f64(T, (1,)) if temperature else np.zeros(1), g.box, g.per32,
                            g.offsets, g.nbrs, _f64(h, ()), d, velocity, temperature,
                            grad_v, grad_T, int(kernel))
        return (grad_v if velocity else None), (grad_T if temperature else None)

    @staticmethod
    def rates(g: Geometry, v: Array, m: Array, rho: Array, omega: Array, h: Array,
              p_short: Array, tau_short: Array | None, rho_long: Array | None = None,
              omega_long: Array | None = None, H: Array | None = None,
              p_long: Array | None = None, tau_long_root: Array | None = None,
              heat_flux: Array | None = None, sound_speed: Array | None = None,
              av_alpha: float = 0.0, av_beta: float = 0.0, kernel: int = 0
              ) -> tuple[Array, Array]:
        n, d = g.n, g.dim
        A_s, B_s, jq, A_l, b_l = _rate_factors(1, omega, rho, p_short, tau_short, heat_flux,
                                               p_long, omega_long, rho_long, tau_long_root)
        long = p_long is not None
        acc, dudt = np.empty((n, d)), np.empty(n)
        _cy().rates(
            g.x, _f64(v, ()), _f64(m, ()), g.box, g.per32, g.offsets, g.nbrs, d,
            _f64(rho, ()), _f64(omega, ()), _f64(h, ()), A_s, B_s, tau_short is not None,
            jq, heat_flux is not None, _f64(sound_speed, (1,)), float(av_alpha),
            float(av_beta), long, _f64(omega_long, (1,)), _f64(H, (1,)), A_l, b_l,
            long and tau_long_root is not None, acc, dudt, int(kernel))
        return acc, dudt


class FortranPasses:
    """The same passes in Fortran loops (one thread)."""

    name = "fortran"

    @staticmethod
    def _f():
        from vdwsph import _fortran
        return _fortran.adaptive

    @staticmethod
    def sums(g: Geometry, m: Array, h: Array, derivative: bool = True, kernel: int = 0
             ) -> tuple[Array, Array | None]:
        rho, drho = np.empty(g.n), np.empty(g.n)
        FortranPasses._f().adaptive_sums(g.x.T, _f64(m, ()), g.box, g.per32, g.offsets,
                                         g.nbrs, _f64(h, ()), int(derivative), int(kernel),
                                         rho, drho)
        return rho, (drho if derivative else None)

    @staticmethod
    def long_derivatives(g: Geometry, m: Array, H: Array, kernel: int = 0
                         ) -> tuple[Array, Array]:
        grad, lap = np.empty((g.n, g.dim)), np.empty(g.n)
        FortranPasses._f().adaptive_long_derivatives(g.x.T, _f64(m, ()), g.box, g.per32,
                                                     g.offsets, g.nbrs, _f64(H, ()),
                                                     int(kernel), grad.T, lap)
        return grad, lap

    @staticmethod
    def gradients(g: Geometry, v: Array | None, m: Array, rho: Array, omega: Array,
                  T: Array | None, h: Array, velocity: bool, temperature: bool,
                  kernel: int = 0) -> tuple[Array | None, Array | None]:
        if not (velocity or temperature):
            return None, None
        n, d = g.n, g.dim
        grad_v = np.empty((n, d, d)) if velocity else np.zeros((1, d, d))
        grad_T = np.empty((n, d)) if temperature else np.zeros((1, d))
        vel = _f64(v, ()) if velocity else np.zeros((n, d))
        FortranPasses._f().adaptive_gradients(
            g.x.T, vel.T, _f64(m, ()), _f64(rho, ()), _f64(omega, ()),
            _f64(T, ()) if temperature else np.zeros(1), g.box, g.per32, g.offsets, g.nbrs,
            _f64(h, ()), int(velocity), int(temperature), int(kernel), grad_v.T, grad_T.T)
        return (grad_v if velocity else None), (grad_T if temperature else None)

    @staticmethod
    def rates(g: Geometry, v: Array, m: Array, rho: Array, omega: Array, h: Array,
              p_short: Array, tau_short: Array | None, rho_long: Array | None = None,
              omega_long: Array | None = None, H: Array | None = None,
              p_long: Array | None = None, tau_long_root: Array | None = None,
              heat_flux: Array | None = None, sound_speed: Array | None = None,
              av_alpha: float = 0.0, av_beta: float = 0.0, kernel: int = 0
              ) -> tuple[Array, Array]:
        n, d = g.n, g.dim
        A_s, B_s, jq, A_l, w_l = _rate_factors(d, omega, rho, p_short, tau_short, heat_flux,
                                               p_long, omega_long, rho_long, tau_long_root)
        long = p_long is not None
        om_l, H_l = (_f64(omega_long, ()), _f64(H, ())) if long else (np.ones(1), np.ones(1))
        acc, dudt = np.empty((n, d)), np.empty(n)
        FortranPasses._f().adaptive_rates(
            g.x.T, _f64(v, ()).T, _f64(m, ()), g.box, g.per32, g.offsets, g.nbrs,
            _f64(rho, ()), _f64(omega, ()), _f64(h, ()), A_s, B_s.T, int(tau_short is not None),
            jq.T, int(heat_flux is not None), _f64(sound_speed, (1,)), float(av_alpha),
            float(av_beta), int(long), om_l, H_l, A_l, w_l.T,
            int(long and tau_long_root is not None), int(kernel), acc.T, dudt)
        return acc, dudt


PASSES = {"numpy": NumpyPasses, "cython": CythonPasses, "fortran": FortranPasses}


PassSet = type[NumpyPasses] | type[CythonPasses] | type[FortranPasses]


def passes_for(backend: object) -> PassSet:
    """The variable-h pass set of a backend instance (or of a backend name).

    An instance's ``variable_h_passes()`` decides when it has one; otherwise
    the set named as the backend (``"numpy"``, ``"cython"`` or ``"fortran"``).
    """
    if isinstance(backend, str):
        return PASSES[backend]
    own = getattr(backend, "variable_h_passes", None)
    if own is not None:
        return own()
    return PASSES[backend.name]
