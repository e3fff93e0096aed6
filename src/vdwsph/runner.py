"""From a scene to a running simulation, and back from a checkpoint.

``simulation_from_scene`` builds the state, the model and the protocol of a
scene; ``resume`` continues an interrupted run from its checkpoint with the
same numbers it would have produced uninterrupted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vdwsph.adaptive_model import AdaptiveModel
from vdwsph.controls import (
    BoxRescale,
    Constant,
    Piecewise,
    Ramp,
    RelaxationThermostat,
    RescaleThermostat,
    Thermostat,
    Variant,
)
from vdwsph.initial import initial_state
from vdwsph.io import load_checkpoint
from vdwsph.model import Model
from vdwsph.scene import Scene, parse_scene
from vdwsph.simulation import Simulation, Stage
from vdwsph.state import State
from vdwsph.threads import resolve_threads

__all__ = ["model_from_scene", "simulation_from_scene", "resume"]


def model_from_scene(scene: Scene, backend: str | None = None, threads: int | None = None) -> Model:
    """The model a scene asks for; ``backend`` and ``threads`` override the scene's.

    The thread count: ``threads`` if given, else ``OMP_NUM_THREADS``, else the
    scene's (lowered to the usable cores); :func:`vdwsph.threads.resolve_threads`.
    """
    n = scene.numerics
    threads, source = resolve_threads(threads, n.threads)
    if n.adaptive:
        model = AdaptiveModel(
            scene.fluid, n.h, n.H, n.eta, n.h_min, n.h_max, backend=backend or n.backend,
            skin=n.skin, av_alpha=n.av_alpha, av_beta=n.av_beta, threads=threads,
            kernel=n.kernel,
        )
        model.threads_source = source
        return model
    model = Model(
        scene.fluid, n.h, n.H, backend=backend or n.backend, neighbour_method=n.neighbours,
        skin=n.skin, av_alpha=n.av_alpha, av_beta=n.av_beta,
        threads=threads, kernel=n.kernel,
    )
    model.threads_source = source
    return model


def _thermostat(scene: Scene, stage, start: int, end: int) -> Thermostat | None:
    if stage.thermostat == "none" or stage.temperature is None:
        return None
    target: Variant
    if isinstance(stage.temperature, tuple):
        target = Ramp(stage.temperature[0], stage.temperature[1], start, end)
    else:
        target = Constant(float(stage.temperature))
    if stage.thermostat == "relax":
        return RelaxationThermostat(scene.fluid, target, stage.tau)
    return RescaleThermostat(scene.fluid, target)


def _protocol(sim: Simulation, scene: Scene, initial_box: np.ndarray) -> None:
    """Stages with their thermostats, and the box as a piecewise-linear length factor."""
    start, knots, factors = 0, [0], [1.0]
    for stage in scene.stages:
        end = start + stage.steps
        sim.stages.append(Stage(stage.name, start, end, _thermostat(scene, stage, start, end)))
        knots.append(end)
        factors.append(factors[-1] * stage.box_scale)
        start = end
    if any(f != 1.0 for f in factors):
        sim.box = BoxRescale(initial_box, Piecewise(tuple(knots), tuple(factors)))


def simulation_from_scene(
    scene: Scene,
    backend: str | None = None,
    threads: int | None = None,
    state: State | None = None,
) -> Simulation:
    """A :class:`Simulation` of ``scene`` at its initial state (or the given ``state``)."""
    model = model_from_scene(scene, backend, threads)
    initial_box = np.array(scene.domain.box, dtype=np.float64)
    if state is None:
        state = initial_state(scene, density=model.long_density)
    n = scene.numerics
    sim = Simulation(state, model, dt=n.dt, integrator=n.integrator,
                     hard_collision=n.hard_collision, adaptive=n.adaptive_dt, dt_safety=n.cfl,
                     dt_max=n.dt_max)
    _protocol(sim, scene, initial_box)
    return sim


def resume(
    checkpoint: str | Path, backend: str | None = None, threads: int | None = None
) -> tuple[Simulation, Scene]:
    """The simulation stored in ``checkpoint``, ready to continue its protocol."""
    state, extra, text = load_checkpoint(checkpoint)
    scene = parse_scene(text, source=str(checkpoint))
    sim = simulation_from_scene(scene, backend, threads, state=state)
    sim.dt = float(extra.get("dt", sim.dt))
    sim.dt_chosen = bool(extra.get("dt_chosen", state.step > 0))
    sim.integrator.collisions = int(extra.get("collisions", 0))
    if "rates_acc" in extra:
        sim.integrator.rates = (np.asarray(extra["rates_acc"]), np.asarray(extra["rates_dudt"]))
    return sim, scene
