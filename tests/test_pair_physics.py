"""Physics of the pair passes, for every backend (the contract, test_backend_contract.py,
checks each pass against the dense reference; here, what the formulas must obey).

- A perfect periodic lattice has uniform density and feels no force.
- The pair sums conserve momentum and total energy for arbitrary inputs,
  and angular momentum when the forces are central.
- grad rho_L and lap rho_L are the exact derivatives of the summation
  density field (finite differences).
- The SPH density gradient of rho0 (1 + eps sin kx) on a lattice converges
  to the analytic gradient as O(H^2) at fixed spacing/H; its velocity and
  temperature gradients equal the kernel-smoothed analytic ones.
- The Laplacian of the summation density converges to the kernel-smoothed
  analytic Laplacian only as the spacing/H falls: at fixed spacing/H its
  lattice error scales as 1/H^2 and dominates the O(H^2) smoothing error.
- close_pairs finds exactly the approaching pairs closer than the distance.
- Listed pairs beyond the kernel support contribute nothing.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from vdwsph import kernels
from vdwsph import lattice as lattice_states

# ---------------------------------------------------------------- helpers


def lattice(counts, spacing):
    """Simple cubic (square in 2D) lattice points (k + 1/2) * spacing, k < counts per axis."""
    return lattice_states.sites(counts, spacing)


def smoothing_factor(k, H, dim):
    """Fourier transform w(k) of Lucy's kernel: smoothing multiplies a mode exp(ikx) by it."""
    return kernels.fourier_transform(k, H, dim)


def sine_density(backend, dim, ratio, modes_per_h, eps=0.2, rho0=1.0):
    """rho0 (1 + eps sin x) sampled by a lattice of spacing H/ratio, period 2 pi along x.

    H = 2 pi / modes_per_h, so kH = 2 pi / modes_per_h with k = 1.  The other
    axes are periodic and just longer than 2H.  Returns the positions, the
    density-pass outputs (kernel H for both scales) and H.
    """
    nx = ratio * modes_per_h
    spacing = 2.0 * np.pi / nx
    H = ratio * spacing
    other = int(np.ceil(2.0 * ratio)) + 1
    counts = [nx] + [other] * (dim - 1)
    x = lattice(counts, spacing)
    box = np.array(counts) * spacing
    periodic = np.ones(dim, dtype=bool)
    m = rho0 * (1.0 + eps * np.sin(x[:, 0])) * spacing**dim
    offsets, nbrs = backend.neighbours(x, box, periodic, H, "cells")
    out = backend.densities(x, m, box, periodic, offsets, nbrs, H, H, True, True)
    return x, out, H


def torque(x, force):
    """Total torque of per-particle forces about the origin (one component in 2D)."""
    if x.shape[1] == 2:
        return np.atleast_1d((x[:, 0] * force[:, 1] - x[:, 1] * force[:, 0]).sum())
    return np.cross(x, force).sum(axis=0)


# ---------------------------------------------------------------- lattice


