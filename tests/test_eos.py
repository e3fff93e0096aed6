"""The per-particle EOS update: Cython against its NumPy reference, and against thermo."""

from __future__ import annotations

import numpy as np
import pytest

from vdwsph import eos, thermo
from vdwsph.fluid import water


def random_inputs(n: int, seed: int):
    fluid = water()
    rng = np.random.default_rng(seed)
    rho = rng.uniform(0.01, 0.99 / fluid.b, n)
    rho_long = rho * rng.uniform(0.8, 1.2, n)
    t = rng.uniform(0.2, 2.0, n)
    u = fluid.c_v * t - fluid.a * rho_long
    return fluid, rho, rho_long, u, t


def test_cython_update_equals_numpy_reference() -> None:
    fluid, rho, rho_long, u, _ = random_inputs(5000, 1)
    args = (rho, rho_long, u, fluid.a, fluid.b, fluid.k_b, fluid.c_v)
    fast, ref = eos.update(*args), eos.update_numpy(*args)
    assert fast.bad == ref.bad == -1
    for name in ("temperature", "p_rep", "p_coh", "sound_speed"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-14,
                                   err_msg=name)


def test_update_matches_thermodynamics() -> None:
    fluid, rho, rho_long, u, t = random_inputs(200, 2)
    out = eos.update(rho, rho, fluid.c_v * t - fluid.a * rho, fluid.a, fluid.b, fluid.k_b,
                     fluid.c_v)
    np.testing.assert_allclose(out.temperature, t, rtol=1e-12)
    # With equal short and long densities the two parts add up to the vdW pressure.
    np.testing.assert_allclose(out.p_rep + out.p_coh, thermo.pressure(fluid, rho, t),
                               rtol=1e-10, atol=1e-9 * np.abs(out.p_coh).max())


def test_signal_speed_bounds_the_adiabatic_sound_speed() -> None:
    fluid, rho, _, _, t = random_inputs(500, 3)
    out = eos.update(rho, rho, fluid.c_v * t - fluid.a * rho, fluid.a, fluid.b, fluid.k_b,
                     fluid.c_v)
    # Adiabatic c^2 = (dp/drho)_T + T (dp/dT)^2 / (rho^2 c_v), by finite differences.
    d = 1e-6
    p = thermo.pressure
    dp_drho = (p(fluid, rho * (1 + d), t) - p(fluid, rho * (1 - d), t)) / (2 * d * rho)
    dp_dt = (p(fluid, rho, t * (1 + d)) - p(fluid, rho, t * (1 - d))) / (2 * d * t)
    c2 = dp_drho + t * dp_dt**2 / (rho**2 * fluid.c_v)
    assert np.all(out.sound_speed > 0)
    assert np.all(out.sound_speed**2 >= c2 * (1 - 1e-6))
    # ... and equals it when the cohesion is switched off.
    ideal = eos.update(rho, rho, fluid.c_v * t, 0.0, fluid.b, fluid.k_b, fluid.c_v)
    c2_rep = c2 + 2 * fluid.a * rho
    np.testing.assert_allclose(ideal.sound_speed**2, c2_rep, rtol=1e-5)


@pytest.mark.parametrize("update", [eos.update, eos.update_numpy])
def test_bad_particles_are_reported_not_returned_as_numbers(update) -> None:
    fluid, rho, rho_long, u, _ = random_inputs(10, 4)
    rho[3] = 1.0 / fluid.b  # rho b = 1: the repulsion diverges
    u[7] = -fluid.a * rho_long[7] - 1.0  # negative temperature
    out = update(rho, rho_long, u, fluid.a, fluid.b, fluid.k_b, fluid.c_v)
    assert out.bad == 3
    assert np.isnan(out.p_rep[3]) and np.isnan(out.p_rep[7])
    assert np.isfinite(np.delete(out.p_rep, [3, 7])).all()


@pytest.mark.parametrize("threads", [2, 3])
def test_threaded_update_gives_the_same_bits_and_the_first_bad_particle(threads) -> None:
    # 5000 particles split into blocks: bad ones in the last block only, then
    # also in the first, must give the lowest index whatever the split.
    fluid, rho, rho_long, u, _ = random_inputs(5000, 5)
    args = (fluid.a, fluid.b, fluid.k_b, fluid.c_v)
    one = eos.update(rho, rho_long, u, *args)
    many = eos.update(rho, rho_long, u, *args, threads=threads)
    assert one.bad == many.bad == -1
    for name in ("temperature", "p_rep", "p_coh", "sound_speed"):
        np.testing.assert_array_equal(getattr(many, name), getattr(one, name), err_msg=name)
    u[4990] = u[4000] = -fluid.a * rho_long[4000] - 1.0
    assert eos.update(rho, rho_long, u, *args, threads=threads).bad == 4000
    rho[10] = 1.0 / fluid.b
    assert eos.update(rho, rho_long, u, *args, threads=threads).bad == 10
    assert eos.update_numpy(rho, rho_long, u, *args).bad == 10


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize(("eta", "eta_v", "M", "long_range"), [
    (0.0, 0.0, 0.0, False), (100.0, 0.0, 0.0, True), (0.0, 10.0, 0.0, True),
    (100.0, 10.0, 833.0, True), (0.0, 0.0, 833.0, True), (100.0, 10.0, 0.0, False),
])
def test_cython_pressure_parts_equal_numpy_reference(dim, eta, eta_v, M, long_range) -> None:
    rng = np.random.default_rng(dim)
    n = 200
    p_rep, p_coh = rng.uniform(1e3, 1e5, n), -rng.uniform(1e3, 1e5, n)
    rho_long = rng.uniform(0.1, 1.5, n)
    grad_v = rng.normal(0.0, 50.0, (n, dim, dim))
    grad_long, lap_long = rng.normal(0.0, 0.5, (n, dim)), rng.normal(0.0, 2.0, n)
    args = (p_rep, p_coh, rho_long, grad_v, grad_long, lap_long, eta, eta_v, M, long_range)
    got, want = eos.pressure_parts(*args), eos.pressure_parts_numpy(*args)
    for name, a, b in zip(("p_short", "tau_short", "p_long", "tau_long_root"), got, want,
                          strict=True):
        if b is None:
            assert a is None, name
            continue
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14 * np.abs(b).max(), err_msg=name)
    # Terms that are off hand the EOS pressures through: the same arrays.
    assert (got[0] is p_rep) == (eta_v == 0)
    assert (got[2] is p_coh) == (long_range and M == 0)
    if eta != 0:
        tau = got[1]
        np.testing.assert_allclose(tau, tau.transpose(0, 2, 1), rtol=0, atol=0)
        assert np.abs(np.trace(tau, axis1=1, axis2=2)).max() <= 1e-12 * np.abs(tau).max()
