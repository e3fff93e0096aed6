"""Linear waves of the SPH scheme, and fits of a mode's amplitude in time.

Theory for the validation cases of :mod:`validation.terms` (scaled units
throughout: length 2.81 nm, mass 1.247e-23 kg, temperature 562 K, time 1 ns).

**The SPH equations linearised on a perfect lattice.**  Particles of mass m
sit on a simple square (2D) or cubic (3D) lattice of spacing s at rest, with
uniform temperature T.  A displacement xi_j = xi exp(i k.X_j) changes the
summation densities by delta rho = i A(k).xi with

    A(k)   = m sum_j grad W(X_j) sin(k.X_j)            (vector; lattice sums over X_j != 0)
    B(k)   = m sum_j Hess W(X_j) (1 - cos(k.X_j))      (matrix)
    L(k)   = m sum_j grad lapW(X_j) sin(k.X_j)         (vector; the M term's Laplacian)

(each with the kernel of the scale concerned, h or H).  The momentum
equation (PHYSICS.md, eq. 8) then gives xi'' = -D(k) xi with the dynamical
matrix

    D = alpha A_h A_h^T + alpha_L A_h A_H^T + A_H (beta A_H + beta_M L)^T
        + (2 p_s / rho_h^2) B_h + (2 p_L / rho_L^2) B_H

where alpha = d(p_s/rho_h^2)/d rho_h along the adiabat of the energy
equation (eq. 9 gives du = (p_s/rho_h^2) d rho_h + (p_L/rho_L^2) d rho_L, and
T = (u + a rho_L)/c_v), beta = d(p_L/rho_L^2)/d rho_L, beta_M = -M/rho_L,
and alpha_L the small coupling through the temperature of the long pressure
(zero when the lattice sum of lap W vanishes).  A longitudinal wave along a
lattice axis has omega^2 = D_xx.  The same sums give the decay rates of a
shear wave, (eta/rho_h^3) A_x^2, and of a temperature wave,
lambda |A|^2 / (rho_h^3 c_v).

**The continuum limit.**  When the sums become integrals (s -> 0 at fixed
h), A -> -rho k W^(k), B -> rho k k^T W^(k), with W^ the kernel's Fourier
transform, and

    omega^2 = k^2 [c_s^2 W^_h^2 + 2 (p_s/rho) W^_h (1 - W^_h) - 2 a rho W^_H
                   + M rho k^2 W^_H^2]

(c_s^2 = gamma k_b T/(1 - rho b)^2, the repulsive part's adiabatic sound
speed), which tends to the van der Waals adiabatic sound speed
c^2 = (dp/drho)_T + T (dp/dT)_rho^2 / (rho^2 c_v) as k -> 0.  The lattice
sums differ from the integrals by aliasing terms that fall with s/h; the
background-pressure term B carries most of it (a few per cent at s = h/4).

**A perfect square lattice is an unstable equilibrium of this scheme** for
water at h = 2, H = 4 at every 2D state tried: D(k) has negative
eigenvalues for short-wavelength shear modes
(:meth:`LatticeWaves.max_growth_rate`), so round-off grows at a rate of
order 100 per unit time.  Runs on such a lattice must stay shorter than
about 30 e-foldings of that rate.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import curve_fit

from vdwsph import kernels, thermo
from vdwsph.fluid import Fluid

__all__ = [
    "adiabatic_sound_speed",
    "lattice_vectors",
    "kernel_gradient_factor",
    "kernel_laplacian_slope",
    "LatticeSums",
    "lattice_sums",
    "LatticeWaves",
    "continuum_sound_omega",
    "mode_amplitude",
    "OscillationFit",
    "fit_oscillation",
    "DecayFit",
    "fit_decay",
]

Array = NDArray[np.float64]


# ------------------------------------------------------------------ thermodynamics


def adiabatic_sound_speed(fluid: Fluid, rho: float, T: float, rel_step: float = 1e-5) -> float:
    """Adiabatic sound speed c (length/time) of the fluid at (rho, T), from its EOS.

    c^2 = (dp/drho)_T + T (dp/dT)_rho^2 / (rho^2 c_v), the derivatives by
    central differences of :func:`vdwsph.thermo.pressure` (constant c_v).
    """
    dr, dt = rel_step * rho, rel_step * T
    dp_drho = (thermo.pressure(fluid, rho + dr, T) - thermo.pressure(fluid, rho - dr, T)) / (2 * dr)
    dp_dT = (thermo.pressure(fluid, rho, T + dt) - thermo.pressure(fluid, rho, T - dt)) / (2 * dt)
    c2 = float(dp_drho + T * dp_dT**2 / (rho**2 * fluid.c_v))
    if c2 <= 0:
        raise ValueError(f"the state rho = {rho}, T = {T} is not mechanically stable (c^2 = {c2})")
    return math.sqrt(c2)


# ------------------------------------------------------------------ continuum dispersion


def continuum_sound_omega(fluid: Fluid, rho: float, T: float, k: float, h: float, H: float,
                          dim: int) -> float:
    """Angular frequency (1/time) of a sound wave of wavenumber k in the continuum SPH limit.

    omega^2 = k^2 [c_s^2 W^_h^2 + 2 (p_s/rho) W^_h (1 - W^_h) - 2 a rho W^_H
    + M rho k^2 W^_H^2] (module docstring); H is ignored without cohesion.
    """
    f = fluid
    free = 1.0 - rho * f.b
    gamma = 1.0 + f.k_b / f.c_v
    cs2 = gamma * f.k_b * T / free**2
    p_s = rho * f.k_b * T / free
    wh = kernels.fourier_transform(k, h, dim)
    w2 = cs2 * wh**2 + 2.0 * p_s / rho * wh * (1.0 - wh)
    if f.has_cohesion:
        wl = kernels.fourier_transform(k, H, dim)
        w2 += -2.0 * f.a * rho * wl + f.M * rho * k * k * wl**2
    return k * math.sqrt(w2)


# ------------------------------------------------------------------ lattice sums


def lattice_vectors(spacing: float, dim: int, radius: float) -> Array:
    """Vectors X != 0 of the simple square/cubic lattice of ``spacing`` with |X| < radius."""
    n = int(math.ceil(radius / spacing))
    axis = np.arange(-n, n + 1) * spacing
    x = np.array(list(itertools.product(axis, repeat=dim)))
    r = np.sqrt(np.einsum("ij,ij->i", x, x))
    return x[(r > 0) & (r < radius)]


def kernel_gradient_factor(r: ArrayLike, h: float, dim: int) -> Array:
    """F(r) = (dW/dr)/r of Lucy's kernel, so that grad W(X) = F(|X|) X (1/length^(d+2))."""
    q = np.asarray(r, dtype=np.float64) / h
    return np.where(q < 1.0, -12.0 * kernels.normalisation(h, dim) * (1.0 - q) ** 2 / h**2, 0.0)


