"""The Cython and Fortran variable-h loops agree with the NumPy reference to round-off."""

from __future__ import annotations

import numpy as np
import pytest
from test_adaptive import _two_phase_state as two_phase_state

from vdwsph import kernels
from vdwsph.adaptive_model import AdaptiveModel
from vdwsph.adaptive_neighbours import gather_list, per_particle_pairs
from vdwsph.adaptive_passes import PASSES, CythonPasses, FortranPasses, Geometry, NumpyPasses
from vdwsph.backends import create as create_backend
from vdwsph.fluid import water

REF = NumpyPasses()


def geometry(dim: int, walls: bool, seed: int = 0, scale: float = 1.0
             ) -> tuple[Geometry, np.ndarray, np.ndarray]:
    """A random two-density system (dense half, sparse half), per-particle supports
    (``scale`` times the default ones)."""
    rng = np.random.default_rng(seed)
    box = np.array([14.0, 12.0, 13.0][:dim])
    n_dense, n_sparse = (220, 40) if dim == 2 else (300, 40)
    dense = rng.uniform(0, 1, (n_dense, dim)) * box
    dense[:, 0] *= 0.4
    sparse = rng.uniform(0, 1, (n_sparse, dim)) * box
    sparse[:, 0] = box[0] * (0.45 + 0.5 * sparse[:, 0] / box[0])
    x = np.vstack([dense, sparse])
    periodic = np.ones(dim, bool)
    if walls:
        periodic[-1] = False
    h = scale * np.where(x[:, 0] < 0.45 * box[0], 1.2, 2.6) * rng.uniform(0.9, 1.1, len(x))
    offsets, nbrs = per_particle_pairs(x, box, periodic, 2.0 * h + 0.2)
    m = rng.uniform(0.3, 0.5, len(x))
    return Geometry(x, box, periodic, offsets, nbrs), m, h


def agree(a, b, rtol=1e-12) -> None:
    a, b = np.asarray(a), np.asarray(b)
    scale = np.abs(b).max()
    assert np.abs(a - b).max() <= rtol * scale, (np.abs(a - b).max(), scale)


COMPILED = pytest.mark.parametrize("compiled", [CythonPasses(), FortranPasses()],
                                   ids=["cython", "fortran"])


KERNEL = pytest.mark.parametrize("kernel", [0, 1, 2, 3],
                                 ids=["lucy", "wendland_c2", "wendland_c4", "wendland_c6"])


@COMPILED
@KERNEL
@pytest.mark.parametrize("dim, walls", [(2, False), (3, False), (3, True)])
def test_kernel_sums_and_long_derivatives_agree(dim: int, walls: bool, compiled,
                                                kernel: int) -> None:
    g, m, h = geometry(dim, walls)
    for derivative in (True, False):
        ref = REF.sums(g, m, h, derivative, kernel)
        got = compiled.sums(g, m, h, derivative, kernel)
        agree(got[0], ref[0])
        if derivative:
            agree(got[1], ref[1])
    H = 2.0 * h
    for got, ref in zip(compiled.long_derivatives(g, m, H, kernel),
                        REF.long_derivatives(g, m, H, kernel), strict=True):
        agree(got, ref)


@COMPILED
@KERNEL
@pytest.mark.parametrize("dim, walls", [(2, False), (3, True)])
def test_gradients_agree(dim: int, walls: bool, compiled, kernel: int) -> None:
    g, m, h = geometry(dim, walls, seed=1)
    rng = np.random.default_rng(4)
    n = g.n
    v, T = rng.normal(0, 1, (n, dim)), rng.uniform(0.5, 1.5, n)
    rho, omega = rng.uniform(0.2, 1.2, n), rng.uniform(0.8, 1.2, n)
    for velocity, temperature in ((True, True), (True, False), (False, True)):
        ref = REF.gradients(g, v, m, rho, omega, T, h, velocity, temperature, kernel)
        got = compiled.gradients(g, v, m, rho, omega, T, h, velocity, temperature, kernel)
        for a, b in zip(got, ref, strict=True):
            assert (a is None) == (b is None)
            if a is not None:
                agree(a, b)


@COMPILED
@KERNEL
@pytest.mark.parametrize("dim, walls", [(2, False), (3, True)])
def test_rates_agree_for_every_term(dim: int, walls: bool, compiled, kernel: int) -> None:
    g, m, h = geometry(dim, walls, seed=2)
    rng = np.random.default_rng(7)
    n = g.n
    v = rng.normal(0, 2, (n, dim))
    tau = rng.normal(0, 1, (n, dim, dim))
    tau = tau + tau.transpose(0, 2, 1)
    common = dict(rho=rng.uniform(0.2, 1.2, n), omega=rng.uniform(0.8, 1.2, n), h=h,
                  p_short=rng.uniform(1, 2, n))
    long = dict(rho_long=rng.uniform(0.2, 1.2, n), omega_long=rng.uniform(0.8, 1.2, n),
                H=2.0 * h, p_long=-rng.uniform(1, 2, n))
    cases = [
        dict(tau_short=None),
        dict(tau_short=tau, **long, tau_long_root=rng.normal(0, 1, (n, dim)),
             heat_flux=rng.normal(0, 1, (n, dim)), sound_speed=rng.uniform(1, 2, n),
             av_alpha=1.0, av_beta=2.0),
        dict(tau_short=None, **long, av_beta=1.5),
    ]
    for case in cases:
        ref = REF.rates(g, v, m, **common, **case, kernel=kernel)
        got = compiled.rates(g, v, m, **common, **case, kernel=kernel)
        agree(got[0], ref[0])
        agree(got[1], ref[1])


