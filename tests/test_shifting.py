"""Particle shifting (vdwsph.shifting): conserves momentum and the centre of mass, regularises
a disordered arrangement, and is off at liquid-vapour interfaces."""

from __future__ import annotations

import numpy as np
import pytest

from vdwsph import kernels
from vdwsph.shifting import ParticleShifting, _pairs, shift_displacements


def _random_box(n=400, side=6.0, dim=3, seed=0):
    rng = np.random.default_rng(seed)
    box = np.full(dim, side)
    return rng.uniform(0, side, (n, dim)), np.full(n, 0.4), box


def _concentration_spread(x, m, box, h, kernel):
    """std of C_i = sum_j (m_j / rho_j) W_ij (1 for a uniform arrangement)."""
    n, dim = x.shape
    i, j, d = _pairs(x, box, h)
    w = kernels.value(np.sqrt((d * d).sum(1)), h, dim, kernel)
    w0 = float(kernels.value(0.0, h, dim, kernel))
    rho = m * w0 + np.bincount(i, m[j] * w, n) + np.bincount(j, m[i] * w, n)
    c = m / rho * w0 + np.bincount(i, m[j] / rho[j] * w, n) + np.bincount(j, m[i] / rho[i] * w, n)
    return float(c.std())


@pytest.mark.parametrize("kernel", ["wendland_c4", "lucy"])
def test_centre_of_mass_is_kept_and_the_pair_sum_is_antisymmetric(kernel):
    x, m, box = _random_box()
    m = m * np.random.default_rng(1).uniform(0.5, 1.5, len(m))  # unequal masses too
    dr, switch = shift_displacements(x, m, box, 2.0, kernel, strength=0.05, on=10.0, off=20.0)
    assert np.all(switch == 1.0)
    assert np.abs(m @ dr).max() < 1e-13 * np.abs(m[:, None] * dr).sum()
    assert np.abs(dr).max() > 0


def test_shifting_makes_a_random_arrangement_more_uniform():
    x, m, box = _random_box(seed=3)
    h, kernel = 2.0, "wendland_c4"
    before = _concentration_spread(x, m, box, h, kernel)
    for _ in range(30):
        dr, _ = shift_displacements(x, m, box, h, kernel, strength=0.05, on=10.0, off=20.0)
        x = np.mod(x + dr, box)
    after = _concentration_spread(x, m, box, h, kernel)
    assert after < 0.5 * before


def test_off_at_a_liquid_vapour_interface_on_in_the_bulk():
    """A dense slab in a dilute gas: shifted in its middle, not within h of its faces."""
    rng = np.random.default_rng(2)
    box = np.array([7.0, 7.0, 30.0])
    side = 0.7
    g = np.arange(10) * side
    zs = 10.0 + np.arange(15) * side
    lattice = np.array([[a, b, c] for a in g for b in g for c in zs])
    x = np.vstack([lattice + rng.uniform(-0.05, 0.05, lattice.shape),
                   rng.uniform(0, 1, (40, 3)) * [7.0, 7.0, 9.0]])
    m = np.full(len(x), 0.4)
    dr, switch = shift_displacements(x, m, box, 2.2, "wendland_c4", strength=0.02,
                                     min_density=0.5)
    z = x[:, 2]
    middle = (z > 13.0) & (z < 17.0)
    faces = ((z > 9.8) & (z < 10.8)) | ((z > 19.0) & (z < 20.0))
    vapour = z < 9.5
    assert switch[middle].mean() > 0.9
    assert switch[faces].max() == 0.0 and switch[vapour].max() == 0.0
    assert np.all(dr[switch == 0.0] == 0.0)
    # the shift in the middle is the disorder's, not a pull towards the vapour
    assert abs(dr[middle, 2].mean()) < 0.2 * np.abs(dr[middle, 2]).mean()


def test_updater_moves_positions_only_and_wraps_them():
    from vdwsph.state import State

    x, m, box = _random_box(n=200)
    v = np.random.default_rng(4).normal(size=x.shape)
    s = State(x.copy(), v.copy(), np.ones(len(m)), m, box, np.ones(3, bool))

    class Sim:
        state = s

    action = ParticleShifting(2.0, "wendland_c4", strength=0.05, on=10.0, off=20.0)
    assert action(Sim()) is True
    assert np.array_equal(s.v, v) and np.array_equal(s.u, np.ones(len(m)))
    assert np.all((s.x >= 0) & (s.x < box)) and not np.array_equal(s.x, x)
    assert action.applied == 1 and action.moved > 0


# -- the scene keys numerics.shifting and numerics.shifting_every


def _tiny(*overrides):
    from scenes_for_tests import TINY_SCENE

    from vdwsph.scene import parse_scene

    text = TINY_SCENE.format(integrator="kick_drift_kick", backend="fortran")
    return parse_scene(text, overrides=list(overrides))


def test_the_scene_key_shifts_as_the_updater_added_by_hand():
    from vdwsph.runner import simulation_from_scene
    from vdwsph.shifting import shifting_updater

    keyed = simulation_from_scene(_tiny("numerics.shifting=0.2", "numerics.shifting_every=3"))
    by_hand = simulation_from_scene(_tiny())
    by_hand.operations.add(shifting_updater(by_hand, strength=0.2, every=3))
    plain = simulation_from_scene(_tiny())
    for sim in (keyed, by_hand, plain):
        sim.run(12)
    np.testing.assert_array_equal(keyed.state.x, by_hand.state.x)
    assert np.abs(keyed.state.x - plain.state.x).max() > 1e-6


def test_the_dry_run_lists_shifting_only_when_it_is_on():
    from vdwsph import terms

    def labels(scene):
        return terms.computed(terms.values(scene.fluid, scene.numerics))

    assert "particle shifting" in labels(_tiny("numerics.shifting=0.2"))
    assert "particle shifting" not in labels(_tiny())


@pytest.mark.parametrize("override, words", [
    ("numerics.shifting=-0.1", "numerics.shifting"),
    ("numerics.shifting_every=0", "numerics.shifting_every"),
])
def test_an_impossible_shifting_key_is_refused_by_name(override, words):
    from vdwsph.scene import SceneError

    with pytest.raises(SceneError, match=words):
        _tiny(override)


def test_shifting_in_a_box_with_walls_is_refused():
    from vdwsph.scene import SceneError

    with pytest.raises(SceneError, match="numerics.shifting: .*periodic"):
        _tiny("numerics.shifting=0.2", "domain.boundary=['periodic', 'periodic', 'wall']")
