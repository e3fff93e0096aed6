"""The model: which terms a scene needs, and the order of the passes that compute them.

One rate evaluation, for a state (x, v, u) in scaled units:

1. neighbour list update (rebuilt only when needed);
2. ``densities``: short density rho (kernel h); long density rho_L (kernel H)
   when there is cohesion (a != 0 or M != 0); its gradient and Laplacian when
   M != 0;
3. the per-particle EOS (the backend's): T = (u + a rho_L)/c_v, repulsive pressure,
   cohesive pressure, signal speed;
4. ``gradients``: the velocity gradient (when eta or eta_v != 0) and the
   temperature gradient (when lambda != 0), both with h;
5. pressure tensors, each as a scalar part plus an optional tensor part:
       short: p_s = p_rep - eta_v div v,          tau_s = -2 eta (grad v)^os
       long:  p_L = -a rho_L^2 - M (rho_L lap rho_L + |grad rho_L|^2 / 2),
              tau_L = M grad rho_L grad rho_L = w w^T,  w = sqrt(M) grad rho_L
              (the rate pass takes the root w: 3 numbers per particle, not 9)
   and the heat flux J_q = -lambda grad T;
6. ``rates``: acceleration and du/dt from both scales, heat and artificial
   viscosity.

A term that is off costs nothing: its pass, or its part of a pass, is not
run, and switching it off leaves the other terms' results unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vdwsph import backends, choices, eos, kernels, terms
from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend
from vdwsph.backends.pair_store import BYTES_PER_PAIR, PairStore
from vdwsph.fluid import Fluid
from vdwsph.neighbours import NeighbourList
from vdwsph.state import State

__all__ = ["Terms", "Fields", "Model", "StabilityError"]

Array = NDArray[np.float64]
Hook = Callable[[State, Array, Array], None]


class StabilityError(RuntimeError):
    """The run left the region where the scheme is valid; the message names the particle."""

    def __init__(self, message: str, particles: tuple[int, ...] = ()):
        super().__init__(message)
        self.particles = particles


@dataclass(frozen=True)
class Terms:
    """Which physics terms are switched on; derived from the fluid and the numerics."""

    long_range: bool
    square_gradient: bool
    shear_viscosity: bool
    bulk_viscosity: bool
    conduction: bool
    artificial_viscosity: bool

    @classmethod
    def for_fluid(cls, fluid: Fluid, av_alpha: float = 0.0, av_beta: float = 0.0,
                  coefficients: Mapping[str, float] | None = None) -> Terms:
        """The terms a fluid and the pair coefficients need (vdwsph.terms.flags).

        ``coefficients``: values of :func:`vdwsph.terms.pair_coefficients` by name
        (Monaghan's two may come as arguments instead).
        """
        given = {"av_alpha": av_alpha, "av_beta": av_beta, **(coefficients or {})}
        return cls(**terms.flags(fluid, given))

    @property
    def velocity_gradient(self) -> bool:
        """Whether the velocity-gradient pass is needed."""
        return self.shear_viscosity or self.bulk_viscosity


@dataclass
class Fields:
    """Everything one evaluation computed, per particle (scaled units)."""

    rho: Array
    rho_long: Array
    temperature: Array
    p_rep: Array
    p_coh: Array
    sound_speed: Array
    acc: Array
    dudt: Array
    grad_rho_long: Array | None = None
    lap_rho_long: Array | None = None
    grad_v: Array | None = None
    grad_T: Array | None = None
    p_short: Array | None = None
    p_long: Array | None = None
    h: Array | None = None           # per-particle smoothing lengths (variable h only)
    H: Array | None = None
    omega: Array | None = None       # grad-h factors Omega_i, Omega_Li (variable h only)
    omega_long: Array | None = None

    @property
    def pressure(self) -> Array:
        """Isotropic local pressure p_short + p_long per particle (without tensor parts)."""
        ps = self.p_rep if self.p_short is None else self.p_short
        pl = self.p_coh if self.p_long is None else self.p_long
        return ps + pl


@dataclass
class _Local:
    """What an evaluation computes between the density and the rate passes."""

    rho: Array
    rho_long: Array
    grad_rho_long: Array | None
    lap_rho_long: Array | None
    eos: eos.EOSState
    grad_v: Array | None
    grad_T: Array | None
    p_short: Array
    tau_short: Array | None
    p_long: Array | None
    tau_long_root: Array | None
    heat_flux: Array | None

    def fields(self, acc: Array, dudt: Array) -> Fields:
        e = self.eos  # its arrays are this evaluation's own (not reused by the next)
        return Fields(
            self.rho, self.rho_long, e.temperature, e.p_rep, e.p_coh, e.sound_speed, acc, dudt,
            self.grad_rho_long, self.lap_rho_long, self.grad_v, self.grad_T, self.p_short,
            self.p_long,
        )


class Model:
    """The SPH discretisation of the van der Waals square-gradient fluid.

    Args:
        fluid: material parameters (scaled units).
        h: short kernel support radius (repulsion, viscosity, heat).
        H: long kernel support radius (cohesion, square gradient); H >= h.
        backend: a backend name (``"fortran"``, ``"cython"`` or ``"numpy"``, see
            :func:`vdwsph.backends.create`) or a backend instance, used as it is.
        neighbour_method: ``"all_pairs"`` (O(N^2), the paper's) or ``"cells"``
            (the old name ``"verlet"`` of ``"all_pairs"`` is accepted with a warning).
        skin: neighbour-list skin (scaled length).
        av_alpha, av_beta: Monaghan artificial viscosity coefficients (0 = off).
        coefficients: the pair coefficients of :func:`vdwsph.terms.pair_coefficients`
            by ``[numerics]`` key name (a name left out takes its default; Monaghan's
            two may come here or as ``av_alpha``, ``av_beta``).
        threads: OpenMP threads of the backend made from a name (default
            ``choices.DEFAULTS["threads"]``); given with an instance, it sets
            that instance's count.
        pair_store_bytes: memory the density pass may use to keep its pairs for the
            rate pass (:mod:`vdwsph.backends.pair_store`, 36 bytes per listed pair);
            above it the rate pass gathers the listed pairs itself.  0 disables.
            The default, about a last-level cache, keeps the store where it pays:
            streamed from main memory it costs two threads more than it saves.
        kernel: smoothing kernel of both scales, a name of
            :data:`vdwsph.kernels.KERNELS` (``"lucy"``, the paper's, by default).
    """

    def __init__(
        self,
        fluid: Fluid,
        h: float,
        H: float,
        backend: str | Backend = choices.DEFAULTS["backend"],
        neighbour_method: str = choices.DEFAULTS["neighbour_method"],
        skin: float = 0.3,
        av_alpha: float = 0.0,
        av_beta: float = 0.0,
        threads: int | None = None,
        pair_store_bytes: int = 32 * 2**20,
        kernel: str = "lucy",
        coefficients: Mapping[str, float] | None = None,
    ):
        if h <= 0:
            raise ValueError(f"h must be positive, got {h}")
        self.kernel = kernels.kernel_name(kernel)
        self.kernel_id = kernels.kernel_id(kernel)
        self.fluid = fluid
        self.coefficients = chk.coefficient_block(av_alpha, av_beta, coefficients)
        """The coefficient block of the rate pass (:func:`vdwsph.terms.pair_coefficients`)."""
        self.terms = Terms.for_fluid(fluid, coefficients=self.pair_coefficients)
        if self.terms.long_range and H < h:
            raise ValueError(f"the long smoothing length H must be at least h, got h = {h}, "
                             f"H = {H}")
        self.h = float(h)
        self.H = float(H) if self.terms.long_range else float(h)
        self.backend: Backend = _backend(backend, threads)
        self.threads_source = "explicit"
        """Where the thread count came from (vdwsph.threads.resolve_threads)."""
        self.neighbours = NeighbourList(self.backend, self.H, skin, neighbour_method)
        self.evaluations = 0
        self.limits: dict[str, float] | None = None
        """Stability limits of the last :meth:`evaluate` (see :meth:`time_step_limits`)."""
        self.limit_particles: dict[str, int] = {}
        """For each of :attr:`limits`, the particle that sets it."""
        self.pair_store_bytes = int(pair_store_bytes)
        self._store: PairStore | None = None

    @property
    def pair_coefficients(self) -> dict[str, float]:
        """The coefficient block by ``[numerics]`` key name."""
        return {name: float(self.coefficients[s]) for name, s in terms.PAIR_SLOTS.items()}

    @property
    def av_alpha(self) -> float:
        """Monaghan's alpha (linear in the signal speed)."""
        return float(self.coefficients[terms.PAIR_SLOTS["av_alpha"]])

    @property
    def av_beta(self) -> float:
        """Monaghan's beta (quadratic)."""
        return float(self.coefficients[terms.PAIR_SLOTS["av_beta"]])

    @property
    def cutoff(self) -> float:
        """Longest kernel support in use."""
        return self.H

    def evaluate(self, state: State, hook: Hook | None = None) -> Fields:
        """Compute densities, EOS and rates for ``state``; raises StabilityError.

        ``hook(state, rho, rho_long)``, when given, runs after the density pass
        and may modify ``state.u`` in place (the thermostat does).
        """
        t, be = self.terms, self.backend
        x, v, m, box, per = state.x, state.v, state.m, state.box, state.periodic
        nl = self.neighbours
        nl.update(x, box, per)
        geom = (box, per, nl.offsets, nl.nbrs)
        store = self._pair_store(state.n, nl.n_pairs)

        rho, rho_l, grad_rl, lap_rl = be.densities(chk.density_inputs(
            x, m, *geom, self.h, self.H, t.long_range, t.square_gradient,
            kernel=self.kernel_id), store=store)
        if rho_l is None:
            rho_l = rho
        if hook is not None:
            hook(state, rho, rho_l)
        local = self._local(state, rho, rho_l, grad_rl, lap_rl)
        acc, dudt = be.rates(chk.rate_inputs(
            x, v, m, rho, rho_l, local.p_short, local.tau_short, local.p_long, local.tau_long_root,
            local.heat_flux, local.eos.sound_speed if t.artificial_viscosity else None,
            *geom, self.h, self.H, kernel=self.kernel_id, coefficients=self.coefficients,
        ), store=store)
        self.evaluations += 1
        self.limits, self.limit_particles = self._limits(local.eos.sound_speed, v, rho)
        return local.fields(acc, dudt)

    def _pair_store(self, n: int, listed: int) -> PairStore | None:
        """The store for the density pass to fill, if it fits the memory budget."""
        if listed * BYTES_PER_PAIR > self.pair_store_bytes:
            self._store = None
            return None
        if self._store is None or not self._store.fits(n, listed):
            self._store = PairStore.for_list(n, int(1.25 * listed) + 16)  # room to grow
        return self._store

    def refresh(self, state: State, fields: Fields) -> Fields:
        """Fields of ``state`` from an evaluation made at the same positions.

        The densities and their gradients depend on the positions alone and are
        taken from ``fields``; temperature, pressures and the velocity and
        temperature gradients are recomputed from ``state.v`` and ``state.u``,
        so they are those of a fresh evaluation.  ``acc`` and ``dudt`` are the
        given ones: after a kick-drift-kick step, the rates the scheme carries
        into the next step (evaluated with the predicted v and u).  Costs the
        EOS and the gradient pass, not the density and rate passes.
        """
        nl = self.neighbours
        nl.update(state.x, state.box, state.periodic)
        local = self._local(state, fields.rho, fields.rho_long, fields.grad_rho_long,
                            fields.lap_rho_long)
        return local.fields(fields.acc, fields.dudt)

    def _local(self, state: State, rho: Array, rho_l: Array, grad_rl: Array | None,
               lap_rl: Array | None) -> _Local:
        """EOS, gradients and pressure tensors from the densities (steps 3-5 above)."""
        f, t = self.fluid, self.terms
        be = self.backend
        e = be.eos(rho, rho_l, state.u, f.a, f.b, f.k_b, f.c_v)
        if e.bad >= 0:
            raise StabilityError(_eos_failure(state, rho, e, f), (e.bad,))

        grad_v, grad_T = None, None
        if t.velocity_gradient or t.conduction:
            short = self.neighbours.sublist(self.h)  # the h pairs: a small part of the H list
            grad_v, grad_T = be.gradients(chk.gradient_inputs(
                state.x, state.v, state.m, rho, e.temperature, state.box, state.periodic,
                *short, self.h, t.velocity_gradient, t.conduction, kernel=self.kernel_id,
            ))

        p_short, tau_short, p_long, tau_long_root = be.pressure_parts(
            e.p_rep, e.p_coh, rho_l, grad_v, grad_rl, lap_rl, f.eta, f.eta_v, f.M,
            t.long_range,
        )
        heat_flux = -f.conductivity * grad_T if grad_T is not None else None
        return _Local(rho, rho_l, grad_rl, lap_rl, e, grad_v, grad_T, p_short, tau_short,
                      p_long, tau_long_root, heat_flux)

    def long_density(self, state: State) -> Array:
        """Summation density that enters T: rho_L with H (rho with h without cohesion)."""
        nl = self.neighbours
        nl.update(state.x, state.box, state.periodic)
        rho, rho_l, _, _ = self.backend.densities(chk.density_inputs(
            state.x, state.m, state.box, state.periodic, nl.offsets, nl.nbrs, self.h, self.H,
            self.terms.long_range, False, kernel=self.kernel_id,
        ))
        return rho if rho_l is None else rho_l

    def temperature(self, state: State, rho_long: Array) -> Array:
        """T = (u + a rho_L) / c_v for a given long density."""
        return (state.u + self.fluid.a * rho_long) / self.fluid.c_v

    def internal_energy(self, temperature: Array, rho_long: Array) -> Array:
        """u = c_v T - a rho_L, the inverse of :meth:`temperature`."""
        return self.fluid.c_v * temperature - self.fluid.a * rho_long

    def stable_time_step(self, state: State, fields: Fields) -> dict[str, float]:
        """Stability limits of the explicit scheme (scaled time), by cause.

        ``cfl``: 0.25 h / max(c + |v|) with the repulsive signal speed c;
        ``viscous``: 0.125 h^2 min(rho) / (eta + eta_v);
        ``conductive``: 0.125 h^2 min(rho) c_v / lambda.

        The factors were set for Lucy's kernel.  For another kernel, h is
        replaced by h times :func:`vdwsph.kernels.width_ratio` (its rms
        radius relative to Lucy's at the same support: 0.894, 0.784, 0.707
        for Wendland C2, C4, C6 in 3D), so the limits are those of Lucy's
        kernel of the same resolution.
        """
        return self.time_step_limits(fields.sound_speed, state.v, fields.rho)

    def time_step_limits(self, sound_speed: Array, v: Array, rho: Array) -> dict[str, float]:
        """The limits of :meth:`stable_time_step` from an evaluation's own arrays.

        Every :meth:`evaluate` stores them in :attr:`limits` (with the velocities
        it saw); a max and a min over the particles, a few microseconds per
        thousand particles (benchmarks/results/timestep.md).
        """
        return self._limits(sound_speed, v, rho)[0]

    def _limits(self, sound_speed: Array, v: Array, rho: Array, h: Array | None = None
                ) -> tuple[dict[str, float], dict[str, int]]:
        """The limits and the particle that sets each; ``h``: per-particle supports
        (variable smoothing length) instead of the model's one h."""
        f, t = self.fluid, self.terms
        speed = np.sqrt(np.einsum("ij,ij->i", v, v))
        speed += sound_speed
        if h is not None:
            return self._limits_per_particle(speed, rho, h, v.shape[1])
        h = self.h
        if self.kernel_id != 0:
            h = h * kernels.width_ratio(self.kernel_id, v.shape[1])
        fast = int(speed.argmax())
        limits = {"cfl": 0.25 * h / float(speed[fast])}
        where = {"cfl": fast}
        if t.velocity_gradient or t.conduction:
            thin = int(rho.argmin())
            rho_min = float(rho[thin])
            if t.velocity_gradient:
                limits["viscous"] = 0.125 * h * h * rho_min / (f.eta + f.eta_v)
                where["viscous"] = thin
            if t.conduction:
                limits["conductive"] = 0.125 * h * h * rho_min * f.c_v / f.conductivity
                where["conductive"] = thin
        return limits, where

    def _limits_per_particle(self, speed: Array, rho: Array, h: Array, dim: int
                             ) -> tuple[dict[str, float], dict[str, int]]:
        """:meth:`_limits` with each particle's own support h_i."""
        f, t = self.fluid, self.terms
        if self.kernel_id != 0:
            h = h * kernels.width_ratio(self.kernel_id, dim)
        crossing = h / speed
        fast = int(crossing.argmin())
        limits = {"cfl": 0.25 * float(crossing[fast])}
        where = {"cfl": fast}
        if t.velocity_gradient or t.conduction:
            h2rho = h * h * rho
            thin = int(h2rho.argmin())
            if t.velocity_gradient:
                limits["viscous"] = 0.125 * float(h2rho[thin]) / (f.eta + f.eta_v)
                where["viscous"] = thin
            if t.conduction:
                limits["conductive"] = 0.125 * float(h2rho[thin]) * f.c_v / f.conductivity
                where["conductive"] = thin
        return limits, where


def _backend(backend: str | Backend, threads: int | None) -> Backend:
    """The model's backend instance: made from a name, or the instance given."""
    if isinstance(backend, str):
        return backends.create(backend,
                               choices.DEFAULTS["threads"] if threads is None else threads)
    # An instance, or an object with its methods (a wrapper that times the passes).
    if not (isinstance(backend, Backend) or hasattr(backend, "rates")):
        raise TypeError(f"backend must be a name ({', '.join(backends.NAMES)}) or a "
                        f"vdwsph.backends.Backend instance, got {backend!r}")
    if threads is not None:
        backend.threads = threads
    return backend


def _eos_failure(state: State, rho: Array, e: eos.EOSState, f: Fluid) -> str:
    i = e.bad
    where = f"particle {i} at x = {np.array2string(state.x[i], precision=4)}"
    if not np.isfinite(rho[i]) or not np.isfinite(state.u[i]):
        return (f"step {state.step}: {where} has a non-finite density or energy "
                f"(rho = {rho[i]}, u = {state.u[i]}); reduce the time step")
    if rho[i] * f.b >= 1.0:
        return (f"step {state.step}: {where} reached rho b = {rho[i] * f.b:.4f} >= 1 "
                f"(rho = {rho[i]:.4f}, limit 1/b = {1 / f.b:.4f}), where the repulsion "
                "diverges; use a larger hard-collision distance, heavier particles or a "
                "smaller time step")
    message = (f"step {state.step}: {where} has temperature {e.temperature[i]:.4g} <= 0 "
               f"(u = {state.u[i]:.4g}); reduce the time step or the cooling rate")
    if rho[i] * f.b > 0.9:
        message += (f"; it is at rho b = {rho[i] * f.b:.3f}, close to 1, where the steep "
                    "repulsion lets a fast compression take more energy out of one particle "
                    "than it holds whatever the time step: slow the flow, or add artificial "
                    "viscosity (numerics.av_alpha)")
    return message
