"""The variable-h passes behind one interface: NumPy reference, Cython or Fortran loops.

A pass set works on a :class:`Geometry` (positions, box, the CSR half list
of the per-particle neighbour list and its full (gather) list) and offers
``solve`` (the smoothing lengths, :func:`vdwsph.adaptive.solve_smoothing`),
``sums`` (the solve's kernel sums), ``long_derivatives``, ``gradients`` and
``rates`` with the arguments of :mod:`vdwsph.adaptive`.  A pass set is an
instance with a thread count (its backend's, :func:`passes_for`).  The
compiled ``solve`` runs each particle's Newton iteration to convergence in
one loop over its own row of the full list, with the reference's bracket,
clamp and bisection rules and tolerance.  ``NumpyPasses`` is the reference;
``CythonPasses`` runs the loops of ``vdwsph._adaptive`` and agrees with it to
round-off (tests/test_adaptive_backends.py), and ``FortranPasses`` those of
``fortran/adaptive.f90`` (module ``adaptive`` of ``vdwsph._fortran``); the
Fortran arrays are views of the C-ordered ones (x (N, d) is x(d, N)).
A backend gives its own set (:func:`passes_for`, ``backend.variable_h_passes()``);
the compiled modules are imported only when a compiled set runs.

Threads: the Fortran solve, long derivatives and gradients are gathers over
the full list (bits independent of the thread count), its rates a scatter
into per-thread slices summed in order (the same bits for a given thread
count; one thread gives the unthreaded loop's bits).  In Cython the solve,
the long derivatives and the gradients are the same gathers on the threads;
its rates run on one thread.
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
    """Positions (N, d), box (d,), periodic flags (d,), a CSR half list and its full list.

    ``goffsets``, ``gnbrs``: the full (gather) list, made from the half list
    when not given; ``gshort``: the length of each row's short part (the
    partners within the short scale's reach; the whole row when not given).
    """

    x: Array
    box: Array
    periodic: NDArray[np.bool_]
    offsets: NDArray[np.int64]
    nbrs: NDArray[np.int32]
    goffsets: NDArray[np.int64] | None = None
    gnbrs: NDArray[np.int32] | None = None
    gshort: NDArray[np.int64] | None = None
    _pairs: object = field(default=None, repr=False)
    _r: Array | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.x = np.ascontiguousarray(self.x, dtype=np.float64)
        self.box = np.ascontiguousarray(self.box, dtype=np.float64)
        self.periodic = np.ascontiguousarray(self.periodic, dtype=bool)
        self.per32 = self.periodic.astype(np.int32)
        if self.goffsets is None or self.gnbrs is None:
            from vdwsph.adaptive_neighbours import gather_list

            self.goffsets, self.gnbrs, self.gshort = gather_list(self.offsets, self.nbrs)
        if self.gshort is None:
            self.gshort = np.diff(self.goffsets)
        self.gstart = np.ascontiguousarray(self.goffsets[:-1])
        self.gend = np.ascontiguousarray(self.goffsets[1:])
        self.gend_short = np.ascontiguousarray(self.gstart + self.gshort)

    def rows(self, short: bool) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(start, end) of each row of the full list, or of its short part."""
        return self.gstart, (self.gend_short if short else self.gend)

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


class _Passes:
    """What every pass set shares: its thread count (an owner's, read at each call)."""

    name = ""

    def __init__(self, threads: int | object = 1) -> None:
        self._owner = None if isinstance(threads, int) else threads
        self._threads = threads if isinstance(threads, int) else 1

    @property
    def threads(self) -> int:
        """Threads of the compiled loops (the owning backend's, when made from one)."""
        return int(self._owner.threads) if self._owner is not None else self._threads

    def __repr__(self) -> str:
        return f"{type(self).__name__}(threads={self.threads})"


def _bounds(g: Geometry, h_min: float, h_max: float | Array, cap: Array | None
            ) -> tuple[Array, Array]:
    """(hi, limit): the solve's upper end min(h_max, cap) and h_max, per particle."""
    limit = np.broadcast_to(np.asarray(h_max, dtype=np.float64), (g.n,)).copy()
    hi = np.minimum(limit, cap) if cap is not None else limit.copy()
    if np.any(hi < h_min):
        k = int(np.argmin(hi - h_min))
        raise ValueError(f"particle {k}: the largest support its neighbour list allows, "
                         f"{hi[k]:.4g}, is below h_min = {h_min}")
    return np.ascontiguousarray(hi), limit


