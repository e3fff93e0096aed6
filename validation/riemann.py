"""Exact solution of the Riemann problem for the ideal gas (Toro, *Riemann Solvers and
Numerical Methods for Fluid Dynamics*, 3rd ed., chapter 4).

Two uniform states, ``left`` for x < 0 and ``right`` for x > 0, of a gas with
p = (gamma - 1) rho e meet at t = 0.  The solution depends on xi = x/t only:
a left wave (shock or rarefaction), a contact discontinuity moving at u*,
and a right wave.  The star-region pressure p* is the root of

    f(p) = f_L(p) + f_R(p) + (u_R - u_L) = 0,
    f_K(p) = (p - p_K) sqrt(A_K / (p + B_K))                      p > p_K (shock)
           = 2 c_K / (gamma - 1) ((p / p_K)^((gamma - 1)/(2 gamma)) - 1)   p <= p_K (rarefaction)

with A_K = 2 / ((gamma + 1) rho_K), B_K = (gamma - 1)/(gamma + 1) p_K; f is
increasing, so brentq on a bracket finds it.  Then
u* = (u_L + u_R)/2 + (f_R(p*) - f_L(p*))/2, and the star densities follow
from the shock adiabat or the isentrope.  Any consistent units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

__all__ = ["GasState", "RiemannSolution", "solve_riemann", "SOD_LEFT", "SOD_RIGHT"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GasState:
    """A uniform state: density rho, velocity u, pressure p."""

    rho: float
    u: float
    p: float

    def sound_speed(self, gamma: float) -> float:
        """c = sqrt(gamma p / rho)."""
        return math.sqrt(gamma * self.p / self.rho)


SOD_LEFT = GasState(1.0, 0.0, 1.0)
"""Sod's left state (Sod 1978)."""
SOD_RIGHT = GasState(0.125, 0.0, 0.1)
"""Sod's right state."""


def _wave_function(p: float, side: GasState, gamma: float) -> float:
    """f_K(p) of the module docstring."""
    if p > side.p:
        a = 2.0 / ((gamma + 1.0) * side.rho)
        b = (gamma - 1.0) / (gamma + 1.0) * side.p
        return (p - side.p) * math.sqrt(a / (p + b))
    c = side.sound_speed(gamma)
    return 2.0 * c / (gamma - 1.0) * ((p / side.p) ** ((gamma - 1.0) / (2.0 * gamma)) - 1.0)


def _star_density(p_star: float, side: GasState, gamma: float) -> float:
    """Density behind the wave facing ``side``: shock adiabat or isentrope."""
    ratio = p_star / side.p
    if p_star > side.p:
        g = (gamma - 1.0) / (gamma + 1.0)
        return side.rho * (ratio + g) / (g * ratio + 1.0)
    return side.rho * ratio ** (1.0 / gamma)


