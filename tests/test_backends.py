"""Every backend computes what the NumPy reference computes (docs/engine.md).

Compiled backends are compared with NumPy on random 2D and 3D configurations,
fully periodic and with a wall axis, with each optional term on and off, to
1e-12 relative to the largest entry.  Neighbour lists must be identical
arrays, for both search methods, and equal to an independent k-d tree search.
Behaviour shared by all backends: switching a term off leaves the others'
results bit for bit unchanged, unrequested outputs are None, and bad input is
rejected with a clear error.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from vdwsph import kernels

GEOMETRIES = [(2, 0), (2, 1), (3, 0), (3, 1)]  # (dimension, number of wall axes)
GEOMETRY_IDS = [f"{d}d-{'walls' if w else 'periodic'}" for d, w in GEOMETRIES]


def _kdtree_pairs(x, box, periodic, cutoff):
    """All pairs i < j within the cutoff, row-sorted, from scipy's periodic k-d tree.

    A wall axis is given a period three times its length, so no image lies
    within the cutoff across it.
    """
    tree = cKDTree(x, boxsize=np.where(periodic, box, 3.0 * box))
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _rows(offsets):
    return np.repeat(np.arange(offsets.size - 1), np.diff(offsets))


# ---------------------------------------------------------------- kernel and neighbours


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_matches_reference(backend, assert_agree, dim):
    h = 1.7
    r = np.concatenate([[0.0, h], np.linspace(0.0, 1.2 * h, 97)])
    w, dwdr = backend.kernel(r, h, dim)
    assert_agree(w, kernels.lucy(r, h, dim))
    assert_agree(dwdr, kernels.lucy_dwdr(r, h, dim))


@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_neighbour_methods_identical_and_complete(backend, make_config, dim, walls):
    cfg = make_config(dim, walls)
    expected = _kdtree_pairs(cfg.x, cfg.box, cfg.periodic, cfg.cutoff)
    lists = {m: backend.neighbours(cfg.x, cfg.box, cfg.periodic, cfg.cutoff, m)
             for m in ("verlet", "cells")}
    for method, (offsets, nbrs) in lists.items():
        assert offsets.dtype == np.int64 and nbrs.dtype == np.int32, method
        assert offsets.shape == (cfg.n + 1,), method
        found = np.column_stack([_rows(offsets), nbrs])
        np.testing.assert_array_equal(found, expected, err_msg=method)
    crossing = np.abs(cfg.x[expected[:, 0]] - cfg.x[expected[:, 1]]) > cfg.cutoff
    assert crossing.any(), "the configuration should have pairs across periodic boundaries"
    assert not crossing[:, ~cfg.periodic].any(), "no pair may cross a wall"


def test_neighbours_thin_wall_axis_and_tiny_systems(backend):
    """A wall axis shorter than the cutoff (one cell) and systems of one or two particles."""
    rng = np.random.default_rng(7)
    box = np.array([9.0, 8.0, 1.5])
    x = rng.uniform(0.0, 1.0, (200, 3)) * box
    periodic = np.array([True, True, False])
    expected = _kdtree_pairs(x, box, periodic, 2.5)
    for method in ("verlet", "cells"):
        offsets, nbrs = backend.neighbours(x, box, periodic, 2.5, method)
        np.testing.assert_array_equal(np.column_stack([_rows(offsets), nbrs]), expected)
        offsets, nbrs = backend.neighbours(x[:1], box, periodic, 2.5, method)
        assert offsets.tolist() == [0, 0] and nbrs.size == 0
        two = np.array([[0.2, 4.0, 0.5], [8.9, 4.0, 0.5]])  # 0.3 apart through the x boundary
        offsets, nbrs = backend.neighbours(two, box, periodic, 2.5, method)
        assert offsets.tolist() == [0, 1, 1] and nbrs.tolist() == [1]


@pytest.mark.parametrize("method", ["verlet", "cells"])
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_neighbours_match_numpy(compiled, reference, make_config, dim, walls, method):
    cfg = make_config(dim, walls, density=0.4)
    got = compiled.neighbours(cfg.x, cfg.box, cfg.periodic, cfg.cutoff, method)
    want = reference.neighbours(cfg.x, cfg.box, cfg.periodic, cfg.cutoff, method)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


# ---------------------------------------------------------------- passes against NumPy


ON_OFF = list(itertools.product([False, True], repeat=2))


@pytest.mark.parametrize(("long_range", "square_gradient"), ON_OFF)
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_densities_match_numpy(compiled, reference, make_config, assert_agree,
                               dim, walls, long_range, square_gradient):
    cfg = make_config(dim, walls).listed(reference)
    got = cfg.densities(compiled, long_range, square_gradient)
    want = cfg.densities(reference, long_range, square_gradient)
    for a, b in zip(got, want, strict=True):
        assert_agree(a, b)


@pytest.mark.parametrize(("velocity", "temperature"), ON_OFF)
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_gradients_match_numpy(compiled, reference, make_config, assert_agree,
                               dim, walls, velocity, temperature):
    cfg = make_config(dim, walls).listed(reference)
    rho = cfg.densities(reference)[0]
    got = cfg.gradients(compiled, rho, velocity, temperature)
    want = cfg.gradients(reference, rho, velocity, temperature)
    for a, b in zip(got, want, strict=True):
        assert_agree(a, b)


LONG = {"no-long": dict(p_long=None, tau_long_root=None), "p-long": dict(tau_long_root=None),
        "p+tau-long": {}}
VISCOSITY = {"no-av": dict(av_alpha=0.0, av_beta=0.0, sound_speed=None),
             "beta-av": dict(av_alpha=0.0, sound_speed=None), "alpha+beta-av": {}}


@pytest.mark.parametrize("viscosity", VISCOSITY)
@pytest.mark.parametrize("heat", [False, True], ids=["no-heat", "heat"])
@pytest.mark.parametrize("long", LONG)
@pytest.mark.parametrize("tau_short", [False, True], ids=["no-tau", "tau"])
@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_rates_match_numpy(compiled, reference, make_config, assert_agree,
                           dim, walls, tau_short, long, heat, viscosity):
    cfg = make_config(dim, walls).listed(reference)
    rho, rho_long = cfg.densities(reference, True, False)[:2]
    changes = {**LONG[long], **VISCOSITY[viscosity]}
    if not tau_short:
        changes["tau_short"] = None
    if not heat:
        changes["heat_flux"] = None
    got = cfg.rates(compiled, rho, rho_long, **changes)
    want = cfg.rates(reference, rho, rho_long, **changes)
    for a, b in zip(got, want, strict=True):
        assert_agree(a, b)


@pytest.mark.parametrize(("dim", "walls"), GEOMETRIES, ids=GEOMETRY_IDS)
def test_close_pairs_match_numpy(compiled, reference, make_config, dim, walls):
    cfg = make_config(dim, walls, density=0.9).listed(reference)
    args = (cfg.x, cfg.v, cfg.box, cfg.periodic, cfg.offsets, cfg.nbrs, 0.6)
    got, want = compiled.close_pairs(*args), reference.close_pairs(*args)
    assert want[0].size > 0
    for a, b in zip(got, want, strict=True):
        assert a.dtype == np.int32
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dim", [2, 3])
def test_thread_counts_agree(compiled, make_config, assert_agree, dim):
    # Above the size where the per-particle loops around the passes go parallel too.
    cfg = make_config(dim, walls=1, n=2500, density=0.9).listed(compiled)
    before = compiled.get_threads()
    results = []
    try:
        for threads in (1, 2):
            compiled.set_threads(threads)
            assert compiled.get_threads() == threads
            dens = cfg.densities(compiled)
            grads = cfg.gradients(compiled, dens[0])
            results.append((*dens, *grads, *cfg.rates(compiled, dens[0], dens[1])))
    finally:
        compiled.set_threads(before)
    for a, b in zip(*results, strict=True):
        assert_agree(a, b)


# ---------------------------------------------------------------- behaviour of every backend


@pytest.mark.parametrize(("dim", "walls"), [(2, 1), (3, 0)], ids=["2d-walls", "3d-periodic"])
def test_switching_a_term_off_leaves_the_others_unchanged(backend, make_config, dim, walls):
    cfg = make_config(dim, walls).listed(backend)
    dens = {flags: cfg.densities(backend, *flags)
            for flags in itertools.product([False, True], repeat=2)}
    for rho, *_ in dens.values():
        np.testing.assert_array_equal(rho, dens[True, True][0])
    np.testing.assert_array_equal(dens[True, False][1], dens[True, True][1])
    for k in (2, 3):
        np.testing.assert_array_equal(dens[False, True][k], dens[True, True][k])

    rho, rho_long = dens[True, True][:2]
    grad_v, grad_T = cfg.gradients(backend, rho)
    np.testing.assert_array_equal(cfg.gradients(backend, rho, temperature=False)[0], grad_v)
    np.testing.assert_array_equal(cfg.gradients(backend, rho, velocity=False)[1], grad_T)

    zero_scalar, zero_vector = np.zeros(cfg.n), np.zeros((cfg.n, dim))
    zero_tensor = np.zeros((cfg.n, dim, dim))
    equivalent = [
        (dict(heat_flux=None), dict(heat_flux=zero_vector)),
        (dict(tau_short=None), dict(tau_short=zero_tensor)),
        (dict(tau_long_root=None), dict(tau_long_root=zero_vector)),
        (dict(p_long=None, tau_long_root=None), dict(p_long=zero_scalar, tau_long_root=None)),
        (dict(av_alpha=0.0, sound_speed=None), dict(av_alpha=0.0)),
    ]
    for off, zero in equivalent:
        acc_off, dudt_off = cfg.rates(backend, rho, rho_long, **off)
        acc_zero, dudt_zero = cfg.rates(backend, rho, rho_long, **zero)
        np.testing.assert_array_equal(acc_off, acc_zero, err_msg=str(off))
        np.testing.assert_array_equal(dudt_off, dudt_zero, err_msg=str(off))


def test_unrequested_outputs_are_none(backend, make_config):
    cfg = make_config(2, 1, n=100).listed(backend)
    rho, rho_long, grad, lap = cfg.densities(backend, False, False)
    assert rho.shape == (cfg.n,) and rho_long is None and grad is None and lap is None
    rho, rho_long, grad, lap = cfg.densities(backend, True, False)
    assert rho_long.shape == (cfg.n,) and grad is None and lap is None
    assert cfg.gradients(backend, rho, False, False) == (None, None)
    grad_v, grad_T = backend.gradients(
        cfg.x, None, cfg.m, rho, cfg.T, cfg.box, cfg.periodic, cfg.offsets, cfg.nbrs,
        cfg.h, False, True,
    )
    assert grad_v is None and grad_T.shape == (cfg.n, 2)


def test_box_smaller_than_twice_the_cutoff_is_rejected(backend, make_config):
    cfg = make_config(3, walls=1).listed(backend)
    short_y = cfg.box.copy()
    short_y[1] = 2.0 * cfg.H - 0.1  # the z axis is a wall: any length is fine there
    with pytest.raises(ValueError, match="axis 1"):
        backend.neighbours(cfg.x * short_y / cfg.box, short_y, cfg.periodic, cfg.cutoff, "verlet")
    with pytest.raises(ValueError, match="axis 1"):
        backend.neighbours(cfg.x, cfg.box, cfg.periodic, 0.5 * cfg.box[1] + 0.01, "cells")
    with pytest.raises(ValueError, match="axis 1"):
        backend.densities(cfg.x, cfg.m, short_y, cfg.periodic, cfg.offsets, cfg.nbrs,
                          cfg.h, cfg.H, True, False)
    rho, rho_long = cfg.densities(backend, True, False)[:2]
    with pytest.raises(ValueError, match="axis 1"):
        cfg.rates(backend, rho, rho_long, box=short_y)
    short_h = cfg.box.copy()
    short_h[1] = 2.0 * cfg.h - 0.1
    with pytest.raises(ValueError, match="axis 1"):
        cfg.rates(backend, rho, rho_long, box=short_h, p_long=None, tau_long_root=None)
    with pytest.raises(ValueError, match="axis 1"):
        backend.gradients(cfg.x, cfg.v, cfg.m, rho, cfg.T, short_h, cfg.periodic,
                          cfg.offsets, cfg.nbrs, cfg.h, True, True)
    with pytest.raises(ValueError, match="axis 1"):
        backend.close_pairs(cfg.x, cfg.v, short_h, cfg.periodic, cfg.offsets, cfg.nbrs,
                            cfg.h)
    # a wall axis shorter than the cutoff is fine
    thin = cfg.box.copy()
    thin[2] = 1.0
    x = cfg.x.copy()
    x[:, 2] *= thin[2] / cfg.box[2]
    backend.neighbours(x, thin, cfg.periodic, cfg.cutoff, "cells")


def test_bad_input_is_rejected(backend, make_config):
    cfg = make_config(2, walls=1, n=50).listed(backend)
    x, box, per, off, nb = cfg.x, cfg.box, cfg.periodic, cfg.offsets, cfg.nbrs

    def dens(**changes):
        args = dict(x=x, m=cfg.m, box=box, periodic=per, offsets=off, nbrs=nb, h=cfg.h,
                    H=cfg.H, long_range=True, square_gradient=True)
        args.update(changes)
        return backend.densities(*args.values())

    with pytest.raises(ValueError, match="method"):
        backend.neighbours(x, box, per, cfg.cutoff, "octree")
    outside = x.copy()
    outside[3, 1] = box[1] + 0.5
    with pytest.raises(ValueError, match="outside the box"):
        backend.neighbours(outside, box, per, cfg.cutoff, "cells")
    for h in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="h must be positive"):
            dens(h=h)
    with pytest.raises(ValueError, match="H must be at least h"):
        dens(H=0.5 * cfg.h)
    with pytest.raises(ValueError, match="H must be at least h"):
        dens(H=0.5 * cfg.h, square_gradient=False)
    with pytest.raises(TypeError, match="float64"):
        dens(x=x.astype(np.float32))
    with pytest.raises(ValueError, match="shape"):
        dens(m=cfg.m[:-1])
    with pytest.raises(ValueError, match="columns"):
        dens(x=np.zeros((cfg.n, 4)))
    with pytest.raises(TypeError, match="int64"):
        dens(offsets=off.astype(np.int32))
    with pytest.raises(ValueError, match="offsets"):
        dens(offsets=off[:-1])

    rho, rho_long = dens(square_gradient=False)[:2]
    with pytest.raises(ValueError, match="H must be at least h"):
        cfg.rates(backend, rho, rho_long, H=0.5 * cfg.h)
    with pytest.raises(ValueError, match="sound_speed"):
        cfg.rates(backend, rho, rho_long, sound_speed=None)
    with pytest.raises(ValueError, match="tau_long_root"):
        cfg.rates(backend, rho, rho_long, p_long=None)
    with pytest.raises(ValueError, match="shape"):
        cfg.rates(backend, rho, rho_long, tau_short=cfg.tau_short[:, :1])
    with pytest.raises(ValueError, match="positive"):
        cfg.rates(backend, np.where(np.arange(cfg.n) == 5, 0.0, rho), rho_long)
    for threads in (0, -2):
        with pytest.raises(ValueError, match="at least 1"):
            backend.set_threads(threads)
