"""Thermodynamics of the van der Waals square-gradient fluid (scaled units).

Equation of state and energy (per unit mass):

    p(rho, T) = rho k_b T / (1 - rho b) - a rho^2
    u(rho, T) = c_v T - a rho

Helmholtz free energy per unit volume, consistent with both:

    f(rho, T) = rho k_b T [ln(rho / (1 - rho b)) - 1] - a rho^2 + rho c_v T (1 - ln T)

(p = rho df/drho - f, u = -T^2 d(f/T)/dT / rho).  f is defined up to a term
rho g(T) (the entropy reference); such a term shifts the chemical potential
mu = df/drho by g(T) and changes no pressure, coexistence density, profile or
tension.

Critical point (dp/drho = d2p/drho2 = 0): T_c = 8a/(27 b k_b), rho_c = 1/(3b),
p_c = a/(27 b^2).  Below T_c the spinodal (dp/drho = 0) is found in closed form
and the binodal by Maxwell's equal-area construction, solved with brentq over
the pressure between the spinodal pressures.

Square-gradient theory of a planar interface at coexistence adds (M/2)|grad rho|^2
to f.  With the grand-potential density relative to coexistence

    dOmega(rho) = f(rho) - f(rho_v) - mu_coex (rho - rho_v)     (>= 0, zero at rho_v, rho_l)

the profile obeys (M/2) rho'(z)^2 = dOmega(rho) and the surface tension is

    sigma = integral_{rho_v}^{rho_l} sqrt(2 M dOmega(rho)) drho = M integral rho'(z)^2 dz.

Functions accept scalar or array temperatures (and densities where it makes
sense), broadcast them, and return arrays of the broadcast shape (NumPy
scalars for scalar input).  Bad input raises ``ValueError`` saying what is wrong.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy  # its submodules load on first use: a run that needs no theory skips them
from numpy.typing import ArrayLike, NDArray

from vdwsph.fluid import Fluid

__all__ = [
    "pressure",
    "temperature",
    "internal_energy",
    "helmholtz_density",
    "chemical_potential",
    "critical_point",
    "spinodal",
    "binodal",
    "grand_potential_excess",
    "surface_tension",
    "interface_profile",
    "interface_width",
]

Array = NDArray[np.float64]
ScalarOrArray = float | Array

_BRENT = {"xtol": 1e-300, "rtol": 4 * np.finfo(float).eps, "maxiter": 200}


# ----------------------------------------------------------------------------- validation


def _temperatures(T: ArrayLike) -> Array:
    t = np.asarray(T, dtype=np.float64)
    bad = ~(np.isfinite(t) & (t > 0))
    if bad.any():
        raise ValueError(f"temperature must be positive and finite, got T = {t[bad].flat[0]}")
    return t


def _densities(fluid: Fluid, rho: ArrayLike) -> Array:
    r = np.asarray(rho, dtype=np.float64)
    bad = ~(np.isfinite(r) & (r > 0) & (r * fluid.b < 1))
    if bad.any():
        limit = f"1/b = {1 / fluid.b:.6g}" if fluid.b > 0 else "infinity (b = 0)"
        raise ValueError(
            f"density rho = {r[bad].flat[0]:.6g} is outside (0, {limit}); "
            "the van der Waals repulsion diverges at rho b = 1"
        )
    return r


def _require_transition(fluid: Fluid) -> None:
    if fluid.a <= 0 or fluid.b <= 0:
        raise ValueError(
            f"a liquid-vapour transition needs a > 0 and b > 0; this fluid has "
            f"a = {fluid.a:.6g}, b = {fluid.b:.6g}"
        )


def _subcritical(fluid: Fluid, T: ArrayLike) -> Array:
    _require_transition(fluid)
    t = _temperatures(T)
    t_c = critical_point(fluid)[0]
    hot = t >= t_c
    if hot.any():
        raise ValueError(
            f"T = {t[hot].flat[0]:.6g} is at or above the critical temperature "
            f"T_c = {t_c:.6g}; there is no liquid-vapour coexistence"
        )
    return t


def _scalar(x: Array) -> ScalarOrArray:
    return x[()] if x.ndim == 0 else x


def _map(func: Callable[[float], tuple[float, ...]], t: Array, n_out: int) -> list[Array]:
    """Apply a scalar function of T elementwise, returning ``n_out`` arrays shaped like t."""
    out = [np.empty(t.shape) for _ in range(n_out)]
    for index in np.ndindex(t.shape):
        for arr, value in zip(out, func(float(t[index])), strict=True):
            arr[index] = value
    return out


# ------------------------------------------------------------------- equation of state


def pressure(fluid: Fluid, rho: ArrayLike, T: ArrayLike) -> ScalarOrArray:
    """p = rho k_b T / (1 - rho b) - a rho^2 (scaled pressure, unit 4438 Pa)."""
    r, t = _densities(fluid, rho), _temperatures(T)
    return _scalar(np.asarray(r * fluid.k_b * t / (1 - r * fluid.b) - fluid.a * r**2))


def temperature(fluid: Fluid, u: ArrayLike, rho: ArrayLike) -> ScalarOrArray:
    """T = (u + a rho) / c_v from specific internal energy u and (long-range) density rho."""
    r = _densities(fluid, rho)
    t = np.asarray((np.asarray(u, dtype=np.float64) + fluid.a * r) / fluid.c_v)
    bad = ~(np.isfinite(t) & (t > 0))
    if bad.any():
        raise ValueError(
            f"internal energy too low: u + a rho must be positive, got T = {t[bad].flat[0]:.6g}"
        )
    return _scalar(t)


def internal_energy(fluid: Fluid, rho: ArrayLike, T: ArrayLike) -> ScalarOrArray:
    """u = c_v T - a rho (scaled specific energy, unit 7.896e6 J/kg)."""
    r, t = _densities(fluid, rho), _temperatures(T)
    return _scalar(np.asarray(fluid.c_v * t - fluid.a * r))


def helmholtz_density(fluid: Fluid, rho: ArrayLike, T: ArrayLike) -> ScalarOrArray:
    """Helmholtz free energy per volume f(rho, T) (module docstring; scaled pressure units)."""
    r, t = _densities(fluid, rho), _temperatures(T)
    ideal = r * fluid.k_b * t * (np.log(r / (1 - r * fluid.b)) - 1)
    return _scalar(np.asarray(ideal - fluid.a * r**2 + r * fluid.c_v * t * (1 - np.log(t))))


def chemical_potential(fluid: Fluid, rho: ArrayLike, T: ArrayLike) -> ScalarOrArray:
    """mu = df/drho per unit mass (scaled specific energy units).

    mu = k_b T [ln(rho/(1 - rho b)) + rho b/(1 - rho b)] - 2 a rho + c_v T (1 - ln T).
    """
    r, t = _densities(fluid, rho), _temperatures(T)
    x = r * fluid.b
    mu = fluid.k_b * t * (np.log(r / (1 - x)) + x / (1 - x)) - 2 * fluid.a * r
    return _scalar(np.asarray(mu + fluid.c_v * t * (1 - np.log(t))))


# ----------------------------------------------------------------------- phase diagram


def critical_point(fluid: Fluid) -> tuple[float, float, float]:
    """(T_c, rho_c, p_c) = (8a/(27 b k_b), 1/(3b), a/(27 b^2))."""
    _require_transition(fluid)
    a, b = fluid.a, fluid.b
    return 8 * a / (27 * b * fluid.k_b), 1 / (3 * b), a / (27 * b**2)


def spinodal(fluid: Fluid, T: ArrayLike) -> tuple[ScalarOrArray, ScalarOrArray]:
    """(rho_low, rho_high): the densities where dp/drho = 0 at temperature T < T_c.

    With x = rho b, dp/drho = 0 reads x (1 - x)^2 = k_b T b / (2a).  Its roots in
    (0, 1) are x = (2/3)(1 + cos(theta/3 - 2 pi k/3)), k = 2 (low) and 1 (high),
    with theta = 2 arcsin(sqrt(1 - T/T_c)).
    """
    t = _subcritical(fluid, T)
    theta = 2 * np.arcsin(np.sqrt(1 - t / critical_point(fluid)[0]))
    x_low = 2 / 3 * (1 + np.cos(theta / 3 - 4 * np.pi / 3))
    x_high = 2 / 3 * (1 + np.cos(theta / 3 - 2 * np.pi / 3))
    return _scalar(np.asarray(x_low / fluid.b)), _scalar(np.asarray(x_high / fluid.b))


def _isotherm_root(fluid: Fluid, T: float, p: float, lo: float, hi: float) -> float:
    """The density in [lo, hi] where p(rho, T) = p, with a sign change guaranteed there.

    Uses (1 - rho b)(p(rho) - p), a cubic that stays finite up to rho = 1/b.
    """
    a, b, kt = fluid.a, fluid.b, fluid.k_b * T

    def cubic(r: float) -> float:
        return r * kt - a * r * r * (1 - r * b) - p * (1 - r * b)

    f_lo, f_hi = cubic(lo), cubic(hi)
    if f_lo * f_hi > 0:
        # p at a spinodal pressure: the root sits on the bracket end, up to round-off.
        return lo if abs(f_lo) < abs(f_hi) else hi
    return scipy.optimize.brentq(cubic, lo, hi, **_BRENT)


def _coexistence(fluid: Fluid, T: float) -> tuple[float, float, float]:
    b, a, kt = fluid.b, fluid.a, fluid.k_b * T
    rho_sl, rho_sh = (float(x) for x in spinodal(fluid, T))
    p_max, p_min = float(pressure(fluid, rho_sl, T)), float(pressure(fluid, rho_sh, T))

    def roots(p: float) -> tuple[float, float]:
        return (_isotherm_root(fluid, T, p, 0.0, rho_sl),
                _isotherm_root(fluid, T, p, rho_sh, 1 / b))

    def equal_area(p: float) -> float:
        # integral of (p(v) - p) dv from v_l to v_v, v = 1/rho; decreasing in p.
        rho_v, rho_l = roots(p)
        log_term = np.log((1 - rho_v * b) / (1 - rho_l * b)) + np.log(rho_l / rho_v)
        return kt * log_term + a * (rho_v - rho_l) - p * (1 / rho_v - 1 / rho_l)

    p_lo = p_min
    if p_lo <= 0:
        # Vapour needs p > 0; the residual grows without bound as p -> 0+.
        p_lo = 1e-3 * p_max
        while equal_area(p_lo) <= 0:
            p_lo *= 1e-3
            if p_lo < 1e-280 * p_max:
                raise ValueError(f"no coexistence pressure found at T = {T:.6g}")
    p_co = scipy.optimize.brentq(equal_area, p_lo, p_max, **_BRENT)
    rho_v, rho_l = roots(p_co)
    return rho_v, rho_l, p_co


def binodal(
    fluid: Fluid, T: ArrayLike
) -> tuple[ScalarOrArray, ScalarOrArray, ScalarOrArray]:
    """(rho_vapour, rho_liquid, p_coexistence) at temperature T < T_c (Maxwell construction)."""
    t = _subcritical(fluid, T)
    rho_v, rho_l, p_co = _map(lambda x: _coexistence(fluid, x), t, 3)
    return _scalar(rho_v), _scalar(rho_l), _scalar(p_co)


# ---------------------------------------------------------------- planar interface theory



def _excess_ratio(fluid: Fluid, T: float, rho_e: float, eps: Array) -> Array:
    """dOmega(rho_e + eps) / eps^2 about a coexistence density rho_e, accurate for any eps.

    Terms of f linear in rho drop out of dOmega, so with f_c = rho k_b T [ln(rho/(1 - rho b))
    - 1] - a rho^2, dOmega = f_c(rho_e + eps) - f_c(rho_e) - f_c'(rho_e) eps, written with
    log1p.  For |eps| < 1e-4 min(rho_e, 1/b - rho_e), where that loses digits, the series
    f2/2 + f3 eps/6 + f4 eps^2/24 (fn the n-th density derivative of f at rho_e) is used;
    truncation and round-off are both ~1e-12 relative at the switch.  Dividing by
    eps^2 keeps the exponential tails of a profile free of underflow.
    """
    kt, a, b = fluid.k_b * T, fluid.a, fluid.b
    free = 1 - rho_e * b
    radius = min(rho_e, free / b)  # the series converges within the distance to 0 or 1/b
    small = np.abs(eps) < 1e-4 * radius
    # Where the series is used, a harmless stand-in keeps the unused closed form finite.
    wide = np.where(small, 0.5 * radius, eps)
    logs = np.log1p(wide / rho_e) - np.log1p(-wide * b / free)
    closed = (kt * ((rho_e + wide) * logs - wide / free) - a * wide**2) / wide**2
    f2 = kt / (rho_e * free**2) - 2 * a
    f3 = kt * (2 * b / (rho_e * free**3) - 1 / (rho_e**2 * free**2))
    f4 = kt * (2 / (rho_e**3 * free**2) - 4 * b / (rho_e**2 * free**3)
               + 6 * b**2 / (rho_e * free**4))
    taylor = f2 / 2 + eps * (f3 / 6 + eps * f4 / 24)
    return np.where(small, taylor, closed)


class _Planar:
    """A planar interface at coexistence temperature T: rho_v, rho_l and dOmega."""

    def __init__(self, fluid: Fluid, T: float) -> None:
        self.fluid, self.T = fluid, T
        self.rho_v, self.rho_l, self.p = _coexistence(fluid, T)
        self.span = self.rho_l - self.rho_v
        self.rho_mid = 0.5 * (self.rho_v + self.rho_l)

    def _ratio(self, near_vapour: Array, eps: Array) -> Array:
        """dOmega / eps^2, eps measured from the nearer coexistence density."""
        return np.maximum(np.where(
            near_vapour,
            _excess_ratio(self.fluid, self.T, self.rho_v, np.where(near_vapour, eps, 0.0)),
            _excess_ratio(self.fluid, self.T, self.rho_l, np.where(near_vapour, 0.0, eps)),
        ), 0.0)

    def excess(self, rho: ArrayLike) -> Array:
        """dOmega(rho) >= 0."""
        r = np.asarray(rho, dtype=np.float64)
        near_vapour = r <= self.rho_mid
        eps = np.where(near_vapour, r - self.rho_v, r - self.rho_l)
        return eps**2 * self._ratio(near_vapour, eps)

    def dy_dz(self, y: Array) -> Array:
        """dy/dz on the profile, with rho = rho_v + span phi and phi = 1/(1 + exp(-2y)).

        rho' = |eps| sqrt(2 (dOmega/eps^2) / M) and drho/dy = 2 span phi (1 - phi); the
        factor |eps| / (span phi (1 - phi)) is exactly 1/(1 - phi) on the vapour side
        and 1/phi on the liquid side, so nothing underflows however far the tail.
        """
        phi, one_minus = scipy.special.expit(2 * y), scipy.special.expit(-2 * y)
        near_vapour = phi <= 0.5
        eps = np.where(near_vapour, self.span * phi, -self.span * one_minus)
        root = np.sqrt(2 * self._ratio(near_vapour, eps) / self.fluid.M)
        return root / (2 * np.where(near_vapour, one_minus, phi))

    def density(self, y: Array) -> Array:
        """rho at profile coordinate y, exact to round-off in both tails."""
        phi = scipy.special.expit(2 * y)
        return np.where(phi <= 0.5, self.rho_v + self.span * phi,
                        self.rho_l - self.span * scipy.special.expit(-2 * y))


def grand_potential_excess(fluid: Fluid, rho: ArrayLike, T: float) -> ScalarOrArray:
    """dOmega(rho) = f(rho) - f(rho_v) - mu_coex (rho - rho_v) at coexistence temperature T.

    Scaled energy per volume (pressure units); zero at both coexistence densities.
    """
    planar = _Planar(fluid, float(_subcritical(fluid, T)))
    return _scalar(planar.excess(_densities(fluid, rho)))


def _tension(fluid: Fluid, T: float) -> tuple[float]:
    if fluid.M == 0:
        return (0.0,)
    planar = _Planar(fluid, T)
    value, _ = scipy.integrate.quad(
        lambda r: np.sqrt(2 * fluid.M * max(float(planar.excess(r)), 0.0)),
        planar.rho_v, planar.rho_l, epsabs=0.0, epsrel=1e-12, limit=200,
    )
    return (value,)


def surface_tension(fluid: Fluid, T: ArrayLike) -> ScalarOrArray:
    """Square-gradient surface tension of the planar interface at T < T_c.

    sigma = integral_{rho_v}^{rho_l} sqrt(2 M dOmega(rho)) drho, in scaled units
    (unit 1.247e-5 N/m).  M = 0 gives 0: without the gradient term the theory's
    interface is sharp and carries no excess free energy.
    """
    t = _subcritical(fluid, T)
    return _scalar(_map(lambda x: _tension(fluid, x), t, 1)[0])


def interface_profile(fluid: Fluid, T: float, z: ArrayLike) -> ScalarOrArray:
    """Planar density profile rho(z) at coexistence: vapour at z -> -inf, liquid at +inf.

    The centre z = 0 is where rho = (rho_v + rho_l)/2.  The profile solves
    (M/2) rho'(z)^2 = dOmega(rho).  It is integrated in the variable y, with
    rho = rho_v + (rho_l - rho_v) / (1 + exp(-2y)), for which dy/dz is smooth and
    tends to constants in both bulk phases (the tails are exponential), so the
    8th-order Runge-Kutta solution (relative tolerance 1e-11) stays accurate and
    inside (rho_v, rho_l) at any distance.  M = 0 gives the sharp step (rho_v
    below 0, rho_l above, the mean at 0).
    """
    t = float(_subcritical(fluid, T))
    zz = np.asarray(z, dtype=np.float64)
    if not np.all(np.isfinite(zz)):
        raise ValueError("interface positions z must be finite")
    planar = _Planar(fluid, t)
    if fluid.M == 0:
        return _scalar(np.where(zz < 0, planar.rho_v,
                                np.where(zz > 0, planar.rho_l, planar.rho_mid)))

    def dy_dz(_z: float, y: Array) -> Array:
        return planar.dy_dz(y)

    y = np.zeros(zz.shape)
    for mask, end in ((zz > 0, zz.max(initial=0.0)), (zz < 0, zz.min(initial=0.0))):
        if mask.any():
            sol = scipy.integrate.solve_ivp(dy_dz, (0.0, end), [0.0], method="DOP853",
                                            dense_output=True, rtol=1e-11, atol=1e-12)
            y[mask] = sol.sol(zz[mask])[0]
    rho = planar.density(y)
    return _scalar(rho)


def _width(fluid: Fluid, T: float, kind: str) -> tuple[float]:
    if fluid.M == 0:
        return (0.0,)
    planar = _Planar(fluid, T)

    def dz_drho(r: float) -> float:
        return float(np.sqrt(fluid.M / (2 * planar.excess(r))))

    if kind == "10-90":
        lo, hi = planar.rho_v + 0.1 * planar.span, planar.rho_v + 0.9 * planar.span
        value, _ = scipy.integrate.quad(dz_drho, lo, hi, epsabs=0.0, epsrel=1e-12, limit=200)
        return (value,)
    # Steepest point: dOmega is largest where its derivative mu - mu_coex vanishes.
    rho_sl, rho_sh = (float(x) for x in spinodal(fluid, T))
    mu_v = float(chemical_potential(fluid, planar.rho_v, T))
    rho_m = scipy.optimize.brentq(lambda r: float(chemical_potential(fluid, r, T)) - mu_v,
                                  rho_sl, rho_sh, **_BRENT)
    return (planar.span * dz_drho(rho_m),)


def interface_width(fluid: Fluid, T: ArrayLike, kind: str = "10-90") -> ScalarOrArray:
    """Thickness of the planar interface at T < T_c (scaled length, unit 2.81 nm).

    kind = "10-90": the distance over which rho rises from rho_v + 0.1 (rho_l - rho_v)
    to rho_v + 0.9 (rho_l - rho_v).  kind = "slope": (rho_l - rho_v) / max rho'(z).
    Both are 0 for M = 0 (sharp interface).
    """
    if kind not in ("10-90", "slope"):
        raise ValueError(f"unknown interface width kind {kind!r}; use '10-90' or 'slope'")
    t = _subcritical(fluid, T)
    return _scalar(_map(lambda x: _width(fluid, x, kind), t, 1)[0])
