"""What is specific to the Cython backend; agreement over flags is tests/test_backend_contract.py.

- 2D systems run as 3D ones with a zero z column: the z parts of the results
  are exact zeros and the 2D results agree with a direct dense evaluation;
- the neighbour search's cell grids at their edge cases, and its list
  buffers, which are reused only once no caller holds them;
- the close-pair buffers, which grow;
- threads and work arrays belong to an instance: two instances with
  different thread counts, alternating or in two Python threads, give the
  bits each gives alone, and each instance keeps its work arrays per
  Python thread.
"""

from __future__ import annotations

import copy
import pickle
import threading
import weakref
from dataclasses import dataclass

import numpy as np
import pytest

from vdwsph import _pairs, kernels
from vdwsph.backends import _checks as chk
from vdwsph.backends.cython_backend import CythonBackend

GEOMETRIES = [(2, 0), (2, 1), (3, 0), (3, 1)]  # (dimension, number of wall axes)
GEOMETRY_IDS = ["2d-periodic", "2d-wall", "3d-periodic", "3d-wall"]
H_SHORT, H_LONG, SKIN = 1.1, 2.2, 0.25


METHODS = ("all_pairs", "cells")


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


# ---------------------------------------------------------------- the passes on an instance

ALL_ON = dict(alpha=0.7, beta=1.3)


def listed(be: CythonBackend, s: System, method: str = "cells"):
    return be.neighbours(chk.neighbour_inputs(s.x, s.box, s.periodic, H_LONG + SKIN, method))


def all_passes(be: CythonBackend, s: System, lst, long_range=True, square_gradient=True,
               tensors=True, heat=True, alpha=0.7, beta=1.3):
    """Every pair pass with the given terms; returns the outputs (None where not asked for)."""
    d = be.densities(chk.density_inputs(s.x, s.m, s.box, s.periodic, *lst, H_SHORT, H_LONG,
                                        long_range, square_gradient))
    grads = be.gradients(chk.gradient_inputs(s.x, s.v, s.m, d.rho, s.T, s.box, s.periodic,
                                             *lst, H_SHORT, True, True))
    rates = be.rates(chk.rate_inputs(
        s.x, s.v, s.m, d.rho, d.rho_long, s.p, s.tau if tensors else None,
        s.p_long if long_range else None,
        s.tau_long_root if tensors and long_range else None, s.J if heat else None,
        s.c if alpha > 0 else None, s.box, s.periodic, *lst, H_SHORT, H_LONG, alpha, beta))
    return (*d, *grads, *rates)


