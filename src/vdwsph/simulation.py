"""Simulation: a state, a model, an integrator and the operations of a run.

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

What acts on a run besides the integrator is an *operation* in
``sim.operations`` (HOOMD-blue's ``Simulation.operations``): *updaters*
change the state at a named hook point of the step (:data:`HOOKS`), *writers*
record it after the step; each fires on a *trigger* (:class:`Periodic`,
:class:`At`, :class:`StageEnds`, :class:`Always`, or any callable of the step
number, combined with ``|``, ``&`` and ``~``)::

    sim.operations.add(Writer(lambda sim: print(sim.state.step), Periodic(100)))
    sim.operations.add(Updater(my_push, At([500]), hook="before_step"))

The scene's protocol is made of the same parts: its box schedule is an
updater (:class:`BoxUpdater`), the run file's frames, log and checkpoints
are writers (:mod:`vdwsph.output`).  The thermostat of the protocol is the
current stage's (``sim.stages``), or without stages ``sim.thermostat``;
setting ``sim.thermostat`` on a simulation with stages is an error
(:class:`SettingConflict`), as it would be ignored.  docs/scripting.md
has worked examples.

Triggers count in protocol positions (:attr:`Simulation.position`): steps
with a fixed dt, reference steps of the scene's dt when adaptive.  An object
in ``sim.writers`` without a ``trigger`` but with an ``every`` attribute (and
optionally a true ``at_stage_ends``) fires every ``every`` steps and at the
last step of every stage, as writers always have.

:meth:`Simulation.state_dict` and :meth:`Simulation.load_state` hold what a
checkpoint needs besides the particles (the next dt, the integrator's own
state from :meth:`vdwsph.integrate.Integrator.state_dict`, the guard's
count): a resumed run continues with the same numbers.
"""

from __future__ import annotations

import bisect
import functools
import math
import time as _time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from vdwsph import choices
from vdwsph.controls import BoxRescale, Thermostat, mean_temperature
from vdwsph.integrate import Integrator, make_integrator
from vdwsph.model import Fields, Model, StabilityError
from vdwsph.state import State

