"""Reduced coexistence validation: a 2D slab's bulk densities against the binodal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from validation.coexistence import coexistence, smoothing_gradient_coefficient
from validation.record import Context
from validation.slabs import SlabFrames, SlabSetup, bulk_densities, region_weights, scene_text
from vdwsph import water


def test_slab_at_t07_reaches_the_binodal(tmp_path: Path) -> None:
    result = coexistence(Context("test", tmp_path, 1, verbose=False))
    assert result.checks, "the case made no comparison"
    assert result.passed, result.failures()
    assert (tmp_path / "coexistence_binodal.png").stat().st_size > 10_000


@pytest.mark.parametrize("dim, closed_form", [(3, 1 / 12), (2, 5 / 56)])
def test_smoothing_gradient_coefficient_is_a_second_moment_of_lucy(
    dim: int, closed_form: float
) -> None:
    # <r^2> of Lucy's kernel: H^2/4 in 3D and 5 H^2/28 in 2D, so a <r^2>/d = a H^2 * closed_form
    a, H = 2.0, 3.0
    assert smoothing_gradient_coefficient(a, H, dim) == pytest.approx(a * H * H * closed_form,
                                                                       rel=1e-7)


def test_region_weights_ramp_smoothly_between_regions() -> None:
    d = np.linspace(0.0, 10.0, 1001)
    inside = region_weights(d, 5.0, 1.0, True)
    assert inside[d < 4.0] == pytest.approx(1.0) and inside[d > 6.0] == pytest.approx(0.0)
    np.testing.assert_allclose(inside + region_weights(d, 5.0, 1.0, False), 1.0)
    assert np.all(np.diff(inside) <= 1e-15)


def test_densities_of_an_ideal_profile_are_exact() -> None:
    # Particles filling the liquid and vapour regions uniformly (many layers, random z) give
    # the mass per volume of each region to sampling accuracy.
    rng = np.random.default_rng(3)
    setup = SlabSetup.centred(0.7, 2, slab_width=10.0, vapour=30.0, transverse=10.0)
    n_l, n_v = 200_000, 20_000
    z = np.concatenate([rng.uniform(15.0, 25.0, n_l),
                        rng.uniform(25.0, 55.0, n_v) % 40.0])
    mass = np.concatenate([np.full(n_l, 1e-3), np.full(n_v, 1e-4)])
    rho = np.concatenate([np.full(n_l, 2.0), np.full(n_v, 0.1)])
    samples = SlabFrames(setup, water(), np.array([10.0, 40.0]), mass, [z], [rho], 0.0, 0,
                         0.0, 0.7)
    d = bulk_densities(samples)
    assert d.liquid == pytest.approx(n_l * 1e-3 / (10.0 * 10.0), rel=0.02)
    assert d.vapour == pytest.approx(n_v * 1e-4 / (10.0 * 30.0), rel=0.05)


def test_centred_slab_setup_builds_and_resizes_its_box() -> None:
    setup = SlabSetup.centred(0.7, 3, slab_width=12.0, vapour=24.0, transverse=7.0, mass=0.25)
    assert setup.box == (7.0, 7.0, 36.0) and setup.length == 36.0 and setup.vapour == 24.0
    thin = setup.with_(slab_width=4.5, vapour=9.0)
    assert thin.box == (7.0, 7.0, 13.5) and thin.mass == 0.25
    assert setup.with_(transverse=9.0).box == (9.0, 9.0, 36.0)
    assert setup.with_(h=1.0).box == setup.box
    assert "box = [7.0, 7.0, 36.0]" in scene_text(setup, 10)