def same_bits(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if x is None or y is None:
            assert x is None and y is None
        else:
            assert x.shape == y.shape and x.tobytes() == y.tobytes()


# ---------------------------------------------------------------- 2D as 3D


@pytest.mark.parametrize("walls", [0, 1])
def test_2d_results_agree_with_the_direct_sums(walls):
    be = CythonBackend(threads=1)
    s = make_system(2, walls)
    lst = listed(be, s)
    rho, rho_long, grad, lap = be.densities(chk.density_inputs(
        s.x, s.m, s.box, s.periodic, *lst, H_SHORT, H_LONG, True, True))
    for got, want in zip((rho, rho_long, grad, lap), reference_densities(s, True, True),
                         strict=True):
        agree(got, want)
    grad_v, grad_T = be.gradients(chk.gradient_inputs(
        s.x, s.v, s.m, rho, s.T, s.box, s.periodic, *lst, H_SHORT, True, True))
    for got, want in zip((grad_v, grad_T), reference_gradients(s, rho, True, True),
                         strict=True):
        agree(got, want)
    acc, dudt = be.rates(chk.rate_inputs(
        s.x, s.v, s.m, rho, rho_long, s.p, s.tau, s.p_long, s.tau_long_root, s.J, s.c,
        s.box, s.periodic, *lst, H_SHORT, H_LONG, 0.7, 1.3))
    want = reference_rates(s, rho, rho_long, s.tau, s.p_long, s.tau_long_root, s.J, s.c,
                           0.7, 1.3)
    assert acc.shape == (s.n, 2) and grad_v.shape == (s.n, 2, 2) and grad.shape == (s.n, 2)
    agree(acc, want[0])
    agree(dudt, want[1])


def test_the_z_column_of_a_2d_system_stays_an_exact_zero():
    """The loops run on three components; a 2D system's z parts come out as exact zeros."""
    s = make_system(2, 1, n=120)
    be = CythonBackend(threads=2)
    offsets, nbrs = listed(be, s)
    n = s.n
    x3, v3 = np.zeros((n, 3)), np.zeros((n, 3))
    x3[:, :2], v3[:, :2] = s.x, s.v
    box3 = np.array([*s.box, 1.0])
    per3 = np.array([*s.periodic, 0], dtype=np.int32)
    rho, rho_long, grad, lap = np.empty(n), np.empty(n), np.full((n, 3), np.nan), np.empty(n)
    _pairs.densities(x3, s.m, box3, per3, offsets, nbrs, H_SHORT, H_LONG, 2, True, True,
                     rho, rho_long, grad, lap, 2)
    grad_v, grad_T = np.full((n, 3, 3), np.nan), np.full((n, 3), np.nan)
    _pairs.gradients(x3, v3, s.m, rho, s.T, box3, per3, offsets, nbrs, H_SHORT, 2, True, True,
                     grad_v, grad_T, 2)
    tau3, w3, J3 = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    tau3[:, :2, :2], w3[:, :2], J3[:, :2] = s.tau, s.tau_long_root, s.J
    acc, dudt = np.full((n, 3), np.nan), np.empty(n)
    _pairs.rates(x3, v3, s.m, rho, rho_long, s.p, tau3, s.p_long, w3, J3, s.c, box3, per3,
                 offsets, nbrs, H_SHORT, H_LONG, 2, chk.coefficient_block(0.7, 1.3), True, True,
                 True, True, acc, dudt, 2)
    for z in (grad[:, 2], grad_v[:, 2, :], grad_v[:, :, 2], grad_T[:, 2], acc[:, 2]):
        assert np.all(z == 0.0)
    got = all_passes(be, s, (offsets, nbrs))
    same_bits(got[:4], (rho, rho_long, grad[:, :2], lap))
    same_bits(got[4:], (grad_v[:, :2, :2], grad_T[:, :2], acc[:, :2], dudt))


# ---------------------------------------------------------------- neighbours


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_neighbour_lists_equal_the_brute_force_pairs(dim, walls, threads):
    s = make_system(dim, walls, n=300)
    expected = reference_pairs(s.x, s.box, s.periodic, H_LONG + SKIN)
    crossing = np.abs(s.x[expected[:, 0]] - s.x[expected[:, 1]]) > H_LONG + SKIN
    assert crossing[:, s.periodic].any() and not crossing[:, ~s.periodic].any()
    be = CythonBackend(threads)
    for method in METHODS:
        offsets, nbrs = listed(be, s, method)
        assert offsets.dtype == np.int64 and nbrs.dtype == np.int32
        np.testing.assert_array_equal(as_pairs(offsets, nbrs), expected, err_msg=method)


def _search(x, box, periodic, cutoff):
    be = CythonBackend(2)
    for method in METHODS:
        yield method, be.neighbours(chk.neighbour_inputs(x, box, periodic, cutoff, method))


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
    for method, (offsets, nbrs) in _search(x, box, periodic, cutoff):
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
        for method, (offsets, nbrs) in _search(x, box, periodic, 2.0):
            np.testing.assert_array_equal(as_pairs(offsets, nbrs), expected, err_msg=method)


def test_a_kept_list_is_never_overwritten_and_a_released_buffer_is_reused():
    be = CythonBackend(1)
    s = make_system(3, 0, n=200)
    kept = listed(be, s)
    kept_copy = (kept[0].copy(), kept[1].copy())
    moved = make_system(3, 0, n=200, seed=1)
    other = listed(be, moved)
    assert not np.shares_memory(other[1], kept[1])
    np.testing.assert_array_equal(kept[1], kept_copy[1])
    buffer = weakref.ref(other[1].base)
    del other
    again = listed(be, moved)
    assert buffer() is not None and np.shares_memory(again[1], buffer())
    # Another instance has buffers of its own.
    assert not np.shares_memory(listed(CythonBackend(1), moved)[1], buffer())


# ---------------------------------------------------------------- close pairs


def test_close_pairs_against_direct_search_and_beyond_the_first_capacity():
    s = make_system(3, 1, n=1500, density=3.0)
    distance = 1.0
    lst = listed(CythonBackend(1), s)
    dx, r = separations(s)
    approaching = np.einsum("ija,ija->ij", s.v[:, None, :] - s.v[None, :, :], dx) < 0
    want = np.column_stack(np.nonzero(np.triu((r < distance) & approaching, k=1)))
    assert len(want) > 2000  # more than the buffers first hold
    for threads in (1, 2, 3):  # each thread takes a block of rows
        be = CythonBackend(threads)
        for _ in range(2):  # the second call reuses the grown buffers
            got_i, got_j = be.close_pairs(chk.close_pair_inputs(s.x, s.v, s.box, s.periodic,
                                                                *lst, distance))
            assert got_i.dtype == np.int32 and got_j.dtype == np.int32
            np.testing.assert_array_equal(np.column_stack([got_i, got_j]), want)


# ---------------------------------------------------------------- threads and work arrays


@pytest.mark.parametrize("dim", [2, 3])
def test_two_threads_repeat_bit_for_bit_and_agree_with_one(dim):
    s = make_system(dim, 1, n=700)
    two, one = CythonBackend(2), CythonBackend(1)
    lst = listed(one, s)
    first = all_passes(two, s, lst)
    same_bits(all_passes(two, s, lst), first)
    for a, b in zip(all_passes(one, s, lst), first, strict=True):
        agree(a, b)


def test_two_instances_with_different_threads_alternating_give_their_solo_bits():
    s = make_system(3, 1, n=2500)
    lst = listed(CythonBackend(1), s)
    solo = {t: all_passes(CythonBackend(t), s, lst) for t in (1, 2)}
    one, two = CythonBackend(1), CythonBackend(2)
    for _ in range(2):
        same_bits(all_passes(one, s, lst), solo[1])
        same_bits(all_passes(two, s, lst), solo[2])
        # Fewer terms on one instance between the calls of the other: its work
        # arrays take other shapes, the other's do not change.
        all_passes(one, s, lst, long_range=False, square_gradient=False, tensors=False)


def test_two_instances_in_two_python_threads_give_their_solo_bits():
    s = make_system(3, 1, n=2500)
    lst = listed(CythonBackend(1), s)
    backends = {1: CythonBackend(1), 2: CythonBackend(2)}
    solo = {t: all_passes(CythonBackend(t), s, lst) for t in backends}
    results: dict[int, list] = {t: [] for t in backends}
    start = threading.Barrier(len(backends))

    def work(t: int) -> None:
        start.wait()
        for _ in range(4):
            results[t].append(all_passes(backends[t], s, lst))

    runners = [threading.Thread(target=work, args=(t,)) for t in backends]
    for r in runners:
        r.start()
    for r in runners:
        r.join()
    for t, runs in results.items():
        assert len(runs) == 4
        for got in runs:
            same_bits(got, solo[t])


def test_one_instance_in_two_python_threads_keeps_a_set_of_work_arrays_per_thread():
    s = make_system(3, 0, n=600)
    be = CythonBackend(2)
    lst = listed(be, s)
    solo = all_passes(be, s, lst)
    mine = dict(be._work.arrays)
    assert mine  # the passes keep their arrays between calls
    results, theirs = [], {}

    def work() -> None:
        for _ in range(3):
            results.append(all_passes(be, s, lst))
        theirs.update(be._work.arrays)

    runners = [threading.Thread(target=work) for _ in range(2)]
    for r in runners:
        r.start()
    for r in runners:
        r.join()
    for got in results:
        same_bits(got, solo)
    assert theirs and all(theirs[k][0] is not mine[k][0] for k in mine)
    all_passes(be, s, lst)
    assert all(be._work.arrays[k][0] is mine[k][0] for k in mine)  # reused by this thread
    be.release_workspace()
    assert not be._work.arrays


def test_instances_do_not_share_work_arrays_and_hold_their_thread_counts():
    a, b = CythonBackend(1), CythonBackend(3)
    s = make_system(3, 0, n=300)
    lst = listed(a, s)
    all_passes(a, s, lst)
    all_passes(b, s, lst)
    assert a._work.arrays["acc"][0] is not b._work.arrays["acc"][0]
    assert (a.threads, b.threads) == (1, 3)
    b.threads = 2
    assert (a.threads, b.threads) == (1, 2)
    with pytest.raises(ValueError, match="at least 1"):
        CythonBackend(0)
    with pytest.raises(TypeError, match="integer"):
        b.threads = 1.5
    assert b.threads == 2


def test_a_copied_or_pickled_instance_has_the_threads_and_work_arrays_of_its_own():
    be = CythonBackend(2)
    s = make_system(3, 0, n=300)
    lst = listed(be, s)
    solo = all_passes(be, s, lst)
    for other in (copy.deepcopy(be), pickle.loads(pickle.dumps(be))):
        assert other.threads == 2 and not other._work.arrays
        same_bits(all_passes(other, s, lst), solo)
        assert other._work.arrays["acc"][0] is not be._work.arrays["acc"][0]