@pytest.mark.parametrize(("dim", "side"), [(2, 12), (3, 7)])
def test_perfect_lattice_is_uniform_and_force_free(backend, dim, side):
    h, H, spacing, mass = 1.6, 3.2, 1.0, 0.4  # 2.56 and 10.24: no lattice distance at h, H
    x = lattice([side] * dim, spacing)
    n = x.shape[0]
    box = np.full(dim, side * spacing)
    periodic = np.ones(dim, dtype=bool)
    m = np.full(n, mass)
    offsets, nbrs = backend.neighbours(x, box, periodic, H + 0.1, "cells")
    rho, rho_long, grad_long, lap_long = backend.densities(
        x, m, box, periodic, offsets, nbrs, h, H, True, True
    )
    for field in (rho, rho_long, lap_long):
        assert np.ptp(field) <= 1e-13 * np.abs(field).max()

    rng = np.random.default_rng(3)
    a = rng.normal(size=(dim, dim))
    tau_s = np.broadcast_to(0.5 * (a + a.T), (n, dim, dim)).copy()
    w_l = np.broadcast_to(rng.normal(size=dim), (n, dim)).copy()  # tau_long = w w^T
    heat = np.broadcast_to(rng.normal(size=dim), (n, dim)).copy()
    p_short, p_long = np.full(n, 1.3), np.full(n, -2.1)
    v = np.zeros((n, dim))
    acc, dudt = backend.rates(
        x, v, m, rho, rho_long, p_short, tau_s, p_long, w_l, heat, np.ones(n),
        box, periodic, offsets, nbrs, h, H, 0.5, 1.0,
    )
    # The sum of the magnitudes of the pair terms on one particle.
    d = x - x[0]
    d -= box * np.rint(d / box)
    r = np.sqrt(np.einsum("ia,ia->i", d, d))
    size = 2.0 * mass * np.array([
        (p_short[0] + np.linalg.norm(tau_s[0]) + np.linalg.norm(heat[0])) / rho[0] ** 2,
        (abs(p_long[0]) + w_l[0] @ w_l[0]) / rho_long[0] ** 2,
    ])
    scale = (size[0] * np.abs(kernels.lucy_dwdr(r, h, dim)).sum()
             + size[1] * np.abs(kernels.lucy_dwdr(r, H, dim)).sum())
    assert np.abs(acc).max() <= 1e-10 * scale
    assert np.abs(dudt).max() <= 1e-10 * scale
    grad_scale = mass * np.abs(kernels.lucy_dwdr(r, H, dim)).sum()
    assert np.abs(grad_long).max() <= 1e-12 * grad_scale


# ---------------------------------------------------------------- two particles


def _pair_rates(backend, v1, p_short=(0.0, 0.0), p_long=None, heat=None, av=(0.0, 0.0)):
    """rates() for particles 0 at (4, 5) and 1 at (4.5, 5) in a walled 10 x 10 box."""
    x = np.array([[4.0, 5.0], [4.5, 5.0]])
    v = np.array([[0.3, 0.0], v1])
    box, periodic = np.array([10.0, 10.0]), np.array([False, False])
    offsets, nbrs = np.array([0, 1, 1], dtype=np.int64), np.array([1], dtype=np.int32)
    rho = np.array([1.0, 1.2])
    return backend.rates(
        x, v, np.array([0.6, 0.9]), rho, 0.8 * rho, np.array(p_short), None,
        None if p_long is None else np.array(p_long), None,
        None if heat is None else np.array(heat), np.array([1.5, 2.5]),
        box, periodic, offsets, nbrs, 1.1, 2.2, *av,
    )


def test_two_particles_follow_the_closed_form(backend):
    """Signs and sizes of every pair term for one pair, from the formulas of docs/engine.md.

    Pressure repels and compression heats; cohesion attracts; heat flows
    along -J; Monaghan viscosity brakes approaching pairs and ignores
    receding ones.  Particle 0 is on the -x side of particle 1.
    """
    m0, m1, r = 0.6, 0.9, 0.5
    dx = np.array([-0.5, 0.0])
    g = kernels.lucy_dwdr(r, 1.1, 2) / r * dx
    g_long = kernels.lucy_dwdr(r, 2.2, 2) / r * dx
    v_ij = np.array([0.5, 0.0])  # approaching: v_ij . dx < 0

    a_short = 2.0 / 1.0**2 + 3.0 / 1.2**2
    acc, dudt = _pair_rates(backend, (-0.2, 0.0), p_short=(2.0, 3.0))
    np.testing.assert_allclose(acc, [-m1 * a_short * g, m0 * a_short * g], rtol=1e-13)
    np.testing.assert_allclose(dudt, 0.5 * a_short * (v_ij @ g) * np.array([m1, m0]), rtol=1e-13)
    assert acc[0, 0] < 0 < acc[1, 0] and np.all(dudt > 0)

    a_long = -4.0 / 0.8**2 - 5.0 / 0.96**2
    acc, _ = _pair_rates(backend, (-0.2, 0.0), p_long=(-4.0, -5.0))
    np.testing.assert_allclose(acc, [-m1 * a_long * g_long, m0 * a_long * g_long], rtol=1e-13)
    assert acc[0, 0] > 0 > acc[1, 0]

    heat = np.array([[0.7, 0.1], [1.1, -0.3]])  # flowing from 0 towards 1
    acc, dudt = _pair_rates(backend, (0.3, 0.0), heat=heat)
    s = (heat[0] / 1.0**2 + heat[1] / 1.2**2) @ g
    np.testing.assert_array_equal(acc, 0.0)
    np.testing.assert_allclose(dudt, [-m1 * s, m0 * s], rtol=1e-13)
    assert dudt[0] < 0 < dudt[1]

    alpha, beta, h = 0.7, 1.3, 1.1
    mu = h * (v_ij @ dx) / (r**2 + 0.01 * h**2)
    visc = (-alpha * 2.0 * mu + beta * mu**2) / 1.1
    acc, dudt = _pair_rates(backend, (-0.2, 0.0), av=(alpha, beta))
    np.testing.assert_allclose(acc, [-m1 * visc * g, m0 * visc * g], rtol=1e-13)
    np.testing.assert_allclose(dudt, 0.5 * visc * (v_ij @ g) * np.array([m1, m0]), rtol=1e-13)
    assert acc[0, 0] < 0 < acc[1, 0]
    acc, dudt = _pair_rates(backend, (0.8, 0.0), av=(alpha, beta))  # receding
    np.testing.assert_array_equal(acc, 0.0)
    np.testing.assert_array_equal(dudt, 0.0)