@pytest.mark.parametrize("kernel", ["lucy", "wendland_c4"])
def test_model_on_compiled_backends_matches_numpy(kernel: str) -> None:
    """A whole variable-h evaluation (solve, EOS, all terms) with Cython loops against NumPy."""
    st = two_phase_state()
    fluid = water().replace(M=800.0)
    fields = {}
    for name in ("numpy", "cython", "fortran"):
        model = AdaptiveModel(fluid, 1.0, 2.0, 2.0, 0.45, 3.6, backend=name, skin=0.3,
                              av_alpha=0.5, av_beta=1.0, kernel=kernel)
        assert isinstance(model.passes, PASSES[name])
        fields[name] = model.evaluate(st.copy())
    ref = fields["numpy"]
    for name in ("cython", "fortran"):
        f = fields[name]
        for key in ("h", "H", "rho", "rho_long", "omega", "omega_long", "acc", "dudt"):
            agree(getattr(f, key), getattr(ref, key), rtol=1e-10)
    assert (ref.omega != 1).any() and ref.h.max() > 2 * ref.h.min()



# ------------------------------------------------------------ the per-particle solve


def rel_agree(a, b, rtol=1e-12) -> None:
    """Element-wise relative agreement."""
    a, b = np.asarray(a), np.asarray(b)
    worst = float(np.max(np.abs(a - b) / np.abs(b)))
    assert worst <= rtol, worst


# Per dimension, eta and (h_min, h_max, cap) of each case: free (h_min and h_max
# beyond nearly every root; no cap), clamps at both ends, and supports capped by
# the list (a cap below the sparse roots, h_max above them).  Both solvers see the
# same listed pairs, so a root beyond the list's reach tests them alike.
SOLVE_CASES = {
    2: (1.7, {"free": (0.02, 8.0, None), "clamps": (0.6, 1.9, None),
              "capped": (0.02, 8.0, 1.3)}),
    3: (1.4, {"free": (0.3, 8.0, None), "clamps": (1.6, 3.2, None),
              "capped": (0.3, 8.0, 2.8)}),
}


@COMPILED
@KERNEL
@pytest.mark.parametrize("dim, walls", [(2, False), (3, False), (3, True)])
@pytest.mark.parametrize("case", ["free", "clamps", "capped"])
def test_solve_agrees_with_numpy(dim: int, walls: bool, compiled, kernel: int,
                                 case: str) -> None:
    """h, rho, omega of the compiled per-particle solve against the vectorised NumPy one.

    eta is scaled by (W(0) / W_Lucy(0))^(1/d), so that every kernel's self term
    weighs as Lucy's does (the lengths of the cases are Lucy's: with another
    kernel more particles clamp or cap; which is checked for Lucy).
    """
    f = (kernels.value(0.0, 1.0, dim, kernel) / kernels.value(0.0, 1.0, dim, 0)) ** (1 / dim)
    g, m, h0 = geometry(dim, walls, seed=3)
    eta, cases = SOLVE_CASES[dim]
    eta *= f
    h_min, h_max, cap_at = cases[case]
    cap = None if cap_at is None else np.minimum(2.0 * h0, cap_at)  # the list serves 2 h0
    for guess in (None, 1.1 * h0):
        ref = REF.solve(g, m, eta, h_min, h_max, guess, cap, kernel)
        got = compiled.solve(g, m, eta, h_min, h_max, guess, cap, kernel)
        for key in ("h", "rho", "omega"):
            rel_agree(getattr(got, key), getattr(ref, key))
        assert np.array_equal(got.clamped, ref.clamped)
        assert np.array_equal(got.capped, ref.capped)
        assert abs(got.iterations - ref.iterations) <= 1
    free = ref.clamped == 0
    assert free.sum() > 100
    if kernel != 0:
        return
    if case == "clamps":
        assert (ref.clamped == -1).sum() > 5 and (ref.clamped == 1).sum() > 5
        assert not ref.capped.any()
    elif case == "capped":
        assert ref.capped.sum() > 5 and free.sum() > 100
    else:
        assert free.mean() > 0.95 and not ref.capped.any() and (ref.omega[free] != 1).all()


