"""Scaled units of the solver and their conversion to and from SI.

The solver works in four base units chosen for nanoscale water:

    length       2.81e-9 m        (2.81 nm)
    mass         1.247e-23 kg
    time         1e-9 s           (1 ns)
    temperature  562 K

Every other unit is a product of powers of these four.  ``DIMENSIONS`` lists
the exponents (length, mass, time, temperature) of each named quantity, and
``unit(name)`` multiplies the base units out, so no derived number is typed
in by hand.  For example the density unit is mass/length^3 = 562.0 kg m^-3.

The van der Waals parameters have their own units:

    a    J m^3 kg^-2   = m^5 kg^-1 s^-2
    b    m^3 kg^-1
    k_b  J kg^-1 K^-1  = m^2 s^-2 K^-1   (gas constant per unit mass; c_v alike)
    M    J m^5 kg^-2   = m^7 kg^-1 s^-2  (square-gradient coefficient)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LENGTH",
    "MASS",
    "TIME",
    "TEMPERATURE",
    "DIMENSIONS",
    "quantities",
    "unit",
    "to_scaled",
    "to_si",
]

LENGTH = 2.81e-9
"""Length unit in m."""
MASS = 1.247e-23
"""Mass unit in kg."""
TIME = 1.0e-9
"""Time unit in s."""
TEMPERATURE = 562.0
"""Temperature unit in K."""

_BASE = (LENGTH, MASS, TIME, TEMPERATURE)

# Exponents of (length, mass, time, temperature); SI unit in the comment.
DIMENSIONS: dict[str, tuple[int, int, int, int]] = {
    "length": (1, 0, 0, 0),  # m
    "mass": (0, 1, 0, 0),  # kg
    "time": (0, 0, 1, 0),  # s
    "temperature": (0, 0, 0, 1),  # K
    "area": (2, 0, 0, 0),  # m^2
    "volume": (3, 0, 0, 0),  # m^3
    "density": (-3, 1, 0, 0),  # kg m^-3
    "specific_volume": (3, -1, 0, 0),  # m^3 kg^-1
    "velocity": (1, 0, -1, 0),  # m s^-1
    "acceleration": (1, 0, -2, 0),  # m s^-2
    "force": (1, 1, -2, 0),  # N
    "energy": (2, 1, -2, 0),  # J
    "specific_energy": (2, 0, -2, 0),  # J kg^-1 (also chemical potential per mass)
    "specific_heat": (2, 0, -2, -1),  # J kg^-1 K^-1
    "pressure": (-1, 1, -2, 0),  # Pa (also energy per volume)
    "viscosity": (-1, 1, -1, 0),  # Pa s
    "thermal_conductivity": (1, 1, -3, -1),  # W m^-1 K^-1
    "heat_flux": (0, 1, -3, 0),  # W m^-2
    "diffusivity": (2, 0, -1, 0),  # m^2 s^-1 (kinematic viscosity, thermal diffusivity)
    "surface_tension": (0, 1, -2, 0),  # N m^-1
    "a": (5, -1, -2, 0),  # J m^3 kg^-2
    "b": (3, -1, 0, 0),  # m^3 kg^-1
    "k_b": (2, 0, -2, -1),  # J kg^-1 K^-1
    "c_v": (2, 0, -2, -1),  # J kg^-1 K^-1
    "M": (7, -1, -2, 0),  # J m^5 kg^-2
}


def quantities() -> list[str]:
    """Names accepted by :func:`unit`, :func:`to_scaled` and :func:`to_si`."""
    return sorted(DIMENSIONS)


def unit(quantity: str) -> float:
    """The scaled unit of ``quantity`` expressed in SI (e.g. ``unit("density")`` = 562.0).

    Raises ``ValueError`` naming the unknown quantity and listing the valid ones.
    """
    try:
        exponents = DIMENSIONS[quantity]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown quantity {quantity!r}; valid quantities are: {', '.join(quantities())}"
        ) from None
    value = 1.0
    for base, power in zip(_BASE, exponents, strict=True):
        value *= base**power
    return value


def to_scaled(value_si: ArrayLike, quantity: str) -> float | NDArray[np.float64]:
    """Convert ``value_si`` (SI units of ``quantity``) to scaled units."""
    return np.asarray(value_si, dtype=np.float64)[()] / unit(quantity)


def to_si(value_scaled: ArrayLike, quantity: str) -> float | NDArray[np.float64]:
    """Convert ``value_scaled`` (scaled units of ``quantity``) to SI units."""
    return np.asarray(value_scaled, dtype=np.float64)[()] * unit(quantity)