def kernel_laplacian_slope(r: ArrayLike, h: float, dim: int) -> Array:
    """d(lap W)/dr of Lucy's kernel (1/length^(d+3)).

    lap W = -12 C (1 - q)(d - (d + 2) q)/h^2, so d/dr = -12 C (2 (d + 2) q - 2 d - 2)/h^3.
    """
    q = np.asarray(r, dtype=np.float64) / h
    c = kernels.normalisation(h, dim)
    return np.where(q < 1.0, -12.0 * c * (2.0 * (dim + 2) * q - 2.0 * dim - 2.0) / h**3, 0.0)


@dataclass(frozen=True)
class LatticeSums:
    """Lattice sums of one kernel for one wavevector (see the module docstring).

    Attributes:
        rho: summation density m (W(0) + sum_j W(X_j)) of the lattice.
        lap: lattice sum m (lapW(0) + sum_j lapW(X_j)) (zero in the continuum).
        A: m sum_j grad W(X_j) sin(k.X_j), shape (d,).
        B: m sum_j Hess W(X_j) (1 - cos(k.X_j)), shape (d, d).
        L: m sum_j grad lapW(X_j) sin(k.X_j), shape (d,).
    """

    rho: float
    lap: float
    A: Array
    B: Array
    L: Array


def lattice_sums(k: ArrayLike, spacing: float, mass: float, h: float, dim: int) -> LatticeSums:
    """The sums of :class:`LatticeSums` for wavevector ``k`` on the lattice of ``spacing``."""
    kv = np.asarray(k, dtype=np.float64)
    x = lattice_vectors(spacing, dim, h)
    r = np.sqrt(np.einsum("ij,ij->i", x, x))
    phase = x @ kv
    sin, one_minus_cos = np.sin(phase), 1.0 - np.cos(phase)
    f = kernel_gradient_factor(r, h, dim)
    d2 = kernels.lucy_d2wdr2(r, h, dim)
    outer = x[:, :, None] * x[:, None, :] / (r * r)[:, None, None]
    hess = f[:, None, None] * np.eye(dim)[None] + (d2 - f)[:, None, None] * outer
    slope = kernel_laplacian_slope(r, h, dim) / r
    return LatticeSums(
        rho=mass * float(kernels.lucy(0.0, h, dim) + kernels.lucy(r, h, dim).sum()),
        lap=mass * float(kernels.lucy_laplacian(0.0, h, dim)
                         + kernels.lucy_laplacian(r, h, dim).sum()),
        A=mass * ((f * sin)[:, None] * x).sum(axis=0),
        B=mass * (one_minus_cos[:, None, None] * hess).sum(axis=0),
        L=mass * ((slope * sin)[:, None] * x).sum(axis=0),
    )


