"""The backend contract (docs/engine.md): every backend instance against one dense reference.

Each pass of every backend instance (NumPy, and each compiled backend on 1
and 2 threads) is checked against :class:`conftest.Dense`, an O(N^2)
evaluation over every pair, on random 2D and 3D configurations, periodic and
walled, with each kernel.  The term flags are not run in their full product
with the geometries: :func:`conftest.pairwise` picks cases in which every
two levels of every two factors meet, plus all terms on and all off.  The
per-particle passes are checked against the NumPy reference, whose formulas
are written out in the tests.  Then what holds for every backend: switching
a term off leaves the other results unchanged, bad input is rejected with
the same errors, and instances live side by side, also in two threads.
"""

from __future__ import annotations

import functools
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest
from conftest import (
    GEOMETRIES,
    GEOMETRY_IDS,
    KERNELS,
    OTHER_COEFFICIENTS,
    Dense,
    agree,
    case_id,
    pairwise,
    random_config,
)
from scenes_for_tests import TINY_SCENE

from vdwsph import backends
from vdwsph.backends import _checks as chk
from vdwsph.backends.numpy_backend import NumpyBackend
from vdwsph.terms import TERMS

GEOMETRY = dict(zip(GEOMETRY_IDS, GEOMETRIES, strict=True))


@functools.cache
def config(geometry: str, seed: int = 0, density: float = 0.7):
    """The random configuration of a geometry, with the NumPy backend's cell list."""
    dim, walls = GEOMETRY[geometry]
    return random_config(dim, walls, seed=seed, density=density).listed(NumpyBackend())


@functools.cache
def dense_densities(geometry: str, kernel: str, long_range: bool, square_gradient: bool):
    return Dense(config(geometry), kernel).densities(long_range, square_gradient)


# ---------------------------------------------------------------- kernel and neighbours


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel(instance, dim, kernel):
    from vdwsph import kernels

    h = 1.7
    r = np.concatenate([[0.0, h], np.linspace(0.0, 1.2 * h, 97)])
    w, dwdr = instance.kernel(r, h, dim, kernel)
    agree(w, kernels.value(r, h, dim, kernel))
    agree(dwdr, kernels.dwdr(r, h, dim, kernel))


@pytest.mark.parametrize("method", ["all_pairs", "cells"])
@pytest.mark.parametrize("geometry", GEOMETRY_IDS)
def test_neighbours(instance, geometry, method):
    cfg = config(geometry)
    offsets, nbrs = instance.neighbours(chk.neighbour_inputs(cfg.x, cfg.box, cfg.periodic,
                                                             cfg.cutoff, method))
    assert offsets.dtype == np.int64 and nbrs.dtype == np.int32
    assert offsets.shape == (cfg.n + 1,)
    rows = np.repeat(np.arange(cfg.n), np.diff(offsets))
    expected = Dense(cfg).pairs(cfg.cutoff)
    np.testing.assert_array_equal(np.column_stack([rows, nbrs]), expected)
    crossing = np.abs(cfg.x[expected[:, 0]] - cfg.x[expected[:, 1]]) > cfg.cutoff
    assert crossing.any(), "the configuration should have pairs across periodic boundaries"
    assert not crossing[:, ~cfg.periodic].any(), "no pair may cross a wall"


def test_neighbours_of_a_thin_wall_axis_and_of_tiny_systems(instance):
    """A wall axis shorter than the cutoff (one cell) and systems of one or two particles."""
    rng = np.random.default_rng(7)
    box = np.array([9.0, 8.0, 1.5])
    x = rng.uniform(0.0, 1.0, (200, 3)) * box
    periodic = np.array([True, True, False])
    for method in ("all_pairs", "cells"):
        got = instance.neighbours(chk.neighbour_inputs(x, box, periodic, 2.5, method))
        want = NumpyBackend().neighbours(chk.neighbour_inputs(x, box, periodic, 2.5, "cells"))
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        offsets, nbrs = instance.neighbours(chk.neighbour_inputs(x[:1], box, periodic, 2.5,
                                                                 method))
        assert offsets.tolist() == [0, 0] and nbrs.size == 0
        two = np.array([[0.2, 4.0, 0.5], [8.9, 4.0, 0.5]])  # 0.3 apart through the x boundary
        offsets, nbrs = instance.neighbours(chk.neighbour_inputs(two, box, periodic, 2.5,
                                                                 method))
        assert offsets.tolist() == [0, 1, 1] and nbrs.tolist() == [1]


