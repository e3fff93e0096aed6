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

import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vdwsph.controls import BoxRescale, Thermostat, mean_temperature
from vdwsph.integrate import Integrator, make_integrator
from vdwsph.model import Fields, Model, StabilityError
from vdwsph.state import State

__all__ = ["Simulation", "Writer", "Stage", "observables"]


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
        adaptive: choose each step from the stability limits (lagged one step).
        dt_safety: fraction of the smallest stability limit used when adaptive.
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
    ):
        if dt <= 0:
            raise ValueError(f"time step must be positive, got {dt}")
        self.state = state
        self.model = model
        self.dt = float(dt)
        self.adaptive = adaptive
        self.dt_safety = float(dt_safety)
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
        """Time step for the next step: fixed, or the safety fraction of the smallest limit."""
        if not self.adaptive:
            return self.dt
        limits = self.model.stable_time_step(self.state, self.fields())
        return self.dt_safety * min(limits.values())

    def run(self, n_steps: int) -> None:
        """Advance ``n_steps`` steps, firing writers; StabilityError stops the run.

        On a stability failure the state is left at the last good step, every
        ``on_failure`` callback runs (the output writers save a last frame and
        checkpoint there), and the error is raised again.
        """
        if n_steps < 0:
            raise ValueError(f"number of steps must be >= 0, got {n_steps}")
        state = self.state
        t_start = _time.perf_counter()
        ends = {stage.end for stage in self.stages}
        try:
            if n_steps and not self.adaptive:
                self.check_time_step(self.dt)
            for _ in range(n_steps):
                self._one_step()
                at_end = state.step in ends
                for writer in self.writers:
                    if (writer.every > 0 and state.step % writer.every == 0) or (
                        at_end and getattr(writer, "at_stage_ends", False)
                    ):
                        writer(self)
        except StabilityError as err:
            for callback in self.on_failure:
                callback(self, err)
            raise
        finally:
            self.wall_time += _time.perf_counter() - t_start

    def run_protocol(self) -> None:
        """Run the rest of the protocol of stages."""
        self.run(max(self.total_steps - self.state.step, 0))

    def _one_step(self) -> None:
        state = self.state
        if self.box is not None and self.box(state):
            self.model.neighbours.invalidate()
            self.integrator.invalidate()
        dt = self.next_dt()
        thermostat = self._thermostat_for(state.step)
        if thermostat is not None:
            thermostat.dt = dt
        fresh = self._fields is not None and self._fields_step == state.step
        if fresh and self.integrator.rates is None and (
            thermostat is None or not self.integrator.hook_at_start
        ):
            self.integrator.rates = (self._fields.acc, self._fields.dudt)
        self.integrator.step(state, dt, thermostat)
        self._fields = None
