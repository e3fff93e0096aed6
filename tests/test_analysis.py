"""Phase analysis: phase split on synthetic densities, shape classification, slab fit, theory."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from vdwsph import analysis, kernels, thermo
from vdwsph.fluid import water
from vdwsph.grid import GridField

# A planar liquid slab at the binodal densities of T = 0.7, small enough (416 particles,
# h = 1, H = 2) that two steps with the NumPy backend take a fraction of a second.
SLAB_SCENE = """
[domain]
dimension = 3
box = [5.0, 5.0, 15.0]
boundary = "periodic"

[fluid]
preset = "water"

[particles]
init = "slab"
axis = "z"
slab_width = 5.0
mass = 0.4
jitter = 0.05
seed = 3
temperature = 0.7

[numerics]
h = 1.0
H = 2.0
dt = 1e-4
hard_collision = 0.4
backend = "numpy"
threads = 1

[[stage]]
name = "coexist"
steps = 2
thermostat = "rescale"
temperature = 0.7

[output]
file = "slab.h5"
frame_every = 1
log_every = 1
checkpoint_every = 0
"""


def make_run(path: Path, text: str = SLAB_SCENE, steps: int = 2) -> Path:
    """Run ``text`` for ``steps`` steps with frames and log entries every step."""
    from vdwsph.output import attach_output
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import parse_scene

    scene = parse_scene(text)
    sim = simulation_from_scene(scene)
    out = attach_output(sim, path, scene.to_toml(), 1, 1)
    sim.run(steps)
    out.close()
    return path


# ------------------------------------------------------------------ phase split


def two_phase_sample(n_vapour: int, n_liquid: int, seed: int = 1):
    """Log-normal vapour (median 0.02) and liquid (median 1.4) densities, random masses."""
    rng = np.random.default_rng(seed)
    rho = np.r_[0.02 * np.exp(rng.normal(0, 0.15, n_vapour)),
                1.4 * np.exp(rng.normal(0, 0.03, n_liquid))]
    m = rng.uniform(0.3, 0.5, n_vapour + n_liquid)
    liquid = np.r_[np.zeros(n_vapour, bool), np.ones(n_liquid, bool)]
    perm = rng.permutation(len(rho))
    return rho[perm], m[perm], liquid[perm]


@pytest.mark.parametrize(("n_vapour", "n_liquid"), [(300, 700), (20, 980)])
def test_two_phases_are_recovered_with_their_densities_and_fractions(
    n_vapour: int, n_liquid: int
) -> None:
    rho, m, liquid = two_phase_sample(n_vapour, n_liquid)
    split = analysis.phase_split(rho, m)
    assert split.two_phase
    np.testing.assert_array_equal(split.is_liquid, liquid)
    assert split.vapour.count == n_vapour and split.liquid.count == n_liquid
    for phase, median, sigma in ((split.vapour, 0.02, 0.15), (split.liquid, 1.4, 0.03)):
        # population median and mode of a log-normal: exp(mu) and exp(mu - sigma^2)
        assert abs(phase.median - median) <= 4 * phase.median_se
        assert 0 < phase.median_se < 3 * sigma * median / math.sqrt(phase.count)
        assert abs(phase.peak - median * math.exp(-sigma**2)) <= 4 * phase.peak_se + 1e-3 * median
    assert split.liquid_mass_fraction == pytest.approx(m[liquid].sum() / m.sum(), rel=1e-12)
    volume = m / rho
    assert split.liquid_volume_fraction == pytest.approx(
        volume[liquid].sum() / volume.sum(), rel=1e-12)
    assert split.vapour.median < split.threshold < split.liquid.median
    assert "two phases" in str(split)


@pytest.mark.parametrize("shape", ["normal", "lognormal", "gamma"])
def test_a_unimodal_distribution_is_single_phase(shape: str) -> None:
    rng = np.random.default_rng(5)
    rho = {"normal": rng.normal(0.4, 0.02, 2000),
           "lognormal": 0.4 * np.exp(rng.normal(0.0, 0.3, 2000)),
           "gamma": 0.1 * rng.gamma(4.0, 1.0, 2000)}[shape]
    median = {"normal": 0.4, "lognormal": 0.4, "gamma": 0.1 * stats.gamma.median(4.0)}[shape]
    split = analysis.phase_split(rho, 0.4, rho_critical=1 / (3 * water().b))
    assert not split.two_phase and split.vapour is None and split.liquid is None
    assert abs(split.single.median - median) <= 4 * split.single.median_se
    # below the critical density a single phase counts as vapour
    assert split.liquid_mass_fraction == 0.0 and not split.is_liquid.any()
    assert "single phase" in str(split)


def test_an_interfacial_shoulder_beside_the_liquid_peak_is_not_the_vapour() -> None:
    # A slab's surface layers give a secondary peak just below the liquid one; the
    # vapour is the distant low-density peak.
    rng = np.random.default_rng(4)
    rho = np.r_[0.1 * np.exp(rng.normal(0, 0.05, 100)), rng.normal(1.05, 0.02, 300),
                rng.normal(1.25, 0.01, 1000)]
    split = analysis.phase_split(rho, 0.4)
    assert split.two_phase and split.vapour.count == 100
    assert split.vapour.median == pytest.approx(0.1, rel=0.02)
    assert split.liquid.peak == pytest.approx(1.25, abs=0.01)


def test_too_few_particles_on_one_side_is_not_a_second_phase() -> None:
    rho, m, _ = two_phase_sample(3, 997)
    assert not analysis.phase_split(rho, m).two_phase


@pytest.mark.parametrize("rho", [[1.0], [1.0, -0.2, 0.3], [[1.0, 2.0]], [1.0, np.nan]])
def test_bad_densities_are_refused(rho: list) -> None:
    with pytest.raises(ValueError, match="densit"):
        analysis.phase_split(rho)


# ------------------------------------------------------------------ shapes


L, N = 10.0, 40


def field_from(func, dim: int = 3, periodic: bool = True) -> GridField:
    box = np.full(dim, L)
    empty = GridField(np.zeros((N,) * dim), box, (periodic,) * dim, 1.0)
    return GridField(func(empty.points()), box, empty.periodic, 1.0)


def wrap(d: np.ndarray) -> np.ndarray:
    return d - L * np.round(d / L)


def ball(centre, radius: float):
    return lambda p: np.where(np.linalg.norm(wrap(p - centre), axis=-1) < radius, 1.4, 0.02)


def test_a_sphere_across_the_box_corner_is_one_drop() -> None:
    # The drop is cut into eight pieces by the box faces; periodic joining makes it one.
    shape = analysis.liquid_shape(field_from(ball(np.zeros(3), 3.0)), 0.7)
    assert shape.kind == "drop" and shape.rank == 0 and shape.regions == 1
    assert shape.liquid_fraction == pytest.approx(4 / 3 * np.pi * 27 / L**3, rel=0.05)


def test_two_drops_are_two_regions() -> None:
    def f(p):
        return np.maximum(ball(np.array([2.0, 2, 2]), 1.5)(p), ball(np.array([7.0, 7, 7]), 2.0)(p))
    shape = analysis.liquid_shape(field_from(f), 0.7)
    assert shape.kind == "drop" and shape.regions == 2
    assert shape.largest == pytest.approx(2.0**3 / (2.0**3 + 1.5**3), rel=0.1)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_cylinder_along_an_axis(axis: int) -> None:
    others = [a for a in range(3) if a != axis]

    def f(p):
        d = wrap(p[..., others] - np.array([9.0, 0.5]))  # straddles two faces
        return np.where(np.linalg.norm(d, axis=-1) < 2.5, 1.4, 0.02)
    shape = analysis.liquid_shape(field_from(f), 0.7)
    expected = tuple(int(a == axis) for a in range(3))
    assert (shape.kind, shape.rank, shape.wraps) == ("cylinder", 1, (expected,))


def test_a_diagonal_cylinder_wraps_along_one_diagonal_direction() -> None:
    u = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)

    def f(p):
        best = np.full(p.shape[:-1], np.inf)
        for sx in (-1, 0, 1):
            for sy in (-1, 0, 1):
                q = wrap(p - 5.0) - np.array([sx * L, sy * L, 0.0])
                q = q - (q @ u)[..., None] * u
                best = np.minimum(best, np.linalg.norm(q, axis=-1))
        return np.where(best < 2.0, 1.4, 0.02)
    shape = analysis.liquid_shape(field_from(f), 0.7)
    assert (shape.kind, shape.wraps) == ("cylinder", ((1, 1, 0),))


@pytest.mark.parametrize("axis", [0, 2])
def test_a_slab_and_its_normal(axis: int) -> None:
    shape = analysis.liquid_shape(
        field_from(lambda p: np.where(np.abs(wrap(p[..., axis] - 1.0)) < 2.0, 1.4, 0.02)), 0.7)
    assert (shape.kind, shape.rank, shape.normal) == ("slab", 2, axis)


def test_a_vapour_bubble_and_a_bicontinuous_network() -> None:
    bubble = analysis.liquid_shape(field_from(lambda p: 1.42 - ball(np.zeros(3), 3.0)(p)), 0.7)
    assert (bubble.kind, bubble.rank, bubble.vapour_rank) == ("bubble", 3, 0)
    k = 2 * np.pi / L

    def gyroid(p):
        x, y, z = (k * p[..., i] for i in range(3))
        g = np.sin(x) * np.cos(y) + np.sin(y) * np.cos(z) + np.sin(z) * np.cos(x)
        return np.where(g > 0, 1.4, 0.02)
    network = analysis.liquid_shape(field_from(gyroid), 0.7)
    assert (network.kind, network.rank, network.vapour_rank) == ("bicontinuous", 3, 3)


def test_without_periodic_faces_nothing_wraps() -> None:
    f = field_from(lambda p: np.where(np.abs(p[..., 2] - 5.0) < 2.0, 1.4, 0.02), periodic=False)
    assert analysis.liquid_shape(f, 0.7).kind == "drop"


def test_2d_shapes() -> None:
    disk = analysis.liquid_shape(field_from(ball(np.zeros(2), 3.0), dim=2), 0.7)
    band = analysis.liquid_shape(
        field_from(lambda p: np.where(np.abs(p[..., 1] - 5.0) < 2.0, 1.4, 0.02), dim=2), 0.7)
    assert disk.kind == "drop"
    assert (band.kind, band.normal) == ("slab", 1)


def test_one_phase_everywhere() -> None:
    assert analysis.liquid_shape(field_from(lambda p: np.full(p.shape[:-1], 0.1)), 0.7).kind \
        == "vapour"
    assert analysis.liquid_shape(field_from(lambda p: np.full(p.shape[:-1], 1.4)), 0.7).kind \
        == "liquid"


# ------------------------------------------------------------------ slab profile


@pytest.mark.parametrize("centre", [15.0, 2.0])  # inside the box, and across its faces
def test_slab_fit_recovers_a_tanh_profile(centre: float) -> None:
    length, w = 30.0, 0.8
    z = (np.arange(240) + 0.5) * length / 240
    d = wrap_long(z - centre, length)
    rho = 0.04 + 0.5 * (1.3 - 0.04) * (np.tanh((d + 5) / w) - np.tanh((d - 5) / w))
    fit = analysis.fit_slab(z, rho, length)
    assert fit.rho_v == pytest.approx(0.04, rel=1e-6)
    assert fit.rho_l == pytest.approx(1.3, rel=1e-6)
    assert fit.w == pytest.approx(w, rel=1e-6)
    assert fit.width_10_90 == pytest.approx(2 * math.atanh(0.8) * w, rel=1e-6)
    for found, expected in zip(sorted([fit.z1, fit.z2]),
                               sorted([(centre - 5) % length, (centre + 5) % length]),
                               strict=True):
        assert abs(wrap_long(found - expected, length)) < 1e-5


def wrap_long(d: np.ndarray, length: float) -> np.ndarray:
    return d - length * np.round(d / length)


# ------------------------------------------------------------------ theory and run files


def test_binodal_comparison_uses_the_maxwell_densities() -> None:
    fluid = water()
    rho_v, rho_l, _ = thermo.binodal(fluid, 0.6)
    rng = np.random.default_rng(2)
    rho = np.r_[rho_v * np.exp(rng.normal(0, 0.1, 400)), rho_l * np.exp(rng.normal(0, 0.02, 600))]
    comp = analysis.compare_with_binodal(analysis.phase_split(rho, 0.4), fluid, 0.6)
    assert (comp.rho_v_theory, comp.rho_l_theory) == (rho_v, rho_l)
    for phase in ("vapour", "liquid"):
        deviation, error = comp.deviation(phase, "median")
        assert abs(deviation) <= 4 * error and error < 0.02
    single = analysis.phase_split(np.random.default_rng(0).normal(0.4, 0.01, 500), 0.4)
    with pytest.raises(ValueError, match="single-phase"):
        analysis.compare_with_binodal(single, fluid, 0.6)
    with pytest.raises(ValueError, match="critical"):
        analysis.compare_with_binodal(analysis.phase_split(rho, 0.4), fluid, 2.0)


def test_analyse_run_finds_the_slab_of_a_real_run(tmp_path: Path) -> None:
    path = make_run(tmp_path / "slab.h5")
    result = analysis.analyse_run(path)
    fluid = water()
    rho_v, rho_l, _ = thermo.binodal(fluid, result.mean_temperature)
    assert result.split.two_phase and result.step == 2 and result.n == 416
    assert result.shape.kind == "slab" and result.shape.normal == 2
    # The planar average of the interpolated field gives the bulk densities the slab
    # was built with (the binodal at T = 0.7) up to SPH lattice-sum errors.
    assert result.slab.rho_l == pytest.approx(rho_l, rel=0.02)
    assert abs(result.slab.rho_v - rho_v) <= 3 * result.slab.rho_v_err
    interfaces = sorted([result.slab.z1, result.slab.z2])
    assert interfaces == pytest.approx([5.0, 10.0], abs=0.5)
    # Isolated vapour particles carry only their own kernel weight m W(0, h).
    assert result.split.vapour.median == pytest.approx(0.4 * float(kernels.lucy(0.0, 1.0, 3)))
    assert any("resolution limit" in note for note in result.notes)
    text = str(result)
    assert "slab" in text and "binodal" in text
    with pytest.raises(IndexError):
        analysis.analyse_run(path, frame=7)
