"""Initial states: counts, masses, temperatures, positions in the box, seeded jitter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from vdwsph import thermo
from vdwsph.initial import (
    initial_state,
    lattice_positions,
    lattice_shape,
    random_positions,
    slab_layout,
    slab_positions,
)
from vdwsph.io.h5md import RunWriter
from vdwsph.scene import SceneError, load_scene, parse_scene

STAGE = """
[[stage]]
steps = 10
thermostat = "rescale"
temperature = {t}
"""


def scene(*overrides: str, t: float = 1.5):
    return parse_scene(STAGE.format(t=t), source="s.toml", overrides=overrides)


def temperature(state, fluid, rho):
    return (state.u + fluid.a * rho) / fluid.c_v


def inside(state):
    x, box = state.x, state.box
    per = state.periodic
    assert np.all(x[:, per] >= 0) and np.all(x[:, per] < box[per])
    assert np.all(x[:, ~per] > 0) and np.all(x[:, ~per] < box[~per])


def min_image(d, box):
    return d - box * np.rint(d / box)


def test_lattice_state_has_the_requested_particles_and_temperature():
    sc = scene("particles.temperature=1.3")
    s = initial_state(sc)
    p = sc.particles
    assert s.n == p.count and s.dim == 3
    assert np.all(s.m == p.mass) and np.all(s.v == 0)
    rho = p.mass * s.n / np.prod(s.box)
    np.testing.assert_allclose(temperature(s, sc.fluid, rho), 1.3, rtol=1e-13)
    inside(s)


def test_jitter_is_bounded_and_seeded():
    sc = scene("particles.jitter=0.2", "particles.seed=7")
    s = initial_state(sc)
    sites = lattice_positions(sc.domain.box, lattice_shape(sc.domain.box, count=s.n))
    offset = min_image(s.x - sites, s.box)
    assert np.abs(offset).max() <= 0.2
    assert np.abs(offset).max() > 0.19  # the jitter is used, not ignored
    assert abs(offset.mean()) < 0.01  # uniform and centred (3000 draws, sd ~0.002)
    again = initial_state(scene("particles.jitter=0.2", "particles.seed=7"))
    other = initial_state(scene("particles.jitter=0.2", "particles.seed=8"))
    assert np.array_equal(s.x, again.x) and np.array_equal(s.u, again.u)
    assert not np.array_equal(s.x, other.x)


def test_unjittered_lattice_sits_on_its_sites():
    sc = scene("particles.jitter=0", "domain.box=[10, 10, 12]", "particles.spacing=1.25")
    s = initial_state(sc)
    shape = lattice_shape(sc.domain.box, spacing=1.25)
    assert shape == (8, 8, 10) and s.n == sc.particles.count == 640
    np.testing.assert_array_equal(s.x, lattice_positions(sc.domain.box, shape))
    # every nearest-neighbour distance is the per-axis spacing (1.25 or 1.2)
    dist, _ = cKDTree(s.x, boxsize=s.box).query(s.x, k=2)
    np.testing.assert_allclose(dist[:, 1], 1.2, rtol=1e-12)


def test_lattice_shape_follows_the_box():
    assert lattice_shape([10, 10, 30], count=3 * 8**3) == (8, 8, 24)
    assert lattice_shape([10, 20], count=200) == (10, 20)
    with pytest.raises(ValueError, match="spacing = "):
        lattice_shape([10, 10, 30], count=1000)
    with pytest.raises(ValueError, match="either a count or a spacing"):
        lattice_shape([10, 10], count=100, spacing=1.0)


def test_walls_keep_particles_strictly_inside():
    sc = scene("domain.boundary=['periodic', 'wall', 'wall']", "particles.jitter=0.2")
    s = initial_state(sc)
    assert list(s.periodic) == [True, False, False]
    inside(s)


def test_random_state_respects_the_minimum_separation():
    sc = scene("particles.init='random'", "particles.count=800", "particles.seed=4")
    s = initial_state(sc)
    assert s.n == 800
    inside(s)
    dist, _ = cKDTree(s.x, boxsize=s.box).query(s.x, k=2)
    assert dist[:, 1].min() >= sc.particles.min_separation
    again = initial_state(sc)
    assert np.array_equal(s.x, again.x)


def test_random_positions_with_walls_and_failure():
    rng = np.random.default_rng(0)
    x = random_positions([10, 10], [False, True], 200, 0.5, rng)
    assert np.all((x >= 0) & (x <= 10))
    d = x[:, None, :] - x[None, :, :]
    d[..., 1] -= 10 * np.rint(d[..., 1] / 10)  # y periodic, x a wall: no image there
    r = np.sqrt((d**2).sum(-1)) + np.eye(len(x)) * 1e9
    assert r.min() >= 0.5
    with pytest.raises(ValueError, match="placed only"):
        # 200 discs of diameter 1.5 cannot fit in a 10 x 10 box (area fraction 3.5)
        random_positions([10, 10], [True, True], 200, 1.5, rng, max_tries=20)


def test_slab_densities_follow_the_binodal():
    sc = scene("particles.init='slab'", "domain.box=[10, 10, 30]", "particles.slab_width=9",
               "particles.jitter=0", t=0.7)
    p = sc.particles
    rho_v, rho_l, _ = thermo.binodal(sc.fluid, 0.7)
    assert (p.vapour_density, p.liquid_density) == (float(rho_v), float(rho_l))
    layout = slab_layout(sc.domain.box, p.axis, p.slab_width, p.mass, p.liquid_density,
                         p.vapour_density)
    x, liquid = slab_positions(layout, sc.domain.box)
    s = initial_state(sc)
    assert s.n == p.count == layout.count == len(x)
    np.testing.assert_array_equal(s.x, x)
    start, width = layout.liquid
    assert abs(width - p.slab_width) < width / layout.liquid_shape[2]  # within a layer
    z = s.x[:, 2]
    in_slab = (z > start) & (z < start + width)
    np.testing.assert_array_equal(in_slab, liquid)
    area = sc.domain.box[0] * sc.domain.box[1]
    assert liquid.sum() * p.mass / (width * area) == pytest.approx(rho_l, rel=1e-12)
    vapour = (~liquid).sum() * p.mass / ((sc.domain.box[2] - width) * area)
    assert vapour == pytest.approx(layout.vapour_density, rel=1e-12)
    # the vapour lattice meets the nominal density to the rounding of its layer count
    layers = layout.vapour_shape[0][2] + layout.vapour_shape[1][2]
    assert abs(vapour / rho_v - 1) <= 0.5 / layers
    # each phase starts at T with its nominal density
    rho = np.where(liquid, rho_l, rho_v)
    np.testing.assert_allclose(temperature(s, sc.fluid, rho), 0.7, rtol=1e-12)
    # neighbouring sites are further apart than twice the jitter bound
    dist, _ = cKDTree(s.x, boxsize=s.box).query(s.x, k=2)
    assert dist[:, 1].min() >= layout.min_spacing * (1 - 1e-12)
    inside(s)


def test_slab_along_a_wall_axis_stays_inside():
    sc = scene("particles.init='slab'", "domain.box=[10, 10, 25]", "particles.axis='z'",
               "domain.boundary=['periodic', 'periodic', 'wall']", "particles.jitter=0.3",
               t=0.7)
    inside(initial_state(sc))


def test_bundled_2d_scene_state():
    sc = load_scene("volume_quench_2d")
    s = initial_state(sc)
    assert s.dim == 2 and s.n == sc.particles.count
    rho = sc.particles.mass * s.n / math.prod(sc.domain.box)
    np.testing.assert_allclose(temperature(s, sc.fluid, rho), sc.particles.temperature,
                               rtol=1e-12)
    inside(s)


def test_density_function_sets_each_temperature_exactly():
    sc = scene("particles.temperature=1.3")

    def rho_long(state):  # any per-particle density field
        return 0.3 + 0.1 * np.sin(state.x[:, 0])

    s = initial_state(sc, density=rho_long)
    np.testing.assert_allclose(temperature(s, sc.fluid, rho_long(s)), 1.3, rtol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        initial_state(sc, density=lambda state: np.zeros(3))


def test_file_init_takes_a_frame_of_an_earlier_run(tmp_path):
    earlier = initial_state(scene())
    earlier.v[:] = np.random.default_rng(1).normal(size=earlier.v.shape)
    path = tmp_path / "earlier.h5"
    fields = ("position", "velocity", "internal_energy")
    with RunWriter(path, earlier, "scene", fields=fields, observables=()) as w:
        for k in range(3):
            earlier.step, earlier.time = 10 * k, 1e-3 * k
            earlier.x[:, 0] = (earlier.x[:, 0] + 0.01) % earlier.box[0]
            w.frame(earlier)
    sc = scene("particles.init='file'", f"particles.file='{path}'", "particles.frame=-1")
    s = initial_state(sc)
    np.testing.assert_array_equal(s.x, earlier.x)
    np.testing.assert_array_equal(s.v, earlier.v)
    np.testing.assert_array_equal(s.u, earlier.u)
    assert (s.step, s.time) == (0, 0.0)
    for bad, key in [
        ([f"particles.file='{tmp_path / 'none.h5'}'"], "particles.file"),
        ([f"particles.file='{path}'", "particles.frame=3"], "particles.frame"),
        ([f"particles.file='{path}'", "domain.box=11"], "domain.box"),
        ([f"particles.file='{path}'", "domain.boundary='wall'"], "domain.boundary"),
    ]:
        with pytest.raises(SceneError, match=rf"^s\.toml: {key}:"):
            initial_state(scene("particles.init='file'", *bad))