@dataclass(frozen=True)
class LatticeWaves:
    """Linear waves of the SPH scheme on a perfect simple lattice at rest (module docstring).

    Attributes:
        fluid: the fluid (scaled units).
        density: nominal mass density m / s^d.
        temperature: the uniform temperature of the particles.
        spacing: lattice spacing s.
        dim: 2 or 3.
        h, H: kernel supports (H is ignored without cohesion).
    """

    fluid: Fluid
    density: float
    temperature: float
    spacing: float
    dim: int
    h: float
    H: float

    @property
    def mass(self) -> float:
        """Particle mass rho s^d."""
        return self.density * self.spacing**self.dim

    def sums(self, k: ArrayLike, long: bool = False) -> LatticeSums:
        """Lattice sums for wavevector ``k`` with the short (h) or long (H) kernel."""
        return lattice_sums(k, self.spacing, self.mass, self.H if long else self.h, self.dim)

    @cached_property
    def rho_short(self) -> float:
        """Summation density of the lattice with kernel h."""
        return self.sums(np.zeros(self.dim)).rho

    def dynamical_matrix(self, k: ArrayLike) -> Array:
        """D(k) (1/time^2) of xi'' = -D xi for displacements xi exp(i k.X) (no transport)."""
        f, T = self.fluid, self.temperature
        s = self.sums(k)
        rho = s.rho
        free = 1.0 - rho * f.b
        p_s = rho * f.k_b * T / free
        dp_drho, dp_dT = f.k_b * T / free**2, rho * f.k_b / free
        alpha = (dp_drho + dp_dT * p_s / (rho**2 * f.c_v)) / rho**2 - 2.0 * p_s / rho**3
        d = alpha * np.outer(s.A, s.A) + (2.0 * p_s / rho**2) * s.B
        if f.has_cohesion:
            g = self.sums(k, long=True)
            rl = g.rho
            p_l = -f.a * rl**2 - f.M * rl * g.lap
            alpha_l = dp_dT * (p_l / rl**2 + f.a) / (f.c_v * rho**2)
            beta = (-2.0 * f.a * rl - f.M * g.lap) / rl**2 - 2.0 * p_l / rl**3
            d += alpha_l * np.outer(s.A, g.A)
            d += np.outer(g.A, beta * g.A - (f.M / rl) * g.L)
            d += (2.0 * p_l / rl**2) * g.B
        return d

    def sound_omega(self, k: float) -> float:
        """Angular frequency of a longitudinal wave of wavenumber k along the x axis."""
        kv = np.zeros(self.dim)
        kv[0] = k
        w2 = self.dynamical_matrix(kv)[0, 0]
        if w2 <= 0:
            raise ValueError(f"no propagating sound wave at k = {k}: omega^2 = {w2}")
        return math.sqrt(w2)

    def transverse_omega2(self, k: float) -> float:
        """omega^2 of a transverse displacement (along y) with k along x: the lattice rigidity."""
        kv = np.zeros(self.dim)
        kv[0] = k
        return float(self.dynamical_matrix(kv)[1, 1])

    def shear_rate(self, k: ArrayLike) -> float:
        """Decay rate (1/time) of a transverse velocity wave v perp k: eta |A|^2 / rho_h^3.

        Valid for k along a lattice axis or diagonal, where A is parallel to k.
        """
        s = self.sums(np.asarray(k, dtype=np.float64))
        return self.fluid.eta * float(s.A @ s.A) / s.rho**3

    def heat_rate(self, k: ArrayLike) -> float:
        """Decay rate (1/time) of a temperature wave at rest: lambda |A|^2 / (rho_h^3 c_v)."""
        s = self.sums(np.asarray(k, dtype=np.float64))
        return self.fluid.conductivity * float(s.A @ s.A) / (s.rho**3 * self.fluid.c_v)

    def max_growth_rate(self, samples: int = 12) -> tuple[float, Array]:
        """Largest growth rate sqrt(-min eig D) (1/time) over a grid of the Brillouin zone.

        The grid has ``samples`` + 1 points from 0 to pi/s on each axis (the
        lattice's symmetry covers the rest).  Returns the rate, 0 when no
        sampled mode is unstable, and the wavevector where it is largest.
        """
        axis = np.linspace(0.0, np.pi / self.spacing, samples + 1)
        worst, where = 0.0, np.zeros(self.dim)
        for kv in itertools.product(axis, repeat=self.dim):
            if not any(kv):
                continue
            d = self.dynamical_matrix(np.array(kv))
            lowest = float(np.linalg.eigvalsh(0.5 * (d + d.T)).min())
            if lowest < worst:
                worst, where = lowest, np.array(kv)
        return math.sqrt(-worst) if worst < 0 else 0.0, where


