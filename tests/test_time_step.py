"""Time step: limits of every step, the fixed-dt warning and guard, adaptive stepping."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import backends, lattice
from vdwsph.controls import mean_temperature
from vdwsph.fluid import water
from vdwsph.io import RunFile
from vdwsph.model import Model, StabilityError
from vdwsph.output import attach_output
from vdwsph.runner import resume, simulation_from_scene
from vdwsph.scene import SceneError, parse_scene
from vdwsph.simulation import Simulation, TimeStepWarning
from vdwsph.state import State

FAST = "fortran" if "fortran" in backends.available() else "numpy"

# The tiny scene stepped at a fifth of its dt for five times the steps: the same
# 1.2e-3 of time, so the adaptive runs have room to take longer steps.
ADAPTIVE = (TINY_SCENE.format(backend=FAST, integrator="{integrator}")
            .replace("dt = 1e-4", "dt = 2e-5\nadaptive_dt = true\ncfl = 0.8\ndt_max = 1e-4")
            .replace("steps = 6", "steps = 30")
            .replace("frame_every = 3", "frame_every = 15")
            .replace("checkpoint_every = 6", "checkpoint_every = 30"))


def adaptive_scene(integrator: str = "kick_drift_kick"):
    return parse_scene(ADAPTIVE.replace("{integrator}", integrator), "adaptive.toml")


def fired_particle(speed: float = 2000.0) -> Simulation:
    """No collisions, one particle fired at its neighbour: the CFL limit falls fast."""
    fluid = water().replace(eta=0.0, eta_v=0.0, conductivity=0.0)
    x = lattice.sites((6, 6, 6), 1.0)
    v = np.zeros_like(x)
    v[0] = [0.0, 0.0, speed]
    u = np.full(len(x), fluid.c_v * 0.6 - fluid.a * 0.4)
    state = State(x, v, u, np.full(len(x), 0.4), np.full(3, 6.0), np.ones(3, bool))
    return Simulation(state, Model(fluid, 1.0, 2.0, backend=FAST), dt=5e-5, hard_collision=0.0)


def record_steps(sim: Simulation) -> list[tuple[float, dict[str, float] | None]]:
    """(dt of each step, the limits known when it was chosen), appended as the run goes."""
    steps: list[tuple[float, dict[str, float] | None]] = []
    step = sim.integrator.step

    def recorded(state, dt, hook=None):
        steps.append((dt, None if sim.limits is None else dict(sim.limits)))
        step(state, dt, hook)

    sim.integrator.step = recorded
    return steps


def test_limits_of_an_evaluation_are_those_of_its_fields() -> None:
    sim = fired_particle()
    fields = sim.fields()  # one evaluation at the state itself
    assert sim.model.limits == sim.model.stable_time_step(sim.state, fields)
    assert sim.model.limit_particles["cfl"] == int(
        np.argmax(fields.sound_speed + np.linalg.norm(sim.state.v, axis=1)))


def test_fixed_dt_crossing_a_limit_warns_once_then_the_guard_stops(tmp_path: Path) -> None:
    sim = fired_particle()
    sim.guard_ratio = 1.5  # stop at once above 1.5 x (the default waits for a sustained excess)
    out = attach_output(sim, tmp_path / "run.h5", "", 1, 1, 0, tmp_path / "run.checkpoint.h5")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(StabilityError) as err:
            sim.run(40)
    out.close()
    ours = [w for w in caught if issubclass(w.category, TimeStepWarning)]
    assert len(ours) == 1, [str(w.message) for w in ours]
    assert "cfl stability limit" in str(ours[0].message)
    message = str(err.value)
    assert f"step {sim.state.step}" in message and "x the cfl stability limit" in message
    assert sim.dt / sim.limits["cfl"] > sim.guard_ratio
    assert err.value.particles  # the fast particle or the one it runs into
    with RunFile(tmp_path / "run.h5") as run:  # the last good state is kept
        assert run.steps[-1] == sim.state.step
        np.testing.assert_array_equal(run.frame(-1)["position"], sim.state.x)


def test_guard_stops_a_dt_that_stays_above_a_limit() -> None:
    sim = fired_particle()
    assert math.isinf(sim.guard_ratio)  # the default: no stop for one step alone
    sim.guard_steps, sim.guard_sustained = 1, 1.0
    sim.on_warning.append(lambda s, message: None)
    with pytest.raises(StabilityError, match="above 1 x the stability limits for 2 steps in a"):
        sim.run(40)
    assert len(sim.warnings) == 1


def test_fixed_dt_below_the_limits_is_unchanged_by_the_guard() -> None:
    # Same bits with the guard as without it (it only reads the limits).
    results = []
    for guard in (True, False):
        scene = adaptive_scene()
        sim = simulation_from_scene(replace(scene, numerics=replace(scene.numerics,
                                                                    adaptive_dt=False)))
        if not guard:
            sim.guard_ratio = sim.guard_steps = math.inf
        sim.run(10)
        assert not sim.warnings
        results.append(sim.state.x.copy())
    np.testing.assert_array_equal(results[0], results[1])


@pytest.mark.parametrize("integrator", ["heun", "kick_drift_kick"])
def test_adaptive_run_keeps_the_protocol_in_time(integrator: str) -> None:
    scene = adaptive_scene(integrator)
    sim = simulation_from_scene(scene)
    n = scene.numerics
    steps = record_steps(sim)
    times = []

    class Stamp:
        every = 30

        def __call__(self, s: Simulation) -> None:
            times.append(s.state.time)

    sim.writers.append(Stamp())
    sim.run_protocol()
    total = scene.total_steps * n.dt
    assert sim.state.time == pytest.approx(total, rel=1e-14)
    assert times == pytest.approx([30 * n.dt, 60 * n.dt], rel=1e-14)  # on the stage ends
    assert len(steps) < scene.total_steps / 2  # longer steps than the scene's dt
    first_dt, _ = steps[0]
    assert first_dt <= n.dt
    for dt, limits in steps[1:]:
        assert limits is not None
        assert dt <= n.cfl * min(limits.values()) * (1 + 1e-12)
        assert dt <= n.dt_max
    # The quench stage's thermostat held its target at the stage's own times.
    assert mean_temperature(sim.state.m, sim.fields().temperature) == pytest.approx(0.5, rel=0.02)


def test_adaptive_resume_is_bit_exact(tmp_path: Path) -> None:
    scene = adaptive_scene()
    straight = simulation_from_scene(scene)
    straight.run_protocol()

    first = simulation_from_scene(scene)
    out = attach_output(first, tmp_path / "run.h5", scene.to_toml(), 15, 5, 30,
                        tmp_path / "run.checkpoint.h5")
    while first.position < 31:  # past the checkpoint at 30, as a killed run would be
        first.run(1)
    out.close(keep_end=False)  # killed: no end frame or checkpoint
    second, _ = resume(tmp_path / "run.checkpoint.h5")
    assert second.position == pytest.approx(30, rel=1e-14)
    assert second.dt_chosen and second.dt != scene.numerics.dt
    out2 = attach_output(second, tmp_path / "run.h5", scene.to_toml(), 15, 5, 30,
                         tmp_path / "run.checkpoint.h5", append=True)
    second.run_protocol()
    out2.close()
    assert second.state.step == straight.state.step
    for name in ("x", "v", "u"):
        np.testing.assert_array_equal(getattr(second.state, name), getattr(straight.state, name))
    with RunFile(tmp_path / "run.h5") as run:
        # A frame at the first step reaching 0, 15, 30, 45, 60 reference steps of time
        # (30 and 60 are stage ends, where the steps land exactly).
        due = np.arange(5) * 15 * scene.numerics.dt
        assert len(run.steps) == 5
        assert np.all(run.times >= due * (1 - 1e-12))
        assert np.all(run.times < due + scene.numerics.dt_max)
        np.testing.assert_allclose(run.times[[2, 4]], due[[2, 4]], rtol=1e-14)


def test_dt_max_below_dt_is_a_clear_scene_error() -> None:
    with pytest.raises(SceneError, match=r"numerics\.dt_max: must be at least dt"):
        parse_scene(ADAPTIVE.replace("{integrator}", "kick_drift_kick").replace(
            "dt_max = 1e-4", "dt_max = 1e-5"), "bad.toml")


def test_scene_with_dt_max_round_trips() -> None:
    scene = adaptive_scene()
    again = parse_scene(scene.to_toml(), "again.toml")
    assert again.numerics == scene.numerics
    plain = parse_scene(TINY_SCENE.format(backend=FAST, integrator="heun"), "t.toml")
    assert math.isinf(plain.numerics.dt_max)
    assert parse_scene(plain.to_toml(), "t2.toml").numerics == plain.numerics


def test_dry_run_reports_the_limits_and_flags_a_dt_above_them(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_SCENE.format(backend=FAST, integrator="heun"))

    def dry(*extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "vdwsph.cli", str(path), "--dry-run",
                               *extra], cwd=tmp_path, capture_output=True, text=True,
                              timeout=300)

    ok = dry()
    assert ok.returncode == 0, ok.stderr
    assert "limits" in ok.stdout and "cfl" in ok.stdout and "conductive" in ok.stdout
    above = dry("--set", "numerics.dt=0.02")
    assert above.returncode == 3
    assert "above the" in above.stderr and "stability limit" in above.stderr
    assert "Traceback" not in above.stderr
    adaptive = dry("--set", "numerics.adaptive_dt=true", "--set", "numerics.dt=0.02")
    assert adaptive.returncode == 0, adaptive.stderr
    assert "first step" in adaptive.stdout


def test_adaptive_run_keeps_a_frame_at_every_stage_end(tmp_path: Path) -> None:
    scene = parse_scene(ADAPTIVE.replace("{integrator}", "kick_drift_kick").replace(
        "frame_every = 15", "frame_every = 25"), "adaptive.toml")
    sim = simulation_from_scene(scene)
    out = attach_output(sim, tmp_path / "run.h5", scene.to_toml(), 25, 5, 0)
    sim.run_protocol()
    out.close()
    dt = scene.numerics.dt
    with RunFile(tmp_path / "run.h5") as run:
        times = run.times
    # frames on crossing 0, 25 and 50 reference steps, and at the stage ends 30 and 60
    assert len(times) == 5
    ends = [t for t in times if min(abs(t - 30 * dt), abs(t - 60 * dt)) <= 1e-14 * 60 * dt]
    assert len(ends) == 2
