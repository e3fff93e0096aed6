"""Operations of a simulation: updaters and writers on triggers, hook points, settings that
conflict, and the integrators' own state through a checkpoint."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import backends
from vdwsph.controls import RescaleThermostat
from vdwsph.io.checkpoint import read_checkpoint, save_checkpoint
from vdwsph.output import attach_output
from vdwsph.runner import resume, simulation_from_scene
from vdwsph.scene import parse_scene
from vdwsph.simulation import (
    HOOKS,
    Always,
    At,
    BoxUpdater,
    Never,
    OnStep,
    Periodic,
    SettingConflict,
    Simulation,
    StageEnds,
    Updater,
    Writer,
    as_trigger,
)

FAST = "fortran" if "fortran" in backends.available() else "numpy"
KDK = "kick_drift_kick"


def tiny(integrator: str = "heun", backend: str = FAST, **replace: str):
    text = TINY_SCENE.format(backend=backend, integrator=integrator)
    for old, new in replace.items():
        text = text.replace(old, new)
    return parse_scene(text, "tiny.toml")


ADAPTIVE = {"dt = 1e-4": "dt = 2e-5\nadaptive_dt = true\ncfl = 0.8\ndt_max = 1e-4",
            "steps = 6": "steps = 30"}


class Recorder:
    """A writer of a script: records the step and time it was called at."""

    def __init__(self):
        self.steps: list[int] = []
        self.times: list[float] = []

    def __call__(self, sim: Simulation) -> None:
        self.steps.append(sim.state.step)
        self.times.append(sim.state.time)


def bits(sim: Simulation) -> tuple[bytes, ...]:
    return tuple(np.ascontiguousarray(getattr(sim.state, k)).tobytes() for k in "xvu")


# -- triggers -------------------------------------------------------------------------------

@pytest.mark.parametrize(("trigger", "expected"), [
    (Periodic(4), [4, 8, 12]),
    (Periodic(4, phase=1), [1, 5, 9]),
    (At([3, 7, 100]), [3, 7]),
    (StageEnds(), [6, 12]),
    (Periodic(5) | StageEnds(), [5, 6, 10, 12]),
    (Periodic(2) & ~StageEnds(), [2, 4, 8, 10]),
    (OnStep(lambda step: step in (2, 11)), [2, 11]),
    (as_trigger(lambda step: step == 9), [9]),
    (as_trigger(3), [3, 6, 9, 12]),
    (Always(), list(range(1, 13))),
    (Never(), []),
])
def test_a_second_writer_fires_on_its_trigger(trigger, expected) -> None:
    sim = simulation_from_scene(tiny())
    rec = sim.operations.add(Writer(Recorder(), trigger))
    sim.run(5)
    sim.run_protocol()  # run() again and again: the trigger counts in the run's steps
    assert rec.action.steps == expected


def test_writers_fire_beside_the_run_file_and_an_old_style_writer(tmp_path: Path) -> None:
    scene = tiny()
    sim = simulation_from_scene(scene)
    attach_output(sim, tmp_path / "run.h5", scene.to_toml(), 3, 2, 6).close(keep_end=False)
    sim = simulation_from_scene(scene)
    out = attach_output(sim, tmp_path / "run.h5", scene.to_toml(), 3, 2, 6)
    mine = sim.operations.add(Writer(Recorder(), Periodic(5)))

    class Old:  # the first API: an ``every`` attribute, and stage ends when asked
        every, at_stage_ends = 4, True

        def __init__(self):
            self.steps = []

        def __call__(self, s):
            self.steps.append(s.state.step)

    old = Old()
    sim.writers.append(old)
    last = Writer(Recorder(), StageEnds())
    sim.operations += last
    sim.run_protocol()
    out.close()
    assert mine.action.steps == [5, 10]
    assert old.steps == [4, 6, 8, 12]
    assert last.action.steps == [6, 12] and sim.operations.writers[-1] is last
    sim.operations.remove(last)
    assert last not in sim.operations
    assert out.frames.last_step == 12 and out.checkpoint.last_step == 12
    assert sim.writers is sim.operations.writers


def test_adaptive_triggers_fire_on_the_step_that_reaches_or_crosses_them() -> None:
    sim = simulation_from_scene(tiny(KDK, **ADAPTIVE))
    periodic = sim.operations.add(Writer(Recorder(), Periodic(7)))
    at = sim.operations.add(Writer(Recorder(), At([10.5, 45])))
    ends = sim.operations.add(Writer(Recorder(), StageEnds()))
    sim.operations.add(Writer(lambda s: seen.append(s.position), Always()))
    seen: list[float] = []
    sim.run_protocol()
    dt = sim.dt_reference
    assert len(seen) < 60  # longer steps than the reference dt
    assert ends.action.times == pytest.approx([30 * dt, 60 * dt], rel=1e-12)
    # Each fires on the first step at or past each of its positions, once.
    crossings = [next(p for p in seen if p >= k - 1e-9) for k in range(7, 60, 7)]
    assert [t / dt for t in periodic.action.times] == pytest.approx(crossings, rel=1e-12)
    assert [t / dt for t in at.action.times] == pytest.approx(
        [next(p for p in seen if p >= k - 1e-9) for k in (10.5, 45)], rel=1e-12)


# -- updaters -------------------------------------------------------------------------------

def test_a_custom_updater_runs_on_its_trigger_and_its_effect_is_seen() -> None:
    sim = simulation_from_scene(tiny(KDK))
    calls: list[int] = []

    def stop_particle_zero(s: Simulation) -> None:
        calls.append(s.state.step)
        s.state.v[0] = 0.0

    sim.operations.add(Updater(stop_particle_zero, At([4]), hook="before_step"))
    after = Updater(lambda s: calls.append(-s.state.step) or False, Periodic(5), "after_step")
    sim.operations.add(after)
    seen = []
    sim.operations.add(Writer(lambda s: seen.append(bits(s)), At([5])))
    sim.run_protocol()
    assert calls == [4, -5, -10]  # before step 4 is taken; after steps 5 and 10
    # The same as stopping the particle by hand between steps 3 and 4.
    ref = simulation_from_scene(tiny(KDK))
    ref.run(4)
    assert ref.state.v[0].any()
    ref.state.v[0] = 0.0
    ref.invalidate()
    ref.run(1)
    assert seen == [bits(ref)]


def test_updaters_at_every_hook_point_fire_in_order() -> None:
    sim = simulation_from_scene(tiny())
    order: list[str] = []

    def note(name):
        def act(*args):
            order.append(name)
            return False
        return act

    for hook in HOOKS:
        sim.operations.add(Updater(note(hook), hook=hook))
    sim.operations.add(Writer(lambda s: order.append("writer")))
    sim.run(6)  # the first stage ends at step 6
    # Heun: the hook in the evaluation at the start of the step.
    step = ["before_step", "after_densities", "after_step", "writer"]
    assert order == step * 5 + ["before_step", "after_densities", "after_step", "stage_end",
                                "writer"]


def test_an_updater_in_the_evaluation_acts_as_a_second_thermostat() -> None:
    sim = simulation_from_scene(tiny())
    extra = RescaleThermostat(sim.model.fluid, 0.9)
    sim.operations.add(Updater(extra, At([8]), hook="after_densities"))
    sim.run_protocol()  # quench to 0.5, but before step 8 at 0.9 (after the stage's)
    ref = simulation_from_scene(tiny())
    ref.run_protocol()
    assert bits(sim) != bits(ref)
    assert extra.dt == pytest.approx(sim.dt)


def test_updaters_are_checked_when_made() -> None:
    with pytest.raises(ValueError, match="unknown hook point 'after_forces'"):
        Updater(lambda s: None, hook="after_forces")
    with pytest.raises(ValueError, match="positive whole number"):
        Periodic(0)
    with pytest.raises(TypeError, match="cannot add"):
        simulation_from_scene(tiny()).operations.add(42)


def test_the_box_schedule_is_an_updater_of_the_scene() -> None:
    sim = simulation_from_scene(tiny(**{"temperature = 0.5\n": "temperature = 0.5\n"
                                        "box_scale = 1.2\n"}))
    (box,) = [op for op in sim.operations.updaters if isinstance(op, BoxUpdater)]
    assert sim.box is box.box
    box0 = sim.state.box.copy()
    sim.run_protocol()  # the schedule acts before each step: the last is step 11
    np.testing.assert_allclose(sim.state.box, box0 * (1 + 0.2 * 5 / 6), rtol=1e-14)
    sim.box = None
    assert not any(isinstance(op, BoxUpdater) for op in sim.operations.updaters)


# -- settings that conflict -----------------------------------------------------------------

def test_a_thermostat_set_on_a_simulation_with_stages_is_an_error() -> None:
    sim = simulation_from_scene(tiny())
    with pytest.raises(SettingConflict) as err:
        sim.thermostat = RescaleThermostat(sim.model.fluid, 1.0)
    message = str(err.value)
    assert "sim.thermostat was set to RescaleThermostat" in message
    assert "2 stage(s) (hot (RescaleThermostat), quench (RescaleThermostat))" in message
    assert "would be ignored" in message and "dataclasses.replace" in message
    sim.thermostat = None  # clearing is no conflict


def test_stages_added_after_a_thermostat_stop_the_run_with_the_same_error() -> None:
    scene = tiny()
    sim = simulation_from_scene(scene)
    stages, sim.stages = sim.stages, []
    sim.thermostat = RescaleThermostat(sim.model.fluid, 1.0)
    sim.stages.extend(stages)
    with pytest.raises(SettingConflict, match="would be ignored"):
        sim.run(1)
    assert sim.state.step == 0
    # The documented way: change a stage's thermostat; that acts.
    sim.thermostat = None
    sim.stages[0] = dataclasses.replace(sim.stages[0],
                                        thermostat=RescaleThermostat(sim.model.fluid, 1.0))
    sim.run(6)
    ref = simulation_from_scene(scene)
    ref.run(6)
    assert bits(sim) != bits(ref)


def test_a_thermostat_without_stages_acts() -> None:
    scene = tiny()
    sim, ref = simulation_from_scene(scene), simulation_from_scene(scene)
    for s in (sim, ref):
        s.stages.clear()
    sim.thermostat = RescaleThermostat(sim.model.fluid, 1.0)
    sim.run(3)
    ref.run(3)
    assert bits(sim) != bits(ref)


# -- integrator state and checkpoints -------------------------------------------------------

@pytest.mark.parametrize("integrator", ["heun", KDK])
def test_integrator_state_round_trips_through_a_checkpoint(tmp_path, integrator) -> None:
    sim = simulation_from_scene(tiny(integrator))
    sim.run(4)
    sim.integrator.collisions = 3
    d = sim.integrator.state_dict()
    assert d["name"] == sim.integrator.name and d["collisions"] == 3
    assert ("rates_acc" in d) == (integrator == KDK)
    save_checkpoint(tmp_path / "c.h5", sim.state, sim.state_dict(), "")
    back = read_checkpoint(tmp_path / "c.h5").extra
    other = simulation_from_scene(tiny(integrator))
    other.load_state(back)
    assert other.integrator.collisions == 3 and other.dt == sim.dt
    if integrator == KDK:
        for a, b in zip(other.integrator.rates, sim.integrator.rates, strict=True):
            assert a.tobytes() == b.tobytes()
    else:
        assert other.integrator.rates is None
    wrong = simulation_from_scene(tiny(KDK if integrator == "heun" else "heun"))
    with pytest.raises(ValueError, match="integrator"):
        wrong.integrator.load_state(back["integrator"])


def test_checkpoints_of_the_earlier_layout_still_load() -> None:
    sim = simulation_from_scene(tiny(KDK))
    sim.run(2)
    acc, dudt = sim.integrator.rates
    old = {"dt": 1e-4, "collisions": 5, "rates_acc": acc.copy(), "rates_dudt": dudt.copy()}
    other = simulation_from_scene(tiny(KDK))
    other.load_state(old)
    assert other.integrator.collisions == 5
    assert other.integrator.rates[0].tobytes() == acc.tobytes()


class Counter:
    """An updater with its own state, kept in checkpoints by name."""

    def __init__(self):
        self.count = 0

    def __call__(self, sim):
        self.count += 1
        return False

    def state_dict(self):
        return {"count": self.count}

    def load_state(self, d):
        self.count = d["count"]


BOX = {'thermostat = "rescale"\ntemperature = 0.5\n': 'thermostat = "none"\nbox_scale = 1.2\n'}
SHIFTING = {"threads = 1": "threads = 1\nshifting = 0.2\nshifting_every = 2"}


@pytest.mark.parametrize("scene", [tiny(KDK), tiny("heun"), tiny(KDK, **ADAPTIVE),
                                   tiny(KDK, **BOX), tiny("heun", **BOX), tiny(KDK, **SHIFTING)],
                         ids=["kdk", "heun", "adaptive", "kdk-box", "heun-box", "shifting"])
def test_resume_from_a_checkpoint_gives_the_same_bits(tmp_path, scene) -> None:
    straight = simulation_from_scene(scene)
    straight_counter = straight.operations.add(Updater(Counter(), name="counter"))
    # With the same writers as the interrupted run: their evaluations must not matter.
    out = attach_output(straight, tmp_path / "straight.h5", scene.to_toml(), 3, 2, 6)
    straight.run_protocol()
    out.close()

    first = simulation_from_scene(scene)
    first.operations.add(Updater(Counter(), name="counter"))
    out = attach_output(first, tmp_path / "run.h5", scene.to_toml(), 3, 2, 6,
                        tmp_path / "run.checkpoint.h5")
    while first.position < (31 if scene.numerics.adaptive_dt else 7):
        first.run(1)  # past the checkpoint at the first stage's end, as a killed run
    out.close(keep_end=False)
    with pytest.raises(SettingConflict, match="'counter'"):
        resume(tmp_path / "run.checkpoint.h5")  # its state has nowhere to go

    ckpt = read_checkpoint(tmp_path / "run.checkpoint.h5")
    assert ckpt.extra["integrator"]["name"] == straight.integrator.name
    assert ckpt.extra["operations"]["counter"]["count"] == ckpt.state.step
    state = ckpt.state
    second = simulation_from_scene(scene, state=state)
    counter = second.operations.add(Updater(Counter(), name="counter"))
    second.load_state(ckpt.extra)
    second.run_protocol()
    assert second.state.step == straight.state.step
    assert bits(second) == bits(straight)
    assert counter.action.count == straight_counter.action.count


@pytest.mark.parametrize("integrator", ["heun", KDK])
def test_writers_that_evaluate_fields_leave_a_box_scaled_run_alone(integrator) -> None:
    # The rates cached by a writer's evaluation are those of the box before the
    # schedule changes it: the step must not start from them.
    scene = tiny(integrator, **{'thermostat = "rescale"\ntemperature = 0.5\n':
                                'thermostat = "none"\nbox_scale = 1.2\n'})
    quiet, written = simulation_from_scene(scene), simulation_from_scene(scene)
    written.operations.add(Writer(lambda s: s.fields(), Periodic(2)))
    quiet.run_protocol()
    written.run_protocol()
    assert bits(quiet) == bits(written)


def test_an_operation_that_would_never_fire_is_an_error() -> None:
    sim = simulation_from_scene(tiny())
    sim.writers.append(lambda s: None)  # no trigger, no ``every``
    with pytest.raises(SettingConflict, match="neither a trigger nor an 'every'"):
        sim.run(1)
    sim.writers.clear()
    sim.operations.updaters.append(lambda s: None)
    with pytest.raises(SettingConflict, match="is not an Updater"):
        sim.run(1)
