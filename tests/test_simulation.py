"""Runs: integrators, thermostats, box rescaling, checkpoints and the stability guard."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import backends
from vdwsph.backends._checks import close_pair_inputs
from vdwsph.controls import (
    LocalThermostat,
    Ramp,
    RelaxationThermostat,
    RescaleThermostat,
    mean_temperature,
)
from vdwsph.fluid import water
from vdwsph.integrate import apply_boundaries, apply_boundaries_numpy
from vdwsph.io import RunFile
from vdwsph.model import Model, StabilityError
from vdwsph.output import attach_output
from vdwsph.runner import resume, simulation_from_scene
from vdwsph.scene import parse_scene
from vdwsph.simulation import ProtocolEndWarning, Simulation, TimeStepWarning
from vdwsph.state import State

FAST = "fortran" if "fortran" in backends.available() else "numpy"

def tiny_scene(backend: str = FAST, integrator: str = "heun"):
    return parse_scene(TINY_SCENE.format(backend=backend, integrator=integrator), "tiny.toml")


def lattice_state(n_side: int, spacing: float, mass: float, u: float, jitter: float, seed: int):
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x += rng.uniform(-jitter, jitter, x.shape)
    n = len(x)
    box = np.full(3, n_side * spacing)
    return State(x % box, rng.normal(0.0, 5.0, x.shape), np.full(n, u), np.full(n, mass), box,
                 np.ones(3, bool))


def square_lattice_state(n_side: int, spacing: float, mass: float, u: float, seed: int) -> State:
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) * spacing
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x += rng.uniform(-0.1 * spacing, 0.1 * spacing, x.shape)
    n = len(x)
    box = np.full(2, n_side * spacing)
    return State(x % box, rng.normal(0.0, 20.0, x.shape), np.full(n, u), np.full(n, mass), box,
                 np.ones(2, bool))


def energy_history(
    integrator: str, dt: float, t_end: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """Total energy every step of an inviscid 2D run, the momentum scale, the momentum change."""
    fluid = water().replace(eta=0.0, eta_v=0.0)
    rho0 = 0.6
    state = square_lattice_state(18, 0.5, rho0 * 0.25, fluid.c_v * 1.5 - fluid.a * rho0, 3)
    model = Model(fluid, 2.0, 4.0, backend=FAST)
    sim = Simulation(state, model, dt=dt, integrator=integrator, hard_collision=0.0)
    p_scale = float(np.abs(state.m[:, None] * state.v).sum())
    p0 = sim.observables()["momentum"]
    energies = [sim.observables()["total_energy"]]
    for _ in range(round(t_end / dt)):
        sim.run(1)
        energies.append(sim.observables()["total_energy"])
    return np.array(energies), p_scale, sim.observables()["momentum"] - p0


@pytest.mark.parametrize(("integrator", "low", "high"),
                         [("kick_drift_kick", 3.0, 5.5), ("heun", 3.0, 9.0)])
def test_energy_error_is_second_order_and_momentum_conserved(
    integrator: str, low: float, high: float
) -> None:
    # The error is the largest excursion over the run, not the end value, which
    # oscillates.  Kick-drift-kick shows its second order (ratio ~4); over this
    # short run Heun's energy error falls faster than its second order requires
    # (ratio ~8), so for it the test asks for at least second order.
    e_coarse, p_scale, mom = energy_history(integrator, 2e-4, 4e-3)
    e_fine, _, _ = energy_history(integrator, 1e-4, 4e-3)
    coarse = np.abs(e_coarse - e_coarse[0]).max() / abs(e_coarse[0])
    fine = np.abs(e_fine - e_fine[0]).max() / abs(e_fine[0])
    assert coarse > 1e-11, "the error must stand above round-off for the ratio to mean much"
    assert low < coarse / fine < high, f"error ratio {coarse / fine:.2f} for halved dt"
    assert np.abs(mom).max() < 1e-12 * p_scale


@pytest.mark.parametrize("integrator", ["heun", "kick_drift_kick"])
def test_rescale_thermostat_reaches_target_including_a_ramp(integrator: str) -> None:
    fluid = water()
    state = lattice_state(6, 1.0, 0.4, fluid.c_v * 1.5 - fluid.a * 0.4, 0.1, 1)
    model = Model(fluid, 1.0, 2.0, backend=FAST)
    sim = Simulation(state, model, dt=1e-4, integrator=integrator)
    sim.thermostat = RescaleThermostat(fluid, Ramp(1.5, 0.8, 0, 10))
    sim.run(10)
    # The thermostat acts within each step; after it the mean has moved only by
    # the heating of (part of) that step.
    target = 0.8
    sim.run(1)
    t_mean = mean_temperature(state.m, sim.fields().temperature)
    assert abs(t_mean - target) < 0.01 * target


def test_box_rescale_keeps_mass_and_moves_particles_affinely() -> None:
    scene = parse_scene(
        TINY_SCENE.format(backend=FAST, integrator="heun").replace(
            'temperature = 0.5\n', 'temperature = 0.5\nbox_scale = 1.2\n'),
        "expand.toml")
    sim = simulation_from_scene(scene)
    sim.state.v[:] = 0.0
    sim.integrator.hard_collision = 0.0
    x0, box0, mass0 = sim.state.x.copy(), sim.state.box.copy(), sim.state.m.sum()
    sim.box(sim.state)  # step 0: factor 1
    np.testing.assert_array_equal(sim.state.x, x0)
    sim.state.step = 9  # halfway through the expansion stage: factor 1.1
    assert sim.box(sim.state)
    np.testing.assert_allclose(sim.state.box, 1.1 * box0, rtol=1e-14)
    np.testing.assert_allclose(sim.state.x, 1.1 * x0, rtol=1e-14)
    assert sim.state.m.sum() == mass0


def test_walls_reflect_and_periodic_axes_wrap() -> None:
    x = np.array([[-0.1, 5.2, 3.0], [10.3, -0.4, 3.0]])
    v = np.array([[-1.0, 1.0, 0.0], [2.0, -3.0, 0.0]])
    apply_boundaries(x, v, np.array([10.0, 5.0, 6.0]), np.array([False, True, True]))
    np.testing.assert_allclose(x, [[0.1, 0.2, 3.0], [9.7, 4.6, 3.0]])
    np.testing.assert_allclose(v, [[1.0, 1.0, 0.0], [-2.0, -3.0, 0.0]])


def test_hard_collisions_are_elastic() -> None:
    fluid = water().replace(a=0.0, M=0.0, eta=0.0, eta_v=0.0, conductivity=0.0)
    x = np.array([[2.0, 2.0, 2.0], [2.5, 2.1, 2.0], [4.5, 4.5, 4.5]])
    v = np.array([[3.0, 0.5, 0.0], [-1.0, 0.0, 0.2], [0.0, 0.0, 0.0]])
    m = np.array([0.4, 0.7, 0.4])
    state = State(x, v, np.full(3, 100.0), m, np.full(3, 9.0), np.ones(3, bool))
    sim = Simulation(state, Model(fluid, 1.0, 1.0, backend=FAST), hard_collision=0.6)
    p0, k0 = m @ v, 0.5 * m @ (v * v).sum(1)
    from vdwsph.integrate import hard_collisions

    assert hard_collisions(state, sim.model, 0.6) == 1
    np.testing.assert_allclose(m @ state.v, p0, rtol=1e-14)
    assert 0.5 * m @ (state.v**2).sum(1) == pytest.approx(k0, rel=1e-14)
    d = x[0] - x[1]
    assert (state.v[0] - state.v[1]) @ d > 0, "the pair must separate after the bounce"


@pytest.mark.parametrize("integrator", ["heun", "kick_drift_kick"])
def test_checkpoint_resume_is_bit_exact(tmp_path, integrator: str) -> None:
    scene = tiny_scene(integrator=integrator)
    straight = simulation_from_scene(scene)
    straight.run_protocol()

    first = simulation_from_scene(scene)
    out = attach_output(first, tmp_path / "run.h5", scene.to_toml(), 3, 2, 6,
                        tmp_path / "run.checkpoint.h5")
    first.run(6)
    first.run(1)  # run past the checkpoint, as a killed run would have
    out.close(keep_end=False)  # killed: no end state is written
    second, _ = resume(tmp_path / "run.checkpoint.h5")
    assert second.state.step == 6
    out2 = attach_output(second, tmp_path / "run.h5", scene.to_toml(), 3, 2, 6,
                         tmp_path / "run.checkpoint.h5", append=True)
    second.run_protocol()
    out2.close()
    for name in ("x", "v", "u"):
        np.testing.assert_array_equal(getattr(second.state, name), getattr(straight.state, name))
    with RunFile(tmp_path / "run.h5") as run:
        assert list(run.steps) == [0, 3, 6, 9, 12]
        np.testing.assert_array_equal(run.frame(-1)["position"], straight.state.x)


def test_stability_guard_names_particle_and_keeps_last_good_state(tmp_path) -> None:
    # Without hard collisions, a particle fired at its neighbour drives rho b past 1.
    fluid = water().replace(eta=0.0, eta_v=0.0, conductivity=0.0)
    state = lattice_state(6, 1.0, 0.4, fluid.c_v * 0.6 - fluid.a * 0.4, 0.0, 2)
    state.v[:] = 0.0
    state.v[0] = [0.0, 0.0, 2000.0]
    model = Model(fluid, 1.0, 2.0, backend=FAST)
    sim = Simulation(state, model, dt=5e-5, hard_collision=0.0)
    sim.guard_ratio = sim.guard_steps = math.inf  # the EOS guard alone (the dt guard is earlier)
    out = attach_output(sim, tmp_path / "bad.h5", "", 1, 1, 0, tmp_path / "bad.checkpoint.h5")
    with pytest.raises(StabilityError) as err, pytest.warns(TimeStepWarning):
        sim.run(40)
    out.close()
    message = str(err.value)
    assert f"step {sim.state.step}" in message and "particle" in message
    assert "rho b" in message or "temperature" in message
    assert err.value.particles
    with RunFile(tmp_path / "bad.h5") as run:
        assert run.steps[-1] == sim.state.step
        assert np.isfinite(run.frame(-1)["density"]).all()
    assert (tmp_path / "bad.checkpoint.h5").is_file()


def test_time_step_above_the_limit_is_refused() -> None:
    fluid = water()
    state = lattice_state(6, 1.0, 0.4, fluid.c_v * 1.5 - fluid.a * 0.4, 0.1, 1)
    sim = Simulation(state, Model(fluid, 1.0, 2.0, backend=FAST), dt=0.05)
    with pytest.raises(StabilityError, match="exceeds the .* stability limit"):
        sim.run(1)
    assert sim.state.step == 0


@pytest.mark.skipif(len(backends.available()) < 2, reason="needs a compiled backend")
def test_backends_agree_over_a_short_run() -> None:
    finals = {}
    for name in backends.available():
        sim = simulation_from_scene(tiny_scene(backend=name))
        sim.run(8)
        finals[name] = sim.state
    ref = finals.pop("numpy")
    for name, st in finals.items():
        np.testing.assert_allclose(st.x, ref.x, rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(st.u, ref.u, rtol=1e-9, err_msg=name)


def test_relaxation_thermostat_approaches_target_at_its_rate() -> None:
    fluid = water()
    state = lattice_state(6, 1.0, 0.4, fluid.c_v * 1.5 - fluid.a * 0.4, 0.1, 1)
    model = Model(fluid, 1.0, 2.0, backend=FAST)
    sim = Simulation(state, model, dt=1e-4)
    tau = 2e-3
    sim.thermostat = RelaxationThermostat(fluid, 1.0, tau)
    t0 = mean_temperature(state.m, sim.fields().temperature)
    sim.run(20)  # t = tau: the excess over the target falls by about 1/e
    t1 = mean_temperature(state.m, sim.fields().temperature)
    ratio = (t1 - 1.0) / (t0 - 1.0)
    assert abs(ratio - np.exp(-1.0)) < 0.05


def _two_temperatures(fluid):
    """A 6^3 lattice whose first half is at T = 1.5 and second half at T = 0.5."""
    state = lattice_state(6, 1.0, 0.4, 0.0, 0.1, 1)
    model = Model(fluid, 1.0, 2.0, backend=FAST)
    t = np.where(np.arange(state.n) < state.n // 2, 1.5, 0.5)
    state.u[:] = model.internal_energy(t, model.long_density(state))
    return state, model


def test_local_thermostat_relaxes_every_particle_at_its_rate() -> None:
    fluid = water()
    state, model = _two_temperatures(fluid)
    rho_long = model.long_density(state)
    before = model.temperature(state, rho_long)
    thermostat = LocalThermostat(fluid, 1.0, 4e-3)
    thermostat.dt = 1e-3
    thermostat(state, rho_long, rho_long)
    # each particle's distance from the target shrinks by 1 - dt/tau, hot and cold alike
    np.testing.assert_allclose(model.temperature(state, rho_long) - 1.0, 0.75 * (before - 1.0),
                               rtol=1e-9, atol=1e-12)
    # a mean-temperature thermostat keeps the spread (scales it); the local one shrinks it
    spread = np.ptp(model.temperature(state, rho_long))
    rescale = RescaleThermostat(fluid, 1.0)
    rescale(state, rho_long, rho_long)
    assert np.ptp(model.temperature(state, rho_long)) > 0.9 * spread
    held = LocalThermostat(fluid, 0.7, 1e-3)
    held.dt = 1e-3  # tau <= dt: every particle at the target
    held(state, rho_long, rho_long)
    np.testing.assert_allclose(model.temperature(state, rho_long), 0.7, rtol=1e-12)


def test_local_thermostat_from_a_scene_holds_the_particles_at_the_target() -> None:
    text = TINY_SCENE.format(backend=FAST, integrator="heun").replace(
        'thermostat = "rescale"', 'thermostat = "local"\ntau = 1e-5')
    sim = simulation_from_scene(parse_scene(text, "local.toml"))
    assert all(isinstance(stage.thermostat, LocalThermostat) for stage in sim.stages)
    sim.run(8)  # into the quench stage, whose target is 0.5
    temperature = sim.model.evaluate(sim.state).temperature
    # set to the target at the start of each step: one step's rates move it by little
    assert np.ptp(temperature) < 0.02
    assert np.mean(temperature) == pytest.approx(0.5, rel=0.02)


def test_adaptive_time_step_stays_within_the_limits() -> None:
    fluid = water()
    state = lattice_state(6, 1.0, 0.4, fluid.c_v * 1.5 - fluid.a * 0.4, 0.1, 1)
    sim = Simulation(state, Model(fluid, 1.0, 2.0, backend=FAST), dt=1.0, adaptive_dt=True,
                     cfl=0.5)
    limits = sim.model.stable_time_step(state, sim.fields())
    sim.run(5)
    assert sim.state.time == pytest.approx(5 * sim.next_dt(), rel=0.05)
    assert sim.next_dt() <= 0.5 * min(limits.values()) * 1.05


def test_the_old_names_of_adaptive_dt_and_cfl_still_work_with_a_warning() -> None:
    fluid = water()
    state = lattice_state(4, 1.0, 0.4, fluid.c_v * 1.5 - fluid.a * 0.4, 0.1, 1)
    model = Model(fluid, 1.0, 2.0, backend="numpy")
    with pytest.warns(DeprecationWarning, match="adaptive_dt"):
        sim = Simulation(state, model, dt=1.0, adaptive=True)
    with pytest.warns(DeprecationWarning, match="numerics.cfl"):
        sim.dt_safety = 0.25
    assert (sim.adaptive_dt, sim.cfl) == (True, 0.25)
    with pytest.warns(DeprecationWarning, match="adaptive_dt"):
        assert sim.adaptive


def test_particle_escaping_through_a_wall_stops_the_run() -> None:
    fluid = water().replace(a=0.0, M=0.0, eta=0.0, eta_v=0.0, conductivity=0.0)
    state = lattice_state(6, 1.0, 0.4, fluid.c_v * 1.0, 0.0, 1)
    state.periodic[:] = False
    state.v[:] = 0.0
    state.v[5] = [0.0, 0.0, 1e5]  # crosses the box and the reflection in one step
    x_before = state.x.copy()
    sim = Simulation(state, Model(fluid, 1.0, 1.0, backend=FAST), dt=1e-4, hard_collision=0.0)
    with pytest.raises(StabilityError, match="particle 5 escaped the box along axis 2"):
        sim.integrator.step(state, 1e-4)
    np.testing.assert_array_equal(state.x, x_before)


def test_close_list_holds_every_close_pair_until_the_next_rebuild() -> None:
    rng = np.random.default_rng(5)
    n, box = 400, np.full(3, 8.0)
    x = rng.uniform(0, 8.0, (n, 3))
    v = rng.normal(0, 1, (n, 3))
    model = Model(water(), 1.0, 2.0, backend=FAST, skin=0.4)
    nl, be, per = model.neighbours, model.backend, np.ones(3, bool)
    nl.update(x, box, per)
    builds = nl.builds
    for _ in range(5):  # moves below half the skin keep both lists valid
        x = (x + rng.uniform(-0.02, 0.02, x.shape)) % box  # at most 0.17 in all
        assert not nl.update(x, box, per)
        full = be.close_pairs(close_pair_inputs(x, v, box, per, nl.offsets, nl.nbrs, 0.6))
        short = be.close_pairs(close_pair_inputs(x, v, box, per, *nl.sublist(0.6), 0.6))
        assert len(full[0]) > 0
        for a, b in zip(full, short, strict=True):
            np.testing.assert_array_equal(a, b)
    assert nl.builds == builds


def test_fields_after_a_kick_drift_kick_step_match_a_fresh_evaluation() -> None:
    # The step's own evaluation at the new positions, refreshed with the final v and u,
    # gives the fields a fresh evaluation gives (every term on: viscosities, conduction,
    # square gradient); only the rates are the scheme's predicted ones.
    sim = simulation_from_scene(tiny_scene(integrator="kick_drift_kick"))
    sim.run(4)  # under the rescale thermostat, which changes u inside the evaluation
    evaluations = sim.model.evaluations
    reused = sim.fields()
    assert sim.model.evaluations == evaluations, "no extra density and rate pass"
    fresh = sim.model.evaluate(sim.state.copy())
    for name in ("rho", "rho_long", "grad_rho_long", "lap_rho_long", "temperature", "p_rep",
                 "p_coh", "sound_speed", "grad_v", "grad_T", "p_short", "p_long"):
        a, b = getattr(reused, name), getattr(fresh, name)
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-12 * scale, name
    # Rates at the predicted v and u: the same to first order in dt.
    assert np.abs(reused.acc - fresh.acc).max() <= 1e-2 * np.abs(fresh.acc).max()
    # Moving a particle from outside makes the step's evaluation unusable.
    sim.state.x[0, 0] = (sim.state.x[0, 0] + 0.01) % sim.state.box[0]
    sim._fields = None
    assert sim.integrator.evaluated_at(sim.state) is None
    sim.fields()
    assert sim.model.evaluations == evaluations + 2


def test_boundaries_match_wrapping_every_coordinate() -> None:
    # apply_boundaries wraps only the coordinates outside [0, L); the result must be
    # that of np.mod on every coordinate, bit for bit, far outside and at L included.
    rng = np.random.default_rng(11)
    box = np.array([20.0, 7.0, 9.0])
    periodic = np.array([True, False, True])
    x = rng.uniform(-0.05, 1.05, (500, 3)) * box
    x[:4] = [[-1e-300, 3.0, 9.0], [45.0, -2.0, -30.0], [20.0 - 1e-15, 7.5, -5e-17],
             [-20.0, 7.0, -9.0]]
    v = rng.normal(size=x.shape)
    expected_x, expected_v = x.copy(), v.copy()
    reference_x, reference_v = x.copy(), v.copy()
    apply_boundaries_numpy(reference_x, reference_v, box, periodic)
    for a in range(3):
        col = expected_x[:, a]
        if periodic[a]:
            np.mod(col, box[a], out=col)
            col[col >= box[a]] = 0.0
        else:
            low, high = col < 0.0, col > box[a]
            col[low] = -col[low]
            col[high] = 2.0 * box[a] - col[high]
            expected_v[low | high, a] *= -1.0
    assert apply_boundaries(x, v, box, periodic) == -1
    assert x.tobytes() == expected_x.tobytes() and v.tobytes() == expected_v.tobytes()
    assert x.tobytes() == reference_x.tobytes() and v.tobytes() == reference_v.tobytes()
    assert np.signbit(x[3]).sum() == 0  # np.mod(-L, L) is +0


def test_boundaries_report_the_first_coordinate_left_outside() -> None:
    # A wall coordinate more than L outside stays outside after the mirror; NaN and
    # inf stay non-finite.  The first of them in particle order is reported.
    box, periodic = np.array([10.0, 10.0]), np.array([True, False])
    x = np.array([[1.0, 2.0], [3.0, 25.0], [np.nan, 1.0], [np.inf, -30.0]])
    v = np.zeros_like(x)
    assert apply_boundaries(x, v, box, periodic) == 1 * 2 + 1
    assert apply_boundaries(x[2:].copy(), v[2:].copy(), box, periodic) == 0
    inside = np.array([[0.0, 10.0], [9.5, 0.0]])
    assert apply_boundaries(inside, np.zeros_like(inside), box, periodic) == -1


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_bounces_match_the_reference(dim: int) -> None:
    # Pairs sharing particles are bounced in order, so a later pair sees the
    # velocities an earlier bounce left; across a periodic face the image counts.
    from vdwsph import _collide
    from vdwsph.integrate import bounce_numpy

    rng = np.random.default_rng(dim)
    n = 40
    box = np.full(dim, 5.0)
    periodic = np.arange(dim) < dim - 1
    x = rng.uniform(0.0, 5.0, (n, dim))
    x[1] = x[0] + 0.3
    x[2] = x[0] - 0.2
    x[3, 0], x[4, 0] = 0.05, 4.95  # close only through the periodic x face
    x[3, 1:], x[4, 1:] = 2.0, 2.1
    v = rng.normal(0.0, 3.0, (n, dim))
    m = rng.uniform(0.3, 0.9, n)
    i = rng.integers(0, n, 60).astype(np.int32)
    j = rng.integers(0, n, 60).astype(np.int32)
    i[:3], j[:3] = [0, 0, 3], [1, 2, 4]
    keep = i != j
    i, j = i[keep], j[keep]
    v0, v_ref = v.copy(), v.copy()
    applied_ref, d_ref, dp_ref = bounce_numpy(x, v_ref, m, box, periodic, i, j)
    applied, d, dp = np.empty(len(i), np.int32), np.empty((len(i), dim)), np.empty((len(i), dim))
    count = _collide.bounce(x, v, m, box, periodic.astype(np.int32), i, j, applied, d, dp)
    assert count == len(applied_ref) > 5
    np.testing.assert_array_equal(applied[:count], applied_ref)
    np.testing.assert_allclose(v, v_ref, rtol=1e-14, atol=1e-13)
    np.testing.assert_allclose(d[:count], d_ref, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(dp[:count], dp_ref, rtol=1e-14, atol=1e-13)
    # Momentum and kinetic energy are conserved by every bounce.
    np.testing.assert_allclose(m @ v, m @ v0, rtol=0, atol=1e-12 * np.abs(m @ np.abs(v0)).max())
    assert abs(m @ (v * v).sum(1) - m @ (v0 * v0).sum(1)) <= 1e-13 * (m @ (v0 * v0).sum(1))


def test_compiled_kicks_match_their_numpy_expressions() -> None:
    # The kick-drift-kick updates in one compiled pass each give the NumPy
    # expressions' values: the same bits without fused multiply-adds, and
    # within a rounding of the product and one of the sum when the native
    # build contracts c + a b into one.
    from vdwsph import _advance

    eps = np.finfo(np.float64).eps

    def same(got, c, ab):
        want = c + ab
        assert np.all(np.abs(got - want) <= eps * (np.abs(want) + np.abs(ab)))

    rng = np.random.default_rng(5)
    x, v, acc = (rng.normal(size=(50, 3)) * s for s in (10.0, 300.0, 1e7))
    u, dudt = rng.uniform(1e4, 1e5, 50), rng.normal(0.0, 1e9, 50)
    dt = 1e-4
    out = np.empty_like(x), np.empty_like(v), np.empty_like(u)
    _advance.kick_drift(x, v, u, acc, dudt, dt, *out)
    same(out[1], v, 0.5 * dt * acc)
    same(out[0], x, dt * out[1])
    same(out[2], u, 0.5 * dt * dudt)
    kicked = np.empty_like(v), np.empty_like(u)
    _advance.kick(v, u, acc, dudt, 0.5 * dt, *kicked)
    same(kicked[0], v, 0.5 * dt * acc)
    same(kicked[1], u, 0.5 * dt * dudt)


@pytest.mark.parametrize("adaptive", [False, True])
def test_a_run_past_its_protocol_warns_once_that_no_thermostat_acts(adaptive) -> None:
    """The tiny scene's stages last 12 steps of dt.  Running on past them leaves the run
    without a thermostat: it says so, once, naming the last stage; a run that ends with
    its protocol does not warn."""
    import warnings

    overrides = ["numerics.adaptive_dt=true", "numerics.dt_max=2e-4"] if adaptive else []
    scene = parse_scene(TINY_SCENE.format(backend=FAST, integrator="kick_drift_kick"),
                        "tiny.toml", overrides=overrides)
    within = simulation_from_scene(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ProtocolEndWarning)
        within.run_protocol()
    past = simulation_from_scene(scene)
    with pytest.warns(ProtocolEndWarning, match="past the end of its protocol .*'quench'") as w:
        past.run(30)
    assert sum(issubclass(r.category, ProtocolEndWarning) for r in w) == 1
    assert past.stage_at(int(past.position)) is None