# ------------------------------------------------------------------ mode amplitudes and fits


def mode_amplitude(x: Array, values: Array, k: float, axis: int = 0) -> float:
    """(2/N) sum_i (values_i - mean) sin(k x_i): the amplitude of a sin(k x) profile.

    The mean is subtracted so that a uniform background (the temperature T0
    of a temperature wave) does not leak into the mode once the particles
    have moved off their lattice sites.
    """
    dev = values - values.mean()
    return 2.0 / len(values) * float(np.dot(dev, np.sin(k * x[:, axis])))


@dataclass(frozen=True)
class OscillationFit:
    """Least-squares fit y = A cos(omega t + phi).

    Attributes: omega (1/time), omega_error (its standard error), amplitude,
    phase, residual (rms misfit / |A|).
    """

    omega: float
    omega_error: float
    amplitude: float
    phase: float
    residual: float

    def __call__(self, t: ArrayLike) -> Array:
        return self.amplitude * np.cos(self.omega * np.asarray(t) + self.phase)


def _crossing_frequency(t: Array, y: Array) -> float:
    """Angular frequency from the mean spacing of the zero crossings of y(t)."""
    s = np.flatnonzero(np.sign(y[1:]) != np.sign(y[:-1]))
    if len(s) < 2:
        raise ValueError("fewer than two zero crossings: run at least one period")
    tc = t[s] - y[s] * (t[s + 1] - t[s]) / (y[s + 1] - y[s])
    return math.pi / float(np.mean(np.diff(tc)))


def fit_oscillation(t: ArrayLike, y: ArrayLike) -> OscillationFit:
    """Fit y = A cos(omega t + phi) (no offset, no decay), started from the zero crossings."""
    t, y = np.asarray(t, dtype=np.float64), np.asarray(y, dtype=np.float64)
    w0 = _crossing_frequency(t, y)
    c, s = np.cos(w0 * t), np.sin(w0 * t)
    (ac, as_), *_ = np.linalg.lstsq(np.stack([c, s], axis=1), y, rcond=None)
    p0 = [math.hypot(ac, as_), w0, math.atan2(-as_, ac)]

    def model(tt: Array, a: float, w: float, phi: float) -> Array:
        return a * np.cos(w * tt + phi)

    p, cov = curve_fit(model, t, y, p0=p0)
    residual = float(np.sqrt(np.mean((y - model(t, *p)) ** 2)) / abs(p[0]))
    return OscillationFit(float(p[1]), float(np.sqrt(cov[1, 1])), float(p[0]), float(p[2]),
                          residual)


@dataclass(frozen=True)
class DecayFit:
    """Least-squares fit y = A exp(-rate t) over the samples used.

    Attributes: rate (1/time), rate_error (standard error), amplitude,
    residual (rms misfit / |A|), t_end (last time used).
    """

    rate: float
    rate_error: float
    amplitude: float
    residual: float
    t_end: float

    def __call__(self, t: ArrayLike) -> Array:
        return self.amplitude * np.exp(-self.rate * np.asarray(t))


def fit_decay(t: ArrayLike, y: ArrayLike, floor: float = 0.05) -> DecayFit:
    """Fit y = A exp(-rate t) to the samples until |y| first falls below floor |y(0)|."""
    t, y = np.asarray(t, dtype=np.float64), np.asarray(y, dtype=np.float64)
    below = np.flatnonzero(np.abs(y) < floor * abs(y[0]))
    stop = int(below[0]) if len(below) else len(y)
    if stop < 4:
        raise ValueError("the amplitude decays below the floor within three samples")
    t, y = t[:stop], y[:stop]
    slope = np.polyfit(t, np.log(np.abs(y)), 1)[0]

    def model(tt: Array, a: float, rate: float) -> Array:
        return a * np.exp(-rate * tt)

    p, cov = curve_fit(model, t, y, p0=[y[0], -slope])
    residual = float(np.sqrt(np.mean((y - model(t, *p)) ** 2)) / abs(p[0]))
    return DecayFit(float(p[1]), float(np.sqrt(cov[1, 1])), float(p[0]), residual, float(t[-1]))
