"""The compiled per-particle passes of a step on several threads: the same bits as on one.

Kicks, boundaries, the finite check and the rebuild test split the particles
into one block per thread above a few thousand particles (vdwsph/_blocks.pxd).
Each must give what one thread gives, and the searches the lowest index.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdwsph import backends
from vdwsph.integrate import apply_boundaries, apply_boundaries_numpy

_advance = pytest.importorskip("vdwsph._advance")
_neighbours = pytest.importorskip("vdwsph._neighbours")


def compiled(threads: int):
    """A compiled backend on ``threads`` threads: its per-particle passes are these loops."""
    return backends.create([b for b in backends.available() if b != "numpy"][0], threads)

N = 5000  # above the size where the passes go parallel
THREADS = [2, 3]


@pytest.fixture
def system():
    rng = np.random.default_rng(11)
    box = np.array([30.0, 20.0, 25.0])
    x = rng.uniform(0.0, 1.0, (N, 3)) * box
    v, acc = rng.normal(0.0, 3.0, (N, 3)), rng.normal(0.0, 1e4, (N, 3))
    u, dudt = rng.uniform(1.0, 2.0, N), rng.normal(0.0, 1e3, N)
    return box, x, v, acc, u, dudt


@pytest.mark.parametrize("threads", THREADS)
def test_kicks_give_the_bits_of_one_thread(system, threads) -> None:
    _, x, v, acc, u, dudt = system
    one = [np.empty_like(a) for a in (x, v, u)]
    many = [np.empty_like(a) for a in (x, v, u)]
    _advance.kick_drift(x, v, u, acc, dudt, 1e-3, *one)
    _advance.kick_drift(x, v, u, acc, dudt, 1e-3, *many, threads)
    for a, b in zip(one, many, strict=True):
        np.testing.assert_array_equal(a, b)
    _advance.kick(v, u, acc, dudt, 5e-4, one[1], one[2])
    _advance.kick(v, u, acc, dudt, 5e-4, many[1], many[2], threads)
    for a, b in zip(one[1:], many[1:], strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("threads", THREADS)
def test_boundaries_match_the_reference_and_find_the_first_escape(system, threads) -> None:
    box, x, v, _, _, _ = system
    periodic = np.array([True, False, True])
    x = x + np.random.default_rng(3).normal(0.0, 2.0, x.shape)  # some outside on every axis
    want_x, want_v = x.copy(), v.copy()
    apply_boundaries_numpy(want_x, want_v, box, periodic)
    got_x, got_v = x.copy(), v.copy()
    assert apply_boundaries(got_x, got_v, box, periodic, compiled(threads)) == -1
    np.testing.assert_array_equal(got_x, want_x)
    np.testing.assert_array_equal(got_v, want_v)
    # A wall coordinate mirrored still outside the box is an escape: the
    # first in index order, whichever block it falls in.
    x[N - 3, 1] = 3.5 * box[1]
    assert apply_boundaries(x.copy(), v.copy(), box, periodic, compiled(threads)) == (N - 3) * 3 + 1
    x[7, 1] = -2.5 * box[1]
    assert apply_boundaries(x.copy(), v.copy(), box, periodic, compiled(threads)) == 7 * 3 + 1
    assert apply_boundaries(x.copy(), v.copy(), box, periodic) == 7 * 3 + 1



@pytest.mark.parametrize("threads", [1, *THREADS])
def test_fused_step_passes_give_the_bits_of_the_passes_in_turn(system, threads) -> None:
    box, x, v, acc, u, dudt = system
    periodic = np.array([True, False, True])
    dt = 2e-3  # moves some particles across every face
    want = [np.empty_like(a) for a in (x, v, u)]
    _advance.kick_drift(x, v, u, acc, dudt, dt, *want)
    assert apply_boundaries(want[0], want[1], box, periodic) == -1
    want_pred = np.empty_like(v), np.empty_like(u)
    _advance.kick(want[1], want[2], acc, dudt, 0.5 * dt, *want_pred)
    assert np.any(want[1] != v + 0.5 * dt * acc)  # some velocities were reflected

    got = [np.empty_like(a) for a in (x, v, u)]
    got_pred = np.empty_like(v), np.empty_like(u)
    flags = periodic.view(np.uint8)
    assert _advance.drift_step(x, v, u, acc, dudt, dt, box, flags, *got, *got_pred,
                               threads) == -1
    for a, b in zip([*want, *want_pred], [*got, *got_pred], strict=True):
        np.testing.assert_array_equal(b, a)

    # The first escape in index order, whichever block it falls in.
    far = x.copy()
    far[N - 5, 1] = 4.0 * box[1]
    far[9, 1] = -3.0 * box[1]
    assert _advance.drift_step(far, v, u, acc, dudt, dt, box, flags, *got, *got_pred,
                               threads) == 9 * 3 + 1

    # The last kick with the new positions copied.
    end = [np.empty_like(a) for a in (x, v, u)]
    _advance.end_step(got[0], got[1], got[2], acc, dudt, 0.5 * dt, *end, threads)
    np.testing.assert_array_equal(end[0], got[0])
    kicked = np.empty_like(v), np.empty_like(u)
    _advance.kick(got[1], got[2], acc, dudt, 0.5 * dt, *kicked)
    np.testing.assert_array_equal(end[1], kicked[0])
    np.testing.assert_array_equal(end[2], kicked[1])

@pytest.mark.parametrize("threads", [1, *THREADS])
def test_finite_check_finds_the_first_non_finite_particle(system, threads) -> None:
    _, _, _, acc, _, dudt = system
    acc, dudt = acc.copy(), dudt.copy()
    assert _advance.first_nonfinite(acc, dudt, threads) == -1
    acc[N - 2, 2] = np.inf
    assert _advance.first_nonfinite(acc, dudt, threads) == N - 2
    dudt[3001] = np.nan
    assert _advance.first_nonfinite(acc, dudt, threads) == 3001
    acc[40, 0] = -np.inf
    assert _advance.first_nonfinite(acc, dudt, threads) == 40
    # Finite values whose sum would overflow are not flagged.
    big = np.full((N, 3), 1e308)
    assert _advance.first_nonfinite(big, np.full(N, 1e308), threads) == -1


@pytest.mark.parametrize("threads", THREADS)
def test_rebuild_test_gives_the_largest_move_of_one_thread(system, threads) -> None:
    box, x_ref, _, _, _, _ = system
    x = x_ref + np.random.default_rng(4).normal(0.0, 0.1, x_ref.shape)
    x[N - 1] += [0.9, 0.0, 0.0]  # the largest move, in the last block
    x[::13] += box  # periodic wraps: no move
    one = _neighbours.max_displacement2(x, x_ref, box)
    assert one == pytest.approx(0.9**2, rel=0.5)
    assert _neighbours.max_displacement2(x, x_ref, box, threads) == one
    x[N // 2, 1] = np.nan
    assert math.isnan(_neighbours.max_displacement2(x, x_ref, box, threads))