# ---------------------------------------------------------------- conservation

TERMS = {
    "pressures": dict(tau_short=None, tau_long_root=None, heat_flux=None, av_alpha=0.0,
                      av_beta=0.0),
    "tensors": dict(heat_flux=None, av_alpha=0.0, av_beta=0.0),
    "heat": dict(p_long=None, tau_long_root=None, av_alpha=0.0, av_beta=0.0),
    "viscosity": dict(tau_short=None, p_long=None, tau_long_root=None, heat_flux=None),
    "all": {},
}


# Each set of terms on one geometry (the contract tests every geometry against
# the dense reference; the conservation laws are properties of the formulas).
TERM_GEOMETRY = {"pressures": (2, 1), "tensors": (3, 0), "heat": (3, 1), "viscosity": (2, 1),
                 "all": (3, 1)}


@pytest.mark.parametrize("terms", TERMS)
def test_pair_sums_conserve_momentum_and_energy(backend, make_config, terms):
    dim, walls = TERM_GEOMETRY[terms]
    cfg = make_config(dim, walls, seed=11).listed(backend)
    rho, rho_long = cfg.densities(backend, True, False)[:2]
    acc, dudt = cfg.rates(backend, rho, rho_long, **TERMS[terms])
    momentum_rate = cfg.m[:, None] * acc
    assert np.abs(momentum_rate.sum(axis=0)).max() <= 1e-13 * np.abs(momentum_rate).sum()
    kinetic_rate = cfg.m * np.einsum("ia,ia->i", cfg.v, acc)
    thermal_rate = cfg.m * dudt
    size = np.abs(kinetic_rate).sum() + np.abs(thermal_rate).sum()
    assert abs(kinetic_rate.sum() + thermal_rate.sum()) <= 1e-13 * size
    assert np.abs(thermal_rate).sum() > 1e-3 * size  # both parts take part


@pytest.mark.parametrize("dim", [2, 3])
def test_central_pair_forces_conserve_angular_momentum(backend, make_config, dim):
    """Scalar pressures and Monaghan viscosity act along dx: no torque in a walled box."""
    cfg = make_config(dim, walls=dim, seed=5).listed(backend)
    rho, rho_long = cfg.densities(backend, True, False)[:2]
    acc, _ = cfg.rates(backend, rho, rho_long, tau_short=None, tau_long_root=None)
    force = cfg.m[:, None] * acc
    size = np.linalg.norm(cfg.x, axis=1) @ np.linalg.norm(force, axis=1)
    assert np.abs(torque(cfg.x, force)).max() <= 1e-13 * size


# ---------------------------------------------------------------- derivatives