def test_the_old_name_of_the_all_pairs_search_still_works(instance):
    cfg = config("3d-walls")
    with pytest.warns(DeprecationWarning, match="all_pairs"):
        a = chk.neighbour_inputs(cfg.x, cfg.box, cfg.periodic, cfg.cutoff, "verlet")
    assert a.method == "all_pairs"
    np.testing.assert_array_equal(instance.neighbours(a)[1], cfg.nbrs)


# ---------------------------------------------------------------- pair passes


BOTH = [False, True]
DENSITY_CASES = pairwise(
    {"geometry": GEOMETRY_IDS, "kernel": KERNELS, "long_range": BOTH, "square_gradient": BOTH},
    extra=[{"geometry": g, "kernel": "lucy", "long_range": on, "square_gradient": on}
           for g in GEOMETRY_IDS for on in BOTH])


@pytest.mark.parametrize("case", DENSITY_CASES, ids=case_id)
def test_densities(instance, case):
    cfg = config(case["geometry"])
    flags = case["long_range"], case["square_gradient"]
    got = instance.densities(cfg.density_inputs(*flags, kernel=case["kernel"]))
    want = dense_densities(case["geometry"], case["kernel"], *flags)
    for a, b in zip(got, want, strict=True):
        agree(a, b)


GRADIENT_CASES = pairwise(
    {"geometry": GEOMETRY_IDS, "kernel": KERNELS, "velocity": BOTH, "temperature": BOTH},
    extra=[{"geometry": g, "kernel": "lucy", "velocity": on, "temperature": on}
           for g in GEOMETRY_IDS for on in BOTH])


@pytest.mark.parametrize("case", GRADIENT_CASES, ids=case_id)
def test_gradients(instance, case):
    cfg = config(case["geometry"])
    rho = dense_densities(case["geometry"], case["kernel"], False, False)[0]
    flags = case["velocity"], case["temperature"]
    got = instance.gradients(cfg.gradient_inputs(rho, *flags, kernel=case["kernel"]))
    want = Dense(cfg, case["kernel"]).gradients(rho, *flags)
    for a, b in zip(got, want, strict=True):
        agree(a, b)


LONG = {"no-long": dict(p_long=None, tau_long_root=None), "p-long": dict(tau_long_root=None),
        "p+tau-long": {}}
VISCOSITY = {"no-av": dict(av_alpha=0.0, av_beta=0.0, sound_speed=None),
             "beta-av": dict(av_alpha=0.0, sound_speed=None), "alpha+beta-av": {}}
# The pair terms of the coefficient block besides Monaghan's: each a factor, on at its
# conftest.COEFFICIENT_VALUES or off (0).
COEFFICIENT_TERMS = {t.name: t.pair for t in TERMS
                     if t.pair and t.name != "artificial_viscosity"}
RATE_FACTORS = {"geometry": GEOMETRY_IDS, "kernel": KERNELS, "tau_short": BOTH,
                "long": list(LONG), "heat": BOTH, "viscosity": list(VISCOSITY),
                **{name: BOTH for name in COEFFICIENT_TERMS}}
RATE_CASES = pairwise(RATE_FACTORS, extra=[
    {"geometry": g, "kernel": "lucy", "tau_short": on, "long": "p+tau-long" if on else "no-long",
     "heat": on, "viscosity": "alpha+beta-av" if on else "no-av",
     **{name: on for name in COEFFICIENT_TERMS}}
    for g in GEOMETRY_IDS for on in BOTH])


def _rate_changes(case: dict) -> dict:
    changes = {**LONG[case["long"]], **VISCOSITY[case["viscosity"]]}
    if not case["tau_short"]:
        changes["tau_short"] = None
    if not case["heat"]:
        changes["heat_flux"] = None
    if COEFFICIENT_TERMS:
        changes["coefficients"] = {k: OTHER_COEFFICIENTS[k] if case[name] else 0.0
                                   for name, slots in COEFFICIENT_TERMS.items() for k in slots}
    return changes


