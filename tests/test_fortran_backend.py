"""The Fortran backend against a dense all-pairs reference (docs/engine.md).

The reference below takes every pair i < j straight from the positions (no
neighbour list), applies the minimum image, and writes each sum of the
engine contract with NumPy and the kernel functions of :mod:`vdwsph.kernels`.
Small random systems in 2D and 3D, with periodic and wall axes, are run
through every flag combination; results must agree to 1e-12 relative.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from vdwsph import kernels

fb = pytest.importorskip("vdwsph.backends.fortran_backend")

H_SHORT, H_LONG, SKIN = 2.0, 4.0, 0.5
CUTOFF = H_LONG + SKIN
RTOL = 1e-12

# (dimension, box lengths, periodic axes)
GEOMETRIES = [
    (2, (9.0, 11.0), (True, True)),
    (2, (9.5, 12.0), (True, False)),
    (2, (10.0, 9.0), (False, False)),
    (3, (9.0, 10.0, 11.0), (True, True, True)),
    (3, (9.5, 10.0, 12.0), (True, False, True)),
    (3, (10.0, 9.0, 9.5), (False, False, False)),
]


def _ids(geometries: list) -> list[str]:
    return [f"{d}d-" + "".join("p" if p else "w" for p in per) for d, _, per in geometries]


# ---------------------------------------------------------------- reference


def all_pairs(x: np.ndarray, box: np.ndarray, periodic: np.ndarray):
    """Every pair i < j with its minimum-image separation x_i - x_j and distance."""
    i, j = np.triu_indices(len(x), k=1)
    dx = x[i] - x[j]
    for a in np.flatnonzero(periodic):
        dx[:, a] -= box[a] * np.round(dx[:, a] / box[a])
    return i, j, dx, np.sqrt(np.einsum("pa,pa->p", dx, dx))


def scatter(n: int, i: np.ndarray, j: np.ndarray, to_i: np.ndarray, to_j: np.ndarray):
    """Per-particle sums of pair values sent to i and to j (values may be vectors, tensors)."""
    tail = to_i.shape[1:]
    to_i = to_i.reshape(len(i), -1)
    to_j = to_j.reshape(len(j), -1)
    out = np.stack([np.bincount(i, to_i[:, c], n) + np.bincount(j, to_j[:, c], n)
                    for c in range(to_i.shape[1])], axis=1)
    return out.reshape((n, *tail))


def grad_factor(r: np.ndarray, h: float, dim: int) -> np.ndarray:
    """(dW/dr)/r from the NumPy kernel (no pair here is at r = 0)."""
    return kernels.lucy_dwdr(r, h, dim) / r


def ref_neighbours(x, box, periodic, cutoff):
    i, j, _, r = all_pairs(x, box, periodic)
    keep = r < cutoff
    offsets = np.zeros(len(x) + 1, np.int64)
    np.cumsum(np.bincount(i[keep], minlength=len(x)), out=offsets[1:])
    return offsets, j[keep].astype(np.int32)  # triu_indices is ordered by (i, j)


def ref_densities(x, m, box, periodic, long_range, square_gradient):
    n, dim = x.shape
    i, j, dx, r = all_pairs(x, box, periodic)
    w = kernels.lucy(r, H_SHORT, dim)
    rho = m * kernels.lucy(0.0, H_SHORT, dim) + scatter(n, i, j, m[j] * w, m[i] * w)
    rho_long = grad = lap = None
    if long_range:
        w = kernels.lucy(r, H_LONG, dim)
        rho_long = m * kernels.lucy(0.0, H_LONG, dim) + scatter(n, i, j, m[j] * w, m[i] * w)
    if square_gradient:
        g = grad_factor(r, H_LONG, dim)[:, None] * dx
        grad = scatter(n, i, j, m[j, None] * g, -m[i, None] * g)
        lw = kernels.lucy_laplacian(r, H_LONG, dim)
        lap = m * kernels.lucy_laplacian(0.0, H_LONG, dim) + scatter(n, i, j, m[j] * lw,
                                                                     m[i] * lw)
    return rho, rho_long, grad, lap


def ref_gradients(x, v, m, rho, T, box, periodic, velocity, temperature):
    n, dim = x.shape
    i, j, dx, r = all_pairs(x, box, periodic)
    g = grad_factor(r, H_SHORT, dim)[:, None] * dx
    grad_v = grad_T = None
    if velocity:
        outer = g[:, :, None] * (v[j] - v[i])[:, None, :]
        grad_v = scatter(n, i, j, m[j, None, None] * outer, m[i, None, None] * outer)
        grad_v /= rho[:, None, None]
    if temperature:
        dTg = (T[j] - T[i])[:, None] * g
        grad_T = scatter(n, i, j, (m[j] / rho[j])[:, None] * dTg, (m[i] / rho[i])[:, None] * dTg)
    return grad_v, grad_T


def ref_rates(x, v, m, rho, rho_long, p_short, tau_short, p_long, tau_long_root, heat_flux,
              sound_speed, box, periodic, av_alpha, av_beta):
    n, dim = x.shape
    i, j, dx, r = all_pairs(x, box, periodic)
    vij = v[i] - v[j]
    acc = np.zeros((n, dim))
    dudt = np.zeros(n)

    def pressure_work(h, dens, p, tau, extra=None):
        g = grad_factor(r, h, dim)[:, None] * dx
        a = p / dens**2
        f = (a[i] + a[j])[:, None] * g
        if tau is not None:
            b = tau / dens[:, None, None] ** 2
            f += np.einsum("pab,pb->pa", b[i] + b[j], g)
        if extra is not None:
            f += extra[:, None] * g
        e = 0.5 * np.einsum("pa,pa->p", vij, f)
        return g, scatter(n, i, j, -m[j, None] * f, m[i, None] * f), scatter(n, i, j, m[j] * e,
                                                                               m[i] * e)

    visc = None
    if av_alpha > 0 or av_beta > 0:
        vdx = np.einsum("pa,pa->p", vij, dx)
        mu = np.where(vdx < 0, H_SHORT * vdx / (r**2 + 0.01 * H_SHORT**2), 0.0)
        visc = av_beta * mu**2
        if av_alpha > 0:
            visc -= av_alpha * 0.5 * (sound_speed[i] + sound_speed[j]) * mu
        visc /= 0.5 * (rho[i] + rho[j])
    g, da, de = pressure_work(H_SHORT, rho, p_short, tau_short, visc)
    acc += da
    dudt += de
    if heat_flux is not None:
        jr = heat_flux / rho[:, None] ** 2
        s = np.einsum("pa,pa->p", jr[i] + jr[j], g)
        dudt += scatter(n, i, j, -m[j] * s, m[i] * s)
    if p_long is not None:
        w = tau_long_root
        tau_long = None if w is None else w[:, :, None] * w[:, None, :]
        _, da, de = pressure_work(H_LONG, rho_long, p_long, tau_long)
        acc += da
        dudt += de
    return acc, dudt


def ref_close_pairs(x, v, box, periodic, offsets, nbrs, distance):
    i = np.repeat(np.arange(len(x)), np.diff(offsets))
    j = nbrs.astype(np.int64)
    dx = x[i] - x[j]
    for a in np.flatnonzero(periodic):
        dx[:, a] -= box[a] * np.round(dx[:, a] / box[a])
    hit = (np.einsum("pa,pa->p", dx, dx) < distance**2) & (
        np.einsum("pa,pa->p", v[i] - v[j], dx) < 0
    )
    return i[hit], j[hit]


# ---------------------------------------------------------------- fixtures


class System:
    """Random particles with random fields, a few tens of neighbours within H each."""

    def __init__(self, dim: int, box, periodic, n: int | None = None, seed: int = 7):
        rng = np.random.default_rng(seed)
        self.box = np.array(box)
        self.periodic = np.array(periodic)
        n = n or int((0.6 if dim == 2 else 0.25) * np.prod(self.box))
        self.x = rng.uniform(0.0, 1.0, (n, dim)) * self.box
        self.v = rng.normal(size=(n, dim))
        self.m = rng.uniform(0.3, 0.5, n)
        self.T = rng.uniform(0.4, 1.2, n)
        self.rho = rng.uniform(0.5, 1.5, n)
        self.rho_long = rng.uniform(0.5, 1.5, n)
        self.p_short = rng.normal(size=n)
        self.p_long = rng.normal(size=n)
        # Not symmetric, so that the contraction (B.g)_a = B[a, b] g_b is tested.
        self.tau_short = rng.normal(size=(n, dim, dim))
        self.tau_long_root = rng.normal(size=(n, dim))
        self.heat_flux = rng.normal(size=(n, dim))
        self.sound_speed = rng.uniform(1.0, 3.0, n)
        offsets, nbrs = fb.neighbours(self.x, self.box, self.periodic, CUTOFF, "cells")
        self.offsets, self.nbrs = offsets.copy(), nbrs.copy()

    @property
    def geom(self):
        return self.box, self.periodic, self.offsets, self.nbrs


@pytest.fixture(params=GEOMETRIES, ids=_ids(GEOMETRIES))
def system(request) -> System:
    dim, box, periodic = request.param
    return System(dim, box, periodic)


@pytest.fixture(autouse=True)
def _restore_threads():
    before = fb.get_threads()
    yield
    fb.set_threads(before)


def assert_close(actual, expected, what: str) -> None:
    """Agreement to RTOL relative to the largest reference entry (sums of mixed sign)."""
    if expected is None:
        assert actual is None, f"{what}: expected None"
        return
    assert actual is not None, f"{what}: got None"
    assert actual.shape == expected.shape, what
    scale = np.abs(expected).max()
    assert scale > 0, f"{what}: empty reference"
    np.testing.assert_allclose(actual, expected, rtol=0, atol=RTOL * scale, err_msg=what)


# ---------------------------------------------------------------- neighbours


NEIGHBOUR_CASES = [
    # dim, box, periodic, cutoff: from one cell per axis to five
    (2, (9.0, 9.0), (True, True), 4.5),
    (2, (23.0, 14.0), (True, False), 4.5),
    (2, (30.0, 12.5), (False, True), 2.5),
    (3, (9.0, 9.0, 9.0), (True, True, True), 4.5),
    (3, (14.0, 20.0, 9.5), (True, False, True), 4.5),
    (3, (13.0, 8.0, 16.0), (False, False, False), 2.6),
    (3, (8.0, 16.0, 8.0), (False, True, False), 7.5),
]


@pytest.mark.parametrize(("dim", "box", "periodic", "cutoff"), NEIGHBOUR_CASES)
def test_neighbour_lists_match_all_pairs(dim, box, periodic, cutoff) -> None:
    rng = np.random.default_rng(3)
    box = np.array(box)
    n = int(0.8 * np.prod(box))
    x = rng.uniform(0.0, 1.0, (n, dim)) * box
    x[:3] = 0.0  # coordinates on the walls (and the periodic origin) are allowed
    x[3:6] = np.where(np.array(periodic), 0.0, box)
    want = ref_neighbours(x, box, np.array(periodic), cutoff)
    for method in ("verlet", "cells"):
        offsets, nbrs = fb.neighbours(x, box, np.array(periodic), cutoff, method)
        assert offsets.dtype == np.int64 and nbrs.dtype == np.int32
        np.testing.assert_array_equal(offsets, want[0], err_msg=method)
        np.testing.assert_array_equal(nbrs, want[1], err_msg=method)


def test_neighbour_buffers_grow_and_never_overwrite_a_held_list() -> None:
    rng = np.random.default_rng(5)
    box, per = np.full(3, 12.0), np.ones(3, bool)
    sparse = rng.uniform(0.0, 12.0, (40, 3))
    dense = rng.uniform(0.0, 12.0, (1500, 3))
    held = fb.neighbours(sparse, box, per, 4.0, "cells")
    kept = (held[0].copy(), held[1].copy())
    for method in ("cells", "verlet"):
        grown = fb.neighbours(dense, box, per, 4.0, method)
        want = ref_neighbours(dense, box, per, 4.0)
        assert len(grown[1]) > 20 * len(kept[1])
        np.testing.assert_array_equal(grown[0], want[0])
        np.testing.assert_array_equal(grown[1], want[1])
        del grown
    np.testing.assert_array_equal(held[0], kept[0])
    np.testing.assert_array_equal(held[1], kept[1])


def test_neighbour_buffers_are_reused_when_released() -> None:
    rng = np.random.default_rng(6)
    box, per = np.full(3, 10.0), np.ones(3, bool)
    x = rng.uniform(0.0, 10.0, (300, 3))

    def address(lst):
        return lst[1].__array_interface__["data"][0]

    # The pattern of a simulation: the new list replaces the previous one.
    lst = fb.neighbours(x, box, per, 4.0, "cells")
    first = address(lst)
    lst = fb.neighbours(x, box, per, 4.0, "cells")
    second = address(lst)
    lst = fb.neighbours(x, box, per, 4.0, "cells")
    assert second != first
    assert address(lst) == first


# ---------------------------------------------------------------- passes


@pytest.mark.parametrize(("long_range", "square_gradient"),
                         list(itertools.product((False, True), repeat=2)))
def test_densities(system: System, long_range: bool, square_gradient: bool) -> None:
    s = system
    got = fb.densities(s.x, s.m, *s.geom, H_SHORT, H_LONG, long_range, square_gradient)
    want = ref_densities(s.x, s.m, s.box, s.periodic, long_range, square_gradient)
    for name, a, b in zip(("rho", "rho_long", "grad_rho_long", "lap_rho_long"), got, want,
                          strict=True):
        assert_close(a, b, name)


@pytest.mark.parametrize(("velocity", "temperature"),
                         list(itertools.product((False, True), repeat=2)))
def test_gradients(system: System, velocity: bool, temperature: bool) -> None:
    s = system
    got = fb.gradients(s.x, s.v if velocity else None, s.m, s.rho, s.T if temperature else None,
                       *s.geom, H_SHORT, velocity, temperature)
    want = ref_gradients(s.x, s.v, s.m, s.rho, s.T, s.box, s.periodic, velocity, temperature)
    for name, a, b in zip(("grad_v", "grad_T"), got, want, strict=True):
        assert_close(a, b, name)


RATE_FLAGS = [
    (tau, long, tau_long, heat, visc)
    for tau, long, tau_long, heat, visc in itertools.product(
        (False, True), (False, True), (False, True), (False, True),
        ((0.0, 0.0), (0.7, 0.0), (0.0, 1.3), (0.7, 1.3)),
    )
    if long or not tau_long
]


def _rate_args(s: System, tau: bool, long: bool, tau_long: bool, heat: bool, visc):
    alpha, beta = visc
    return (
        s.x, s.v, s.m, s.rho, s.rho_long if long else None, s.p_short,
        s.tau_short if tau else None, s.p_long if long else None,
        s.tau_long_root if tau_long else None, s.heat_flux if heat else None,
        s.sound_speed if alpha > 0 else None, *s.geom, H_SHORT, H_LONG, alpha, beta,
    )


def test_rates_every_flag_combination(system: System) -> None:
    s = system
    for flags in RATE_FLAGS:
        args = _rate_args(s, *flags)
        acc, dudt = fb.rates(*args)
        want_acc, want_dudt = ref_rates(*args[:11], s.box, s.periodic, *args[-2:])
        assert_close(acc, want_acc, f"acc {flags}")
        assert_close(dudt, want_dudt, f"dudt {flags}")


def test_rates_conserve_momentum_and_energy(system: System) -> None:
    """sum m a = 0 and sum m (v.a + du/dt) = 0 pair by pair, so to round-off."""
    s = system
    acc, dudt = fb.rates(*_rate_args(s, True, True, True, True, (0.7, 1.3)))
    momentum = s.m[:, None] * acc
    assert np.abs(momentum.sum(0)).max() < 1e-13 * np.abs(momentum).sum()
    power = s.m * (np.einsum("ia,ia->i", s.v, acc) + dudt)
    assert abs(power.sum()) < 1e-13 * np.abs(power).sum()


def test_close_pairs(system: System) -> None:
    s = system
    got = fb.close_pairs(s.x, s.v, *s.geom, 1.2)
    want = ref_close_pairs(s.x, s.v, s.box, s.periodic, s.offsets, s.nbrs, 1.2)
    assert got[0].dtype == np.int32 and got[1].dtype == np.int32
    assert len(want[0]) > 0
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_close_pairs_beyond_initial_capacity() -> None:
    """A collapsing cluster: every pair approaches, far more than the first buffer holds."""
    rng = np.random.default_rng(11)
    box, per = np.full(3, 10.0), np.ones(3, bool)
    x = 5.0 + rng.uniform(-1.0, 1.0, (120, 3))
    v = -(x - 5.0)
    offsets, nbrs = fb.neighbours(x, box, per, 3.0, "cells")
    got = fb.close_pairs(x, v, box, per, offsets, nbrs, 1.0)
    want = ref_close_pairs(x, v, box, per, offsets, nbrs, 1.0)
    assert len(want[0]) > 500
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_kernel_matches_numpy_reference() -> None:
    r = np.linspace(0.0, 2.5, 51)
    for dim in (1, 2, 3):
        w, dwdr = fb.kernel(r, 2.0, dim)
        np.testing.assert_allclose(w, kernels.lucy(r, 2.0, dim), rtol=1e-14, atol=0)
        np.testing.assert_allclose(dwdr, kernels.lucy_dwdr(r, 2.0, dim), rtol=1e-14, atol=0)


# ---------------------------------------------------------------- threads


def _all_outputs(s: System):
    dens = fb.densities(s.x, s.m, *s.geom, H_SHORT, H_LONG, True, True)
    grads = fb.gradients(s.x, s.v, s.m, s.rho, s.T, *s.geom, H_SHORT, True, True)
    rates = fb.rates(*_rate_args(s, True, True, True, True, (0.7, 1.3)))
    return [*dens, *grads, *rates]


def test_threads_agree_and_reruns_are_bit_identical() -> None:
    fb.set_threads(2)
    if fb.get_threads() != 2:
        pytest.skip("built without OpenMP")
    s = System(3, (12.0, 12.0, 12.0), (True, True, True), n=900)
    two = _all_outputs(s)
    again = _all_outputs(s)
    fb.set_threads(1)
    assert fb.get_threads() == 1
    one = _all_outputs(s)
    for a, b, c in zip(two, again, one, strict=True):
        np.testing.assert_array_equal(a, b)
        assert_close(a, c, "2 threads against 1")


# ---------------------------------------------------------------- bad input


def test_bad_input_is_rejected() -> None:
    s = System(3, (9.0, 10.0, 11.0), (True, True, True), n=50)
    with pytest.raises(ValueError, match=r"axis 0 \(x\)"):
        fb.neighbours(s.x, np.array([8.0, 10.0, 11.0]), s.periodic, CUTOFF, "cells")
    with pytest.raises(ValueError, match="axis 2"):
        fb.densities(s.x, s.m, np.array([9.0, 10.0, 7.0]), s.periodic, s.offsets, s.nbrs,
                     H_SHORT, H_LONG, True, False)
    with pytest.raises(TypeError, match="float64"):
        fb.densities(s.x.astype(np.float32), s.m, *s.geom, H_SHORT, H_LONG, False, False)
    with pytest.raises(ValueError, match="shape"):
        fb.densities(s.x, s.m[:-1], *s.geom, H_SHORT, H_LONG, False, False)
    with pytest.raises(ValueError, match="method"):
        fb.neighbours(s.x, s.box, s.periodic, CUTOFF, "octree")
    with pytest.raises(ValueError, match="outside the box"):
        fb.neighbours(s.x + np.array([0.0, 0.0, 11.5]), s.box, s.periodic, CUTOFF, "verlet")
    with pytest.raises(TypeError, match="int32"):
        fb.densities(s.x, s.m, s.box, s.periodic, s.offsets, s.nbrs.astype(np.int64),
                     H_SHORT, H_LONG, False, False)
    with pytest.raises(ValueError, match="sound_speed"):
        fb.rates(*_rate_args(s, False, False, False, False, (0.5, 0.0))[:10], None,
                 *s.geom, H_SHORT, H_LONG, 0.5, 0.0)
    with pytest.raises(ValueError, match="kernel distances"):
        fb.kernel(np.array([-0.1, 0.2]), 2.0, 3)
    with pytest.raises(ValueError, match="at least 1"):
        fb.set_threads(0)