class NumpyPasses(_Passes):
    """The NumPy reference passes (:mod:`vdwsph.adaptive`)."""

    name = "numpy"

    def solve(self, g: Geometry, m: Array, eta: float, h_min: float, h_max: float | Array,
              guess: Array | None = None, cap: Array | None = None, kernel: int = 0,
              tol: float = 1e-13, max_iter: int = 100, short: bool = False
              ) -> adaptive.Smoothing:
        """The smoothing lengths (:func:`vdwsph.adaptive.solve_smoothing`, vectorised;
        ``short`` is for the compiled sets, which then walk the rows' short parts)."""

        def sums(h: Array, derivative: bool = True) -> tuple[Array, Array | None]:
            return self.sums(g, m, h, derivative, kernel)

        return adaptive.solve_smoothing(None, m, eta, g.dim, h_min, h_max, guess, cap, tol,
                                        max_iter, sums=sums, kernel=kernel)

    def sums(self, g: Geometry, m: Array, h: Array, derivative: bool = True, kernel: int = 0
             ) -> tuple[Array, Array | None]:
        return adaptive._sums(g.pairs, m, h, g.dim, derivative, kernel)

    def long_derivatives(self, g: Geometry, m: Array, H: Array, kernel: int = 0
                         ) -> tuple[Array, Array]:
        return adaptive.long_derivatives(adaptive.pairs_within(g.pairs, H), m, H, g.dim, kernel)

    def gradients(self, g: Geometry, v: Array | None, m: Array, rho: Array, omega: Array,
                  T: Array | None, h: Array, velocity: bool, temperature: bool,
                  kernel: int = 0) -> tuple[Array | None, Array | None]:
        return adaptive.gradients(adaptive.pairs_within(g.pairs, h), v, m, rho, omega, T, h,
                                  g.dim, velocity, temperature, kernel)

    def rates(self, g: Geometry, v: Array, m: Array, rho: Array, omega: Array, h: Array,
              p_short: Array, tau_short: Array | None, rho_long: Array | None = None,
              omega_long: Array | None = None, H: Array | None = None,
              p_long: Array | None = None, tau_long_root: Array | None = None,
              heat_flux: Array | None = None, sound_speed: Array | None = None,
              av_alpha: float = 0.0, av_beta: float = 0.0, kernel: int = 0
              ) -> tuple[Array, Array]:
        return adaptive.rates(g.pairs, v, m, g.dim, rho, omega, h, p_short, tau_short,
                              rho_long, omega_long, H, p_long, tau_long_root, heat_flux,
                              sound_speed, av_alpha, av_beta, kernel)


_EMPTY = np.zeros(1, np.int32)


def _nonempty(nbrs: NDArray[np.int32]) -> NDArray[np.int32]:
    """The list's partners, or a never-read stand-in when it is empty (f2py rejects size 0)."""
    return nbrs if nbrs.size else _EMPTY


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
    ``jq = J_q / Omega`` (the loops divide by rho_i rho_j), ``A_l = p_long / (Omega_L rho_L^2)`` and
    ``b_l = w / rho_L``; a part that is off is a zero stand-in of one particle
    and ``width`` components (the loops are told not to read it).
    """
    scale = 1.0 / (omega * rho**2)
    A_s = np.ascontiguousarray(p_short * scale)
    B_s = (np.ascontiguousarray(tau_short * scale[:, None, None])
           if tau_short is not None else np.zeros((1, width, width)))
    jq = (np.ascontiguousarray(heat_flux / omega[:, None]) if heat_flux is not None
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


class _CompiledSolve(_Passes):
    """The per-particle solve of the compiled sets, over the full list's distances."""

    def _distances(self, g: Geometry) -> Array:
        raise NotImplementedError

    def distances(self, g: Geometry) -> Array:
        """r_ij of every entry of the full list, computed once per geometry (both scales'
        solves and the gathers read them)."""
        if g._r is None:
            g._r = self._distances(g)
        return g._r

    def _solve(self, g: Geometry, r: Array, m: Array, eta: float, lo: float, hi: Array,
               guess: Array, tol: float, max_iter: int, kernel: int, short: bool,
               out: tuple) -> None:
        raise NotImplementedError

    def solve(self, g: Geometry, m: Array, eta: float, h_min: float, h_max: float | Array,
              guess: Array | None = None, cap: Array | None = None, kernel: int = 0,
              tol: float = 1e-13, max_iter: int = 100, short: bool = False
              ) -> adaptive.Smoothing:
        """The smoothing lengths, each particle's Newton iteration to convergence in one
        compiled loop (the rules and outputs of :func:`vdwsph.adaptive.solve_smoothing`),
        over its row of the full list (its short part with ``short``: ``cap`` must then
        be within the short part's reach)."""
        lo = float(h_min)
        hi, limit = _bounds(g, lo, h_max, cap)
        start = (np.ascontiguousarray(guess, dtype=np.float64) if guess is not None
                 else 0.5 * (lo + hi))
        n = g.n
        h, rho, omega = np.empty(n), np.empty(n), np.empty(n)
        clamped, iters = np.empty(n, np.int32), np.empty(n, np.int32)
        self._solve(g, self.distances(g), _f64(m, ()), float(eta), lo, hi, start, float(tol),
                    int(max_iter), int(kernel), short, (h, rho, omega, clamped, iters))
        worst = int(iters.max()) if n else 0
        if worst > max_iter:
            k = int(np.flatnonzero(iters > max_iter)[0])
            raise RuntimeError(f"particle {k}: the smoothing length did not converge in "
                               f"{max_iter} iterations (h = {h[k]:.6g})")
        capped = (clamped == 1) & (hi < limit * (1.0 - 1e-12))
        return adaptive.Smoothing(h, rho, omega, clamped.astype(np.int8), capped, worst)


