"""The Cython backend against a direct evaluation of docs/engine.md.

The reference here sums every pair of a small random system with dense
(N, N) arrays: rho_i = m_i W(0) + sum_{j != i} m_j W(r_ij) and so on, each
particle's sum taken whole rather than scattered from a half list.  The
backend's half-list passes must agree with it to 1e-12 relative to the
largest entry, in 2D and 3D, periodic and with a wall axis, for every
combination of optional terms.  Neighbour lists must equal the brute-force
pair set exactly, for both search methods and any thread count.
"""

from __future__ import annotations

import itertools
import weakref
from dataclasses import dataclass

import numpy as np
import pytest

from vdwsph import kernels
from vdwsph.backends import cython_backend as cy

GEOMETRIES = [(2, 0), (2, 1), (3, 0), (3, 1)]  # (dimension, number of wall axes)
GEOMETRY_IDS = ["2d-periodic", "2d-wall", "3d-periodic", "3d-wall"]
H_SHORT, H_LONG, SKIN = 1.1, 2.2, 0.25


@dataclass
class System:
    """Random particles with arbitrary values of every per-particle pass input."""

    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    box: np.ndarray
    periodic: np.ndarray
    T: np.ndarray
    p: np.ndarray
    p_long: np.ndarray
    tau: np.ndarray
    tau_long_root: np.ndarray
    J: np.ndarray
    c: np.ndarray

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]