@functools.cache
def dense_rates(key: str):
    case = {c["geometry"] + case_id(c): c for c in RATE_CASES}[key]
    rho, rho_long = dense_densities(case["geometry"], case["kernel"], True, False)[:2]
    return Dense(config(case["geometry"]), case["kernel"]).rates(rho, rho_long,
                                                                  **_rate_changes(case))


@pytest.mark.parametrize("case", RATE_CASES, ids=case_id)
def test_rates(instance, case):
    cfg = config(case["geometry"])
    rho, rho_long = dense_densities(case["geometry"], case["kernel"], True, False)[:2]
    got = instance.rates(cfg.rate_dataclass(rho, rho_long, case["kernel"],
                                            **_rate_changes(case)))
    want = dense_rates(case["geometry"] + case_id(case))
    for a, b in zip(got, want, strict=True):
        agree(a, b)


def test_the_pairwise_cases_cover_every_two_levels():
    for cases, factors in ((RATE_CASES, RATE_FACTORS),):
        for a, b in [(a, b) for a in factors for b in factors if a < b]:
            met = {(c[a], c[b]) for c in cases}
            assert met == {(x, y) for x in factors[a] for y in factors[b]}, (a, b)
    assert len(RATE_CASES) < 40  # instead of 4 x 4 x 2 x 3 x 2 x 3 = 576


@pytest.mark.parametrize("geometry", GEOMETRY_IDS)
def test_close_pairs(instance, geometry):
    cfg = config(geometry, density=0.9)
    got = instance.close_pairs(chk.close_pair_inputs(cfg.x, cfg.v, cfg.box, cfg.periodic,
                                                     cfg.offsets, cfg.nbrs, 0.6))
    want = Dense(cfg).close_pairs(0.6)
    assert want[0].size > 0
    for a, b in zip(got, want, strict=True):
        assert a.dtype == np.int32
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- per-particle passes


@pytest.fixture
def particles():
    """5000 particles (above the size where the compiled passes go parallel), a few outside."""
    rng = np.random.default_rng(11)
    n = 5000
    box = np.array([30.0, 20.0, 25.0])
    x = rng.uniform(0.0, 1.0, (n, 3)) * box
    x[::97] += rng.normal(0.0, 3.0, (len(x[::97]), 3))  # some outside the box
    v, acc = rng.normal(0.0, 3.0, (n, 3)), rng.normal(0.0, 1e4, (n, 3))
    u, dudt = rng.uniform(1.0, 2.0, n), rng.normal(0.0, 1e3, n)
    periodic = np.array([True, False, True])
    return box, periodic, x, v, u, acc, dudt


def test_boundaries(instance, particles):
    box, periodic, x, v, *_ = particles
    got_x, got_v = x.copy(), v.copy()
    assert instance.boundaries(got_x, got_v, box, periodic) == -1
    # periodic axes wrap as np.mod; walls mirror the coordinate and reverse the velocity
    want_x, want_v = x.copy(), v.copy()
    for a in range(3):
        if periodic[a]:
            want_x[:, a] = np.mod(x[:, a], box[a])
        else:
            out = (x[:, a] < 0) | (x[:, a] > box[a])
            want_x[:, a] = np.where(x[:, a] < 0, -x[:, a],
                                    np.where(x[:, a] > box[a], 2 * box[a] - x[:, a], x[:, a]))
            want_v[out, a] *= -1
    np.testing.assert_array_equal(got_x, want_x)
    np.testing.assert_array_equal(got_v, want_v)
    far = x.copy()
    far[4000, 1] = 3.0 * box[1]  # mirrored once it is still outside
    far[4100, 0] = np.nan
    assert instance.boundaries(far, v.copy(), box, periodic) == 4000 * 3 + 1


def test_first_nonfinite(instance, particles):
    *_, acc, dudt = particles
    assert instance.first_nonfinite(acc, dudt) == -1
    bad_acc, bad_dudt = acc.copy(), dudt.copy()
    bad_acc[3001, 2] = np.inf
    bad_dudt[4000] = np.nan
    assert instance.first_nonfinite(bad_acc, bad_dudt) == 3001
    bad_dudt[40] = -np.inf
    assert instance.first_nonfinite(bad_acc, bad_dudt) == 40


