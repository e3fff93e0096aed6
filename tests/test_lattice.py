"""Lattice states (vdwsph.lattice): sites, spacing, periodic box, jitter."""

from __future__ import annotations

import numpy as np
import pytest

from vdwsph import lattice
from vdwsph.initial import lattice_positions


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_spacing_gives_the_density(dim: int) -> None:
    s = lattice.spacing(0.4, 0.8, dim)
    assert 0.4 / s**dim == pytest.approx(0.8, rel=1e-14)


def test_sites_are_cell_centres() -> None:
    x = lattice.sites((3, 2), 0.5)
    np.testing.assert_allclose(x, [[0.25, 0.25], [0.25, 0.75], [0.75, 0.25], [0.75, 0.75],
                                   [1.25, 0.25], [1.25, 0.75]], rtol=0, atol=1e-15)


def test_lattice_state_fills_its_periodic_box_at_rest() -> None:
    counts, s, m = (4, 3, 5), 0.7, 0.2
    state = lattice.lattice_state(counts, s, m)
    assert state.n == 60 and state.dim == 3
    np.testing.assert_array_equal(state.box, np.array(counts) * s)
    assert state.periodic.all()
    np.testing.assert_array_equal(state.x, lattice_positions(state.box, counts))
    assert not state.v.any() and not state.u.any()
    assert state.m.sum() / np.prod(state.box) == pytest.approx(m / s**3)


def test_jitter_is_seeded_bounded_and_wrapped() -> None:
    a = lattice.lattice_state((5, 5), 1.0, 1.0, jitter=0.6, seed=3)
    b = lattice.lattice_state((5, 5), 1.0, 1.0, jitter=0.6, seed=3)
    np.testing.assert_array_equal(a.x, b.x)
    assert ((a.x >= 0) & (a.x < a.box)).all()
    perfect = lattice.sites((5, 5), 1.0)
    d = a.x - perfect
    d -= a.box * np.rint(d / a.box)
    assert np.abs(d).max() <= 0.6 and np.abs(d).max() > 0.3
