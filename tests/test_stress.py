"""Pressure tensor by the virial route: pair forces, lattices, profiles, spheres, collisions."""

from __future__ import annotations

import numpy as np
import pytest

from vdwsph import Model, State, stress, water
from vdwsph.initial import lattice_positions
from vdwsph.integrate import hard_collisions
from vdwsph.simulation import Simulation


def _jittered_state(dim: int, n_side: int, mass: float, density: float, seed: int = 3,
                    velocity: float = 2.0) -> State:
    spacing = (mass / density) ** (1 / dim)
    box = np.full(dim, n_side * spacing)
    x = lattice_positions(box, (n_side,) * dim)
    rng = np.random.default_rng(seed)
    x = np.mod(x + rng.uniform(-0.15, 0.15, x.shape), box)
    v = rng.normal(0.0, velocity, x.shape)
    return State(x, v, np.zeros(len(x)), np.full(len(x), mass), box, np.ones(dim, dtype=bool))


def _at_temperature(state: State, model: Model, T: float) -> State:
    state.u[:] = model.internal_energy(np.full(state.n, T), model.long_density(state))
    return state


@pytest.mark.parametrize("backend", ["numpy", "cython"])
@pytest.mark.parametrize("dim", [2, 3])
def test_pair_forces_reproduce_the_backend_acceleration(backend: str, dim: int) -> None:
    # every term on: viscosity, square gradient, heat, artificial viscosity; moving particles
    model = Model(water(), 2.0, 4.0, backend=backend, neighbour_method="cells", av_alpha=0.5,
                  av_beta=0.5)
    state = _at_temperature(_jittered_state(dim, 12 if dim == 3 else 16, 0.4, 0.9), model, 0.9)
    fields = model.evaluate(state)
    pairs = stress.pair_forces(state, fields, model)
    acc = stress.pair_accelerations(state, pairs)
    assert np.abs(acc - fields.acc).max() <= 1e-12 * np.abs(fields.acc).max()
    # Newton's third law is built in: the pair forces sum to zero
    assert np.abs((state.m[:, None] * acc).sum(axis=0)).max() <= 1e-9 * np.abs(pairs.force).max()


@pytest.mark.parametrize("dim, mass, n_side", [(2, 0.2, 24), (3, 0.4, 12)])
def test_uniform_lattice_virial_is_the_eos_pressure_and_isotropic(dim: int, mass: float,
                                                                  n_side: int) -> None:
    model = Model(water(), 2.0, 4.0, backend="cython", neighbour_method="cells")
    spacing = (mass / 1.0) ** (1 / dim)
    box = np.full(dim, n_side * spacing)
    x = lattice_positions(box, (n_side,) * dim)
    state = _at_temperature(State(x, np.zeros_like(x), np.zeros(len(x)), np.full(len(x), mass),
                                  box, np.ones(dim, dtype=bool)), model, 1.0)
    fields = model.evaluate(state)
    p = stress.pressure_tensor(state, stress.pair_forces(state, fields, model))
    scale = fields.p_rep.mean() + np.abs(fields.p_long).mean()
    # cubic symmetry: isotropic, no shear, to round-off
    assert np.ptp(np.diag(p)) <= 1e-10 * scale
    assert np.abs(p - np.diag(np.diag(p))).max() <= 1e-10 * scale
    # continuum: sum_j m_j F(r) r_a r_b -> -rho delta_ab, so P = p_EOS up to the lattice sums
    # (h/dx = 2.7 in 3D, 4.5 in 2D: about 1% of the two pressures' sum)
    assert abs(p[0, 0] - fields.pressure.mean()) <= 0.02 * scale


def test_each_part_of_the_virial_is_the_eos_part_on_a_fine_lattice() -> None:
    # the repulsive and cohesive parts separately, on a lattice fine enough for 0.2%
    fluid = water().replace(M=0.0)
    model = Model(fluid, 2.0, 4.0, backend="cython", neighbour_method="cells")
    spacing = (0.1 / 1.0) ** 0.5
    box = np.full(2, 40 * spacing)
    x = lattice_positions(box, (40, 40))
    state = _at_temperature(State(x, np.zeros_like(x), np.zeros(len(x)), np.full(len(x), 0.1),
                                  box, np.ones(2, dtype=bool)), model, 1.0)
    fields = model.evaluate(state)
    p = stress.pressure_tensor(state, stress.pair_forces(state, fields, model))
    assert p[0, 0] == pytest.approx(fields.pressure.mean(),
                                    abs=2e-3 * (fields.p_rep.mean() - fields.p_coh.mean()))


def _sample_state_and_pairs(dim: int = 3):
    model = Model(water(), 2.0, 4.0, backend="cython", neighbour_method="cells")
    state = _at_temperature(_jittered_state(dim, 12, 0.4, 0.8), model, 1.0)
    return state, stress.pair_forces(state, model.evaluate(state), model)


def test_profile_integrates_to_the_box_tensor() -> None:
    state, pairs = _sample_state_and_pairs()
    rng = np.random.default_rng(5)
    impulses = stress.Impulses(state.x[:40].copy(), rng.normal(0, 0.3, (40, 3)),
                               rng.normal(0, 0.1, (40, 3)), 0.01)
    for bins in (7, 23):
        profile = stress.pressure_profile(state, pairs, 2, bins, impulses)
        box = stress.pressure_tensor(state, pairs, impulses)
        np.testing.assert_allclose(profile.diagonal.mean(axis=0), np.diag(box), rtol=1e-11)
        assert profile.density.mean() == pytest.approx(state.m.sum() / np.prod(state.box))
        np.testing.assert_allclose(profile.normal, profile.diagonal[:, 2])


