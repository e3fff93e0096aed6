"""Simulation: a state, a model, an integrator and the controls and writers of a run.

In the style of HOOMD-blue: build a :class:`Simulation` (from a scene with
:func:`vdwsph.runner.simulation_from_scene`, or from a state and a model),
then call :meth:`Simulation.run` as often as you like.  Temperature and box
follow variants, so a quench is declared::

    sim = simulation_from_scene(load_scene("quench"))
    sim.run(50)                       # the scene's protocol drives the controls
    sim.run_protocol()                # ... or run what is left of it

    sim = Simulation(state, model, dt=1e-4)          # or by hand:
    sim.thermostat = RescaleThermostat(fluid, Steps((0, 50), (1.5, 0.5)))
    sim.run(3050)

Writers are callables fired every ``every`` steps (after the step); a writer
with a true ``at_stage_ends`` attribute also fires at the last step of every
stage of the protocol, so the end of each stage is kept whatever ``every`` is.
"""

from __future__ import annotations

import math
import time as _time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vdwsph.controls import BoxRescale, Thermostat, mean_temperature
from vdwsph.integrate import Integrator, make_integrator
from vdwsph.model import Fields, Model, StabilityError
from vdwsph.state import State

__all__ = ["Simulation", "Writer", "Stage", "observables", "TimeStepWarning",
           "GUARD_RATIO", "GUARD_STEPS", "GUARD_SUSTAINED"]

GUARD_RATIO = math.inf
"""A fixed dt above this multiple of a stability limit stops the run at once (default: never
for one step alone: near rho b = 1 one close pair's signal speed can spike the CFL limit for
a few steps of an otherwise stable run, validation/extremes.py)."""
GUARD_STEPS = 100
"""A fixed dt above :data:`GUARD_SUSTAINED` times a limit for more than this many steps in a
row stops the run."""
GUARD_SUSTAINED = 1.5
"""The ratio to a limit that a fixed dt may not keep for more than :data:`GUARD_STEPS` steps
(the limits carry Courant factors: short of it, a run may go on with a warning)."""
_EPS = 1e-9  # reference steps: positions closer than this to a boundary are on it


class TimeStepWarning(UserWarning):
    """A fixed time step crossed a stability limit during the run."""


class Writer(Protocol):
    """Anything called with the simulation every ``every`` steps."""

    every: int

    def __call__(self, sim: Simulation) -> None: ...


@dataclass(frozen=True)
class Stage:
    """A stretch of the protocol: steps [start, end) with its thermostat (or none)."""

    name: str
    start: int
    end: int
    thermostat: Thermostat | None


def observables(state: State, fields: Fields, model: Model) -> dict[str, float | np.ndarray]:
    """Conserved and mean quantities of a state (scaled units).

    Energies are totals over particles: kinetic sum m v^2/2, thermal sum m c_v T,
    cohesive -sum m a rho_L (so thermal + cohesive = sum m u), and total.
    """
    f, m = model.fluid, state.m
    kinetic = 0.5 * float(np.dot(m, np.einsum("ij,ij->i", state.v, state.v)))
    thermal = f.c_v * float(np.dot(m, fields.temperature))
    cohesive = -f.a * float(np.dot(m, fields.rho_long))
    return {
        "mass": float(m.sum()),
        "momentum": m @ state.v,
        "kinetic_energy": kinetic,
        "thermal_energy": thermal,
        "cohesive_energy": cohesive,
        "total_energy": kinetic + float(np.dot(m, state.u)),
        "mean_temperature": mean_temperature(m, fields.temperature),
        "mean_pressure": float(np.mean(fields.pressure)),
        "min_density": float(fields.rho.min()),
        "max_density": float(fields.rho.max()),
    }


OBSERVABLE_NAMES = (
    "mass", "momentum", "kinetic_energy", "thermal_energy", "cohesive_energy", "total_energy",
    "mean_temperature", "mean_pressure", "min_density", "max_density",
)