class CythonPasses(_CompiledSolve):
    """The same passes in Cython loops (the gathers on the threads, the rates on one)."""

    name = "cython"

    def _distances(self, g: Geometry) -> Array:
        r = np.empty(max(int(g.goffsets[-1]), 1))
        _cy().distances(g.x, g.box, g.per32, g.goffsets, _nonempty(g.gnbrs), g.dim, r,
                        self.threads)
        return r

    def _solve(self, g: Geometry, r: Array, m: Array, eta: float, lo: float, hi: Array,
               guess: Array, tol: float, max_iter: int, kernel: int, short: bool,
               out: tuple) -> None:
        _cy().solve(m, *g.rows(short), _nonempty(g.gnbrs), r, g.dim, eta, lo, hi, guess, tol,
                    max_iter, kernel, self.threads, *out)

    def sums(self, g: Geometry, m: Array, h: Array, derivative: bool = True, kernel: int = 0
             ) -> tuple[Array, Array | None]:
        rho, drho = np.empty(g.n), np.empty(g.n)
        _cy().sums(g.x, _f64(m, ()), g.box, g.per32, g.offsets, g.nbrs, _f64(h, ()),
                       g.dim, rho, drho, derivative, int(kernel))
        return rho, (drho if derivative else None)

    def long_derivatives(self, g: Geometry, m: Array, H: Array, kernel: int = 0
                         ) -> tuple[Array, Array]:
        grad, lap = np.empty((g.n, g.dim)), np.empty(g.n)
        _cy().gather_long_derivatives(g.x, _f64(m, ()), g.box, g.per32, *g.rows(False),
                                      _nonempty(g.gnbrs), self.distances(g), _f64(H, ()),
                                      g.dim, grad, lap, int(kernel), self.threads)
        return grad, lap

    def gradients(self, g: Geometry, v: Array | None, m: Array, rho: Array, omega: Array,
                  T: Array | None, h: Array, velocity: bool, temperature: bool,
                  kernel: int = 0) -> tuple[Array | None, Array | None]:
        if not (velocity or temperature):
            return None, None
        n, d = g.n, g.dim
        grad_v = np.empty((n, d, d)) if velocity else np.zeros((1, 1, 1))
        grad_T = np.empty((n, d)) if temperature else np.zeros((1, 1))
        _cy().gather_gradients(g.x, _f64(v, (1, 1)) if velocity else np.zeros((1, 1)),
                               _f64(m, ()), _f64(rho, ()), _f64(omega, ()),
                               _f64(T, (1,)) if temperature else np.zeros(1), g.box, g.per32,
                               *g.rows(True), _nonempty(g.gnbrs), self.distances(g),
                               _f64(h, ()), d, velocity,
                               temperature, grad_v, grad_T, int(kernel), self.threads)
        return (grad_v if velocity else None), (grad_T if temperature else None)

    def rates(self, g: Geometry, v: Array, m: Array, rho: Array, omega: Array, h: Array,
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


class FortranPasses(_CompiledSolve):
    """The same passes in Fortran loops, on the instance's threads (OpenMP).

    The instance owns the work array of the threaded rates (per-thread
    accumulator slices), reused from call to call.
    """

    name = "fortran"

    def __init__(self, threads: int | object = 1) -> None:
        super().__init__(threads)
        self._work = np.empty(1)

    @staticmethod
    def _f():
        from vdwsph import _fortran
        return _fortran.adaptive

    def _distances(self, g: Geometry) -> Array:
        r = np.empty(max(int(g.goffsets[-1]), 1))
        self._f().adaptive_distances(g.x.T, g.box, g.per32, g.goffsets, _nonempty(g.gnbrs),
                                     self.threads, r)
        return r

    def _solve(self, g: Geometry, r: Array, m: Array, eta: float, lo: float, hi: Array,
               guess: Array, tol: float, max_iter: int, kernel: int, short: bool,
               out: tuple) -> None:
        self._f().adaptive_solve(g.dim, m, *g.rows(short), _nonempty(g.gnbrs), r, eta, lo, hi,
                                 guess, tol, max_iter, kernel, self.threads, *out)

    def sums(self, g: Geometry, m: Array, h: Array, derivative: bool = True, kernel: int = 0
             ) -> tuple[Array, Array | None]:
        rho, drho = np.empty(g.n), np.empty(g.n)
        self._f().adaptive_sums(g.x.T, _f64(m, ()), g.box, g.per32, g.offsets,
                                _nonempty(g.nbrs), _f64(h, ()), int(derivative), int(kernel),
                                rho, drho)
        return rho, (drho if derivative else None)

    def long_derivatives(self, g: Geometry, m: Array, H: Array, kernel: int = 0
                         ) -> tuple[Array, Array]:
        grad, lap = np.empty((g.n, g.dim)), np.empty(g.n)
        self._f().adaptive_gather_long_derivatives(
            g.x.T, _f64(m, ()), g.box, g.per32, *g.rows(False), _nonempty(g.gnbrs),
            self.distances(g), _f64(H, ()),
            int(kernel), self.threads, grad.T, lap)
        return grad, lap

    def gradients(self, g: Geometry, v: Array | None, m: Array, rho: Array, omega: Array,
                  T: Array | None, h: Array, velocity: bool, temperature: bool,
                  kernel: int = 0) -> tuple[Array | None, Array | None]:
        if not (velocity or temperature):
            return None, None
        n, d = g.n, g.dim
        grad_v = np.empty((n, d, d)) if velocity else np.zeros((1, d, d))
        grad_T = np.empty((n, d)) if temperature else np.zeros((1, d))
        vel = _f64(v, ()) if velocity else np.zeros((n, d))
        self._f().adaptive_gather_gradients(
            g.x.T, vel.T, _f64(m, ()), _f64(rho, ()), _f64(omega, ()),
            _f64(T, ()) if temperature else np.zeros(1), g.box, g.per32, *g.rows(True),
            _nonempty(g.gnbrs), self.distances(g), _f64(h, ()), int(velocity),
            int(temperature), int(kernel), self.threads, grad_v.T, grad_T.T)
        return (grad_v if velocity else None), (grad_T if temperature else None)

    def rates(self, g: Geometry, v: Array, m: Array, rho: Array, omega: Array, h: Array,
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
        threads = self.threads
        need = (d + 1) * n * threads if threads > 1 else 1
        if self._work.size < need:
            self._work = np.empty(need)
        acc, dudt = np.empty((n, d)), np.empty(n)
        self._f().adaptive_rates(
            g.x.T, _f64(v, ()).T, _f64(m, ()), g.box, g.per32, g.offsets, _nonempty(g.nbrs),
            _f64(rho, ()), _f64(omega, ()), _f64(h, ()), A_s, B_s.T, int(tau_short is not None),
            jq.T, int(heat_flux is not None), _f64(sound_speed, (1,)), float(av_alpha),
            float(av_beta), int(long), om_l, H_l, A_l, w_l.T,
            int(long and tau_long_root is not None), int(kernel), threads, self._work,
            acc.T, dudt)
        return acc, dudt


PASSES = {"numpy": NumpyPasses, "cython": CythonPasses, "fortran": FortranPasses}


PassSet = NumpyPasses | CythonPasses | FortranPasses


def passes_for(backend: object) -> PassSet:
    """The variable-h pass set of a backend instance (or of a backend name, one thread).

    An instance's ``variable_h_passes()`` decides when it has one (a pass
    set, or a pass-set class made here on the backend's threads); otherwise
    the set named as the backend (``"numpy"``, ``"cython"`` or ``"fortran"``),
    whose thread count follows the backend's.
    """
    if isinstance(backend, str):
        return PASSES[backend]()
    own = getattr(backend, "variable_h_passes", None)
    chosen = own() if own is not None else PASSES[backend.name]
    return chosen(backend) if isinstance(chosen, type) else chosen
