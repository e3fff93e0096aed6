"""The kernel choice (numerics.kernel): Lucy and the Wendland C2, C4, C6 kernels.

- Every kernel is normalised in 1, 2 and 3 dimensions (quadrature), its
  first moments are those of a normalised kernel, and dW/dr, d2W/dr2 and the
  Laplacian equal finite differences of W.
- Each backend's kernel function and pair passes agree with the NumPy
  reference to round-off for every kernel.
- A perfect lattice has uniform density and feels no force with every
  kernel; the pair sums conserve momentum and energy with every kernel.
- The scene key is validated and reaches the model; an unknown kernel is a
  clear error.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from vdwsph import kernels, lattice
from vdwsph.model import Model
from vdwsph.scene import SceneError, parse_scene

ALL = kernels.KERNELS
WENDLAND = ALL[1:]
DIMS = (1, 2, 3)
H = 1.7


def sphere_area(r, dim):
    return {1: 2.0, 2: 2 * np.pi * r, 3: 4 * np.pi * r**2}[dim]


def radial_integral(func, dim, h=H):
    """Integral over R^dim of a radial function; exact for the kernels' polynomials."""
    value, _ = integrate.fixed_quad(lambda r: func(r) * sphere_area(r, dim), 0.0, h, n=30)
    return value


# ---------------------------------------------------------------- closed forms


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL)
def test_kernel_is_normalised_and_has_the_moments_of_one(name, dim):
    w = lambda r: kernels.value(r, H, dim, name)  # noqa: E731
    assert radial_integral(w, dim) == pytest.approx(1.0, abs=1e-12)
    # integral x_a dW/dx_a = -1 per axis (an integration by parts of the normalisation)
    moment = radial_integral(lambda r: r * kernels.dwdr(r, H, dim, name) / dim, dim)
    assert moment == pytest.approx(-1.0, abs=1e-12)
    # integral r^2 lap W = 2 d, integral lap W = 0
    lap = lambda r: kernels.laplacian(r, H, dim, name)  # noqa: E731
    assert radial_integral(lambda r: r * r * lap(r), dim) == pytest.approx(2 * dim, rel=1e-11)
    scale = radial_integral(lambda r: np.abs(lap(r)), dim)
    assert abs(radial_integral(lap, dim)) < 1e-12 * scale


def test_normalisation_in_cartesian_quadrature_2d_and_3d():
    """Independent of the radial formula: a Cartesian grid sum over the support."""
    h = 1.0
    for name in WENDLAND:
        g = np.linspace(-h, h, 401)
        cell = (g[1] - g[0])
        x, y = np.meshgrid(g, g, indexing="ij")
        two = kernels.value(np.hypot(x, y), h, 2, name).sum() * cell**2
        g3 = np.linspace(-h, h, 161)
        c3 = g3[1] - g3[0]
        x, y, z = np.meshgrid(g3, g3, g3, indexing="ij")
        three = kernels.value(np.sqrt(x * x + y * y + z * z), h, 3, name).sum() * c3**3
        assert two == pytest.approx(1.0, abs=2e-4)
        assert three == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL)
def test_derivatives_match_finite_differences(name, dim):
    r = np.linspace(0.03, 0.97, 41) * H
    step = 1e-5 * H
    fd_w = (kernels.value(r + step, H, dim, name) - kernels.value(r - step, H, dim, name)) / (
        2 * step)
    dw = kernels.dwdr(r, H, dim, name)
    fd_dw = (kernels.dwdr(r + step, H, dim, name) - kernels.dwdr(r - step, H, dim, name)) / (
        2 * step)
    d2w = kernels.d2wdr2(r, H, dim, name)
    np.testing.assert_allclose(dw, fd_w, rtol=0, atol=1e-8 * np.abs(dw).max())
    np.testing.assert_allclose(d2w, fd_dw, rtol=0, atol=1e-8 * np.abs(d2w).max())
    np.testing.assert_allclose(kernels.grad_factor(r, H, dim, name) * r, dw,
                               rtol=1e-13, atol=1e-15 * np.abs(dw).max())
    np.testing.assert_allclose(kernels.laplacian(r, H, dim, name), d2w + (dim - 1) * dw / r,
                               rtol=0, atol=1e-12 * np.abs(d2w).max())
    # the r -> 0 limits the pair loops use for the self terms
    f0 = kernels.grad_factor(0.0, H, dim, name)
    assert f0 == pytest.approx(float(kernels.grad_factor(1e-6 * H, H, dim, name)), rel=1e-4)
    assert kernels.laplacian(0.0, H, dim, name) == pytest.approx(dim * f0, rel=1e-14)


@pytest.mark.parametrize("name", ALL)
def test_compact_support_and_smooth_edge(name):
    for dim in DIMS:
        outside = np.array([H, 1.3 * H])
        for func in (kernels.value, kernels.dwdr, kernels.d2wdr2, kernels.laplacian):
            assert np.all(func(outside, H, dim, name) == 0)
        edge = H * (1 - 1e-6)
        assert abs(kernels.value(edge, H, dim, name)) < 1e-15 * kernels.value(0.0, H, dim, name)


