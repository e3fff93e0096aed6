"""Material parameters of the van der Waals square-gradient fluid (scaled units).

A :class:`Fluid` holds everything the equations of state and transport need:

    p(rho, T) = rho k_b T / (1 - rho b) - a rho^2,    u(rho, T) = c_v T - a rho

plus the square-gradient coefficient ``M`` and the transport coefficients.
:func:`water` is the preset for water, converted in code from the SI values
quoted by the paper; :func:`water_paper` is the paper's own rounded scaled set.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

from vdwsph import units

__all__ = ["Fluid", "water", "water_paper", "WATER_SI"]

# Unit name in vdwsph.units of each Fluid field.
_FIELD_UNITS: dict[str, str] = {
    "a": "a",
    "b": "b",
    "k_b": "k_b",
    "M": "M",
    "c_v": "c_v",
    "eta": "viscosity",
    "eta_v": "viscosity",
    "conductivity": "thermal_conductivity",
}

WATER_SI: dict[str, float] = {
    "a": 1.045e3,  # J m^3 kg^-2
    "b": 1.038e-3,  # m^3 kg^-1
    "k_b": 4.615e2,  # J kg^-1 K^-1, gas constant per unit mass of water
    "M": 9.244e-17,  # J m^5 kg^-2
}
"""SI van der Waals parameters of water (Kjelstrup & Bedeaux 2008, as quoted by the paper)."""

# Transport coefficients of the authors' 3D research configurations, scaled units.
_ETA_WATER = 100.0
_ETA_V_WATER = 10.0
_CONDUCTIVITY_WATER = 9.2e6


@dataclass(frozen=True)
class Fluid:
    """Parameters of a van der Waals square-gradient fluid, all in scaled units.

    Attributes:
        a: cohesion parameter (unit 0.01405 J m^3 kg^-2); 0 for an ideal gas.
        b: excluded specific volume (unit 1.779e-3 m^3 kg^-1); 0 for point particles.
            Densities must stay below 1/b.
        k_b: gas constant per unit mass (unit 0.01405 J kg^-1 K^-1), > 0.
        M: square-gradient coefficient (unit 1.109e-19 J m^5 kg^-2); 0 switches it off.
        c_v: specific heat at constant volume (same unit as k_b), > 0; ``None``
            (the default) means c_v = k_b, the paper's choice.
        eta: shear viscosity (unit 4.438e-6 Pa s).
        eta_v: bulk viscosity (unit 4.438e-6 Pa s).
        conductivity: thermal conductivity lambda (unit 6.235e-8 W m^-1 K^-1).
    """

    a: float
    b: float
    k_b: float
    M: float = 0.0
    c_v: float | None = None
    eta: float = 0.0
    eta_v: float = 0.0
    conductivity: float = 0.0

    def __post_init__(self) -> None:
        if self.c_v is None:
            object.__setattr__(self, "c_v", self.k_b)
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"fluid parameter {field.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"fluid parameter {field.name} must be finite, got {value}")
            if value < 0:
                raise ValueError(f"fluid parameter {field.name} must not be negative, got {value}")
            object.__setattr__(self, field.name, float(value))
        for name in ("k_b", "c_v"):
            if getattr(self, name) == 0:
                raise ValueError(f"fluid parameter {name} must be positive, got 0")

    @classmethod
    def from_si(cls, **si_values: float) -> Fluid:
        """A fluid from SI values of the same fields (a in J m^3 kg^-2, eta in Pa s, ...)."""
        unknown = sorted(set(si_values) - set(_FIELD_UNITS))
        if unknown:
            raise ValueError(
                f"unknown fluid parameter(s) {', '.join(unknown)}; "
                f"valid ones are: {', '.join(_FIELD_UNITS)}"
            )
        scaled: dict[str, Any] = {
            name: None if value is None else float(units.to_scaled(value, _FIELD_UNITS[name]))
            for name, value in si_values.items()
        }
        return cls(**scaled)

    def to_si(self) -> dict[str, float]:
        """The parameters in SI units, keyed by field name."""
        return {
            name: float(units.to_si(getattr(self, name), quantity))
            for name, quantity in _FIELD_UNITS.items()
        }

    def replace(self, **changes: float | None) -> Fluid:
        """A copy with some fields changed (scaled units).

        c_v keeps its value unless given; ``c_v=None`` resets it to the (new) k_b.
        """
        return dataclasses.replace(self, **changes)

    @property
    def has_cohesion(self) -> bool:
        """True when the fluid has an attractive (long-range) part: a != 0 or M != 0."""
        return self.a != 0 or self.M != 0


def water(
    *,
    c_v: float | None = None,
    eta: float = _ETA_WATER,
    eta_v: float = _ETA_V_WATER,
    conductivity: float = _CONDUCTIVITY_WATER,
) -> Fluid:
    """Water: the SI parameters of :data:`WATER_SI` converted to scaled units.

    Scaled values: a = 7.438e4, b = 0.5834, k_b = 3.285e4, M = 833.3
    (within 0.15% of the paper's rounded set, :func:`water_paper`).

    ``c_v`` defaults to k_b, as in the paper.  The transport defaults (scaled) are
    those of the authors' 3D research configurations; converted with
    :mod:`vdwsph.units` they are

    - eta = 100 -> 4.44e-4 Pa s: the shear viscosity of liquid water near 63 C, a
      third of its value at the paper's quench temperature T = 0.5 = 281 K (1.4e-3 Pa s);
    - eta_v = 10 -> 4.44e-5 Pa s, far below real water's bulk viscosity
      (about 2.4e-3 Pa s at 25 C);
    - conductivity = 9.2e6 -> 0.574 W m^-1 K^-1, that of liquid water at about
      280 K (0.61 W m^-1 K^-1 at 25 C).

    All arguments are in scaled units.
    """
    return Fluid.from_si(**WATER_SI).replace(
        c_v=c_v, eta=eta, eta_v=eta_v, conductivity=conductivity
    )


def water_paper(
    *,
    c_v: float | None = None,
    eta: float = _ETA_WATER,
    eta_v: float = _ETA_V_WATER,
    conductivity: float = _CONDUCTIVITY_WATER,
) -> Fluid:
    """Water with the paper's rounded scaled parameters.

    a = 7.446e4, b = 0.5842, k_b = 3.285e4, M = 834.5.  The paper prints
    b = 58.42, a typo for 0.5842 (its threshold rho b = 1 and liquid density 1.45
    need the latter).  Other arguments as for :func:`water`.
    """
    return Fluid(a=7.446e4, b=0.5842, k_b=3.285e4, M=834.5, c_v=c_v, eta=eta, eta_v=eta_v,
                 conductivity=conductivity)
