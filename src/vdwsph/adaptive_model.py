"""The model with variable smoothing lengths (``numerics.smoothing = "adaptive"``).

Each particle solves its short length h_i = eta (m_i / rho_i)^(1/d) and its
long (cohesive) length H_i = eta_L (m_i / rho_Li)^(1/d) with its summation
densities, eta_L = eta H / h (the scene's ratio), each clamped: h_i to
[h_min, h_max], H_i to the same interval times H / h.  The pair terms are
those of :mod:`vdwsph.adaptive` (grad-h SPH, gather and scatter halves);
the per-particle EOS and the pressure parts are the fixed-h model's
(:mod:`vdwsph.eos`).  docs/variable_h.md has the design and its measurements.

The variable-h passes run in the NumPy reference (:mod:`vdwsph.adaptive`)
with the ``numpy`` backend and in the Cython or Fortran loops with the
compiled ones (:mod:`vdwsph.adaptive_passes`, on the backend's threads); the
backend runs the EOS, the boundaries and the hard collisions.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from vdwsph import adaptive, choices
from vdwsph.adaptive_neighbours import AdaptiveNeighbourList
from vdwsph.adaptive_passes import Geometry, passes_for
from vdwsph.backends.base import Backend
from vdwsph.fluid import Fluid
from vdwsph.model import Array, Fields, Hook, Model, StabilityError, _eos_failure, _Local
from vdwsph.state import State

__all__ = ["AdaptiveModel"]

_GRAD_H = ("av_alpha", "av_beta")
"""The pair coefficients whose terms the variable-h rate pass implements."""
_ROUNDS = 16  # list rebuilds allowed while the supports grow within one evaluation


class AdaptiveModel(Model):
    # The first guess of each solve: the last two solutions extrapolated linearly
    # in time to the new state (the last solution when there is one only, or when
    # False).  The root is the same to the solve's tolerance; it takes fewer
    # iterations from a closer start.
    extrapolate = True

    """SPH of the van der Waals square-gradient fluid with grad-h variable smoothing.

    Args:
        fluid: material parameters (scaled units).
        h, H: the scene's short and long lengths; only their ratio H/h is used
            (eta_L = eta H / h), and ``h`` is the default of ``h_min``.
        eta: h_i = eta (m_i / rho_i)^(1/d) (about V_d eta^d neighbours in the support).
        h_min, h_max: clamps of h_i (length); H_i is clamped to them times H/h.
        backend, neighbour_method, skin, av_alpha, av_beta, threads: as :class:`Model`
            (``neighbour_method`` is not used: the per-particle list is a k-d tree gather).
        growth: room (> 1) a particle's support has before the list is rebuilt.
        kernel: smoothing kernel of both scales (a name of :data:`vdwsph.kernels.KERNELS`).
    """

    def __init__(
        self,
        fluid: Fluid,
        h: float,
        H: float,
        eta: float,
        h_min: float,
        h_max: float,
        backend: str | Backend = choices.DEFAULTS["backend"],
        neighbour_method: str = "cells",
        skin: float = 0.3,
        av_alpha: float = 0.0,
        av_beta: float = 0.0,
        threads: int | None = None,
        growth: float = 1.2,
        kernel: str = "lucy",
        coefficients: Mapping[str, float] | None = None,
    ):
        super().__init__(fluid, h, H, backend, neighbour_method, skin, av_alpha, av_beta,
                         threads, pair_store_bytes=0, kernel=kernel, coefficients=coefficients)
        missing = [k for k, v in self.pair_coefficients.items() if v != 0 and k not in _GRAD_H]
        if missing:
            raise ValueError(f"the pair term(s) of {', '.join(missing)} have no variable-h "
                             "(grad-h) form; use numerics.smoothing = \"fixed\"")
        if eta <= 0:
            raise ValueError(f"eta must be positive, got {eta}")
        if not 0 < h_min <= h_max:
            raise ValueError(f"need 0 < h_min <= h_max, got h_min = {h_min}, h_max = {h_max}")
        self.eta = float(eta)
        self.ratio = self.H / self.h  # 1 without cohesion
        self.eta_long = self.eta * self.ratio
        self.h_min, self.h_max = float(h_min), float(h_max)
        self.neighbours = AdaptiveNeighbourList(self.backend, self.support_max, skin, growth)
        self.passes = passes_for(self.backend)
        self._h: Array | None = None
        self._H: Array | None = None
        self._solved_at: float | None = None  # the time of the last solve
        self._before: tuple[float, Array, Array] | None = None  # (time, h, H) of the one before
        self.solve_iterations = 0

    @property
    def support_max(self) -> float:
        """The largest support any particle can take: h_max H / h (h_max without cohesion)."""
        return self.h_max * self.ratio

    @property
    def cutoff(self) -> float:
        """Longest kernel support possible."""
        return self.support_max

    # ------------------------------------------------------------ smoothing

    def smoothing(self, state: State) -> tuple[adaptive.Smoothing, adaptive.Smoothing | None]:
        """Solve h_i (and H_i with cohesion) for ``state``, rebuilding the list as needed.

        Returns the short and the long solution (``None`` without cohesion).
        A particle whose solution reaches the largest support its list row
        serves gets a list twice as wide and is solved again.
        """
        n, m = state.n, state.m
        nl, t = self.neighbours, self.terms
        self.check_box(state.box, state.periodic)
        warm = self._h is not None and self._h.shape == (n,)
        h0 = self._h if warm else np.full(n, self.h)
        H0 = self._H if warm else np.full(n, self.H)
        support = np.maximum(h0, H0)
        nl.update(state.x, state.box, state.periodic, support, h0)
        if warm:
            h0, H0 = self._first_guess(state.time, h0, H0)
        for _ in range(_ROUNDS):
            g = Geometry(state.x, state.box, state.periodic, nl.offsets, nl.nbrs, nl.goffsets,
                         nl.gnbrs, nl.gshort)
            long = None
            if t.long_range:
                long = self.passes.solve(g, m, self.eta_long, self.h_min * self.ratio,
                                         self.support_max, H0, nl.caps, self.kernel_id)
            # the short scale walks the rows' short parts: capped at their reach
            short = self.passes.solve(g, m, self.eta, self.h_min, self.h_max, h0,
                                      nl.short_caps, self.kernel_id, short=True)
            capped = short.capped | (long.capped if long is not None else False)
            self.solve_iterations += short.iterations + (long.iterations if long else 0)
            if not capped.any():
                if warm and self._solved_at is not None and state.time != self._solved_at:
                    self._before = (self._solved_at, self._h, self._H)
                elif not warm:
                    self._before = None
                self._solved_at = float(state.time)
                self._h = short.h
                self._H = long.h if long is not None else short.h
                self._geometry = g
                return short, long
            H1 = long.h if long is not None else short.h
            support = np.maximum(short.h, H1)
            if long is not None:
                support = np.where(long.capped, 2.0 * nl.caps, support)
            short_support = np.where(short.capped, 2.0 * nl.short_caps, short.h)
            support = np.maximum(support, short_support)
            h0, H0 = short.h, H1
            nl.build(state.x, state.box, state.periodic, support, short_support)
        raise RuntimeError(f"the smoothing lengths kept outgrowing the neighbour list in "
                           f"{_ROUNDS} rebuilds")

    def _first_guess(self, time: float, h: Array, H: Array) -> tuple[Array, Array]:
        """h and H of the last solve, extrapolated linearly in time from the two last
        solves to ``time`` (when there are two, earlier than ``time``)."""
        before, last = self._before, self._solved_at
        if not self.extrapolate or before is None or last is None:
            return h, H
        t0, h_before, H_before = before
        if not (time > last > t0) or h_before.shape != h.shape:
            return h, H
        f = (time - last) / (last - t0)
        return h + f * (h - h_before), H + f * (H - H_before)

    def check_box(self, box: Array, periodic: np.ndarray) -> None:
        """ValueError unless every periodic length is at least 2 (h_max H/h + skin)."""
        need = 2.0 * (self.support_max + self.neighbours.skin)
        for a, (length, per) in enumerate(zip(box, periodic, strict=True)):
            if per and length < need:
                raise ValueError(
                    f"periodic axis {'xyz'[a]} has length {length:.4g} < 2 (h_max H/h + skin) "
                    f"= {need:.4g}: the largest support must stay within half the box; "
                    "lower numerics.h_max or enlarge the box")

    # ------------------------------------------------------------ evaluation

    def evaluate(self, state: State, hook: Hook | None = None) -> Fields:
        """Densities with their own h_i and H_i, EOS and grad-h rates for ``state``."""
        t = self.terms
        short, long = self.smoothing(state)
        g, ps = self._geometry, self.passes
        rho = short.rho
        rho_l, H, omega_l = (long.rho, long.h, long.omega) if long is not None else (
            rho, short.h, short.omega)
        grad_rl = lap_rl = None
        if t.square_gradient:
            grad_rl, lap_rl = ps.long_derivatives(g, state.m, H, self.kernel_id)
        if hook is not None:
            hook(state, rho, rho_l)
        local = self._local_h(state, g, rho, rho_l, grad_rl, lap_rl, short.h, short.omega)
        acc, dudt = ps.rates(
            g, state.v, state.m, rho, short.omega, short.h, local.p_short,
            local.tau_short, rho_l, omega_l, H, local.p_long, local.tau_long_root,
            local.heat_flux, local.eos.sound_speed if t.artificial_viscosity else None,
            self.av_alpha, self.av_beta, self.kernel_id,
        )
        self.evaluations += 1
        self.limits, self.limit_particles = self._limits(local.eos.sound_speed, state.v, rho,
                                                         short.h)
        fields = local.fields(acc, dudt)
        fields.h, fields.H, fields.omega, fields.omega_long = short.h, H, short.omega, omega_l
        return fields

    def refresh(self, state: State, fields: Fields) -> Fields:
        """Fields of ``state`` from an evaluation at the same positions (see :class:`Model`)."""
        nl = self.neighbours
        g = Geometry(state.x, state.box, state.periodic, nl.offsets, nl.nbrs, nl.goffsets,
                     nl.gnbrs, nl.gshort)
        local = self._local_h(state, g, fields.rho, fields.rho_long, fields.grad_rho_long,
                              fields.lap_rho_long, fields.h, fields.omega)
        out = local.fields(fields.acc, fields.dudt)
        out.h, out.H, out.omega, out.omega_long = fields.h, fields.H, fields.omega, \
            fields.omega_long
        return out

    def _local_h(self, state: State, g: Geometry, rho: Array, rho_l: Array,
                 grad_rl: Array | None, lap_rl: Array | None, h: Array, omega: Array
                 ) -> _Local:
        """EOS, gradients (own h_i) and pressure parts, as :meth:`Model._local`."""
        f, t = self.fluid, self.terms
        e = self.backend.eos(rho, rho_l, state.u, f.a, f.b, f.k_b, f.c_v)
        if e.bad >= 0:
            raise StabilityError(_eos_failure(state, rho, e, f), (e.bad,))
        grad_v, grad_T = None, None
        if t.velocity_gradient or t.conduction:
            grad_v, grad_T = self.passes.gradients(
                g, state.v, state.m, rho, omega, e.temperature, h, t.velocity_gradient,
                t.conduction, self.kernel_id)
        p_short, tau_short, p_long, tau_long_root = self.backend.pressure_parts(
            e.p_rep, e.p_coh, rho_l, grad_v, grad_rl, lap_rl, f.eta, f.eta_v, f.M,
            t.long_range)
        heat_flux = -f.conductivity * grad_T if grad_T is not None else None
        return _Local(rho, rho_l, grad_rl, lap_rl, e, grad_v, grad_T, p_short, tau_short,
                      p_long, tau_long_root, heat_flux)

    def long_density(self, state: State) -> Array:
        """The density that enters T: rho_L with its own H_i (rho without cohesion)."""
        short, long = self.smoothing(state)
        return short.rho if long is None else long.rho

    def stable_time_step(self, state: State, fields: Fields) -> dict[str, float]:
        """Stability limits with each particle's own h_i (scaled time), by cause.

        ``cfl``: 0.25 min_i h_i / (c_i + |v_i|); ``viscous``: 0.125 min_i h_i^2
        rho_i / (eta + eta_v); ``conductive``: 0.125 min_i h_i^2 rho_i c_v / lambda.
        For a kernel other than Lucy's, h_i is scaled by
        :func:`vdwsph.kernels.width_ratio`, as in :meth:`Model.stable_time_step`.
        """
        h = fields.h if fields.h is not None else np.full(state.n, self.h)
        return self._limits(fields.sound_speed, state.v, fields.rho, h)[0]
