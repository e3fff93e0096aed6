"""The pair store: rates from the density pass's kept pairs are the same bits as without."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import positional

from vdwsph import backends
from vdwsph.backends.pair_store import PairStore

COMPILED = [b for b in ("cython", "fortran") if b in backends.available()]
H_SHORT, H_LONG, SKIN = 1.0, 2.0, 0.3


def random_system(dim: int, walls: int, seed: int = 0, n: int = 120):
    rng = np.random.default_rng([dim, walls, seed])
    box = np.full(dim, 2.0 * (H_LONG + SKIN) + 0.5)
    periodic = np.arange(dim) < dim - walls
    x = rng.uniform(0.0, 1.0, (n, dim)) * box
    return dict(
        x=x, v=rng.normal(size=(n, dim)), m=rng.uniform(0.3, 0.9, n), box=box,
        periodic=periodic, p=rng.uniform(0.5, 5.0, n), p_long=-rng.uniform(1.0, 9.0, n),
        tau=rng.normal(size=(n, dim, dim)), tau_long_root=rng.normal(size=(n, dim)),
        J=rng.normal(size=(n, dim)), c=rng.uniform(1.0, 3.0, n),
    )


@pytest.mark.parametrize("backend", COMPILED)
@pytest.mark.parametrize(("dim", "walls"), [(2, 0), (2, 1), (3, 0), (3, 2)])
@pytest.mark.parametrize("long", ["none", "p", "p+tau"])
@pytest.mark.parametrize("threads", [1, 2])
def test_rates_from_the_store_are_the_same_bits(backend, dim, walls, long, threads):
    _check_store(positional(backend, threads), dim, walls, long)


def _check_store(be, dim: int, walls: int, long: str) -> None:
    s = random_system(dim, walls)
    x, box, per = s["x"], s["box"], s["periodic"]
    radius = (H_LONG if long != "none" else H_SHORT) + SKIN
    offsets, nbrs = be.neighbours(x, box, per, radius, "cells")
    long_range, sg = long != "none", long == "p+tau"
    store = PairStore.for_list(len(x), int(offsets[-1]))
    plain = be.densities(x, s["m"], box, per, offsets, nbrs, H_SHORT, H_LONG, long_range, sg)
    kept = be.densities(x, s["m"], box, per, offsets, nbrs, H_SHORT, H_LONG, long_range, sg,
                        store=store)
    for a, b in zip(plain, kept, strict=True):
        assert (a is None and b is None) or a.tobytes() == b.tobytes()
    assert store.holds(x, nbrs, H_SHORT, H_LONG if long_range else H_SHORT, long_range)
    rho, rho_long = plain[0], plain[1]
    args = (x, s["v"], s["m"], rho, rho_long, s["p"], s["tau"],
            s["p_long"] if long_range else None, s["tau_long_root"] if sg else None, s["J"], s["c"],
            box, per, offsets, nbrs, H_SHORT, H_LONG, 0.7, 0.3)
    acc, dudt = be.rates(*args)
    acc_s, dudt_s = be.rates(*args, store=store)
    assert acc.tobytes() == acc_s.tobytes() and dudt.tobytes() == dudt_s.tobytes()
    # The kept pairs are exactly those of the list inside the longest support in use.
    dx = x[:, None, :] - x[None, :, :]
    dx[..., per] -= box[per] * np.rint(dx[..., per] / box[per])
    support = H_LONG if long_range or sg else H_SHORT
    inside = (dx**2).sum(-1) < support**2
    expected = [int(np.count_nonzero(inside[i, i + 1:])) for i in range(len(x))]
    np.testing.assert_array_equal(store.counts, expected)


@pytest.mark.parametrize("backend", COMPILED)
def test_a_store_from_other_positions_or_supports_is_not_used(backend):
    be = positional(backend)
    s = random_system(3, 0, seed=4)
    x, box, per = s["x"], s["box"], s["periodic"]
    offsets, nbrs = be.neighbours(x, box, per, H_LONG + SKIN, "cells")
    store = PairStore.for_list(len(x), int(offsets[-1]))
    rho, rho_long, _, _ = be.densities(x, s["m"], box, per, offsets, nbrs, H_SHORT, H_LONG,
                                       True, False, store=store)
    moved = x.copy()
    moved[0] = (moved[0] + 0.05) % box
    assert not store.holds(moved, nbrs, H_SHORT, H_LONG, True)
    assert not store.holds(x, nbrs, H_SHORT, 1.5, True)
    assert not store.holds(x, nbrs, H_SHORT, H_LONG, False)
    args = (s["v"], s["m"], rho, rho_long, s["p"], None, s["p_long"], None, None, None,
            box, per, offsets, nbrs, H_SHORT, H_LONG, 0.0, 0.0)
    # At the moved positions the store is ignored: the result is that of a fresh gather.
    acc_s, _ = be.rates(moved, *args, store=store)
    acc, _ = be.rates(moved, *args)
    assert acc.tobytes() == acc_s.tobytes()
    # A store too small for the list is not filled.
    small = PairStore.for_list(len(x), int(offsets[-1]) // 2)
    be.densities(x, s["m"], box, per, offsets, nbrs, H_SHORT, H_LONG, True, False, store=small)
    assert small.filled_for is None


def test_model_keeps_a_store_only_within_its_budget():
    from vdwsph import Model, water

    s = random_system(3, 0, seed=2)
    from vdwsph.state import State

    n = len(s["x"])  # light particles: random positions stay far below rho b = 1
    state = State(s["x"], s["v"], np.full(n, 1e5), np.full(n, 0.02), s["box"], s["periodic"])
    backend = COMPILED[0] if COMPILED else "numpy"
    kept = Model(water(), H_SHORT, H_LONG, backend=backend)
    kept.evaluate(state)
    assert kept._store is not None and kept._store.filled_for is not None
    lean = Model(water(), H_SHORT, H_LONG, backend=backend, pair_store_bytes=0)
    lean.evaluate(state)
    assert lean._store is None
    a, b = kept.evaluate(state), lean.evaluate(state)
    assert a.acc.tobytes() == b.acc.tobytes() and a.dudt.tobytes() == b.dudt.tobytes()
