"""From a scene to a running simulation, and back from a checkpoint.

``simulation_from_scene`` builds the state, the model and the protocol of a
scene; ``resume`` continues an interrupted run from its checkpoint with the
same numbers it would have produced uninterrupted.  ``open_checkpoint`` reads
and verifies a checkpoint, falling back to the previous one when the last is
damaged; ``check_extension`` decides whether a changed scene only extends the
protocol of a checkpoint's run (the one change a resumed run accepts).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from vdwsph import terms
from vdwsph.adaptive_model import AdaptiveModel
from vdwsph.controls import (
    BoxRescale,
    Constant,
    LocalThermostat,
    Piecewise,
    Ramp,
    RelaxationThermostat,
    RescaleThermostat,
    Thermostat,
    Variant,
)
from vdwsph.initial import initial_state
from vdwsph.io.checkpoint import Checkpoint, previous_path, read_checkpoint
from vdwsph.io.safety import CheckpointError
from vdwsph.model import Model
from vdwsph.scene import Scene, SceneError, parse_scene
from vdwsph.shifting import shifting_updater
from vdwsph.simulation import BoxUpdater, Simulation, Stage
from vdwsph.state import State
from vdwsph.threads import resolve_threads

__all__ = ["model_from_scene", "simulation_from_scene", "resume", "open_checkpoint",
           "check_extension"]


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
            skin=n.skin, coefficients=terms.pair_values(n), threads=threads,
            kernel=n.kernel,
        )
        model.threads_source = source
        return model
    model = Model(
        scene.fluid, n.h, n.H, backend=backend or n.backend, neighbour_method=n.neighbours,
        skin=n.skin, coefficients=terms.pair_values(n), threads=threads, kernel=n.kernel,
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
    if stage.thermostat == "local":
        return LocalThermostat(scene.fluid, target, stage.tau)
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
        sim.operations.add(BoxUpdater(BoxRescale(initial_box,
                                                 Piecewise(tuple(knots), tuple(factors)))))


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
                     hard_collision=n.hard_collision, adaptive_dt=n.adaptive_dt, cfl=n.cfl,
                     dt_max=n.dt_max)
    _protocol(sim, scene, initial_box)
    strength = n.extra.get("shifting", 0.0)
    if strength > 0:
        sim.operations.add(shifting_updater(sim, strength=strength,
                                            every=n.extra.get("shifting_every", 4)))
    return sim


def open_checkpoint(path: str | Path, warn=sys.stderr) -> Checkpoint:
    """Read and verify the checkpoint at ``path``; if it is damaged or missing and the
    previous one (:func:`~vdwsph.io.checkpoint.previous_path`) is sound, that one,
    with a warning on ``warn`` naming what was wrong.  Raises
    :class:`~vdwsph.io.safety.CheckpointError` when neither can be used."""
    try:
        return read_checkpoint(path)
    except CheckpointError as err:
        prev = previous_path(path)
        if not prev.is_file():
            raise
        try:
            ckpt = read_checkpoint(prev)
        except CheckpointError as err_prev:
            raise CheckpointError(f"{err}; the previous checkpoint too: {err_prev}") from None
        if warn is not None:
            print(f"sph-run: warning: {err}; resuming from the previous checkpoint {prev} "
                  f"(step {ckpt.state.step})", file=warn)
        return ckpt


def check_extension(old: Scene, new: Scene, step: int) -> list[str]:
    """What ``new`` adds to the protocol of ``old`` (a run now at ``step``), as sentences.

    Raises :class:`~vdwsph.scene.SceneError` unless ``new`` equals ``old`` except
    for a longer last stage or further stages: anything else would change the
    part already run.  A stage whose temperature ramps or whose box is scaled
    cannot be made longer (its rates would change), only followed.
    """
    def rest(scene: Scene) -> Scene:
        return dataclasses.replace(scene, stages=(), text="", source="", overrides=())

    if rest(old) != rest(new):
        changed = [f.name for f in dataclasses.fields(Scene)
                   if f.name not in ("stages", "text", "source", "overrides")
                   and getattr(old, f.name) != getattr(new, f.name)]
        raise SceneError(
            "a resumed run can only extend the protocol (more steps, further stages); "
            f"this scene also changes [{'], ['.join(changed)}]"
        )
    if len(new.stages) < len(old.stages):
        raise SceneError(f"a resumed run can only extend the protocol; the scene has "
                         f"{len(new.stages)} stages, the run {len(old.stages)}")
    added = []
    for k, (a, b) in enumerate(zip(old.stages, new.stages, strict=False)):
        last = k == len(old.stages) - 1
        if a == b:
            continue
        if not last or dataclasses.replace(b, steps=a.steps) != a or b.steps < a.steps:
            how = "has fewer steps" if b.steps < a.steps else "changes"
            raise SceneError(
                f"a resumed run can only extend the protocol; stage {k + 1} ({a.name}) "
                f"{how}" + ("" if last else " and it is not the last stage")
            )
        if isinstance(a.temperature, tuple) or a.box_scale != 1.0:
            raise SceneError(
                f"stage {k + 1} ({a.name}) ramps its temperature or scales the box: making "
                "it longer would change the steps already run; add a further stage instead"
            )
        added.append(f"stage {k + 1} ({a.name}) {a.steps} -> {b.steps} steps")
    for k, b in enumerate(new.stages[len(old.stages):], start=len(old.stages)):
        added.append(f"new stage {k + 1} ({b.name}) of {b.steps} steps")
    if new.total_steps < step:
        raise SceneError(f"the protocol ends at step {new.total_steps}, before the "
                         f"checkpoint's step {step}")
    return added


def resume(
    checkpoint: str | Path | Checkpoint, backend: str | None = None, threads: int | None = None,
    scene: Scene | None = None,
) -> tuple[Simulation, Scene]:
    """The simulation stored in ``checkpoint``, ready to continue its protocol.

    ``scene`` replaces the stored scene; give only one that
    :func:`check_extension` accepts.
    """
    ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else read_checkpoint(checkpoint)
    if scene is None:
        scene = parse_scene(ckpt.scene_text, source=str(ckpt.path))
    sim = simulation_from_scene(scene, backend, threads, state=ckpt.state)
    sim.load_state(ckpt.extra)
    return sim, scene