def make_system(dim: int, walls: int, n: int = 90, seed: int = 0, density: float = 0.8) -> System:
    """Uniform random positions, a fifth of them pushed against the faces of each axis."""
    rng = np.random.default_rng([dim, walls, n, seed])
    m = rng.uniform(0.3, 0.9, n)
    aspect = np.array([1.0, 0.9, 1.1])[:dim]
    box = (m.sum() / density / aspect.prod()) ** (1.0 / dim) * aspect
    box = np.maximum(box, 2.0 * (H_LONG + SKIN))
    periodic = np.arange(dim) < dim - walls
    x = rng.uniform(0.0, 1.0, (n, dim)) * box
    for a in range(dim):
        face = rng.choice(n, n // 5, replace=False)
        gap = rng.uniform(0.0, 0.3, face.size)
        x[face, a] = np.where(rng.random(face.size) < 0.5, gap, box[a] - gap - 1e-9)
    return System(
        x=x, v=rng.normal(0.0, 1.0, (n, dim)), m=m, box=box, periodic=periodic,
        T=rng.uniform(0.4, 1.6, n), p=rng.uniform(0.5, 5.0, n), p_long=-rng.uniform(1.0, 9.0, n),
        tau=rng.normal(0.0, 1.0, (n, dim, dim)), tau_long_root=rng.normal(0.0, 1.7, (n, dim)),
        J=rng.normal(0.0, 2.0, (n, dim)),
        c=rng.uniform(1.0, 3.0, n),
    )


def agree(a: np.ndarray | None, b: np.ndarray | None, rtol: float = 1e-12) -> None:
    """a equals the reference b to rtol relative to b's largest entry (None only with None)."""
    if a is None or b is None:
        assert a is None and b is None
        return
    assert a.shape == b.shape
    scale = np.max(np.abs(b), initial=0.0)
    np.testing.assert_array_less(np.max(np.abs(a - b), initial=0.0), rtol * scale + 1e-300)


# ---------------------------------------------------------------- the direct reference


def separations(s: System) -> tuple[np.ndarray, np.ndarray]:
    """dx[i, j] = x_i - x_j (minimum image) and r[i, j], with r[i, i] set to infinity."""
    return separations_of(s.x, s.box, s.periodic)


def separations_of(x, box, periodic) -> tuple[np.ndarray, np.ndarray]:
    dx = x[:, None, :] - x[None, :, :]
    for a in np.flatnonzero(periodic):
        dx[..., a] -= box[a] * np.rint(dx[..., a] / box[a])
    r = np.sqrt(np.einsum("ija,ija->ij", dx, dx))
    np.fill_diagonal(r, np.inf)
    return dx, r


def grad_kernel(dx: np.ndarray, r: np.ndarray, h: float, dim: int) -> np.ndarray:
    """grad_i W(r_ij, h) = (dW/dr / r) dx_ij, zero beyond the support."""
    inside = r < h
    factor = np.zeros_like(r)
    factor[inside] = kernels.lucy_dwdr(r[inside], h, dim) / r[inside]
    return factor[..., None] * dx


def reference_densities(s: System, long_range: bool, square_gradient: bool):
    dx, r = separations(s)
    others = np.isfinite(r)
    r0 = np.where(others, r, 0.0)  # the diagonal is masked out below
    rho = s.m * kernels.lucy(0.0, H_SHORT, s.dim)
    rho = rho + np.where(others, kernels.lucy(r0, H_SHORT, s.dim), 0.0) @ s.m
    rho_long = grad = lap = None
    if long_range:
        w = np.where(others, kernels.lucy(r0, H_LONG, s.dim), 0.0)
        rho_long = s.m * kernels.lucy(0.0, H_LONG, s.dim) + w @ s.m
    if square_gradient:
        grad = np.einsum("ija,j->ia", grad_kernel(dx, r, H_LONG, s.dim), s.m)
        lw = np.where(others, kernels.lucy_laplacian(r0, H_LONG, s.dim), 0.0)
        lap = s.m * kernels.lucy_laplacian(0.0, H_LONG, s.dim) + lw @ s.m
    return rho, rho_long, grad, lap


def reference_gradients(s: System, rho: np.ndarray, velocity: bool, temperature: bool):
    dx, r = separations(s)
    g = grad_kernel(dx, r, H_SHORT, s.dim)
    grad_v = grad_T = None
    if velocity:
        dv = s.v[None, :, :] - s.v[:, None, :]  # v_j - v_i
        grad_v = np.einsum("j,ija,ijb->iab", s.m, g, dv) / rho[:, None, None]
    if temperature:
        dT = s.T[None, :] - s.T[:, None]
        grad_T = np.einsum("j,ij,ija->ia", s.m / rho, dT, g)
    return grad_v, grad_T


def reference_rates(s: System, rho, rho_long, tau, p_long, tau_long_root, J, c, alpha, beta):
    """acc_i = -sum_j m_j f_ij and dudt_i = sum_j m_j (v_ij.f_ij / 2 - s_ij), every j != i."""
    dx, r = separations(s)
    vij = s.v[:, None, :] - s.v[None, :, :]
    acc = np.zeros((s.n, s.dim))
    dudt = np.zeros(s.n)
    scales = [(H_SHORT, rho, s.p, tau)]
    if p_long is not None:
        w = tau_long_root
        scales.append((H_LONG, rho_long, p_long,
                       None if w is None else w[:, :, None] * w[:, None, :]))
    for k, (h, dens, p, t) in enumerate(scales):
        g = grad_kernel(dx, r, h, s.dim)
        a = p / dens**2
        coeff = a[:, None] + a[None, :]
        if k == 0 and (alpha > 0 or beta > 0):
            vdx = np.einsum("ija,ija->ij", vij, dx)
            r2 = np.einsum("ija,ija->ij", dx, dx)
            mu = np.where(vdx < 0, h * vdx / (r2 + 0.01 * h * h), 0.0)
            cbar = 0.0 if c is None else 0.5 * (c[:, None] + c[None, :])
            rhobar = 0.5 * (dens[:, None] + dens[None, :])
            coeff = coeff + (-alpha * cbar * mu + beta * mu**2) / rhobar
        f = coeff[..., None] * g
        if t is not None:
            b = t / dens[:, None, None] ** 2
            f += np.einsum("ijab,ijb->ija", b[:, None] + b[None, :], g)
        acc -= np.einsum("j,ija->ia", s.m, f)
        dudt += 0.5 * np.einsum("j,ija,ija->i", s.m, vij, f)
        if k == 0 and J is not None:
            q = J / dens[:, None] ** 2
            dudt -= np.einsum("j,ija,ija->i", s.m, q[:, None, :] + q[None, :, :], g)
    return acc, dudt


def reference_pairs(x, box, periodic, cutoff: float) -> np.ndarray:
    """All (i, j), i < j, with r_ij < cutoff, sorted by i then j."""
    _, r = separations_of(x, box, periodic)
    i, j = np.nonzero(np.triu(r < cutoff, k=1))
    return np.column_stack([i, j])


def as_pairs(offsets: np.ndarray, nbrs: np.ndarray) -> np.ndarray:
    return np.column_stack([np.repeat(np.arange(offsets.size - 1), np.diff(offsets)), nbrs])


# ---------------------------------------------------------------- helpers for the backend


def listed(s: System, method: str = "cells"):
    return cy.neighbours(s.x, s.box, s.periodic, H_LONG + SKIN, method)


def backend_densities(s: System, lst, long_range=True, square_gradient=True):
    return cy.densities(s.x, s.m, s.box, s.periodic, *lst, H_SHORT, H_LONG, long_range,
                        square_gradient)


def backend_rates(s: System, lst, rho, rho_long, tau, p_long, tau_long_root, J, c, alpha,
                  beta):
    return cy.rates(s.x, s.v, s.m, rho, rho_long, s.p, tau, p_long, tau_long_root, J, c, s.box,
                    s.periodic, *lst, H_SHORT, H_LONG, alpha, beta)


@pytest.fixture
def two_threads():
    before = cy.get_threads()
    cy.set_threads(2)
    yield
    cy.set_threads(before)


# ---------------------------------------------------------------- kernel and neighbours


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_matches_numpy_kernels(dim):
    h = 1.3
    r = np.linspace(0.0, 1.3 * h, 101)
    w, dwdr = cy.kernel(r, h, dim)
    agree(w, kernels.lucy(r, h, dim))
    agree(dwdr, kernels.lucy_dwdr(r, h, dim))


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_neighbour_lists_equal_the_brute_force_pairs(dim, walls, threads):
    s = make_system(dim, walls, n=300)
    expected = reference_pairs(s.x, s.box, s.periodic, H_LONG + SKIN)
    crossing = np.abs(s.x[expected[:, 0]] - s.x[expected[:, 1]]) > H_LONG + SKIN
    assert crossing[:, s.periodic].any() and not crossing[:, ~s.periodic].any()
    before = cy.get_threads()
    cy.set_threads(threads)
    try:
        lists = {method: listed(s, method) for method in ("verlet", "cells")}
    finally:
        cy.set_threads(before)
    for method, (offsets, nbrs) in lists.items():
        assert offsets.dtype == np.int64 and nbrs.dtype == np.int32
        np.testing.assert_array_equal(as_pairs(offsets, nbrs), expected, err_msg=method)


@pytest.mark.parametrize(
    "lengths",
    [(5.0, 11.0, 1.0), (5.0, 5.0, 1.0), (7.0, 11.0, 30.0), (6.9, 9.2, 13.8), (60.0, 70.0, 80.0)],
    ids=["2-4-1-cells", "2-2-1-cells", "3-4-13-cells", "multiples-of-cutoff", "dilute"],
)
def test_cell_grids_with_few_cells_per_axis(lengths):
    """Two cells on a periodic axis, one on a wall axis, L a multiple of the cutoff.

    Particles sit on cell faces and on the walls.  With fewer than three
    cells on every axis the cells method scans all pairs; in the dilute box
    the grid would have many more cells than particles and is coarsened.
    """
    cutoff = 2.3
    rng = np.random.default_rng(3)
    box = np.array(lengths)
    periodic = np.array([True, True, False])
    x = rng.uniform(0.0, 1.0, (400, 3)) * box
    x[:40, 0] = rng.integers(0, 3, 40) * cutoff
    x[40:50, 2] = 0.0
    x[50:60, 2] = box[2]
    expected = reference_pairs(x, box, periodic, cutoff)
    for method in ("verlet", "cells"):
        offsets, nbrs = cy.neighbours(x, box, periodic, cutoff, method)
        np.testing.assert_array_equal(as_pairs(offsets, nbrs), expected, err_msg=method)


def test_particles_exactly_at_the_periodic_length():
    """x = L is the same point as x = 0: its partners just below L must all be found."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        box = rng.uniform(8.0, 20.0, 3)
        periodic = np.array([True, True, True])
        x = rng.uniform(0.0, 1.0, (200, 3)) * box
        for a in range(3):
            x[:20, a] = box[a]
            x[20:40, a] = box[a] * rng.uniform(0.97, 1.0, 20)
        expected = reference_pairs(x, box, periodic, 2.0)
        for method in ("verlet", "cells"):
            offsets, nbrs = cy.neighbours(x, box, periodic, 2.0, method)
            np.testing.assert_array_equal(as_pairs(offsets, nbrs), expected, err_msg=method)


def test_a_kept_list_is_never_overwritten_and_a_released_buffer_is_reused():
    s = make_system(3, 0, n=200)
    kept = listed(s)
    kept_copy = (kept[0].copy(), kept[1].copy())
    moved = make_system(3, 0, n=200, seed=1)
    other = listed(moved)
    assert not np.shares_memory(other[1], kept[1])
    np.testing.assert_array_equal(kept[1], kept_copy[1])
    buffer = weakref.ref(other[1].base)
    del other
    again = listed(moved)
    assert buffer() is not None and np.shares_memory(again[1], buffer())


# ---------------------------------------------------------------- passes


ON_OFF = list(itertools.product([False, True], repeat=2))


@pytest.mark.parametrize(("long_range", "square_gradient"), ON_OFF)
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_densities_against_direct_sums(dim, walls, long_range, square_gradient):
    s = make_system(dim, walls)
    got = backend_densities(s, listed(s), long_range, square_gradient)
    want = reference_densities(s, long_range, square_gradient)
    for a, b in zip(got, want, strict=True):
        agree(a, b)


@pytest.mark.parametrize(("velocity", "temperature"), ON_OFF)
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_gradients_against_direct_sums(dim, walls, velocity, temperature):
    s = make_system(dim, walls)
    rho = reference_densities(s, False, False)[0]
    got = cy.gradients(s.x, s.v if velocity else None, s.m, rho, s.T if temperature else None,
                       s.box, s.periodic, *listed(s), H_SHORT, velocity, temperature)
    want = reference_gradients(s, rho, velocity, temperature)
    for a, b in zip(got, want, strict=True):
        agree(a, b)


VISCOSITY = {"no-av": (0.0, 0.0), "beta": (0.0, 1.3), "alpha+beta": (0.7, 1.3)}


def rate_terms(s: System, tau: bool, long: str, heat: bool, viscosity: str) -> dict:
    alpha, beta = VISCOSITY[viscosity]
    return dict(
        tau=s.tau if tau else None,
        p_long=None if long == "none" else s.p_long,
        tau_long_root=s.tau_long_root if long == "p+tau" else None,
        J=s.J if heat else None,
        c=s.c if alpha > 0 else None,
        alpha=alpha, beta=beta,
    )


@pytest.mark.parametrize("viscosity", VISCOSITY)
@pytest.mark.parametrize("heat", [False, True], ids=["no-heat", "heat"])
@pytest.mark.parametrize("long", ["none", "p", "p+tau"])
@pytest.mark.parametrize("tau", [False, True], ids=["no-tau", "tau"])
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_rates_against_direct_sums(dim, walls, tau, long, heat, viscosity):
    s = make_system(dim, walls, n=60)
    rho, rho_long = reference_densities(s, True, False)[:2]
    terms = rate_terms(s, tau, long, heat, viscosity)
    got = backend_rates(s, listed(s), rho, rho_long, **terms)
    want = reference_rates(s, rho, rho_long, **terms)
    for a, b in zip(got, want, strict=True):
        agree(a, b)


@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_rates_conserve_momentum_and_energy(dim, walls):
    """sum_i m_i a_i = 0 and sum_i m_i (v_i.a_i + du_i/dt) = 0, to round-off of the terms."""
    s = make_system(dim, walls, n=400)
    lst = listed(s)
    rho, rho_long = backend_densities(s, lst, True, False)[:2]
    acc, dudt = backend_rates(s, lst, rho, rho_long, **rate_terms(s, True, "p+tau", True,
                                                                 "alpha+beta"))
    momentum = s.m[:, None] * acc
    power = s.m * (np.einsum("ia,ia->i", s.v, acc) + dudt)
    assert np.all(np.abs(momentum.sum(0)) <= 1e-12 * np.abs(momentum).sum(0))
    assert abs(power.sum()) <= 1e-12 * np.abs(power).sum()


def test_close_pairs_against_direct_search_and_beyond_the_first_capacity():
    s = make_system(3, 1, n=1500, density=3.0)
    distance = 1.0
    lst = listed(s)
    dx, r = separations(s)
    approaching = np.einsum("ija,ija->ij", s.v[:, None, :] - s.v[None, :, :], dx) < 0
    want = np.column_stack(np.nonzero(np.triu((r < distance) & approaching, k=1)))
    assert len(want) > 2000  # more than the buffers first hold
    before = cy.get_threads()
    try:
        for threads in (1, 2, 3):  # each thread takes a block of rows
            cy.set_threads(threads)
            got_i, got_j = cy.close_pairs(s.x, s.v, s.box, s.periodic, *lst, distance)
            assert got_i.dtype == np.int32 and got_j.dtype == np.int32
            np.testing.assert_array_equal(np.column_stack([got_i, got_j]), want)
    finally:
        cy.set_threads(before)


# ---------------------------------------------------------------- threads


def all_passes(s: System, lst):
    dens = backend_densities(s, lst)
    grads = cy.gradients(s.x, s.v, s.m, dens[0], s.T, s.box, s.periodic, *lst, H_SHORT, True,
                         True)
    rates = backend_rates(s, lst, dens[0], dens[1],
                          **rate_terms(s, True, "p+tau", True, "alpha+beta"))
    return (*dens, *grads, *rates)


@pytest.mark.parametrize("dim", [2, 3])
def test_two_threads_repeat_bit_for_bit_and_agree_with_one(dim, two_threads):
    s = make_system(dim, 1, n=700)
    lst = listed(s)
    first, second = all_passes(s, lst), all_passes(s, lst)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    cy.set_threads(1)
    for a, b in zip(all_passes(s, lst), first, strict=True):
        agree(a, b)


def test_thread_count_is_checked():
    before = cy.get_threads()
    try:
        cy.set_threads(3)
        assert cy.get_threads() == 3
        with pytest.raises(ValueError, match="at least 1"):
            cy.set_threads(0)
        with pytest.raises(TypeError, match="integer"):
            cy.set_threads(1.5)
        assert cy.get_threads() == 3
    finally:
        cy.set_threads(before)


# ---------------------------------------------------------------- bad input


def test_bad_input_is_rejected_with_clear_errors():
    s = make_system(3, 1, n=50)
    lst = listed(s)
    short = s.box.copy()
    short[1] = 2.0 * H_LONG - 0.1
    with pytest.raises(ValueError, match=r"axis 1 \(y\)"):
        cy.neighbours(s.x * short / s.box, short, s.periodic, H_LONG, "cells")
    with pytest.raises(ValueError, match=r"axis 1 \(y\)"):
        cy.densities(s.x, s.m, short, s.periodic, *lst, H_SHORT, H_LONG, True, False)
    with pytest.raises(TypeError, match="float64"):
        cy.neighbours(s.x.astype(np.float32), s.box, s.periodic, H_LONG, "verlet")
    with pytest.raises(ValueError, match="method"):
        cy.neighbours(s.x, s.box, s.periodic, H_LONG, "tree")
    with pytest.raises(ValueError, match="nbrs holds indices outside"):
        cy.densities(s.x, s.m, s.box, s.periodic, lst[0], lst[1] + s.n, H_SHORT, H_LONG,
                     True, False)
    rho, rho_long = backend_densities(s, lst, True, False)[:2]
    with pytest.raises(ValueError, match="sound_speed"):
        backend_rates(s, lst, rho, rho_long, **{**rate_terms(s, False, "p", False,
                                                             "alpha+beta"), "c": None})
    with pytest.raises(ValueError, match="shape"):
        backend_rates(s, lst, rho, rho_long, **{**rate_terms(s, True, "p", False, "no-av"),
                                                "tau": s.tau[:, :2, :2]})
