"""Glass starts (particles.glass): disordered, uniform, reproducible, per phase for slabs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from vdwsph import kernels
from vdwsph.glass import glass_positions
from vdwsph.initial import initial_state
from vdwsph.scene import SceneError, parse_scene

LATTICE = """
[domain]
dimension = {dim}
box = {box}
[particles]
count = {count}
mass = 0.4
{extra}
[numerics]
h = 1.2
H = 2.4
skin = 0.2
hard_collision = 0.4
[[stage]]
steps = 1
thermostat = "rescale"
temperature = 0.7
"""


def max_structure_factor(x, box, shells=1.3):
    """max S(k) = |sum exp(i k.x)|^2 / N over the box's wavevectors with 0 < |k| s < 2 pi shells.

    A lattice commensurate with the periodic box (any crystal that fits it) has
    Bragg peaks S ~ N there; a disordered arrangement has S of order 1 (a few at a
    liquid's first peak).
    """
    n, dim = x.shape
    spacing = float(np.prod(box) / n) ** (1 / dim)
    top = int(np.ceil(shells * box.max() / spacing))
    best = 0.0
    for m in itertools.product(range(-top, top + 1), repeat=dim):
        k = 2 * np.pi * np.array(m) / box
        kk = np.linalg.norm(k)
        if kk == 0 or kk * spacing > 2 * np.pi * shells or m[0] < 0:
            continue
        best = max(best, abs(np.exp(1j * (x @ k)).sum()) ** 2 / n)
    return best


def summation_density(x, box, m, h):
    tree = cKDTree(x, boxsize=box)
    pairs = tree.query_pairs(h, output_type="ndarray")
    dx = x[pairs[:, 0]] - x[pairs[:, 1]]
    dx -= box * np.rint(dx / box)
    w = m * kernels.value(np.linalg.norm(dx, axis=1), h, x.shape[1])
    n = len(x)
    return (m * kernels.value(0.0, h, x.shape[1]) + np.bincount(pairs[:, 0], w, n)
            + np.bincount(pairs[:, 1], w, n))


@pytest.mark.parametrize(("dim", "side"), [(2, 24), (3, 8)])
def test_glass_is_disordered_and_uniform(dim, side):
    rho0 = 1.3
    n = side**dim
    box = np.full(dim, (n * 0.4 / rho0) ** (1 / dim))
    scene = parse_scene(LATTICE.format(dim=dim, box=box[0], count=n, extra="glass = true"))
    x = initial_state(scene).x
    lattice = initial_state(parse_scene(LATTICE.format(dim=dim, box=box[0], count=n,
                                                       extra="jitter = 0.1"))).x
    s_glass, s_lattice = max_structure_factor(x, box), max_structure_factor(lattice, box)
    assert s_lattice > 0.3 * n  # the jittered lattice keeps its Bragg peaks
    # no Bragg peak: no lattice, and no crystal fitting the box (S ~ N); the largest
    # S is that of a dense liquid's first peak (about 3) among a few hundred wavevectors
    assert s_glass < 0.06 * n
    # uniform: the summation density (h = 3 spacings) varies by < 1%, against the
    # several per cent of uncorrelated random positions
    h = 3 * box[0] / side
    rho = summation_density(x, box, 0.4, h)
    random = summation_density(np.random.default_rng(5).uniform(0, 1, x.shape) * box, box,
                               0.4, h)
    assert rho.std() / rho.mean() < 0.01
    assert random.std() / random.mean() > 4 * rho.std() / rho.mean()
    assert rho.mean() == pytest.approx(rho0, rel=0.02)
    # no close pairs: the nearest neighbour is at least half the mean spacing away
    d, _ = cKDTree(x, boxsize=box).query(x, 2)
    assert d[:, 1].min() > 0.5 * box[0] / side


def test_same_seed_same_bits_other_seed_other_glass():
    box = [8.0, 8.0]
    a = glass_positions(box, 100, np.random.default_rng(3))
    b = glass_positions(box, 100, np.random.default_rng(3))
    c = glass_positions(box, 100, np.random.default_rng(4))
    assert a.tobytes() == b.tobytes()
    assert np.abs(a - c).max() > 1.0
    assert np.all((a >= 0) & (a < 8.0))


def test_slab_glass_keeps_each_phase_in_its_region():
    text = """
[domain]
dimension = 2
box = [12.0, 30.0]
[particles]
init = "slab"
mass = 0.4
slab_width = 10.0
glass = true
[numerics]
h = 1.5
H = 3.0
hard_collision = 0.4
[[stage]]
steps = 1
thermostat = "rescale"
temperature = 0.7
"""
    scene = parse_scene(text)
    p = scene.particles
    x = initial_state(scene).x
    lattice = initial_state(parse_scene(text.replace("glass = true", "jitter = 0.1")))
    assert len(x) == lattice.n
    from vdwsph.initial import slab_layout

    layout = slab_layout(scene.domain.box, p.axis, p.slab_width, p.mass, p.liquid_density,
                         p.vapour_density)
    start, w = layout.liquid
    n_liquid = int(np.prod(layout.liquid_shape))
    z = x[:, p.axis]
    inside = (z >= start) & (z < start + w)
    assert np.count_nonzero(inside[:n_liquid]) == n_liquid
    assert np.count_nonzero(inside[n_liquid:]) == 0
    # the liquid core (away from the faces) holds the liquid density within 2%
    core = (z > start + 2.0) & (z < start + w - 2.0)
    density = np.count_nonzero(core) * p.mass / ((w - 4.0) * scene.domain.box[0])
    assert density == pytest.approx(p.liquid_density, rel=0.02)
    assert 'glass = true' in scene.to_toml() and "jitter" not in scene.to_toml()
    assert parse_scene(scene.to_toml()).particles == p


def test_glass_scene_errors():
    base = LATTICE.format(dim=2, box=10.0, count=100, extra="{extra}")
    with pytest.raises(SceneError, match="particles.jitter: has no effect with glass"):
        parse_scene(base.format(extra="glass = true\njitter = 0.1"))
    walled = base.replace("box = 10.0", 'box = 10.0\nboundary = ["periodic", "wall"]')
    with pytest.raises(SceneError, match="particles.glass: a glass start needs a periodic box"):
        parse_scene(walled.format(extra="glass = true"))
    with pytest.raises(SceneError, match="particles.glass"):
        parse_scene(base.format(extra="glass = 1"))