def test_kicks_drift_and_end_of_step(instance, particles):
    box, periodic, x, v, u, acc, dudt = particles
    np.mod(x, box, out=x)
    dt, half = 1e-3, 5e-4
    out = [np.empty_like(a) for a in (x, v, u, v, u)]
    assert instance.drift_step(x, v, u, acc, dudt, dt, box, periodic, *out) == -1
    x_new, v_new, u_new, v_pred, u_pred = out
    want_v = v + half * acc
    want_x = x + dt * want_v
    NumpyBackend().boundaries(want_x, want_v, box, periodic)
    tight = dict(rtol=1e-15, atol=1e-12)  # a fused multiply-add may round once instead of twice
    np.testing.assert_allclose(v_new, want_v, **tight)
    np.testing.assert_allclose(x_new, want_x, **tight)
    np.testing.assert_allclose(u_new, u + half * dudt, **tight)
    np.testing.assert_allclose(v_pred, want_v + half * acc, **tight)
    np.testing.assert_allclose(u_pred, u_new + half * dudt, **tight)

    kicked = [np.empty_like(v), np.empty_like(u)]
    instance.kick(v, u, acc, dudt, half, *kicked)
    np.testing.assert_allclose(kicked[0], v + half * acc, **tight)
    np.testing.assert_allclose(kicked[1], u + half * dudt, **tight)

    end = [np.empty_like(a) for a in (x, v, u)]
    instance.end_step(x_new, v_new, u_new, acc, dudt, half, *end)
    np.testing.assert_array_equal(end[0], x_new)
    np.testing.assert_allclose(end[1], v_new + half * acc, **tight)
    np.testing.assert_allclose(end[2], u_new + half * dudt, **tight)


def test_max_displacement2(instance, particles):
    box, _, x, *_ = particles
    np.mod(x, box, out=x)
    moved = x + np.random.default_rng(2).normal(0.0, 0.1, x.shape)
    moved[7, 0] += box[0]  # a periodic wrap is no move
    d = moved - x
    d -= box * np.rint(d / box)
    assert instance.max_displacement2(moved, x, box) == pytest.approx(
        float((d * d).sum(axis=1).max()), rel=1e-15)
    moved[9, 1] = np.nan
    assert np.isnan(instance.max_displacement2(moved, x, box))