@COMPILED
def test_solve_reports_what_the_reference_reports(compiled) -> None:
    """A list below h_min is a ValueError; too few iterations a RuntimeError."""
    g, m, h0 = geometry(2, False, seed=3)
    with pytest.raises(ValueError, match="below h_min"):
        compiled.solve(g, m, 1.5, 1.0, 4.0, None, np.full(g.n, 0.9))
    with pytest.raises(RuntimeError, match="did not converge in 2"):
        compiled.solve(g, m, 1.5, 0.5, 4.0, None, 2.0 * h0, max_iter=2)


def test_gather_list_holds_every_pair_in_both_rows() -> None:
    g, _, _ = geometry(3, True)
    goff, gnb, short = gather_list(g.offsets, g.nbrs)
    assert np.array_equal(short, np.diff(goff))
    half = {(i, int(j)) for i in range(g.n) for j in g.nbrs[g.offsets[i]:g.offsets[i + 1]]}
    full = [(i, int(j)) for i in range(g.n) for j in gnb[goff[i]:goff[i + 1]]]
    assert len(full) == 2 * len(half)
    assert set(full) == half | {(j, i) for i, j in half}
    for i in range(g.n):
        row = gnb[goff[i]:goff[i + 1]]
        assert np.all(np.diff(row) > 0)


# ------------------------------------------------------------ threads


def _all_passes(passes, g, m, h, seed: int = 5):
    rng = np.random.default_rng(seed)
    n, dim = g.n, g.dim
    v, T = rng.normal(0, 1, (n, dim)), rng.uniform(0.5, 1.5, n)
    rho, omega = rng.uniform(0.2, 1.2, n), rng.uniform(0.8, 1.2, n)
    s = passes.solve(g, m, 1.2, 0.5, 4.0, None, 2.0 * h)
    ld = passes.long_derivatives(g, m, 2.0 * h)
    gr = passes.gradients(g, v, m, rho, omega, T, h, True, True)
    tau = rng.normal(0, 1, (n, dim, dim))
    rates = passes.rates(g, v, m, rho, omega, h, rng.uniform(1, 2, n), tau + tau.transpose(0, 2, 1),
                         rng.uniform(0.2, 1.2, n), omega, 2.0 * h, -rng.uniform(1, 2, n),
                         rng.normal(0, 1, (n, dim)), rng.normal(0, 1, (n, dim)),
                         rng.uniform(1, 2, n), 1.0, 2.0)
    gathers = [s.h, s.rho, s.omega, *ld, *gr]
    return gathers, list(rates)


@pytest.mark.parametrize("name", ["cython", "fortran"])
def test_thread_count_changes_no_gather_bits(name: str) -> None:
    """The gathers (solve, long derivatives, gradients) give the same bits on 1 and 2
    threads; the rates agree to round-off and repeat their bits on 2 threads."""
    g, m, h = geometry(3, True, seed=6)
    one = passes_for_threads(name, 1)
    two = passes_for_threads(name, 2)
    assert one.threads == 1 and two.threads == 2
    g1, r1 = _all_passes(one, g, m, h)
    g2, r2 = _all_passes(two, g, m, h)
    for a, b in zip(g1, g2, strict=True):
        assert np.array_equal(a, b)
    for a, b in zip(r1, r2, strict=True):
        agree(a, b, rtol=1e-13)
    for a, b in zip(r2, _all_passes(two, g, m, h)[1], strict=True):
        assert np.array_equal(a, b)


def passes_for_threads(name: str, threads: int):
    """The pass set of a backend instance on ``threads`` threads (its thread count follows)."""
    backend = create_backend(name, threads=1)
    model_passes = AdaptiveModel(water(), 1.0, 2.0, 2.0, 0.45, 3.6, backend=backend).passes
    backend.threads = threads
    return model_passes


def test_gather_list_with_radii_keeps_each_rows_own_reach() -> None:
    """With the build distances and radii, row i holds exactly the partners within R_i,
    those within its short radius first."""
    rng = np.random.default_rng(8)
    box = np.array([12.0, 11.0, 10.0])
    x = rng.uniform(0, 1, (300, 3)) * box
    periodic = np.array([True, True, False])
    radius = rng.uniform(1.0, 3.0, len(x))
    offsets, nbrs, r = per_particle_pairs(x, box, periodic, radius, distances=True)
    goff, gnb, short = gather_list(offsets, nbrs, r, radius, 0.6 * radius)
    assert 0 < short.sum() < 0.5 * goff[-1]
    for i in range(len(x)):
        dx = x[i] - x
        dx[:, :2] -= box[:2] * np.rint(dx[:, :2] / box[:2])
        dist = np.sqrt((dx * dx).sum(axis=1))
        dist[i] = np.inf
        near = np.flatnonzero(dist < 0.6 * radius[i])
        rest = np.flatnonzero((dist >= 0.6 * radius[i]) & (dist < radius[i]))
        assert short[i] == near.size
        assert np.array_equal(gnb[goff[i]:goff[i + 1]], np.concatenate([near, rest]))