def test_wendland_transforms_are_non_negative_lucy_is_not():
    """Dehnen & Aly 2012: the Wendland kernels are positive definite in 3D, Lucy is not."""
    r = np.linspace(0.0, 1.0, 4001)
    k = np.linspace(0.5, 60.0, 300)
    for name in ALL:
        w = kernels.value(r, 1.0, 3, name)
        # 3D transform 4 pi int r^2 W sin(kr)/(kr) dr (trapezoidal, W smooth at r = 1)
        sinc = np.sinc(np.outer(k, r) / np.pi)
        ft = np.trapezoid(4 * np.pi * r * r * w * sinc, r, axis=1)
        if name == "lucy":
            assert ft.min() < -1e-4
        else:
            assert ft.min() > -1e-7


def test_kernel_ids_and_errors():
    assert [kernels.kernel_id(n) for n in ALL] == [0, 1, 2, 3]
    assert kernels.kernel_name(2) == "wendland_c4"
    for bad in ("gauss", 4, -1, True):
        with pytest.raises(ValueError, match="kernel"):
            kernels.kernel_id(bad)
    with pytest.raises(ValueError, match="h must be positive"):
        kernels.value(0.1, 0.0, 3, "wendland_c2")
    with pytest.raises(ValueError, match="dimension"):
        kernels.normalisation(1.0, 4, "wendland_c2")


# ---------------------------------------------------------------- backends


# Every pass of every backend with each kernel, against the dense reference:
# tests/test_backend_contract.py (the kernel is one of its pairwise factors).


def test_the_kernel_makes_a_difference(reference, make_config):
    cfg = make_config(3, 0).listed(reference)
    rho = {name: cfg.densities(reference, kernel=name)[0] for name in ALL}
    for name in WENDLAND:
        assert np.abs(rho["lucy"] - rho[name]).max() > 1e-3 * rho["lucy"].max()


@pytest.mark.parametrize("name", WENDLAND)
def test_rates_from_the_pair_store_match_for_each_kernel(compiled, make_config, assert_agree,
                                                         name):
    from vdwsph.backends.pair_store import PairStore

    cfg = make_config(3, 0).listed(compiled)
    kid = kernels.kernel_id(name)
    store = PairStore.for_list(cfg.n, int(cfg.offsets[-1]) + 16)
    rho, rho_long, _, _ = compiled.densities(cfg.x, cfg.m, cfg.box, cfg.periodic, cfg.offsets,
                                             cfg.nbrs, cfg.h, cfg.H, True, False, store=store,
                                             kernel=kid)
    args = cfg.rate_inputs(rho, rho_long)
    names = ("x", "v", "m", "rho", "rho_long", "p_short", "tau_short", "p_long",
             "tau_long_root", "heat_flux", "sound_speed", "box", "periodic", "offsets", "nbrs",
             "h", "H", "av_alpha", "av_beta")
    stored = compiled.rates(*(args[k] for k in names), store=store, kernel=kid)
    gathered = compiled.rates(*(args[k] for k in names), kernel=kid)
    for a, b in zip(stored, gathered, strict=True):
        assert_agree(a, b)


@pytest.mark.parametrize("name", WENDLAND)
@pytest.mark.parametrize(("dim", "side"), [(2, 12), (3, 7)])
def test_perfect_lattice_is_uniform_and_force_free(backend, name, dim, side):
    h, H, mass = 1.6, 3.2, 0.4
    kid = kernels.kernel_id(name)
    x = lattice.sites([side] * dim, 1.0)
    n = x.shape[0]
    box = np.full(dim, float(side))
    periodic = np.ones(dim, dtype=bool)
    m = np.full(n, mass)
    offsets, nbrs = backend.neighbours(x, box, periodic, H + 0.1, "cells")
    rho, rho_long, grad_long, lap_long = backend.densities(
        x, m, box, periodic, offsets, nbrs, h, H, True, True, kernel=kid)
    for field in (rho, rho_long, lap_long):
        assert np.ptp(field) <= 1e-13 * np.abs(field).max()
    rng = np.random.default_rng(3)
    a = rng.normal(size=(dim, dim))
    tau_s = np.broadcast_to(0.5 * (a + a.T), (n, dim, dim)).copy()
    w_l = np.broadcast_to(rng.normal(size=dim), (n, dim)).copy()
    heat = np.broadcast_to(rng.normal(size=dim), (n, dim)).copy()
    acc, dudt = backend.rates(
        x, np.zeros((n, dim)), m, rho, rho_long, np.full(n, 1.3), tau_s, np.full(n, -2.1), w_l,
        heat, np.ones(n), box, periodic, offsets, nbrs, h, H, 0.5, 1.0, kernel=kid)
    d = x - x[0]
    d -= box * np.rint(d / box)
    r = np.sqrt(np.einsum("ia,ia->i", d, d))
    scale = mass * (np.abs(kernels.dwdr(r, h, dim, kid)).sum() * 10 / rho[0] ** 2
                    + np.abs(kernels.dwdr(r, H, dim, kid)).sum() * 10 / rho_long[0] ** 2)
    assert np.abs(acc).max() <= 1e-10 * scale
    assert np.abs(dudt).max() <= 1e-10 * scale
    assert np.abs(grad_long).max() <= 1e-12 * mass * np.abs(kernels.dwdr(r, H, dim, kid)).sum()


