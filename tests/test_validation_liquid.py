"""The flow and layering validation cases: their measures (fast), reduced runs of both."""

from __future__ import annotations

import numpy as np
import pytest

from validation.liquid import (
    core_profile,
    flow,
    layer_peak,
    layering,
    maxwell_fit,
    slab_setup,
)
from validation.record import Context
from validation.slabs import SlabFrames
from vdwsph import thermo, water


def test_maxwell_fit_recovers_a_decay_and_a_residual():
    rng = np.random.default_rng(0)
    t = np.linspace(0.005, 0.6, 120)
    g = 300 * np.exp(-t / 0.05) + 40 + rng.normal(0, 5, t.size)
    fit = maxwell_fit(t, g, 0.2)
    assert fit.tau == pytest.approx(0.05, rel=0.1)
    assert fit.g_inf == pytest.approx(40, abs=3 * fit.g_inf_err + 1)
    no_residual = maxwell_fit(t, 300 * np.exp(-t / 0.05) + rng.normal(0, 5, t.size), 0.2)
    assert abs(no_residual.g_inf) < 3 * no_residual.g_inf_err + 1


def test_layer_peak_tells_layers_from_disorder():
    """Layers at the spacing: S ~ N a^2 / 4; uniform random positions: S of order 1."""
    rng = np.random.default_rng(1)
    spacing, core, n = 0.67, 1.5, 600
    random = rng.uniform(-core, core, n)
    layers = np.repeat(np.arange(-core, core, spacing), n // 5)[:n] + rng.normal(0, 0.03, n)
    assert layer_peak(random, core, spacing) < 10
    assert layer_peak(layers, core, spacing) > 20 * layer_peak(random, core, spacing)


def _frames(z_frames, box, mass=0.4):
    setup = slab_setup(0.7, "binodal", "quick")
    n = len(z_frames[0])
    return SlabFrames(setup, water(), np.asarray(box, float), np.full(n, mass),
                      [np.asarray(z) for z in z_frames],
                      [np.where(np.abs(np.asarray(z) - box[-1] / 2) < 4, 1.3, 0.02)
                       for z in z_frames], 0.0, 0, 0.0, 0.7)


def test_core_profile_time_noise_and_spread_of_a_moving_uniform_liquid():
    """Particles redrawn every frame: the time average is flat, spread ~ its time noise."""
    rng = np.random.default_rng(2)
    box = (7.0, 7.0, 27.0)
    rho_l = float(thermo.binodal(water(), 0.7)[1])
    n = int(rho_l * 49 * 9 / 0.4)
    frames = _frames([13.5 + rng.uniform(-4.5, 4.5, n) for _ in range(50)], box)
    lay = core_profile(frames, 1.5)
    assert lay.profile.mean() == pytest.approx(rho_l, rel=0.05)
    assert 0.5 < lay.spread / (lay.time_noise * np.sqrt(5)) < 2.5 or lay.spread < 3 * lay.time_noise
    frozen = _frames([13.5 + rng.uniform(-4.5, 4.5, n)] * 50, box)
    assert core_profile(frozen, 1.5).time_noise == 0.0


def test_reduced_layering_case_runs_and_reads_a_liquid():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as out:
        result = layering(Context("test", Path(out), 1, verbose=False))
    row = dict(zip(result.tables[0].columns, result.tables[0].rows[0], strict=True))
    assert abs(row["rho_l error %"]) < 5  # a 2D liquid of 124 particles after 400 steps
    assert np.isfinite(row["spread / glass"]) and np.isfinite(row["S / glass"])


def test_reduced_flow_case_runs():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as out:
        result = flow(Context("test", Path(out), 1, verbose=False))
    row = dict(zip(result.tables[0].columns, result.tables[0].rows[0], strict=True))
    assert row["G_0"] > 0 and np.isfinite(row["G_late"])