def test_profile_shares_a_pair_by_the_length_of_its_segment_in_each_bin() -> None:
    # one pair from z = 1.25 to z = 3.25 across bins of width 1
    x = np.array([[0.5, 0.5, 3.25], [0.5, 0.5, 1.25]])
    state = State(x, np.zeros_like(x), np.zeros(2), np.ones(2), np.full(3, 5.0),
                  np.ones(3, dtype=bool))
    pairs = stress.PairForces(np.array([0]), np.array([1]), np.array([[0.0, 0.0, 2.0]]),
                              np.array([[0.0, 0.0, 1.0]]), 2)
    profile = stress.pressure_profile(state, pairs, 2, 5)
    # r_z F_z = 2 spread over z in [1.25, 3.25]: bins 1, 2, 3 get 0.75, 1, 0.25 of 2 / 2
    np.testing.assert_allclose(profile.normal * (25.0 * 1.0), [0, 0.75, 1.0, 0.25, 0], atol=1e-14)


def test_sphere_pressure_counts_the_part_of_each_segment_inside() -> None:
    x = np.array([[5.0, 5.0, 5.0], [7.0, 5.0, 5.0]])
    state = State(x, np.zeros_like(x), np.zeros(2), np.ones(2), np.full(3, 20.0),
                  np.ones(3, dtype=bool))
    pairs = stress.PairForces(np.array([1]), np.array([0]), np.array([[2.0, 0.0, 0.0]]),
                              np.array([[3.0, 0.0, 0.0]]), 2)
    volume = 4 / 3 * np.pi
    inside = stress.sphere_pressure(state, pairs, [6.0, 5.0, 5.0], 1.0)   # segment inside
    assert inside[0, 0] * volume == pytest.approx(6.0)
    half = stress.sphere_pressure(state, pairs, [7.0, 5.0, 5.0], 1.0)     # half of it
    assert half[0, 0] * volume == pytest.approx(3.0)
    away = stress.sphere_pressure(state, pairs, [6.0, 8.0, 5.0], 1.0)     # misses it
    assert away[0, 0] == 0.0
    wrapped = stress.sphere_pressure(state, pairs, [6.0 + 20.0, 5.0, 25.0], 1.0)
    assert wrapped[0, 0] * volume == pytest.approx(6.0)


def test_sphere_pressure_of_a_uniform_lattice_is_the_box_pressure() -> None:
    model = Model(water(), 2.0, 4.0, backend="cython", neighbour_method="cells")
    state = _at_temperature(_jittered_state(3, 16, 0.4, 1.0, velocity=0.0), model, 1.0)
    fields = model.evaluate(state)
    pairs = stress.pair_forces(state, fields, model)
    box = np.trace(stress.pressure_tensor(state, pairs)) / 3
    sphere = np.trace(stress.sphere_pressure(state, pairs, 0.5 * state.box, 4.5)) / 3
    scale = fields.p_rep.mean() + np.abs(fields.p_long).mean()
    assert abs(sphere - box) <= 0.01 * scale


def test_slab_tension_formula() -> None:
    p = np.diag([1.0, 3.0, 10.0])
    assert stress.slab_tension(p, np.array([4.0, 4.0, 20.0]), 2) == pytest.approx(10 * 8.0)
    assert stress.slab_tension(np.diag([2.0, 5.0]), np.array([3.0, 8.0]), 1) == pytest.approx(12)


def test_collision_log_records_the_momentum_exchanged() -> None:
    x = np.array([[1.0, 1.0, 1.0], [1.5, 1.0, 1.0]])
    v = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    m = np.array([0.4, 0.2])
    state = State(x, v.copy(), np.zeros(2), m, np.full(3, 10.0), np.ones(3, dtype=bool))
    model = Model(water(), 2.0, 4.0, backend="numpy")
    log: list = []
    assert hard_collisions(state, model, 0.6, log) == 1
    (i, j, xi, rij, dp), = log
    np.testing.assert_allclose(dp, m[i] * (state.v[i] - v[i]))
    np.testing.assert_allclose(-dp, m[j] * (state.v[j] - v[j]))
    imp = stress.Impulses.from_log(log, 3, 1e-4)
    # a bounce pushes the pair apart: positive pressure along the line of centres
    assert imp.virial()[0, 0] > 0 and imp.virial()[1, 1] == 0
    assert stress.Impulses.from_log([], 3, 1.0).virial().shape == (3, 3)


def test_recording_collisions_does_not_change_the_run() -> None:
    model = Model(water(), 2.0, 4.0, backend="cython", neighbour_method="cells")
    base = _at_temperature(_jittered_state(2, 24, 0.2, 1.2, velocity=30.0), model, 1.0)
    states = []
    for record in (False, True):
        sim = Simulation(base.copy(), Model(water(), 2.0, 4.0, backend="cython",
                                            neighbour_method="cells"),
                         dt=1e-4, integrator="kick_drift_kick", hard_collision=0.3)
        if record:
            sim.integrator.collision_log = []
        sim.run(5)
        states.append(sim.state)
    np.testing.assert_array_equal(states[0].x, states[1].x)
    np.testing.assert_array_equal(states[0].v, states[1].v)