def test_bounce(instance):
    rng = np.random.default_rng(5)
    box, periodic = np.array([6.0, 6.0, 6.0]), np.array([True, True, False])
    x = rng.uniform(0.0, 6.0, (40, 3))
    v, m = rng.normal(0.0, 1.0, (40, 3)), rng.uniform(0.5, 1.5, 40)
    i = np.array([0, 1, 0, 5, 7, 5], np.int32)
    j = np.array([1, 2, 3, 6, 8, 6], np.int32)
    v_got, v_want = v.copy(), v.copy()
    got = instance.bounce(x, v_got, m, box, periodic, i, j)
    want = NumpyBackend().bounce(x, v_want, m, box, periodic, i, j)
    np.testing.assert_array_equal(got[0], want[0])
    for a, b in zip((v_got, *got[1:]), (v_want, *want[1:]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)
    # momentum and kinetic energy are kept
    np.testing.assert_allclose((m[:, None] * v_got).sum(0), (m[:, None] * v).sum(0), atol=1e-12)
    np.testing.assert_allclose((m * (v_got**2).sum(1)).sum(), (m * (v**2).sum(1)).sum())


def test_eos_and_pressure_parts(instance):
    from vdwsph import eos

    rng = np.random.default_rng(4)
    n, dim = 4000, 3
    rho, rho_l = rng.uniform(0.1, 1.5, n), rng.uniform(0.1, 1.5, n)
    u = rng.uniform(2.0, 5.0, n)
    args = (3.0, 0.5, 1.0, 1.5)
    got, want = instance.eos(rho, rho_l, u, *args), eos.update_numpy(rho, rho_l, u, *args)
    for name in ("temperature", "p_rep", "p_coh", "sound_speed"):
        agree(getattr(got, name), getattr(want, name), 1e-14)
    assert got.bad == want.bad
    grad_v = rng.normal(size=(n, dim, dim))
    grad_l, lap_l = rng.normal(size=(n, dim)), rng.normal(size=n)
    for terms in ((0.3, 0.2, 0.1, True), (0.0, 0.0, 0.0, True), (0.3, 0.0, 0.0, False)):
        got = instance.pressure_parts(want.p_rep, want.p_coh, rho_l, grad_v, grad_l, lap_l,
                                      *terms)
        ref = eos.pressure_parts_numpy(want.p_rep, want.p_coh, rho_l, grad_v, grad_l, lap_l,
                                       *terms)
        for a, b in zip(got, ref, strict=True):
            agree(a, b, 1e-14)


# ---------------------------------------------------------------- every backend


def test_switching_a_term_off_leaves_the_others_unchanged(instance):
    cfg = config("2d-walls")
    dens = {flags: instance.densities(cfg.density_inputs(*flags))
            for flags in [(False, False), (False, True), (True, False), (True, True)]}
    for rho, *_ in dens.values():
        np.testing.assert_array_equal(rho, dens[True, True][0])
    np.testing.assert_array_equal(dens[True, False][1], dens[True, True][1])
    for k in (2, 3):
        np.testing.assert_array_equal(dens[False, True][k], dens[True, True][k])

    rho, rho_long = dens[True, True][:2]
    grad_v, grad_T = instance.gradients(cfg.gradient_inputs(rho))
    np.testing.assert_array_equal(
        instance.gradients(cfg.gradient_inputs(rho, temperature=False))[0], grad_v)
    np.testing.assert_array_equal(
        instance.gradients(cfg.gradient_inputs(rho, velocity=False))[1], grad_T)
    assert instance.gradients(cfg.gradient_inputs(rho, False, False)) == (None, None)

    n, dim = cfg.n, cfg.dim
    equivalent = [
        (dict(heat_flux=None), dict(heat_flux=np.zeros((n, dim)))),
        (dict(tau_short=None), dict(tau_short=np.zeros((n, dim, dim)))),
        (dict(tau_long_root=None), dict(tau_long_root=np.zeros((n, dim)))),
        (dict(p_long=None, tau_long_root=None), dict(p_long=np.zeros(n), tau_long_root=None)),
        (dict(av_alpha=0.0, sound_speed=None), dict(av_alpha=0.0)),
    ]
    for off, zero in equivalent:
        got_off = instance.rates(cfg.rate_dataclass(rho, rho_long, **off))
        got_zero = instance.rates(cfg.rate_dataclass(rho, rho_long, **zero))
        for a, b in zip(got_off, got_zero, strict=True):
            np.testing.assert_array_equal(a, b, err_msg=str(off))


def test_unrequested_outputs_are_none(instance):
    cfg = config("2d-walls")
    rho, rho_long, grad, lap = instance.densities(cfg.density_inputs(False, False))
    assert rho.shape == (cfg.n,) and rho_long is None and grad is None and lap is None
    rho, rho_long, grad, lap = instance.densities(cfg.density_inputs(True, False))
    assert rho_long.shape == (cfg.n,) and grad is None and lap is None
    grad_v, grad_T = instance.gradients(chk.gradient_inputs(
        cfg.x, None, cfg.m, rho, cfg.T, cfg.box, cfg.periodic, cfg.offsets, cfg.nbrs,
        cfg.h, False, True))
    assert grad_v is None and grad_T.shape == (cfg.n, 2)


def test_a_box_shorter_than_twice_the_cutoff_is_rejected():
    cfg = config("3d-walls")
    short_y = cfg.box.copy()
    short_y[1] = 2.0 * cfg.H - 0.1  # the z axis is a wall: any length is fine there
    with pytest.raises(ValueError, match="axis 1"):
        chk.neighbour_inputs(cfg.x * short_y / cfg.box, short_y, cfg.periodic, cfg.cutoff,
                             "all_pairs")
    with pytest.raises(ValueError, match="axis 1"):
        chk.density_inputs(cfg.x, cfg.m, short_y, cfg.periodic, cfg.offsets, cfg.nbrs,
                           cfg.h, cfg.H, True, False)
    rho, rho_long = dense_densities("3d-walls", "lucy", True, False)[:2]
    with pytest.raises(ValueError, match="axis 1"):
        cfg.rate_dataclass(rho, rho_long, box=short_y)
    short_h = cfg.box.copy()
    short_h[1] = 2.0 * cfg.h - 0.1
    with pytest.raises(ValueError, match="axis 1"):
        cfg.rate_dataclass(rho, rho_long, box=short_h, p_long=None, tau_long_root=None)
    with pytest.raises(ValueError, match="axis 1"):
        chk.gradient_inputs(cfg.x, cfg.v, cfg.m, rho, cfg.T, short_h, cfg.periodic,
                            cfg.offsets, cfg.nbrs, cfg.h, True, True)
    with pytest.raises(ValueError, match="axis 1"):
        chk.close_pair_inputs(cfg.x, cfg.v, short_h, cfg.periodic, cfg.offsets, cfg.nbrs,
                              cfg.h)
    thin = cfg.box.copy()  # a wall axis shorter than the cutoff is fine
    thin[2] = 1.0
    x = cfg.x.copy()
    x[:, 2] *= thin[2] / cfg.box[2]
    chk.neighbour_inputs(x, thin, cfg.periodic, cfg.cutoff, "cells")


def test_bad_input_is_rejected():
    cfg = random_config(2, walls=1, n=50).listed(NumpyBackend())
    x, box, per, off, nb = cfg.x, cfg.box, cfg.periodic, cfg.offsets, cfg.nbrs

    def dens(**changes):
        args = dict(x=x, m=cfg.m, box=box, periodic=per, offsets=off, nbrs=nb, h=cfg.h,
                    H=cfg.H, long_range=True, square_gradient=True)
        args.update(changes)
        return chk.density_inputs(*args.values())

    with pytest.raises(ValueError, match="neighbour method"):
        chk.neighbour_inputs(x, box, per, cfg.cutoff, "octree")
    outside = x.copy()
    outside[3, 1] = box[1] + 0.5
    with pytest.raises(ValueError, match="outside the box"):
        chk.neighbour_inputs(outside, box, per, cfg.cutoff, "cells")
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
    rho, rho_long = NumpyBackend().densities(dens(square_gradient=False))[:2]
    with pytest.raises(ValueError, match="H must be at least h"):
        cfg.rate_dataclass(rho, rho_long, H=0.5 * cfg.h)
    with pytest.raises(ValueError, match="sound_speed"):
        cfg.rate_dataclass(rho, rho_long, sound_speed=None)
    with pytest.raises(ValueError, match="tau_long_root"):
        cfg.rate_dataclass(rho, rho_long, p_long=None)
    with pytest.raises(ValueError, match="shape"):
        cfg.rate_dataclass(rho, rho_long, tau_short=cfg.tau_short[:, :1])
    with pytest.raises(ValueError, match="positive"):
        cfg.rate_dataclass(np.where(np.arange(cfg.n) == 5, 0.0, rho), rho_long)
    with pytest.raises(ValueError, match="numerics.av_beta must not be negative"):
        cfg.rate_dataclass(rho, rho_long, av_beta=-1.0)
    with pytest.raises(ValueError, match="unknown pair coefficient.*friction"):
        cfg.rate_dataclass(rho, rho_long, coefficients={"friction": 1.0})
    with pytest.raises(ValueError, match="given twice"):
        cfg.rate_dataclass(rho, rho_long, coefficients={"av_alpha": 1.0})
    with pytest.raises(ValueError, match="coefficient block must be float64"):
        cfg.rate_dataclass(rho, rho_long, av_alpha=0.0, av_beta=0.0,
                           coefficients=np.zeros(len(chk.coefficient_block()) + 1))


@pytest.mark.parametrize("name", [n for n in backends.available() if n != "numpy"])
def test_the_compiled_rate_passes_refuse_a_block_longer_than_they_read(name):
    """A block longer than the compiled pair terms read (a registry ahead of the build)."""
    cfg = random_config(3, n=300).listed(NumpyBackend())
    rho, rho_long = NumpyBackend().densities(cfg.density_inputs(True, False))[:2]
    a = cfg.rate_dataclass(rho, rho_long)
    be = backends.create(name, 1)
    be.rates(a)
    a.coefficients = np.zeros(17)
    with pytest.raises(ValueError, match="pair coefficients|coefficient block has 17"):
        be.rates(a)


@pytest.mark.parametrize("name", backends.available())
def test_create_checks_its_arguments(name):
    be = backends.create(name, threads=3)
    assert be.name == name and be.threads == 3 and "threads=3" in repr(be)
    assert backends.create(be) is be
    for threads in (0, -2):
        with pytest.raises(ValueError, match="at least 1"):
            backends.create(name, threads=threads)
    with pytest.raises(TypeError, match="integer"):
        be.threads = 1.5
    with pytest.raises(ValueError, match="unknown backend"):
        backends.create("fortan")
    assert backends.NAMES[0] == "numpy" and set(backends.available()) <= set(backends.NAMES)


@pytest.mark.skipif(not [b for b in backends.available() if b != "numpy"],
                    reason="needs a compiled backend")
@pytest.mark.parametrize("dim", [2, 3])
def test_thread_counts_agree(dim):
    """Above the size where the per-particle loops around the passes go parallel too."""
    cfg = random_config(dim, walls=1, n=2500, density=0.9).listed(NumpyBackend())
    for name in [b for b in backends.available() if b != "numpy"]:
        results = []
        for threads in (1, 2):
            be = backends.create(name, threads=threads)
            dens = be.densities(cfg.density_inputs())
            grads = be.gradients(cfg.gradient_inputs(dens[0]))
            results.append((*dens, *grads, *be.rates(cfg.rate_dataclass(dens[0], dens[1]))))
        for a, b in zip(*results, strict=True):
            agree(a, b)


# ---------------------------------------------------------------- instances side by side

SCENE = TINY_SCENE.format(backend="numpy", integrator="heun")

RUNS = [("numpy", 1), ("numpy", 2)] + [(b, t) for b in backends.available() if b != "numpy"
                                       for t in (1, 2)]


def _run(name: str, threads: int, steps: int = 4) -> bytes:
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import parse_scene

    sim = simulation_from_scene(parse_scene(SCENE), name, threads)
    assert sim.model.backend.name == name and sim.model.backend.threads == threads
    sim.run(steps)
    s = sim.state
    return s.x.tobytes() + s.v.tobytes() + s.u.tobytes()


@functools.cache
def solo(name: str, threads: int) -> bytes:
    return _run(name, threads)


def test_models_with_different_backends_and_threads_in_one_process():
    """Runs made in turns, with every backend and thread count, give their solo bits."""
    alone = {run: solo(*run) for run in RUNS}
    again = {run: _run(*run) for run in reversed(RUNS)}
    for run in RUNS:
        assert again[run] == alone[run], run


@pytest.mark.skipif(len(RUNS) < 3, reason="needs a compiled backend")
def test_models_in_two_python_threads_at_once():
    """Two models stepped in two Python threads at once give their solo bits."""
    compiled = [r for r in RUNS if r[0] != "numpy"]
    pairs = [(compiled[0], compiled[-1]), (("numpy", 1), compiled[1])]
    for pair in pairs:
        results: dict = {}

        def work(run, results=results):
            results[run] = _run(*run)

        workers = [threading.Thread(target=work, args=(run,)) for run in pair]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        for run in pair:
            assert results[run] == solo(*run), run


def test_the_numpy_backend_runs_a_scene_without_compiled_code(tmp_path):
    """With every compiled module of vdwsph made unimportable, a numpy scene still runs."""
    script = textwrap.dedent(f"""
        import importlib.abc, sys

        class Blocker(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.startswith("vdwsph._") and name != "vdwsph._build":
                    raise ImportError(f"compiled module {{name}} blocked")
                return None

        sys.meta_path.insert(0, Blocker())
        from vdwsph.runner import simulation_from_scene
        from vdwsph.scene import parse_scene

        scene = parse_scene({SCENE!r}, overrides=["numerics.integrator='heun'"])
        sim = simulation_from_scene(scene, "numpy", 1)
        sim.run(3)
        loaded = sorted(m for m in sys.modules if m.startswith("vdwsph._"))
        print("steps", sim.state.step, "compiled", loaded)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "steps 3 compiled []" in out.stdout