class Simulation:
    """A run: ``state`` advanced by ``integrator`` under ``model`` with controls and writers.

    Args:
        state: initial particle state (modified in place by :meth:`run`).
        model: the SPH model (fluid, kernels, backend).
        dt: fixed time step (scaled time), or the first step when ``adaptive``.
        integrator: ``"heun"`` (improved Euler) or ``"verlet"`` (kick-drift-kick).
        hard_collision: elastic collision distance (scaled length; 0 disables).
        adaptive: choose each step from the stability limits of the last
            evaluation (lagged one step); the protocol (stages, writers) is
            then counted in reference steps of ``dt`` of simulated time.
        dt_safety: fraction of the smallest stability limit used when adaptive.
        dt_max: largest adaptive step.

    With a fixed ``dt`` the limits of every step's evaluation are checked: the
    first crossing warns (:class:`TimeStepWarning`, or the ``on_warning``
    callbacks), and a dt above :data:`GUARD_SUSTAINED` times a limit for more
    than :data:`GUARD_STEPS` steps in a row (or above ``guard_ratio`` times one,
    if a script sets it) stops the run with a StabilityError (docs/time_step.md).
    """

    def __init__(
        self,
        state: State,
        model: Model,
        dt: float = 1e-4,
        integrator: str = "heun",
        hard_collision: float = 0.6,
        adaptive: bool = False,
        dt_safety: float = 1.0,
        dt_max: float = math.inf,
    ):
        if dt <= 0:
            raise ValueError(f"time step must be positive, got {dt}")
        if not dt_max >= dt:
            raise ValueError(f"dt_max must be at least dt = {dt}, got {dt_max}")
        self.state = state
        self.model = model
        self.dt = float(dt)
        """The next step: fixed, or when adaptive the one chosen after the last step."""
        self.dt_reference = float(dt)
        """The scene's dt: the unit in which an adaptive run counts its protocol."""
        self.adaptive = adaptive
        self.dt_safety = float(dt_safety)
        self.dt_max = float(dt_max)
        self.dt_chosen = False
        """Adaptive: whether :attr:`dt` was already chosen from limits (a resumed run)."""
        self.limits: dict[str, float] | None = None
        """Stability limits of the last step's last evaluation."""
        self.on_warning: list[Callable[[Simulation, str], None]] = []
        self.warnings: list[str] = []
        self.guard_ratio = GUARD_RATIO
        self.guard_steps = GUARD_STEPS
        self.guard_sustained = GUARD_SUSTAINED
        self._above = 0  # steps in a row with a fixed dt above a limit
        self.integrator: Integrator = make_integrator(integrator, model, hard_collision)
        self.thermostat: Thermostat | None = None
        self.box: BoxRescale | None = None
        self.stages: list[Stage] = []
        self.writers: list[Writer] = []
        self.on_failure: list[Callable[[Simulation, StabilityError], None]] = []
        self._fields: Fields | None = None
        self._fields_step = -1
        self.wall_time = 0.0

    # -- state queries -----------------------------------------------------
    def fields(self) -> Fields:
        """Fields (densities, temperature, pressures, rates) of the current state.

        After a kick-drift-kick step they come from the step's own evaluation
        at the new positions, brought up to date by :meth:`Model.refresh`
        (no extra density or rate pass); ``acc`` and ``dudt`` are then the
        rates the scheme carries into the next step.
        """
        if self._fields is None or self._fields_step != self.state.step:
            last = self.integrator.evaluated_at(self.state)
            if last is not None:
                self._fields = self.model.refresh(self.state, last)
            else:
                self._fields = self.integrator.evaluate(self.state)
            self._fields_step = self.state.step
        return self._fields

    def observables(self) -> dict[str, float | np.ndarray]:
        """Conserved and mean quantities of the current state; see :func:`observables`."""
        return observables(self.state, self.fields(), self.model)

    @property
    def total_steps(self) -> int:
        """Last step of the protocol (0 without stages)."""
        return self.stages[-1].end if self.stages else 0

    def stage_at(self, step: int) -> Stage | None:
        """The protocol stage containing ``step``, if any."""
        for stage in self.stages:
            if stage.start <= step < stage.end:
                return stage
        return None

    # -- running -----------------------------------------------------------
    def _thermostat_for(self, step: int) -> Thermostat | None:
        if self.stages:
            stage = self.stage_at(step)
            return stage.thermostat if stage is not None else None
        return self.thermostat

    @property
    def position(self) -> float:
        """Where the run is in its protocol, in steps.

        ``state.step`` with a fixed dt; adaptive, the simulated time in
        reference steps, ``state.time / dt_reference``.
        """
        if not self.adaptive:
            return self.state.step
        return self.state.time / self.dt_reference

    def _clock(self, state: State) -> float:
        return state.time / self.dt_reference

    def check_time_step(self, dt: float) -> None:
        """Raise StabilityError when ``dt`` exceeds a stability limit of the current state."""
        limits = self.model.stable_time_step(self.state, self.fields())
        cause, limit = min(limits.items(), key=lambda kv: kv[1])
        if dt > limit:
            raise StabilityError(
                f"step {self.state.step}: time step {dt:.3g} exceeds the {cause} stability "
                f"limit {limit:.3g} (limits: "
                + ", ".join(f"{k} {v:.3g}" for k, v in limits.items())
                + "); use a smaller numerics.dt or numerics.adaptive_dt = true"
            )

    def next_dt(self) -> float:
        """Time step for the next step: fixed, or the adaptive choice (see :attr:`dt`).

        Adaptive, before the first step: the scene's dt, lowered to the safety
        fraction of the current state's limits and to ``dt_max`` if above them.
        """
        if not self.adaptive or self.dt_chosen:
            return self.dt
        limits = self.model.stable_time_step(self.state, self.fields())
        return min(self.dt, self.dt_safety * min(limits.values()), self.dt_max)

    def _after_step(self) -> None:
        """Read the step's limits: choose the next adaptive dt, or guard a fixed one."""
        limits = self.model.limits
        if limits is None:
            return
        self.limits = limits
        cause, limit = min(limits.items(), key=lambda kv: kv[1])
        if self.adaptive:
            self.dt = min(self.dt_safety * limit, self.dt_max)
            self.dt_chosen = True
            return
        ratio = self.dt / limit
        if ratio <= 1.0:
            self._above = 0
            return
        self._above = self._above + 1 if ratio > self.guard_sustained else 0
        values = ", ".join(f"{k} {v:.3g}" for k, v in limits.items())
        step = self.state.step
        particle = self.model.limit_particles.get(cause, -1)
        who = f" set by particle {particle}" if particle >= 0 else ""
        if ratio > self.guard_ratio or self._above > self.guard_steps:
            why = (f"is {ratio:.3g} x the {cause} stability limit {limit:.3g}{who}, above "
                   f"the guard's {self.guard_ratio:g} x" if ratio > self.guard_ratio else
                   f"has been above {self.guard_sustained:g} x the stability limits for "
                   f"{self._above} steps in a row (now {ratio:.3g} x the {cause} limit "
                   f"{limit:.3g}{who})")
            raise StabilityError(
                f"step {step}: time step {self.dt:.3g} {why} (limits: {values}); use a "
                "smaller numerics.dt or numerics.adaptive_dt = true",
                (particle,) if particle >= 0 else ())
        if not self.warnings:
            self._warn(
                f"step {step}: time step {self.dt:.3g} is above the {cause} stability limit "
                f"{limit:.3g}{who} ({ratio:.3g} x; limits: {values}); the run stops if it "
                f"stays above {self.guard_sustained:g} x for {self.guard_steps} steps in a "
                "row; use a smaller numerics.dt or numerics.adaptive_dt = true")

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        if self.on_warning:
            for callback in self.on_warning:
                callback(self, message)
        else:
            warnings.warn(message, TimeStepWarning, stacklevel=4)

    def run(self, n_steps: int) -> None:
        """Advance ``n_steps`` steps, firing writers; StabilityError stops the run.

        On a stability failure the state is left at the last good step, every
        ``on_failure`` callback runs (the output writers save a last frame and
        checkpoint there), and the error is raised again.
        """
        if n_steps < 0:
            raise ValueError(f"number of steps must be >= 0, got {n_steps}")
        self._run(n_steps, None)

    def _run(self, n_steps: int | None, until: float | None) -> None:
        """``n_steps`` steps, or (adaptive) steps until the protocol position ``until``."""
        state = self.state
        t_start = _time.perf_counter()
        ends = {stage.end for stage in self.stages}
        try:
            if not self.adaptive:
                if n_steps:
                    self.check_time_step(self.dt)
                for _ in range(n_steps or 0):
                    self._one_step()
                    at_end = state.step in ends
                    for writer in self.writers:
                        if (writer.every > 0 and state.step % writer.every == 0) or (
                            at_end and getattr(writer, "at_stage_ends", False)
                        ):
                            writer(self)
                return
            done = 0
            while True:
                before = self.position + _EPS
                if n_steps is not None and done >= n_steps:
                    break
                if until is not None and before >= until:
                    break
                self._one_step()
                done += 1
                after = self.position + _EPS
                at_end = any(abs(self.position - end) < _EPS for end in ends)
                for writer in self.writers:
                    if (writer.every > 0 and (after // writer.every) > (before // writer.every)
                            ) or (at_end and getattr(writer, "at_stage_ends", False)):
                        writer(self)
        except StabilityError as err:
            for callback in self.on_failure:
                callback(self, err)
            raise
        finally:
            self.wall_time += _time.perf_counter() - t_start

    def run_protocol(self) -> None:
        """Run the rest of the protocol of stages."""
        if self.adaptive:
            self._run(None, float(self.total_steps))
        else:
            self.run(max(self.total_steps - self.state.step, 0))

    def _boundary_after(self, position: float) -> float | None:
        """The first stage boundary after ``position`` (reference steps), if any."""
        for stage in self.stages:
            if stage.end > position + _EPS:
                return float(stage.end)
        return None

    def _one_step(self) -> None:
        state = self.state
        clock = self._clock if self.adaptive else None
        if self.box is not None:
            self.box.clock = clock
            if self.box(state):
                self.model.neighbours.invalidate()
                self.integrator.invalidate()
        dt = self.next_dt()
        boundary = None
        if self.adaptive:
            position = self.position
            boundary = self._boundary_after(position)
            if boundary is not None and (boundary - position) * self.dt_reference <= dt:
                dt = (boundary - position) * self.dt_reference  # land on the stage's end
            else:
                boundary = None
            position += _EPS
        else:
            position = state.step
        thermostat = self._thermostat_for(position)
        if thermostat is not None:
            thermostat.dt = dt
            thermostat.clock = clock
        fresh = self._fields is not None and self._fields_step == state.step
        if fresh and self.integrator.rates is None and (
            thermostat is None or not self.integrator.hook_at_start
        ):
            self.integrator.rates = (self._fields.acc, self._fields.dudt)
        self.integrator.step(state, dt, thermostat)
        if boundary is not None:
            state.time = boundary * self.dt_reference
        self._fields = None
        self._after_step()