@dataclass(frozen=True)
class RiemannSolution:
    """The exact solution; :meth:`sample` evaluates it at xi = x/t.

    Attributes:
        left, right: the initial states; gamma: the ratio of specific heats.
        p_star, u_star: pressure and velocity between the waves.
        rho_star_left, rho_star_right: densities either side of the contact.
    """

    left: GasState
    right: GasState
    gamma: float
    p_star: float
    u_star: float
    rho_star_left: float
    rho_star_right: float

    @property
    def left_wave(self) -> str:
        """"shock" or "rarefaction"."""
        return "shock" if self.p_star > self.left.p else "rarefaction"

    @property
    def right_wave(self) -> str:
        """"shock" or "rarefaction"."""
        return "shock" if self.p_star > self.right.p else "rarefaction"

    def _shock_speed(self, side: GasState, sign: float) -> float:
        g, c = self.gamma, side.sound_speed(self.gamma)
        q = math.sqrt((g + 1.0) / (2.0 * g) * self.p_star / side.p + (g - 1.0) / (2.0 * g))
        return side.u + sign * c * q

    def _star_sound_speed(self, side: GasState) -> float:
        g = self.gamma
        return side.sound_speed(g) * (self.p_star / side.p) ** ((g - 1.0) / (2.0 * g))

    @property
    def speeds(self) -> dict[str, float]:
        """Wave speeds: ``left head``/``left tail`` (rarefaction) or ``left shock``,
        ``contact``, and the same for the right wave."""
        out: dict[str, float] = {}
        g = self.gamma
        if self.left_wave == "shock":
            out["left shock"] = self._shock_speed(self.left, -1.0)
        else:
            out["left head"] = self.left.u - self.left.sound_speed(g)
            out["left tail"] = self.u_star - self._star_sound_speed(self.left)
        out["contact"] = self.u_star
        if self.right_wave == "shock":
            out["right shock"] = self._shock_speed(self.right, 1.0)
        else:
            out["right tail"] = self.u_star + self._star_sound_speed(self.right)
            out["right head"] = self.right.u + self.right.sound_speed(g)
        return out

    def _fan(self, side: GasState, xi: Array, sign: float) -> tuple[Array, Array, Array]:
        """Inside a rarefaction fan (sign -1 left, +1 right): Toro eqs. 4.56 and 4.63."""
        g, c = self.gamma, side.sound_speed(self.gamma)
        base = 2.0 / (g + 1.0) - sign * (g - 1.0) / ((g + 1.0) * c) * (side.u - xi)
        rho = side.rho * base ** (2.0 / (g - 1.0))
        u = 2.0 / (g + 1.0) * (-sign * c + 0.5 * (g - 1.0) * side.u + xi)
        p = side.p * base ** (2.0 * g / (g - 1.0))
        return rho, u, p

    def _side(self, xi: Array, side: GasState, rho_star: float,
              sign: float) -> tuple[Array, Array, Array]:
        """Solution on one side of the contact (sign -1 left, +1 right)."""
        rho = np.full_like(xi, rho_star)
        u = np.full_like(xi, self.u_star)
        p = np.full_like(xi, self.p_star)
        g = self.gamma
        if (self.left_wave if sign < 0 else self.right_wave) == "shock":
            outside = sign * (xi - self._shock_speed(side, sign)) > 0
        else:
            head = side.u + sign * side.sound_speed(g)
            tail = self.u_star + sign * self._star_sound_speed(side)
            outside = sign * (xi - head) > 0
            fan = ~outside & (sign * (xi - tail) > 0)
            fr, fu, fp = self._fan(side, xi[fan], sign)
            rho[fan], u[fan], p[fan] = fr, fu, fp
        rho[outside], u[outside], p[outside] = side.rho, side.u, side.p
        return rho, u, p

    def sample(self, xi: ArrayLike) -> tuple[Array, Array, Array]:
        """(rho, u, p) at xi = x/t (arrays of the shape of ``xi``)."""
        xi = np.atleast_1d(np.asarray(xi, dtype=np.float64))
        rho, u, p = np.empty_like(xi), np.empty_like(xi), np.empty_like(xi)
        left = xi < self.u_star
        for mask, side, rs, sign in ((left, self.left, self.rho_star_left, -1.0),
                                     (~left, self.right, self.rho_star_right, 1.0)):
            r, v, q = self._side(xi[mask], side, rs, sign)
            rho[mask], u[mask], p[mask] = r, v, q
        return rho, u, p


def solve_riemann(left: GasState, right: GasState, gamma: float = 1.4) -> RiemannSolution:
    """The exact solution of the Riemann problem ``left | right``; ValueError on vacuum."""
    if min(left.rho, left.p, right.rho, right.p) <= 0 or gamma <= 1:
        raise ValueError("densities and pressures must be positive and gamma > 1")
    c_l, c_r = left.sound_speed(gamma), right.sound_speed(gamma)
    du = right.u - left.u
    if 2.0 * (c_l + c_r) / (gamma - 1.0) <= du:
        raise ValueError("the initial states generate a vacuum")

    def f(p: float) -> float:
        return _wave_function(p, left, gamma) + _wave_function(p, right, gamma) + du

    lo, hi = 1e-12 * min(left.p, right.p), max(left.p, right.p)
    while f(hi) < 0:
        hi *= 2.0
    p_star = brentq(f, lo, hi, xtol=1e-15 * hi, rtol=4 * np.finfo(float).eps, maxiter=500)
    u_star = 0.5 * (left.u + right.u) + 0.5 * (
        _wave_function(p_star, right, gamma) - _wave_function(p_star, left, gamma))
    return RiemannSolution(left, right, gamma, p_star, u_star,
                           _star_density(p_star, left, gamma), _star_density(p_star, right, gamma))
