"""Planar interface theory of the SPH model itself: gradient coefficients and a mean-field solver.

The SPH model's cohesion is a pair potential.  With P_L / rho_L^2 = -a the
long-range acceleration is 2 a sum_j m_j grad_i W(r_ij, H), the force of the
potential energy V = -a sum_i sum_j m_i m_j W(r_ij, H).  In the continuum,
with rho(x) the mass per volume and the moment <r^2>_H = int r^2 W(r, H) d^d r
(H^2/4 in 3D, 5 H^2/28 in 2D for Lucy's kernel),

    V = -a int int rho(x) rho(x') W_H(x - x') dx dx'
      ~= -a int rho^2 dx + a (<r^2>_H / (2d)) int |grad rho|^2 dx,

so the smoothing of the cohesion adds the gradient coefficient

    M_H = a <r^2>_H / d              (a H^2/12 in 3D, 5 a H^2/56 in 2D)

to M in square-gradient theory: M_total = M + M_H
(:func:`cohesive_gradient_coefficient`).

The repulsion is smoothed too, over h.  At a fixed temperature the SPH
forces are those of the free energy sum_i m_i psi(rho_i), rho_i the
summation density with kernel h and psi(rho) = k_b T [ln(rho/(1 - rho b)) - 1]
(d psi/d rho = p_rep/rho^2).  In the continuum that is int rho psi(W_h * rho),
and its gradient expansion adds

    K_h(rho) = -(<r^2>_h / d) k_b T b / (1 - rho b)^2

(:func:`repulsive_gradient_coefficient`): negative, and not small in a dense
liquid (at T = 1 and rho = 1 it is -37% of M_H for h = 2, H = 4), since
k_b T b/(1 - rho b)^2 grows far beyond a there.  The local theory with the
density-dependent coefficient K(rho) = M + M_H + K_h(rho) gives
:func:`local_tension` and :func:`local_width`.

K(rho_l) is negative when H / h is below :func:`stiffness_ratio`, which
depends on T only (for one kernel shape on both scales, M aside): 1.81 at
T = 0.7 and 1.41 at T = 0.9 for water.  The uniform liquid then gains free
energy from density waves about a kernel long, and well below that ratio
the planar mean field has no smooth solution: in 3D with Wendland C4,
h = 2.2 and T = 0.7 it converges from H = 3.5 on (K(rho_l) = -1.3e4) and
not at H = 3 (K(rho_l) = -2.6e4), where band-limited solutions depend on
the band and their liquid's pressure misses the vapour's.

Both expansions need the interface to be wide compared with the kernels.
:func:`solve_planar` avoids them: it minimises, for a periodic planar profile
rho(z) of fixed mass, the model's continuum free energy per area

    F = int rho psi(rho_h) dz - a int rho (W_H * rho) dz + (M/2) int (d rho_L/dz)^2 dz,
    rho_h = W_h * rho,   rho_L = W_H * rho,

with the kernels projected on the normal (convolutions done exactly in
Fourier space: the projected kernel's transform is the d-dimensional
transform of W at k along z, :func:`vdwsph.kernels.fourier_transform`).
The square-gradient term is written with the long density rho_L, on which
the SPH Korteweg tensor is built; it is about 1% of M_total, so this choice
moves sigma by well under 1%.  Newton's method
with the mass constraint and the mirror symmetry of the slab (which fixes
its position) solves the Euler-Lagrange equation

    psi(rho_h) + W_h * (rho psi'(rho_h)) - 2 a W_H * rho - M W_H * rho_L'' = mu

to a residual below 1e-7 k_b T.  Lucy's kernel is not positive definite in
2D and 3D, and at wavelengths of about a particle spacing the continuum is
unstable (:func:`kernel_first_zero`); the solver keeps the modes below
k h = 7.9 (2D) or 4.8 (3D).  For T >= 0.8 sigma moves by less than 2e-3 when
that band is narrowed to 0.8 of it; at T = 0.7 by 0.1% in 2D but 2-3% in 3D;
further down the interface is as sharp as the band and the solution depends on
it (the liquid and vapour pressures ``PlanarProfile.pressure`` and
``pressure_vapour`` then disagree).  The
surface tension is the excess grand potential per area and interface,
sigma = (F - mu m_A + p L) / 2.

Scaled units throughout (length 2.81 nm, density mass/length^d, pressure
energy/length^d, tension energy/length^(d-1)).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.sparse.linalg import LinearOperator, cg

from vdwsph import kernels, thermo
from vdwsph.fluid import Fluid

__all__ = [
    "kernel_second_moment",
    "cohesive_gradient_coefficient",
    "effective_gradient_coefficient",
    "repulsive_gradient_coefficient",
    "gradient_stiffness",
    "stiffness_ratio",
    "local_tension",
    "local_width",
    "kernel_first_zero",
    "PlanarProfile",
    "solve_planar",
    "ten_ninety_width",
]

Array = NDArray[np.float64]


# ------------------------------------------------------------------ gradient coefficients


def kernel_second_moment(support: float, dim: int, kernel: str = "lucy") -> float:
    """<r^2> = int r^2 W(r, support) d^d r of ``kernel`` (Lucy's by default), by quadrature."""
    shell = {1: lambda r: 2.0, 2: lambda r: 2 * np.pi * r, 3: lambda r: 4 * np.pi * r * r}[dim]
    w = lambda r: float(kernels.value(r, support, dim, kernel))  # noqa: E731
    value, _ = quad(lambda r: r * r * shell(r) * w(r),
                    0.0, support, epsabs=0.0, epsrel=1e-13)
    return value


def cohesive_gradient_coefficient(fluid: Fluid, H: float, dim: int,
                                  kernel: str = "lucy") -> float:
    """M_H = a <r^2>_H / d: the gradient coefficient of the H-smoothed cohesion (units of M)."""
    return fluid.a * kernel_second_moment(H, dim, kernel) / dim


def effective_gradient_coefficient(fluid: Fluid, H: float, dim: int,
                                   kernel: str = "lucy") -> float:
    """M_total = M + M_H, the coefficient square-gradient theory needs for the SPH model."""
    return fluid.M + cohesive_gradient_coefficient(fluid, H, dim, kernel)


def repulsive_gradient_coefficient(fluid: Fluid, rho: ArrayLike, T: float, h: float,
                                   dim: int, kernel: str = "lucy") -> Array:
    """K_h(rho) = -(<r^2>_h / d) k_b T b / (1 - rho b)^2 of the h-smoothed repulsion."""
    r = np.asarray(rho, dtype=np.float64)
    return (-(kernel_second_moment(h, dim, kernel) / dim) * fluid.k_b * T * fluid.b
            / (1 - r * fluid.b)**2)


def gradient_stiffness(fluid: Fluid, rho: ArrayLike, T: float, h: float, H: float,
                       dim: int, kernel: str = "lucy") -> Array:
    """K(rho) = M + M_H + K_h(rho): the gradient coefficient of the smoothed model at rho.

    Negative when the repulsion's smoothing over h outweighs the cohesion's
    over H.  In the dense liquid that happens for H / h below
    :func:`stiffness_ratio`: the uniform liquid then gains free energy from
    density waves of about a kernel's length, and the planar mean field has
    no smooth profile once K(rho_l) is well below zero (:func:`solve_planar`
    names it when it fails).  Units of M (energy length^(d+2) / mass^2).
    """
    return (effective_gradient_coefficient(fluid, H, dim, kernel)
            + repulsive_gradient_coefficient(fluid, rho, T, h, dim, kernel))


def stiffness_ratio(fluid: Fluid, T: float, h: float, dim: int, kernel: str = "lucy") -> float:
    """The H / h at which K(rho_l) = 0 at the binodal liquid of T, both scales with ``kernel``.

    From K = M + (<r^2>_1 / d)(a H^2 - k_b T b h^2 / (1 - rho_l b)^2) = 0 with
    <r^2>_1 the kernel's second moment at unit support: H/h = sqrt(k_b T b /
    (a (1 - rho_l b)^2) - M d / (a <r^2>_1 h^2)) (0 when M alone keeps K > 0).
    """
    rho_l = float(thermo.binodal(fluid, T)[1])
    moment = kernel_second_moment(1.0, dim, kernel)
    x = (fluid.k_b * T * fluid.b / (fluid.a * (1 - rho_l * fluid.b) ** 2)
         - fluid.M * dim / (fluid.a * moment * h * h))
    return float(np.sqrt(max(x, 0.0)))


def _coefficient(fluid: Fluid, T: float, H: float, dim: int, h: float | None,
                 kernel: str = "lucy"):
    m_total = effective_gradient_coefficient(fluid, H, dim, kernel)
    if h is None:
        return lambda r: m_total
    return lambda r: m_total + float(repulsive_gradient_coefficient(fluid, r, T, h, dim, kernel))


def local_tension(fluid: Fluid, T: float, H: float, dim: int, h: float | None = None,
                  kernel: str = "lucy") -> float:
    """Square-gradient tension int sqrt(2 K(rho) dOmega(rho)) drho (energy/length^(d-1)).

    K = M_total, plus K_h(rho) when ``h`` is given; NaN where K is not
    positive over the whole density range (the expansion has failed).
    """
    rho_v, rho_l, _ = thermo.binodal(fluid, T)
    k = _coefficient(fluid, T, H, dim, h, kernel)
    if min(k(rho_v), k(rho_l)) <= 0:
        return float("nan")
    value, _ = quad(lambda r: np.sqrt(2 * k(r) * max(float(
        thermo.grand_potential_excess(fluid, r, T)), 0.0)), rho_v, rho_l,
        epsabs=0.0, epsrel=1e-10, limit=200)
    return value


def local_width(fluid: Fluid, T: float, H: float, dim: int, h: float | None = None,
                kernel: str = "lucy") -> float:
    """10-90 thickness of the square-gradient profile with K(rho) (see :func:`local_tension`)."""
    rho_v, rho_l, _ = thermo.binodal(fluid, T)
    k = _coefficient(fluid, T, H, dim, h, kernel)
    if min(k(rho_v), k(rho_l)) <= 0:
        return float("nan")
    span = rho_l - rho_v
    value, _ = quad(lambda r: np.sqrt(k(r) / (2 * float(
        thermo.grand_potential_excess(fluid, r, T)))),
        rho_v + 0.1 * span, rho_v + 0.9 * span, epsabs=0.0, epsrel=1e-10, limit=200)
    return value


# ------------------------------------------------------------------ planar mean field


@dataclass(frozen=True)
class PlanarProfile:
    """Mean-field planar slab of the SPH model's continuum (see the module docstring).

    Attributes:
        z: cell centres (dz/2, 3 dz/2, ...) of the periodic box (length).
        rho: mass per volume rho(z); the liquid is centred at L/2.
        rho_short: rho_h = W_h * rho, the summation density with kernel h.
        rho_long: rho_L = W_H * rho.
        mu: chemical potential per mass (uniform to the residual), without
            the term c_v T (1 - ln T) of :func:`vdwsph.thermo.chemical_potential`.
        pressure: pressure of the uniform liquid at this mu (EOS).
        pressure_vapour: pressure of the uniform vapour at this mu; it is
            the one in sigma (the vapour branch is the well-conditioned one).
            The two agree when the mass puts both phases near coexistence.
        tension: sigma per interface (energy/length^(d-1)).
        residual: max |delta F/delta rho - mu| at the solution (projected on the
            allowed changes; energy per mass).
        length: box length L.
    """

    z: Array
    rho: Array
    rho_short: Array
    rho_long: Array
    mu: float
    pressure: float
    pressure_vapour: float
    tension: float
    residual: float
    length: float


def kernel_first_zero(support: float, dim: int, kernel: str = "lucy") -> float:
    """Smallest k > 0 where the transform of ``kernel`` changes sign (1/length; inf if none).

    Lucy's kernel (Wendland's phi_{2,1}) is positive definite in 1D only: in
    2D and 3D its transform has negative lobes, the first from k h = 15.79
    (2D) and 9.56 (3D).  A uniform continuum with the h-smoothed repulsion is
    then unstable in narrow bands of wavelengths of about a particle
    spacing; the planar solver keeps only modes below half this k.  The
    Wendland kernels are positive definite in 1, 2 and 3D: no zero (inf).
    """
    return _first_zero_kh(dim, kernels.kernel_name(kernel)) / support


@functools.cache
def _first_zero_kh(dim: int, kernel: str = "lucy") -> float:
    """First sign change of hat W(k) in units of 1/h (inf when there is none below 40/h)."""
    k = np.linspace(0.5, 40.0, 800)
    w = kernels.fourier_transform(k, 1.0, dim, kernel=kernel)
    change = np.flatnonzero(np.diff(np.sign(w)) != 0)
    if len(change) == 0:
        return float("inf")
    lo, hi = k[change[0]], k[change[0] + 1]
    return float(brentq(lambda x: kernels.fourier_transform(x, 1.0, dim, kernel=kernel), lo, hi,
                        xtol=1e-12))


_BAND = 0.5
"""Modes kept by the planar solver: k < _BAND kernel_first_zero(h) (k h < 7.9 in 2D,
< 4.8 in 3D).  Lucy's kernel is not positive definite in 2D and 3D, and closer to the
zero the continuum has directions of negative curvature localised in the interface
(k h ~ 9.6 in 2D): there the model's continuum minimiser is not a smooth profile.  At
0.5 the second variation at the solution is positive (tested), and the profile of an
interface several kernels wide has no content left at those k."""


class _Functional:
    """The discretised free energy per area, its gradient and Hessian products.

    Profiles are kept mirror-symmetric about L/2 and band-limited to
    k < _BAND kernel_first_zero(h): :meth:`project` is the orthogonal projector on
    the allowed changes (it also removes the mean, which fixes the mass).
    """

    def __init__(self, fluid: Fluid, T: float, h: float, H: float, dim: int, n: int,
                 length: float, kernel: str = "lucy"):
        self.kt, self.a, self.b, self.M = fluid.k_b * T, fluid.a, fluid.b, fluid.M
        self.dz = length / n
        k = 2 * np.pi * np.fft.rfftfreq(n, self.dz)
        self.wh = kernels.fourier_transform(k, h, dim, kernel=kernel)
        self.wH = kernels.fourier_transform(k, H, dim, kernel=kernel)
        self.k2 = k * k
        self.keep = k < _BAND * kernel_first_zero(h, dim, kernel)
        self.linear = -2 * self.a * self.wH + self.M * self.k2 * self.wH**2
        # Preconditioner: the inverse curvature of the uniform liquid, mode by mode.
        rho_l = float(thermo.binodal(fluid, T)[1])
        lam = (2 * self.dpsi(rho_l) * self.wh + rho_l * self.d2psi(rho_l) * self.wh**2
               + self.linear)
        self.inverse = np.where(self.keep, 1.0 / np.maximum(lam, 1e-3 * lam[0]), 0.0)
        self.inverse[0] = 0.0

    def conv(self, x: Array, w: Array) -> Array:
        return np.fft.irfft(np.fft.rfft(x) * w, n=len(x))

    def project(self, x: Array) -> Array:
        fk = np.fft.rfft(0.5 * (x + x[::-1]))
        fk[0] = 0.0
        fk[~self.keep] = 0.0
        return np.fft.irfft(fk, n=len(x))

    def band_limit(self, x: Array) -> Array:
        """x without the modes the solver leaves out, mean kept."""
        fk = np.fft.rfft(x)
        fk[~self.keep] = 0.0
        return np.fft.irfft(fk, n=len(x))

    def precondition(self, x: Array) -> Array:
        return np.fft.irfft(np.fft.rfft(0.5 * (x + x[::-1])) * self.inverse, n=len(x))

    def psi(self, r: ArrayLike) -> Array:
        return self.kt * (np.log(r / (1 - r * self.b)) - 1)

    def dpsi(self, r: ArrayLike) -> Array:
        return self.kt / (r * (1 - r * self.b))

    def d2psi(self, r: ArrayLike) -> Array:
        x = r * self.b
        return self.kt * (2 * x - 1) / (r * r * (1 - x) ** 2)

    def valid(self, rho: Array) -> bool:
        rh = self.conv(rho, self.wh)
        return bool(np.all(rho > 0) and np.all(rh > 0) and np.all(rh * self.b < 1))

    def energy(self, rho: Array) -> float:
        """F per area (energy/length^(d-1))."""
        rh = self.conv(rho, self.wh)
        fk = np.fft.rfft(rho)
        rl = np.fft.irfft(fk * self.wH, n=len(rho))
        grad2 = np.fft.irfft(1j * np.sqrt(self.k2) * fk * self.wH, n=len(rho)) ** 2
        dens = rho * self.psi(rh) - self.a * rho * rl + 0.5 * self.M * grad2
        return float(dens.sum() * self.dz)

    def gradient(self, rho: Array) -> Array:
        """delta F / delta rho(z) (energy per mass)."""
        rh = self.conv(rho, self.wh)
        return (self.psi(rh) + self.conv(rho * self.dpsi(rh), self.wh)
                + self.conv(rho, self.linear))

    def hessian(self, rho: Array):
        """The second variation at rho as a function of the change eta."""
        rh = self.conv(rho, self.wh)
        d1, d2 = self.dpsi(rh), rho * self.d2psi(rh)

        def apply(eta: Array) -> Array:
            ek = np.fft.rfft(eta)
            eh = np.fft.irfft(ek * self.wh, n=len(eta))
            out = d1 * eh + self.conv(eta * d1 + d2 * eh, self.wh)
            return out + np.fft.irfft(ek * self.linear, n=len(eta))

        return apply


def _initial_profile(fluid: Fluid, T: float, z: Array, length: float, mass_per_area: float,
                     width: float) -> Array:
    """Two tanh interfaces between the binodal densities, holding the given mass."""
    rho_v, rho_l, _ = thermo.binodal(fluid, T)
    w = width / (2 * np.arctanh(0.8))

    def profile(half: float) -> Array:
        return rho_v + 0.5 * (rho_l - rho_v) * (np.tanh((z - 0.5 * length + half) / w)
                                                - np.tanh((z - 0.5 * length - half) / w))

    dz = z[1] - z[0]
    half = brentq(lambda s: profile(s).sum() * dz - mass_per_area, 1e-6, 0.5 * length - 1e-6)
    return profile(half)


def solve_planar(
    fluid: Fluid, T: float, h: float, H: float, dim: int, length: float,
    mass_per_area: float | None = None, dz: float = 0.1, tol: float = 1e-7,
    max_iter: int = 60, kernel: str = "lucy",
) -> PlanarProfile:
    """Minimise the model's continuum free energy for a periodic slab (module docstring).

    Args:
        fluid, T: the fluid and temperature (T < T_c).
        h, H: kernel supports of the repulsion and of the cohesion.
        dim: dimension of the SPH model (2 or 3) whose kernels are projected.
        length: period L along the normal; it must hold two interfaces and
            bulk phases (several interface widths).
        mass_per_area: mass per transverse area; default: the liquid at the
            binodal over half the box and vapour over the rest.
        dz: grid spacing (length); the cell count is rounded to an even number.
        tol: Newton stops when the projected max |delta F/delta rho - mu| < tol k_b T.
        kernel: the kernel of both scales (:data:`vdwsph.kernels.KERNELS`).

    Raises RuntimeError when Newton's method does not converge.
    """
    n = 2 * max(8, round(length / dz / 2))
    z = (np.arange(n) + 0.5) * length / n
    rho_v, rho_l, _ = thermo.binodal(fluid, T)
    if mass_per_area is None:
        mass_per_area = 0.5 * (rho_v + rho_l) * length
    fn = _Functional(fluid, T, h, H, dim, n, length, kernel)
    width = local_width(fluid, T, H, dim, kernel=kernel)
    rho = fn.band_limit(_initial_profile(fluid, T, z, length, mass_per_area, width))
    residual = np.inf
    try:
        for _ in range(max_iter):
            g = fn.project(fn.gradient(rho))
            residual = float(np.abs(g).max())
            if residual < tol * fn.kt:
                break
            rho = _newton_step(fn, rho, g)
        else:
            raise RuntimeError(f"planar mean-field solver did not converge at T = {T} "
                               f"(residual {residual / fn.kt:.3g} k_b T)")
    except RuntimeError as exc:
        raise RuntimeError(f"{exc}{_why_no_profile(fluid, T, h, H, dim, kernel)}") from None
    mu = float(fn.gradient(rho).mean())
    p_l = _bulk_pressure(fluid, T, mu, liquid=True)
    p_v = _bulk_pressure(fluid, T, mu, liquid=False)
    omega = fn.energy(rho) - mu * float(rho.sum() * fn.dz)
    tension = 0.5 * (omega + p_v * length)
    return PlanarProfile(z, rho, fn.conv(rho, fn.wh), fn.conv(rho, fn.wH), mu, p_l, p_v,
                         tension, residual, length)


def _why_no_profile(fluid: Fluid, T: float, h: float, H: float, dim: int, kernel: str) -> str:
    """The reason a planar solution can be missing, when it applies ('' otherwise)."""
    rho_l = float(thermo.binodal(fluid, T)[1])
    stiffness = float(gradient_stiffness(fluid, rho_l, T, h, H, dim, kernel))
    if stiffness >= 0:
        return ""
    return (f"; the liquid's gradient stiffness K(rho_l) = M + M_H + K_h is {stiffness:.3g} < 0 "
            f"(H/h = {H / h:.3g}, K = 0 at H/h = {stiffness_ratio(fluid, T, h, dim, kernel):.3g}):"
            " the repulsion's smoothing over h outweighs the cohesion's over H and the "
            "continuum has no smooth planar interface")


def _bulk_pressure(fluid: Fluid, T: float, mu: float, liquid: bool) -> float:
    """Pressure of the uniform phase (liquid or vapour branch) at chemical potential mu.

    mu is the functional's: psi + rho psi' - 2 a rho, thermo's chemical
    potential without its term c_v T (1 - ln T), which F leaves out.
    """
    shift = fluid.c_v * T * (1 - np.log(T))
    low, high = (float(x) for x in thermo.spinodal(fluid, T))
    lo, hi = (high, (1 - 1e-12) / fluid.b) if liquid else (1e-12 * low, low)
    rho = brentq(lambda r: float(thermo.chemical_potential(fluid, r, T)) - shift - mu, lo, hi,
                 xtol=1e-15, rtol=1e-14)
    return float(thermo.pressure(fluid, rho, T))


def _newton_step(fn: _Functional, rho: Array, g: Array) -> Array:
    """One preconditioned Newton step in the allowed subspace, with Armijo backtracking.

    When the step is not a descent direction or backtracking fails, the
    Hessian is shifted (Levenberg) and the step recomputed.
    """
    hess = fn.hessian(rho)
    n = len(rho)
    precond = LinearOperator((n, n), matvec=fn.precondition, dtype=np.float64)
    shift = 0.0
    e0 = fn.energy(rho)
    for _ in range(30):
        op = LinearOperator((n, n), dtype=np.float64,
                            matvec=lambda x, s=shift: fn.project(hess(fn.project(x)) + s * x))
        step, _ = cg(op, -g, rtol=1e-6, atol=1e-10 * fn.kt, maxiter=2 * n, M=precond)
        step = fn.project(step)
        slope = fn.dz * float(step @ g)
        t = 1.0
        while slope < 0.0 and t > 1e-8:
            trial = rho + t * step
            if fn.valid(trial) and (fn.energy(trial) <= e0 + 1e-4 * t * slope
                                    or _smaller(fn, trial, g)):
                return trial
            t *= 0.5
        shift = max(10 * shift, 1e-3 * float(fn.inverse[1]) ** -1)
    raise RuntimeError("planar mean-field solver: no descent step found")


def _smaller(fn: _Functional, trial: Array, g: Array) -> bool:
    """Near the solution energy changes drown in round-off: accept a smaller residual."""
    return float(np.abs(fn.project(fn.gradient(trial))).max()) < 0.5 * float(np.abs(g).max())


def ten_ninety_width(z: ArrayLike, rho: ArrayLike, rho_v: float, rho_l: float) -> float:
    """10-90 thickness of a monotonic rise from rho_v to rho_l sampled at increasing z.

    The 10% and 90% crossings are found by linear interpolation (first
    crossing of each level from the vapour side).
    """
    zz, rr = np.asarray(z, dtype=np.float64), np.asarray(rho, dtype=np.float64)
    if rho_l < rho_v:
        raise ValueError("rho_l must exceed rho_v")

    def crossing(level: float) -> float:
        k = int(np.argmax(rr >= level))
        if k == 0 or rr[k] < level:
            raise ValueError(f"the profile does not cross {level:.4g}")
        return float(zz[k - 1] + (level - rr[k - 1]) * (zz[k] - zz[k - 1]) / (rr[k] - rr[k - 1]))

    span = rho_l - rho_v
    return crossing(rho_v + 0.9 * span) - crossing(rho_v + 0.1 * span)
