"""The Cython and Fortran variable-h loops agree with the NumPy reference to round-off."""

from __future__ import annotations

import numpy as np
import pytest
from test_adaptive import _two_phase_state as two_phase_state

from vdwsph.adaptive_model import AdaptiveModel
from vdwsph.adaptive_neighbours import per_particle_pairs
from vdwsph.adaptive_passes import PASSES, CythonPasses, FortranPasses, Geometry, NumpyPasses
from vdwsph.fluid import water


def geometry(dim: int, walls: bool, seed: int = 0) -> tuple[Geometry, np.ndarray, np.ndarray]:
    """A random two-density system (dense half, sparse half), per-particle supports."""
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
    h = np.where(x[:, 0] < 0.45 * box[0], 1.2, 2.6) * rng.uniform(0.9, 1.1, len(x))
    offsets, nbrs = per_particle_pairs(x, box, periodic, 2.0 * h + 0.2)
    m = rng.uniform(0.3, 0.5, len(x))
    return Geometry(x, box, periodic, offsets, nbrs), m, h


def agree(a, b, rtol=1e-12) -> None:
    a, b = np.asarray(a), np.asarray(b)
    scale = np.abs(b).max()
    assert np.abs(a - b).max() <= rtol * scale, (np.abs(a - b).max(), scale)


COMPILED = pytest.mark.parametrize("compiled", [CythonPasses, FortranPasses],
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
        ref = NumpyPasses.sums(g, m, h, derivative, kernel)
        got = compiled.sums(g, m, h, derivative, kernel)
        agree(got[0], ref[0])
        if derivative:
            agree(got[1], ref[1])
    H = 2.0 * h
    for got, ref in zip(compiled.long_derivatives(g, m, H, kernel),
                        NumpyPasses.long_derivatives(g, m, H, kernel), strict=True):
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
        ref = NumpyPasses.gradients(g, v, m, rho, omega, T, h, velocity, temperature, kernel)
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
        ref = NumpyPasses.rates(g, v, m, **common, **case, kernel=kernel)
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
        assert model.passes is PASSES[name]
        fields[name] = model.evaluate(st.copy())
    ref = fields["numpy"]
    for name in ("cython", "fortran"):
        f = fields[name]
        for key in ("h", "H", "rho", "rho_long", "omega", "omega_long", "acc", "dudt"):
            agree(getattr(f, key), getattr(ref, key), rtol=1e-10)
    assert (ref.omega != 1).any() and ref.h.max() > 2 * ref.h.min()