__all__ = ["Simulation", "Writer", "Updater", "BoxUpdater", "Operations", "Stage",
           "Trigger", "Periodic", "At", "StageEnds", "Always", "Never", "OnStep",
           "as_trigger", "HOOKS", "SettingConflict", "observables", "TimeStepWarning",
           "ProtocolEndWarning",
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

HOOKS = ("before_step", "after_densities", "after_step", "stage_end")
"""The hook points of a step where updaters act, in the order they come:

- ``before_step``: before the step (after the previous step's writers), called
  ``action(sim)``; the box schedule acts here;
- ``after_densities``: inside the step's evaluation, between the density pass
  and the EOS (the one at the start of a Heun step, the one at the predicted end
  of a kick-drift-kick step), called ``action(state, rho, rho_long)`` with the
  state being evaluated; the thermostat acts here, at no extra evaluation;
- ``after_step``: after the step, before the writers, called ``action(sim)``;
- ``stage_end``: after the last step of a stage of the protocol, after the
  ``after_step`` updaters and before the writers, called ``action(sim)``.

An updater at ``before_step``, ``after_step`` or ``stage_end`` returns False
when it left the state alone; anything else (``None`` too) tells the
simulation that the state may have changed, and the cached rates and
neighbour list are dropped (one more evaluation and list build).
"""


class SettingConflict(ValueError):
    """A setting of a script that the simulation would ignore: two settings conflict."""


# -- triggers --------------------------------------------------------------
class Trigger:
    """When an operation fires.

    A trigger is asked about one step: ``trigger(sim, before, after)`` is
    whether the step that took the run from protocol position ``before`` to
    ``after`` (:attr:`Simulation.position`: steps with a fixed dt, reference
    steps when adaptive) fires it.  Writers and the updaters after a step ask
    about the step just taken; updaters before a step (and in its evaluation)
    ask about the step that led to the current position, so that
    ``Periodic(10)`` acts before steps 0, 10, 20, ... are taken, as
    HOOMD-blue's updaters do.  Combine triggers with ``|``, ``&`` and ``~``.
    """

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        raise NotImplementedError

    def __or__(self, other: Any) -> Trigger:
        return _Or(self, as_trigger(other))

    def __and__(self, other: Any) -> Trigger:
        return _And(self, as_trigger(other))

    def __invert__(self) -> Trigger:
        return _Not(self)


@dataclass(frozen=True)
class Periodic(Trigger):
    """Every ``every`` steps, at positions ``phase + k * every``.

    Adaptive, the step that reaches or crosses such a position fires it.
    """

    every: int
    phase: int = 0

    def __post_init__(self) -> None:
        if int(self.every) != self.every or self.every < 1:
            raise ValueError(f"Periodic: every must be a positive whole number of steps, "
                             f"got {self.every!r} (use Never() for an operation that never "
                             "fires)")

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        every, phase = self.every, self.phase
        return (after + _EPS - phase) // every > (before + _EPS - phase) // every


@dataclass(frozen=True, init=False)
class At(Trigger):
    """At the given steps (adaptive: the step that reaches or crosses each)."""

    steps: tuple[float, ...]

    def __init__(self, steps: Iterable[float] | float):
        values = (steps,) if isinstance(steps, int | float) else tuple(steps)
        object.__setattr__(self, "steps", tuple(sorted(values)))

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        k = bisect.bisect_right(self.steps, before + _EPS)
        return k < len(self.steps) and self.steps[k] <= after + _EPS


@dataclass(frozen=True)
class StageEnds(Trigger):
    """At the last step of every stage of the protocol (``sim.stages``)."""

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        for stage in sim.stages:
            if abs(after - stage.end) < _EPS:
                return True
        return False


@dataclass(frozen=True)
class Always(Trigger):
    """At every step."""

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        return True


@dataclass(frozen=True)
class Never(Trigger):
    """At no step (an operation kept but switched off)."""

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        return False


@dataclass(frozen=True)
class OnStep(Trigger):
    """Whenever ``predicate(step)`` is true, with ``step`` the state's step count
    (after the step for writers, before it for updaters that act before it)."""

    predicate: Callable[[int], bool]

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        return bool(self.predicate(sim.state.step))


@dataclass(frozen=True)
class _Or(Trigger):
    a: Trigger
    b: Trigger

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        return self.a(sim, before, after) or self.b(sim, before, after)


@dataclass(frozen=True)
class _And(Trigger):
    a: Trigger
    b: Trigger

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        return self.a(sim, before, after) and self.b(sim, before, after)


@dataclass(frozen=True)
class _Not(Trigger):
    a: Trigger

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        return not self.a(sim, before, after)


def as_trigger(value: Any) -> Trigger:
    """A trigger from a trigger, a number of steps (:class:`Periodic`), ``None``
    (:class:`Always`) or a callable of the step number (:class:`OnStep`)."""
    if isinstance(value, Trigger):
        return value
    if value is None:
        return Always()
    if isinstance(value, bool):
        return Always() if value else Never()
    if isinstance(value, int | np.integer):
        return Periodic(int(value))
    if callable(value):
        return OnStep(value)
    raise TypeError(f"not a trigger: {value!r} (use Periodic, At, StageEnds, Always, a number "
                    "of steps or a callable of the step)")


@dataclass(frozen=True)
class _Every(Trigger):
    """``Periodic(every) | StageEnds()`` (or either alone) in one call: the writers of a run
    file ask it after every step."""

    every: int
    at_stage_ends: bool

    def __call__(self, sim: Simulation, before: float, after: float) -> bool:
        every = self.every
        if every > 0 and (after + _EPS) // every > (before + _EPS) // every:
            return True
        if self.at_stage_ends:
            for stage in sim.stages:
                if abs(after - stage.end) < _EPS:
                    return True
        return False

    def __repr__(self) -> str:
        parts = ([f"Periodic({self.every})"] if self.every > 0 else []) + (
            ["StageEnds()"] if self.at_stage_ends else [])
        return " | ".join(parts) or "Never()"


@functools.lru_cache(maxsize=256)
def every_trigger(every: int, at_stage_ends: bool = False) -> Trigger:
    """The trigger of a writer fired every ``every`` steps (none if ``every <= 0``), and
    with ``at_stage_ends`` at the last step of every stage too: ``Periodic(every) |
    StageEnds()`` (one shared object per pair of values: triggers are immutable)."""
    return _Every(every, bool(at_stage_ends))


def _fires(op: Any, sim: Simulation, before: float, after: float) -> bool:
    """Whether operation ``op`` fires for the step (before, after]."""
    trigger = getattr(op, "trigger", None)
    if trigger is not None:
        return trigger(sim, before, after)
    # A writer of the first API: ``every`` steps, and stage ends if it asks.
    return every_trigger(getattr(op, "every", 0), bool(getattr(op, "at_stage_ends", False)))(
        sim, before, after)


# -- operations ------------------------------------------------------------
class Updater:
    """``action`` at hook point ``hook`` (:data:`HOOKS`) of every step ``trigger`` fires on.

    ``name`` (optional) finds it again in :class:`Operations` and keys its state
    in a checkpoint when the action has ``state_dict``/``load_state`` methods.
    """

    def __init__(self, action: Callable[..., Any], trigger: Any = None,
                 hook: str = "before_step", name: str = ""):
        if hook not in HOOKS:
            raise ValueError(f"unknown hook point {hook!r}; choose one of {', '.join(HOOKS)}")
        if not callable(action):
            raise TypeError(f"an updater's action must be callable, got {action!r}")
        self.action = action
        self.trigger = as_trigger(trigger)
        self.hook = hook
        self.name = name

    def __call__(self, *args: Any) -> Any:
        return self.action(*args)

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"Updater({label}{self.action!r}, {self.trigger!r}, hook={self.hook!r})"


class BoxUpdater(Updater):
    """The box schedule (:class:`~vdwsph.controls.BoxRescale`) as an updater before every
    step; an adaptive run follows it in simulated time."""

    def __init__(self, box: BoxRescale, name: str = "box"):
        super().__init__(self._apply, Always(), "before_step", name)
        self.box = box

    def _apply(self, sim: Simulation) -> bool:
        self.box.clock = sim._clock if sim.adaptive_dt else None
        return self.box(sim.state)

    def __repr__(self) -> str:
        return f"BoxUpdater({self.box!r})"


class Writer:
    """``action(sim)`` after every step ``trigger`` fires on (the state is not to be changed:
    use an :class:`Updater` at ``after_step`` for that)."""

    def __init__(self, action: Callable[[Simulation], Any], trigger: Any = None, name: str = ""):
        if not callable(action):
            raise TypeError(f"a writer's action must be callable, got {action!r}")
        self.action = action
        self.trigger = as_trigger(trigger)
        self.name = name

    def __call__(self, sim: Simulation) -> None:
        self.action(sim)

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"Writer({label}{self.action!r}, {self.trigger!r})"


class Operations:
    """The updaters and writers of a simulation, each fired on its trigger.

    ``updaters`` and ``writers`` are plain lists (in the order operations fire);
    :meth:`add` puts an operation in the right one.
    """

    def __init__(self) -> None:
        self.updaters: list[Updater] = []
        self.writers: list[Any] = []

    def add(self, op: Any) -> Any:
        """Add an :class:`Updater` or a writer (a :class:`Writer`, or any callable of the
        simulation with a ``trigger`` or ``every`` attribute); returns it."""
        if isinstance(op, Updater):
            self.updaters.append(op)
        elif isinstance(op, Writer) or (callable(op) and (
                hasattr(op, "trigger") or hasattr(op, "every"))):
            self.writers.append(op)
        else:
            raise TypeError(
                f"cannot add {op!r} as an operation: wrap a callable in Updater(action, "
                "trigger, hook=...) or Writer(action, trigger)")
        return op

    def __iadd__(self, op: Any) -> Operations:
        """``sim.operations += op`` is :meth:`add`."""
        self.add(op)
        return self

    def remove(self, op: Any) -> None:
        """Remove an operation added before."""
        for ops in (self.updaters, self.writers):
            if any(o is op for o in ops):
                ops[:] = [o for o in ops if o is not op]
                return
        raise ValueError(f"{op!r} is not an operation of this simulation")

    def find(self, name: str) -> Any | None:
        """The first operation named ``name``, or None."""
        return next((op for op in self if getattr(op, "name", "") == name), None)

    def __iter__(self) -> Iterator[Any]:
        yield from self.updaters
        yield from self.writers

    def __len__(self) -> int:
        return len(self.updaters) + len(self.writers)

    def __contains__(self, op: object) -> bool:
        return any(o is op for o in self)

    def at(self, hook: str) -> list[Updater]:
        """The updaters at hook point ``hook``, in order."""
        return [u for u in self.updaters if u.hook == hook]


def _chain(hooks: list[Callable[[State, np.ndarray, np.ndarray], Any]]
           ) -> Callable[[State, np.ndarray, np.ndarray], None]:
    def hook(state: State, rho: np.ndarray, rho_long: np.ndarray) -> None:
        for h in hooks:
            h(state, rho, rho_long)
    return hook


class TimeStepWarning(UserWarning):
    """A fixed time step crossed a stability limit during the run."""


class ProtocolEndWarning(UserWarning):
    """A run went on past the end of its last stage, where no stage's thermostat acts."""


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


def _renamed(old: str, new: str) -> None:
    warnings.warn(f"Simulation.{old} is now Simulation.{new}, the name of the scene key "
                  f"numerics.{new}; the old name will go", DeprecationWarning, stacklevel=3)


class _Renamed:
    """An old attribute name of :class:`Simulation` (deprecated): reads and writes the new
    one, converting a written value with ``cast``."""

    def __init__(self, new: str, cast: Callable[[Any], Any]) -> None:
        self.new, self.cast = new, cast

    def __set_name__(self, owner: type, name: str) -> None:
        self.old = name

    def __get__(self, sim: Any, owner: type | None = None) -> Any:
        if sim is None:
            return self
        _renamed(self.old, self.new)
        return getattr(sim, self.new)

    def __set__(self, sim: Any, value: Any) -> None:
        _renamed(self.old, self.new)
        setattr(sim, self.new, self.cast(value))


class Simulation:
    """A run: ``state`` advanced by ``integrator`` under ``model`` with controls and writers.

    Args:
        state: initial particle state (modified in place by :meth:`run`).
        model: the SPH model (fluid, kernels, backend).
        dt: fixed time step (scaled time), or the first step when ``adaptive_dt``.
        integrator: ``"heun"`` (improved Euler) or ``"kick_drift_kick"``.
        hard_collision: elastic collision distance (scaled length; 0 disables).
        adaptive_dt: choose each step from the stability limits of the last
            evaluation (lagged one step); the protocol (stages, writers) is
            then counted in reference steps of ``dt`` of simulated time.
        cfl: fraction of the smallest stability limit used when adaptive.
        dt_max: largest adaptive step.

    The arguments and attributes have the names of the scene's
    ``[numerics]`` keys; the old names ``adaptive`` and ``dt_safety`` still
    work, with a DeprecationWarning.

    With a fixed ``dt`` the limits of every step's evaluation are checked: the
    first crossing warns (:class:`TimeStepWarning`, or the ``on_warning``
    callbacks), and a dt above :data:`GUARD_SUSTAINED` times a limit for more
    than :data:`GUARD_STEPS` steps in a row (or above ``guard_ratio`` times one,
    if a script sets it) stops the run with a StabilityError (docs/time_step.md).

    ``operations`` holds the updaters and writers (see the module's text);
    ``writers`` is ``operations.writers`` and ``box`` the schedule of the
    :class:`BoxUpdater` named ``"box"``.  ``thermostat`` acts in a run without
    stages; with stages each stage's own thermostat acts, and setting
    ``thermostat`` raises :class:`SettingConflict`.
    """

    def __init__(
        self,
        state: State,
        model: Model,
        dt: float = 1e-4,
        integrator: str = choices.DEFAULTS["integrator"],
        hard_collision: float = choices.DEFAULTS["hard_collision"],
        adaptive_dt: bool = False,
        cfl: float = 1.0,
        dt_max: float = math.inf,
        *,
        adaptive: bool | None = None,
        dt_safety: float | None = None,
    ):
        if adaptive is not None:
            _renamed("adaptive", "adaptive_dt")
            adaptive_dt = adaptive
        if dt_safety is not None:
            _renamed("dt_safety", "cfl")
            cfl = dt_safety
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
        self.adaptive_dt = bool(adaptive_dt)
        self.cfl = float(cfl)
        self.dt_max = float(dt_max)
        self.dt_chosen = False
        """Adaptive: whether :attr:`dt` was already chosen from limits (a resumed run)."""
        self.limits: dict[str, float] | None = None
        """Stability limits of the last step's last evaluation."""
        self.on_warning: list[Callable[[Simulation, str], None]] = []
        self.warnings: list[str] = []
        self._warned_time_step = False  # each warning once per run
        self._warned_past_end = False
        self.guard_ratio = GUARD_RATIO
        self.guard_steps = GUARD_STEPS
        self.guard_sustained = GUARD_SUSTAINED
        self._above = 0  # steps in a row with a fixed dt above a limit
        self.integrator: Integrator = make_integrator(integrator, model, hard_collision)
        self.operations = Operations()
        """Updaters and writers, each on its trigger."""
        self._thermostat: Thermostat | None = None
        self.stages: list[Stage] = []
        self._previous: float | None = None  # position at the start of the last step
        self.on_failure: list[Callable[[Simulation, StabilityError], None]] = []
        self._fields: Fields | None = None
        self._fields_step = -1
        self.wall_time = 0.0

    # -- settings --------------------------------------------------------------
    adaptive = _Renamed("adaptive_dt", bool)
    dt_safety = _Renamed("cfl", float)

    @property
    def writers(self) -> list[Any]:
        """The writers, ``operations.writers`` (a list: append to it, or use
        :meth:`Operations.add`)."""
        return self.operations.writers

    @writers.setter
    def writers(self, writers: Iterable[Any]) -> None:
        self.operations.writers[:] = list(writers)

    @property
    def thermostat(self) -> Thermostat | None:
        """The thermostat of a run without stages (``None``: none).

        With stages the protocol's stages choose it: setting one then raises
        :class:`SettingConflict` (it would be ignored), and so does a run whose
        stages were added after a thermostat was set.
        """
        return self._thermostat

    @thermostat.setter
    def thermostat(self, thermostat: Thermostat | None) -> None:
        if thermostat is not None and self.stages:
            raise SettingConflict(self._thermostat_conflict(thermostat))
        self._thermostat = thermostat

    def _thermostat_conflict(self, thermostat: Thermostat) -> str:
        names = ", ".join(
            f"{s.name} ({'no thermostat' if s.thermostat is None else type(s.thermostat).__name__})"
            for s in self.stages)
        return (
            f"sim.thermostat was set to {type(thermostat).__name__}, but this simulation runs "
            f"a protocol of {len(self.stages)} stage(s) ({names}) and each stage's own "
            "thermostat acts in its steps, so the one set would be ignored. Change a stage's "
            "thermostat (sim.stages[k] = dataclasses.replace(sim.stages[k], thermostat=...)), "
            "or clear sim.stages to run without a protocol, or add it as an updater acting in "
            "addition to the stages': sim.operations.add(Updater(thermostat, "
            "hook=\"after_densities\"))"
        )

    def check_settings(self) -> None:
        """Raise :class:`SettingConflict` if something set would be ignored by :meth:`run`."""
        if self._thermostat is not None and self.stages:
            raise SettingConflict(self._thermostat_conflict(self._thermostat))
        for op in self.operations.updaters:
            if not isinstance(op, Updater):
                raise SettingConflict(
                    f"{op!r} in sim.operations.updaters is not an Updater: it has no hook "
                    "point or trigger and would never act; add it as "
                    "sim.operations.add(Updater(action, trigger, hook=...))")
        for op in self.operations.writers:
            if getattr(op, "trigger", None) is None and not hasattr(op, "every"):
                raise SettingConflict(
                    f"{op!r} in sim.writers has neither a trigger nor an 'every' attribute: "
                    "it would never be called; add it as "
                    "sim.operations.add(Writer(action, trigger))")

    @property
    def box(self) -> BoxRescale | None:
        """The box schedule: that of the :class:`BoxUpdater` named ``"box"``, if any."""
        op = self.operations.find("box")
        return op.box if isinstance(op, BoxUpdater) else None

    @box.setter
    def box(self, box: BoxRescale | None) -> None:
        ups = self.operations.updaters
        k = next((k for k, op in enumerate(ups) if isinstance(op, BoxUpdater)
                  and op.name == "box"), None)
        if box is None:
            if k is not None:
                del ups[k]
        elif k is not None:
            ups[k] = BoxUpdater(box)
        else:
            # Before the updaters a script added: the box changes first, as it always did.
            ups.insert(0, BoxUpdater(box))

    def invalidate(self) -> None:
        """The state was changed from outside the step: drop the cached rates, fields
        and neighbour list (the next step evaluates them afresh)."""
        self.model.neighbours.invalidate()
        self.integrator.invalidate()
        self._fields = None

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
        if not self.adaptive_dt:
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
        if not self.adaptive_dt or self.dt_chosen:
            return self.dt
        limits = self.model.stable_time_step(self.state, self.fields())
        return min(self.dt, self.cfl * min(limits.values()), self.dt_max)

    def _after_step(self) -> None:
        """Read the step's limits: choose the next adaptive dt, or guard a fixed one."""
        limits = self.model.limits
        if limits is None:
            return
        self.limits = limits
        cause, limit = min(limits.items(), key=lambda kv: kv[1])
        if self.adaptive_dt:
            self.dt = min(self.cfl * limit, self.dt_max)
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
        if not self._warned_time_step:
            self._warned_time_step = True
            self._warn(
                f"step {step}: time step {self.dt:.3g} is above the {cause} stability limit "
                f"{limit:.3g}{who} ({ratio:.3g} x; limits: {values}); the run stops if it "
                f"stays above {self.guard_sustained:g} x for {self.guard_steps} steps in a "
                "row; use a smaller numerics.dt or numerics.adaptive_dt = true")

    def _warn(self, message: str, category: type[Warning] = TimeStepWarning) -> None:
        self.warnings.append(message)
        if self.on_warning:
            for callback in self.on_warning:
                callback(self, message)
        else:
            warnings.warn(message, category, stacklevel=4)

    def run(self, n_steps: int) -> None:
        """Advance ``n_steps`` steps, firing the operations; StabilityError stops the run.

        On a stability failure the state is left at the last good step, every
        ``on_failure`` callback runs (the output writers save a last frame and
        checkpoint there), and the error is raised again.  A conflict of
        settings (:meth:`check_settings`) raises :class:`SettingConflict` first.
        """
        if n_steps < 0:
            raise ValueError(f"number of steps must be >= 0, got {n_steps}")
        self._run(n_steps, None)

    def _run(self, n_steps: int | None, until: float | None) -> None:
        """``n_steps`` steps, or (adaptive) steps until the protocol position ``until``."""
        self.check_settings()
        t_start = _time.perf_counter()
        try:
            if not self.adaptive_dt and n_steps:
                self.check_time_step(self.dt)
            done = 0
            while n_steps is None or done < n_steps:
                before = self.position
                if until is not None and before + _EPS >= until:
                    break
                self._one_step(before)
                done += 1
                self._after_operations(before, self.position)
        except StabilityError as err:
            for callback in self.on_failure:
                callback(self, err)
            raise
        finally:
            self.wall_time += _time.perf_counter() - t_start

    def _after_operations(self, before: float, after: float) -> None:
        """The updaters after the step, those of a stage's end, then the writers."""
        ops = self.operations
        if ops.updaters:
            at_end = None
            for op in list(ops.updaters):
                if op.hook == "after_step" or op.hook == "stage_end":
                    if op.hook == "stage_end":
                        if at_end is None:
                            at_end = StageEnds()(self, before, after)
                        if not at_end:
                            continue
                    if op.trigger(self, before, after) and op(self) is not False:
                        self.invalidate()
        for writer in list(ops.writers):
            if _fires(writer, self, before, after):
                writer(self)

    def run_protocol(self) -> None:
        """Run the rest of the protocol of stages."""
        if self.adaptive_dt:
            self._run(None, float(self.total_steps))
        else:
            self.run(max(self.total_steps - self.state.step, 0))

    def _boundary_after(self, position: float) -> float | None:
        """The first stage boundary after ``position`` (reference steps), if any."""
        for stage in self.stages:
            if stage.end > position + _EPS:
                return float(stage.end)
        return None

    def _one_step(self, position: float) -> None:
        state = self.state
        start = position
        clock = self._clock if self.adaptive_dt else None
        # Updaters before the step and in its evaluation ask about the step that led here.
        last = (self._previous if self._previous is not None else position - 1, position)
        hooks: list[Callable[[State, np.ndarray, np.ndarray], Any]] = []
        for op in list(self.operations.updaters):
            if op.hook == "before_step":
                if op.trigger(self, *last) and op(self) is not False:
                    # Fields a writer evaluated before the change are stale too (the rates
                    # must not depend on whether a frame was written at this step).
                    self.invalidate()
            elif op.hook == "after_densities" and op.trigger(self, *last):
                hooks.append(op.action)
        dt = self.next_dt()
        boundary = None
        if self.adaptive_dt:
            boundary = self._boundary_after(position)
            if boundary is not None and (boundary - position) * self.dt_reference <= dt:
                dt = (boundary - position) * self.dt_reference  # land on the stage's end
            else:
                boundary = None
            position += _EPS
        thermostat = self._thermostat_for(position)
        if self.stages and not self._warned_past_end and position >= self.stages[-1].end:
            self._warned_past_end = True
            last_stage = self.stages[-1]
            self._warn(f"step {state.step}: the run goes on past the end of its protocol "
                       f"(stage {last_stage.name!r} ended at {last_stage.end} steps of the "
                       f"reference dt{', adaptive steps are longer' if self.adaptive_dt else ''})"
                       ": no stage's thermostat acts from here; lengthen the last stage",
                       ProtocolEndWarning)
        if thermostat is not None:
            hooks.insert(0, thermostat)
        for h in hooks:
            if isinstance(h, Thermostat):
                h.dt = dt
                h.clock = clock
        hook = None if not hooks else hooks[0] if len(hooks) == 1 else _chain(hooks)
        fresh = self._fields is not None and self._fields_step == state.step
        if fresh and self.integrator.rates is None and (
            hook is None or not self.integrator.hook_at_start
        ):
            self.integrator.rates = (self._fields.acc, self._fields.dudt)
        self._fields = None  # stale after the step; freed before its evaluation
        self.integrator.step(state, dt, hook)
        if boundary is not None:
            state.time = boundary * self.dt_reference
        self._previous = start
        self._after_step()

    # -- checkpoints -----------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint holds besides the particles, so that a resumed run continues
        with the same numbers: the next dt, the integrator's own state
        (:meth:`Integrator.state_dict`), the guard's count, where the last step started,
        and the state of every named operation that has a ``state_dict`` method."""
        d: dict[str, Any] = {"dt": self.dt, "integrator": self.integrator.state_dict(),
                             "guard_steps_above": self._above}
        if self.adaptive_dt:
            d["dt_chosen"] = int(self.dt_chosen)
        if self._previous is not None:
            d["previous_position"] = float(self._previous)
        ops = {}
        for op in self.operations:
            target = getattr(op, "action", op)
            name = getattr(op, "name", "")
            if name and callable(getattr(target, "state_dict", None)):
                ops[name] = target.state_dict()
        if ops:
            d["operations"] = ops
        return d

    def load_state(self, d: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict` (read back from a checkpoint).

        Checkpoints written before integrators kept their own state hold
        ``collisions``, ``rates_acc`` and ``rates_dudt`` at the top level: they
        are read as well.
        """
        self.dt = float(d.get("dt", self.dt))
        self.dt_chosen = bool(d.get("dt_chosen", self.state.step > 0))
        integrator = d.get("integrator")
        if integrator is None:
            integrator = {k: d[k] for k in ("collisions", "rates_acc", "rates_dudt") if k in d}
        self.integrator.load_state(integrator)
        self._above = int(d.get("guard_steps_above", 0))
        previous = d.get("previous_position")
        self._previous = None if previous is None else float(previous)
        for name, value in d.get("operations", {}).items():
            op = self.operations.find(name)
            target = getattr(op, "action", op)
            if op is None or not callable(getattr(target, "load_state", None)):
                raise SettingConflict(
                    f"the checkpoint holds the state of operation {name!r}, which this "
                    "simulation does not have (add it before loading the checkpoint)")
            target.load_state(value)
        self._fields = None
