"""The particle-shifting pass of every backend (Backend.shifts) against the NumPy formula,
and the shifting updater on the run's own backend and neighbour list."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import agree

from vdwsph import backends
from vdwsph.backends import _checks as chk
from vdwsph.shifting import ParticleShifting, shift_displacements, shifting_updater

SKIN = 0.3


def _random(dim, n, seed, side=6.0):
    """Random positions in a periodic box of side ``side``, unequal masses."""
    rng = np.random.default_rng(seed)
    box = np.full(dim, side)
    x = rng.uniform(0.0, side, (n, dim))
    m = 0.4 * rng.uniform(0.5, 1.5, n)
    return x, m, box, np.ones(dim, bool)


def _shifts(instance, x, m, box, periodic, h, kernel, **switch):
    """``instance.shifts`` over its own cell list within h + SKIN (pairs beyond h included)."""
    offsets, nbrs = instance.neighbours(chk.neighbour_inputs(x, box, periodic, h + SKIN,
                                                             "cells"))
    return instance.shifts(chk.shift_inputs(x, m, box, periodic, offsets, nbrs, h, 0.05,
                                            kernel=kernel, **switch))


@pytest.mark.parametrize("kernel", ["lucy", "wendland_c4"])
@pytest.mark.parametrize("dim, n", [(2, 150), (3, 300)])
def test_shifts_agree_with_the_numpy_formula(instance, dim, n, kernel):
    """Displacements and switch to 1e-12 of the largest, with the switch partly on, partly
    off and partly between (thresholds set for a random arrangement)."""
    x, m, box, periodic = _random(dim, n, seed=dim)
    h = 2.0
    switch = {"on": 0.15, "off": 0.5}
    ref_dr, ref_sw = shift_displacements(x, m, box, h, kernel, 0.05, **switch)
    dr, sw = _shifts(instance, x, m, box, periodic, h, kernel, **switch)
    assert dr.shape == (n, dim) and sw.shape == (n,)
    agree(dr, ref_dr)
    agree(sw, ref_sw)
    assert (ref_sw == 1.0).any() and (ref_sw == 0.0).any()
    assert ((ref_sw > 0.0) & (ref_sw < 1.0)).any()


@pytest.mark.parametrize("kernel", ["lucy", "wendland_c4"])
def test_min_density_switches_the_sparse_particles_off(instance, kernel):
    x, m, box, periodic = _random(3, 300, seed=5)
    h = 2.0
    kd = backends.create("numpy")
    w0 = float(kd.kernel(np.zeros(1), h, 3, kernel)[0][0])
    # the summation density: a Shepard-free sum over the same pairs (its median as threshold)
    d = x[:, None, :] - x[None, :, :]
    d -= box * np.rint(d / box)
    r = np.sqrt((d * d).sum(-1))
    w = kd.kernel(r.ravel(), h, 3, kernel)[0].reshape(r.shape)
    w[np.arange(len(x)), np.arange(len(x))] = w0
    rho = w @ m
    limit = float(np.median(rho))
    switch = {"on": 10.0, "off": 20.0, "min_density": limit}
    ref_dr, ref_sw = shift_displacements(x, m, box, h, kernel, 0.05, **switch)
    dr, sw = _shifts(instance, x, m, box, periodic, h, kernel, **switch)
    assert np.array_equal(ref_sw, np.where(rho < limit, 0.0, 1.0))
    agree(dr, ref_dr)
    agree(sw, ref_sw)
    assert np.all(dr[rho < limit] == 0.0)


def test_a_particle_without_partners_is_not_moved(instance):
    x = np.array([[1.0, 1.0, 1.0], [4.5, 4.5, 4.5]])
    m = np.array([0.4, 0.7])
    box, periodic = np.full(3, 6.0), np.ones(3, bool)
    dr, sw = _shifts(instance, x, m, box, periodic, 2.0, "lucy")
    assert np.array_equal(dr, np.zeros((2, 3))) and np.array_equal(sw, np.ones(2))


def test_the_shift_inputs_are_checked():
    x, m, box, periodic = _random(3, 20, seed=0)
    offsets = np.zeros(21, np.int64)
    nbrs = np.zeros(0, np.int32)
    args = (x, m, box, periodic, offsets, nbrs)
    with pytest.raises(ValueError, match="0 <= on < off"):
        chk.shift_inputs(*args, 2.0, 0.05, on=0.2, off=0.1)
    with pytest.raises(ValueError, match="twice"):
        chk.shift_inputs(*args, 3.5, 0.05)
    with pytest.raises(ValueError, match="m must be positive"):
        chk.shift_inputs(x, np.zeros(20), box, periodic, offsets, nbrs, 2.0, 0.05)
    with pytest.raises(TypeError, match="strength"):
        chk.shift_inputs(*args, 2.0, "0.05")


# -- the updater runs the run's backend over the model's list


def _tiny(backend, *overrides):
    from scenes_for_tests import TINY_SCENE

    from vdwsph.scene import parse_scene

    text = TINY_SCENE.format(integrator="kick_drift_kick", backend=backend)
    return parse_scene(text, overrides=list(overrides))


@pytest.mark.parametrize("name", backends.NAMES)
def test_the_updater_calls_the_runs_backend(name, monkeypatch):
    from vdwsph.runner import simulation_from_scene

    if name not in backends.available():
        pytest.skip(f"backend {name} is not built")
    sim = simulation_from_scene(_tiny(name, "numerics.shifting=0.2", "numerics.shifting_every=2"))
    be = sim.model.backend
    assert be.name == name
    calls = []
    original = be.shifts

    def counted(a):
        calls.append(a)
        return original(a)

    monkeypatch.setattr(be, "shifts", counted)
    sim.run(6)
    assert len(calls) == 3  # steps 0, 2, 4
    assert all(a.h == sim.model.h and a.kernel == sim.model.kernel_id for a in calls)


def test_the_runs_backends_shift_a_run_alike():
    """A few shifted steps on each backend: the same positions to round-off."""
    from vdwsph.runner import simulation_from_scene

    runs = {}
    for name in backends.available():
        sim = simulation_from_scene(_tiny(name, "numerics.shifting=0.2",
                                          "numerics.shifting_every=1"))
        sim.run(4)
        runs[name] = sim.state.x
    for name, x in runs.items():
        d = x - runs["numpy"]
        d -= 6.0 * np.rint(d / 6.0)
        assert np.abs(d).max() < 1e-10, name


@pytest.mark.parametrize("name", backends.NAMES)
def test_the_models_list_serves_while_valid_and_is_left_alone(name):
    """No rebuild of the model's list for a shift; its sublist within h + skin is used."""
    from vdwsph.runner import simulation_from_scene

    if name not in backends.available():
        pytest.skip(f"backend {name} is not built")
    sim = simulation_from_scene(_tiny(name))
    sim.run(1)
    nl = sim.model.neighbours
    builds = nl.builds
    action = ParticleShifting(sim.model.h, sim.model.kernel, strength=0.2)
    s = sim.state
    x = s.x.copy()
    expected = sim.model.backend.shifts(chk.shift_inputs(
        x, s.m, s.box, s.periodic, *nl.sublist(sim.model.h), sim.model.h, 0.2,
        kernel=sim.model.kernel))
    assert action(sim)
    assert nl.builds == builds
    moved = np.mod(x + expected.dr, s.box)
    assert np.array_equal(s.x, moved)
    # a list gone stale (a particle moved more than half the skin) is not rebuilt here
    s.x[0, 0] = np.mod(s.x[0, 0] + 0.6 * nl.skin + 0.1, s.box[0])
    assert nl.needs_rebuild(s.x, s.box, s.periodic)
    x = s.x.copy()
    expected, _ = shift_displacements(x, s.m, s.box, sim.model.h, sim.model.kernel, 0.2)
    assert action(sim)
    assert nl.builds == builds
    d = s.x - x
    d -= s.box * np.rint(d / s.box)
    agree(d, expected, rtol=1e-9)  # (round-off of the positions' wrap)


def test_shifting_updater_takes_the_models_h_and_kernel():
    from vdwsph.runner import simulation_from_scene

    sim = simulation_from_scene(_tiny("numpy", "numerics.kernel='wendland_c4'"))
    up = shifting_updater(sim, strength=0.1, every=3)
    assert up.action.h == sim.model.h and up.action.kernel == "wendland_c4"