@pytest.mark.parametrize("name", WENDLAND)
def test_pair_sums_conserve_momentum_and_energy(backend, make_config, name):
    cfg = make_config(3, 1, seed=11).listed(backend)
    kid = kernels.kernel_id(name)
    rho, rho_long = backend.densities(cfg.x, cfg.m, cfg.box, cfg.periodic, cfg.offsets,
                                      cfg.nbrs, cfg.h, cfg.H, True, False, kernel=kid)[:2]
    args = cfg.rate_inputs(rho, rho_long)
    names = ("x", "v", "m", "rho", "rho_long", "p_short", "tau_short", "p_long",
             "tau_long_root", "heat_flux", "sound_speed", "box", "periodic", "offsets", "nbrs",
             "h", "H", "av_alpha", "av_beta")
    acc, dudt = backend.rates(*(args[k] for k in names), kernel=kid)
    momentum = cfg.m[:, None] * acc
    assert np.abs(momentum.sum(axis=0)).max() <= 1e-13 * np.abs(momentum).sum()
    kinetic = cfg.m * np.einsum("ia,ia->i", cfg.v, acc)
    thermal = cfg.m * dudt
    assert abs(kinetic.sum() + thermal.sum()) <= 1e-13 * (np.abs(kinetic).sum()
                                                          + np.abs(thermal).sum())


def test_bad_kernel_id_is_rejected(backend, make_config):
    cfg = make_config(2, 0).listed(backend)
    with pytest.raises(ValueError, match="kernel"):
        backend.densities(cfg.x, cfg.m, cfg.box, cfg.periodic, cfg.offsets, cfg.nbrs,
                          cfg.h, cfg.H, True, False, kernel=7)


# ---------------------------------------------------------------- scene and model


SCENE = """
[domain]
dimension = 2
box = 12.0
[particles]
count = 144
mass = 0.5
[numerics]
h = 1.5
H = 3.0
backend = "numpy"
{extra}
[[stage]]
steps = 1
thermostat = "rescale"
temperature = 0.7
"""


def test_scene_key_reaches_the_model():
    from vdwsph.runner import model_from_scene

    scene = parse_scene(SCENE.format(extra='kernel = "wendland_c4"'))
    assert scene.numerics.kernel == "wendland_c4"
    model = model_from_scene(scene)
    assert (model.kernel, model.kernel_id) == ("wendland_c4", 2)
    assert 'kernel = "wendland_c4"' in scene.to_toml()
    assert parse_scene(SCENE.format(extra="")).numerics.kernel == "lucy"


def test_unknown_kernel_in_scene_is_a_clear_error():
    with pytest.raises(SceneError, match=r"numerics\.kernel: unknown value 'cubic'"):
        parse_scene(SCENE.format(extra='kernel = "cubic"'))


def test_model_rejects_unknown_kernel():
    from vdwsph.fluid import water

    with pytest.raises(ValueError, match="unknown kernel"):
        Model(water(), 1.5, 3.0, backend="numpy", kernel="gauss")


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL)
def test_second_moment_matches_adaptive_quadrature(name, dim):
    from vdwsph import interface_theory

    h = 1.3
    want = interface_theory.kernel_second_moment(h, dim, name)
    assert kernels.second_moment(h, dim, name) == pytest.approx(want, rel=1e-12)
    ratio = kernels.width_ratio(name, dim)
    assert ratio == pytest.approx(np.sqrt(want / interface_theory.kernel_second_moment(h, dim)),
                                  rel=1e-12)
    assert (ratio == 1.0) == (name == "lucy")


def test_stability_limits_scale_with_the_kernel_width():
    """Same state and fields: each limit of a Wendland model is Lucy's with h -> ratio h."""
    from vdwsph.initial import initial_state
    from vdwsph.runner import model_from_scene

    scene = parse_scene(SCENE.format(extra=""))
    lucy = model_from_scene(scene)
    state = initial_state(scene, density=lucy.long_density)
    fields = lucy.evaluate(state)
    base = lucy.stable_time_step(state, fields)
    for name in WENDLAND:
        model = model_from_scene(parse_scene(SCENE.format(extra=f'kernel = "{name}"')))
        limits = model.stable_time_step(state, fields)
        ratio = kernels.width_ratio(name, 2)
        assert limits["cfl"] == pytest.approx(ratio * base["cfl"], rel=1e-14)
        assert limits["viscous"] == pytest.approx(ratio**2 * base["viscous"], rel=1e-14)
