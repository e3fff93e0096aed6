"""Controls applied during a run: variants (scheduled values), thermostats, box rescaling.

A *variant* is a value that depends on the step: ``Constant``, ``Ramp``
(linear between two steps) or ``Steps`` (piecewise constant).  Thermostats and
the box schedule take variants, so a quench is declared rather than coded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vdwsph.fluid import Fluid
from vdwsph.state import State

__all__ = [
    "Variant",
    "Constant",
    "Ramp",
    "Steps",
    "Piecewise",
    "as_variant",
    "Thermostat",
    "RescaleThermostat",
    "RelaxationThermostat",
    "mean_temperature",
    "BoxRescale",
]

Array = NDArray[np.float64]


class Variant:
    """A value as a function of the step number."""

    def __call__(self, step: int) -> float:
        raise NotImplementedError


@dataclass(frozen=True)
class Constant(Variant):
    """The same value at every step."""

    value: float

    def __call__(self, step: int) -> float:
        return self.value


@dataclass(frozen=True)
class Ramp(Variant):
    """Linear from ``start`` at step ``t0`` to ``end`` at step ``t1``; constant outside."""

    start: float
    end: float
    t0: int
    t1: int

    def __post_init__(self) -> None:
        if self.t1 < self.t0:
            raise ValueError(f"ramp must end after it starts (t0 = {self.t0}, t1 = {self.t1})")

    def __call__(self, step: int) -> float:
        if step <= self.t0 or self.t1 == self.t0:
            return self.start if step <= self.t0 else self.end
        if step >= self.t1:
            return self.end
        return self.start + (self.end - self.start) * (step - self.t0) / (self.t1 - self.t0)


@dataclass(frozen=True)
class Steps(Variant):
    """Piecewise constant: ``values[k]`` from step ``starts[k]`` (``starts[0]`` is the first)."""

    starts: tuple[int, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.starts) != len(self.values) or not self.starts:
            raise ValueError("Steps needs as many start steps as values, at least one")
        if list(self.starts) != sorted(self.starts):
            raise ValueError("Steps start steps must increase")

    def __call__(self, step: int) -> float:
        k = int(np.searchsorted(self.starts, step, side="right")) - 1
        return self.values[max(k, 0)]


@dataclass(frozen=True)
class Piecewise(Variant):
    """Piecewise linear through (``steps[k]``, ``values[k]``); constant beyond the ends."""

    steps: tuple[int, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.steps) != len(self.values) or not self.steps:
            raise ValueError("Piecewise needs as many steps as values, at least one")
        if list(self.steps) != sorted(self.steps):
            raise ValueError("Piecewise steps must not decrease")

    def __call__(self, step: int) -> float:
        return float(np.interp(step, self.steps, self.values))


def as_variant(value: float | Variant) -> Variant:
    """A number becomes a Constant; a Variant is returned as it is."""
    return value if isinstance(value, Variant) else Constant(float(value))


def mean_temperature(m: Array, temperature: Array) -> float:
    """Mass-weighted mean temperature."""
    return float(np.dot(m, temperature) / m.sum())


class Thermostat:
    """Acts on the thermal part c_v T of the internal energy, never on velocities.

    It is called by the model between the density pass and the EOS at the
    start of each step (so it needs no extra evaluation): the new T_i come
    from :meth:`temperatures` (by default T_i scaled by the common
    :meth:`factor`) and u_i = c_v T_i - a rho_L,i is reset from them.
    """

    def __init__(self, fluid: Fluid, temperature: float | Variant):
        self.fluid = fluid
        self.temperature = as_variant(temperature)
        self.dt = 0.0
        self.clock: Callable[[State], float] | None = None
        """Where the protocol is for a state (default ``state.step``; an adaptive run
        sets simulated time in reference steps)."""

    def factor(self, mean_t: float, target: float) -> float:
        raise NotImplementedError

    def temperatures(self, m: Array, t: Array, target: float) -> Array:
        """The particles' temperatures after this step's action on ``t``."""
        return self.factor(mean_temperature(m, t), target) * t

    def __call__(self, state: State, rho: Array, rho_long: Array) -> None:
        f = self.fluid
        t = (state.u + f.a * rho_long) / f.c_v
        target = self.temperature(state.step if self.clock is None else self.clock(state))
        state.u[:] = f.c_v * self.temperatures(state.m, t, target) - f.a * rho_long


def _time_constant(tau: float) -> float:
    if tau <= 0:
        raise ValueError(f"thermostat time constant tau must be positive, got {tau}")
    return float(tau)


class RescaleThermostat(Thermostat):
    """Every step, scale all particle temperatures by T_target / mean(T) (the authors' scheme)."""

    def factor(self, mean_t: float, target: float) -> float:
        return target / mean_t


class RelaxationThermostat(Thermostat):
    """Relax the mean temperature towards the target with time constant ``tau``.

    Per step the scale factor is 1 + (dt / tau)(T_target / mean(T) - 1).
    """

    def __init__(self, fluid: Fluid, temperature: float | Variant, tau: float):
        super().__init__(fluid, temperature)
        self.tau = _time_constant(tau)

    def factor(self, mean_t: float, target: float) -> float:
        return 1.0 + (self.dt / self.tau) * (target / mean_t - 1.0)


class LocalThermostat(Thermostat):
    """Relax every particle's temperature towards the target with time constant ``tau``.

    Per step T_i -> T_i + w (T_target - T_i), w = min(dt / tau, 1) (so tau <= dt holds
    every particle at the target): a heat bath at each particle, acting on the thermal
    part of u only.  Unlike the mean-temperature thermostats it removes temperature
    differences between the phases, such as the cooling of a thin vapour by the
    expansion of the particles that evaporate into it, which conduction through few
    vapour particles leaves standing.  It takes heat in and out where the temperature
    differs from the target, so total energy is not conserved (nor is it by the others).
    """

    def __init__(self, fluid: Fluid, temperature: float | Variant, tau: float):
        super().__init__(fluid, temperature)
        self.tau = _time_constant(tau)

    def temperatures(self, m: Array, t: Array, target: float) -> Array:
        return t + min(self.dt / self.tau, 1.0) * (target - t)


class BoxRescale:
    """Affine box rescaling following a variant of the length factor.

    ``scale(step)`` is the box length relative to ``reference`` (the box when
    the schedule was made).  Each step the positions and the box are scaled by
    the change of the factor; masses, velocities and internal energies are kept,
    so the cohesive energy changes with the density, as it would physically.
    """

    def __init__(self, reference: Array, scale: float | Variant):
        self.reference = np.asarray(reference, dtype=np.float64).copy()
        self.scale = as_variant(scale)
        self.clock: Callable[[State], float] | None = None
        """As :attr:`Thermostat.clock`."""

    def __call__(self, state: State) -> bool:
        """Apply the scale for ``state.step`` (or the clock's); returns whether the box changed."""
        new_box = self.reference * self.scale(state.step if self.clock is None
                                              else self.clock(state))
        if np.array_equal(new_box, state.box):
            return False
        factor = new_box / state.box
        state.x *= factor
        state.box[:] = new_box
        return True