@pytest.mark.parametrize(("dim", "walls"), [(2, 0), (3, 1)])
def test_long_density_derivatives_are_exact(backend, make_config, dim, walls):
    """grad rho_L and lap rho_L are the derivatives of rho_L(x_i) with respect to x_i.

    Moving x_i moves its own kernel too, so the finite-difference Laplacian
    misses the self term m_i lapW(0, H).  Central differences with step
    1e-4 H are accurate to ~1e-7 relative (errors fall as step^2).
    """
    cfg = make_config(dim, walls, seed=2).listed(backend)
    _, rho_long, grad_long, lap_long = cfg.densities(backend, True, True)
    step = 1e-4 * cfg.H
    for i in (3, 77, 250):
        fd_grad = np.empty(dim)
        fd_lap = 0.0
        for a in range(dim):
            shifted = []
            for sign in (1.0, -1.0):
                x = cfg.x.copy()
                x[i, a] += sign * step
                moved = backend.densities(x, cfg.m, cfg.box, cfg.periodic, cfg.offsets,
                                          cfg.nbrs, cfg.h, cfg.H, True, False)[1]
                shifted.append(moved[i])
            fd_grad[a] = (shifted[0] - shifted[1]) / (2.0 * step)
            fd_lap += (shifted[0] - 2.0 * rho_long[i] + shifted[1]) / step**2
        fd_lap += cfg.m[i] * kernels.lucy_laplacian(0.0, cfg.H, dim)
        assert np.abs(grad_long[i] - fd_grad).max() <= 1e-6 * rho_long[i] / cfg.H
        self_term = cfg.m[i] * abs(kernels.lucy_laplacian(0.0, cfg.H, dim))
        assert abs(lap_long[i] - fd_lap) <= 1e-6 * self_term


def test_density_gradient_converges_as_h_squared(backend):
    """At spacing/H = 1/6 the error of d rho/dx falls about 4x per halving of H.

    Measured (kH = 1.05, 0.52, 0.26): errors 4.7e-2, 1.2e-2, 2.7e-3 of the
    amplitude, order 2.0-2.1; the smoothing error 1 - w(kH) accounts for all
    of it but a lattice error of 3.7e-4, constant at fixed spacing/H.
    """
    errors = []
    for modes in (6, 12, 24):
        x, (_, _, grad, _), H = sine_density(backend, 2, 6, modes)
        exact = 0.2 * np.cos(x[:, 0])
        smoothed = smoothing_factor(1.0, H, 2) * exact
        errors.append(np.abs(grad[:, 0] - exact).max() / 0.2)
        assert np.abs(grad[:, 0] - smoothed).max() <= 1e-3 * 0.2
        assert np.abs(grad[:, 1]).max() <= 1e-12 * 0.2
    assert all(fine <= coarse / 3.0 for coarse, fine in itertools.pairwise(errors))


def test_laplacian_converges_as_the_spacing_falls(backend):
    """At kH = 1.05 the lattice error of lap rho_L falls >= 4x per halving of spacing/H.

    Measured (spacing/H = 1/4, 1/8, 1/16): 3.2, 0.53, 0.048 of the analytic
    amplitude rho0 eps k^2, against a smoothing error 1 - w(kH) = 0.048.
    """
    errors = []
    for ratio in (4, 8, 16):
        x, (_, _, _, lap), H = sine_density(backend, 2, ratio, 6)
        smoothed = -0.2 * smoothing_factor(1.0, H, 2) * np.sin(x[:, 0])
        errors.append(np.abs(lap - smoothed).max() / 0.2)
    assert all(fine <= coarse / 4.0 for coarse, fine in itertools.pairwise(errors))
    assert errors[-1] <= 0.1


