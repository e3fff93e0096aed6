"""The strain validation case: its machinery (fast), the measurement itself in validation/."""

from __future__ import annotations

import numpy as np
import pytest

from validation.strain import StrainSetup, _stretch, run_strain
from vdwsph.state import State


def test_stretch_preserves_volume_and_maps_affinely():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 5, (20, 3))
    s = State(x.copy(), np.zeros_like(x), np.zeros(20), np.ones(20), np.full(3, 5.0),
              np.ones(3, bool))
    _stretch(s, 0.02)
    assert np.prod(s.box) == pytest.approx(125.0, rel=1e-14)
    np.testing.assert_allclose(s.x / x, np.broadcast_to([1.02, 1 / 1.02, 1.0], x.shape),
                               rtol=1e-15)


def test_zero_strain_gives_exactly_zero_stress_difference():
    """Both branches start from the same state; without a stretch they are the same run."""
    setup = StrainSetup("zero", dim=2, side=14, mass=0.832, h=2.0, H=4.0, T=0.7,
                        equilibrate=20, steps=40, every=20, strain=0.0, threads=1)
    run = run_strain(setup, log=None)
    assert np.all(run.dN == 0.0)
    assert np.all(np.isfinite(run.N_ref)) and np.any(run.N_ref != 0.0)


def test_stretch_shows_as_an_instantaneous_stress():
    """A 2% stretch of a dense liquid raises P_yy over P_xx at once (G_0 > 0, finite)."""
    setup = StrainSetup("2D", dim=2, side=14, mass=0.832, h=2.0, H=4.0, T=0.7,
                        equilibrate=20, steps=20, every=20, threads=1)
    run = run_strain(setup, log=None)
    assert run.G0 > 0 and np.isfinite(run.G0)