def test_velocity_and_temperature_gradients_of_smooth_fields(backend):
    """v = (A sin y, B sin x), T = T0 + C sin x + D sin y on a square lattice, spacing h/6.

    The SPH gradients equal the kernel-smoothed analytic ones w(kh) grad to
    1e-3 of the amplitude; grad_v[i, a, b] is d v_b / d x_a.
    """
    side, ratio = 36, 6
    spacing = 2.0 * np.pi / side
    h = ratio * spacing
    x = lattice([side, side], spacing)
    n = x.shape[0]
    box = np.full(2, side * spacing)
    periodic = np.ones(2, dtype=bool)
    m = np.full(n, spacing**2)
    A, B, C, D = 0.7, -1.9, 0.4, 1.1
    v = np.column_stack([A * np.sin(x[:, 1]), B * np.sin(x[:, 0])])
    T = 1.0 + C * np.sin(x[:, 0]) + D * np.sin(x[:, 1])
    offsets, nbrs = backend.neighbours(x, box, periodic, h, "cells")
    rho = backend.densities(x, m, box, periodic, offsets, nbrs, h, h, False, False)[0]
    grad_v, grad_T = backend.gradients(x, v, m, rho, T, box, periodic, offsets, nbrs,
                                       h, True, True)
    w = smoothing_factor(1.0, h, 2)
    expected_v = np.zeros((n, 2, 2))
    expected_v[:, 1, 0] = A * np.cos(x[:, 1])
    expected_v[:, 0, 1] = B * np.cos(x[:, 0])
    expected_T = np.column_stack([C * np.cos(x[:, 0]), D * np.cos(x[:, 1])])
    assert np.abs(grad_v - w * expected_v).max() <= 1e-3 * max(abs(A), abs(B))
    assert np.abs(grad_T - w * expected_T).max() <= 1e-3 * max(abs(C), abs(D))


# ---------------------------------------------------------------- close pairs and skin


def test_close_pairs_by_hand(backend):
    box = np.array([10.0, 10.0])
    periodic = np.array([True, False])
    particles = [  # position, velocity
        ((1.0, 5.0), (1.0, 0.0)),    # 0 \ approaching head-on, r = 0.5
        ((1.5, 5.0), (-1.0, 0.0)),   # 1 /
        ((5.0, 5.0), (0.0, 0.0)),    # 2 \ close but at rest: v_ij.dx = 0
        ((5.4, 5.0), (0.0, 0.0)),    # 3 /
        ((5.0, 2.0), (0.0, 1.0)),    # 4 \ approaching along y, r = 0.5
        ((5.0, 2.5), (0.0, -1.0)),   # 5 /
        ((8.0, 8.0), (-1.0, 0.0)),   # 6 \ receding, r = 0.5
        ((8.5, 8.0), (1.0, 0.0)),    # 7 /
        ((2.0, 8.0), (1.0, 0.0)),    # 8 \ approaching, but r = 0.7
        ((2.7, 8.0), (-1.0, 0.0)),   # 9 /
        ((0.1, 1.0), (-1.0, 0.0)),   # 10 \ approaching through the periodic x boundary,
        ((9.8, 1.0), (1.0, 0.0)),    # 11 / r = 0.3
        ((7.0, 0.1), (0.0, -1.0)),   # 12 \ would approach through y, but y has walls
        ((7.0, 9.8), (0.0, 1.0)),    # 13 /
        ((1.0, 5.5), (0.0, -1.0)),   # 14: approaches 0 (r = 0.5); 0.71 from 1
    ]
    x = np.array([p for p, _ in particles])
    v = np.array([u for _, u in particles])
    offsets, nbrs = backend.neighbours(x, box, periodic, 1.0, "all_pairs")
    i, j = backend.close_pairs(x, v, box, periodic, offsets, nbrs, 0.6)
    assert i.dtype == np.int32 and j.dtype == np.int32
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == [(0, 1), (0, 14), (4, 5), (10, 11)]


@pytest.mark.parametrize(("dim", "walls"), [(2, 1), (3, 0)])
def test_listed_pairs_beyond_the_support_contribute_nothing(backend, make_config,
                                                            assert_agree, dim, walls):
    cfg = make_config(dim, walls, seed=4, density=0.4)
    tight = cfg.listed(backend, cutoff=cfg.H * (1.0 + 1e-9))
    loose = cfg.listed(backend, cutoff=cfg.H + 0.9)
    assert loose.nbrs.size > 1.5 * tight.nbrs.size
    results = []
    for c in (tight, loose):
        dens = c.densities(backend)
        results.append((*dens, *c.gradients(backend, dens[0]),
                        *c.rates(backend, dens[0], dens[1])))
    for a, b in zip(*results, strict=True):
        assert_agree(a, b, rtol=1e-13)
