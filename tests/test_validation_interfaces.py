"""The validation cases "interface" and "drops" at their test level, and their helpers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from validation.drops import DropSetup, drop_centre, drop_state, drops
from validation.interfaces import interface
from validation.record import Context
from validation.slabs import (
    SlabSetup,
    bulk_anisotropy,
    centre_shift,
    make_simulation,
    profile_state,
    smoothed,
)
from vdwsph import State, thermo, water


def test_interface_case_passes_at_test_level(tmp_path: Path) -> None:
    result = interface(Context("test", tmp_path, 1, verbose=False))
    assert result.passed, result.failures()
    names = [c.name for c in result.checks]
    assert any("sigma vs mean field" in n for n in names)
    assert all((tmp_path / f).is_file() for f in result.figures)


def test_drops_case_passes_at_test_level(tmp_path: Path) -> None:
    result = drops(Context("test", tmp_path, 1, verbose=False))
    assert result.passed, result.failures()
    assert result.checks and all((tmp_path / f).is_file() for f in result.figures)


def _slab_setup() -> SlabSetup:
    return SlabSetup(dim=2, temperature=1.0, box=(9.0, 30.0), slab_width=12.0, mass=0.2,
                     hard_collision=0.3)


def test_slab_scene_holds_the_binodal_densities() -> None:
    setup = _slab_setup()
    sim = make_simulation(setup, 10)
    rho_v, rho_l, _ = thermo.binodal(water(), 1.0)
    expected = (rho_l * 12.0 + rho_v * 18.0) * 9.0 / 0.2
    assert sim.state.n == pytest.approx(expected, rel=0.03)
    assert sim.stages[0].thermostat is not None


def test_profile_state_reproduces_the_profile() -> None:
    setup = _slab_setup()
    z = (np.arange(300) + 0.5) * 0.1
    rho = 0.2 + 0.4 * (np.tanh(z - 9.0) - np.tanh(z - 21.0))
    model = make_simulation(setup, 1).model
    state = profile_state(setup, z, rho, model)
    assert state.n == round(rho.sum() * 0.1 * 9.0 / 0.2)
    counts, _ = np.histogram(state.x[:, 1], bins=30, range=(0, 30))
    expected = rho.reshape(30, 10).mean(axis=1) * 9.0 / 0.2
    np.testing.assert_allclose(counts, expected, atol=1.5)
    assert np.all((state.x[:, 0] >= 0) & (state.x[:, 0] < 9.0))
    temperature = (state.u + water().a * model.long_density(state)) / water().c_v
    np.testing.assert_allclose(temperature, 1.0, rtol=1e-12)


def test_centre_shift_puts_the_liquid_in_the_middle() -> None:
    box = np.array([5.0, 20.0])
    y = np.mod(np.linspace(-3.0, 3.0, 61) + 1.0, 20.0)  # a dense layer around y = 1
    x = np.stack([np.full_like(y, 1.0), y], axis=1)
    state = State(x, np.zeros_like(x), np.zeros(len(y)), np.ones(len(y)), box,
                  np.ones(2, dtype=bool))
    assert centre_shift(state, 1) == pytest.approx(9.0)


def test_smoothing_keeps_constants_and_mass() -> None:
    flat = np.full(64, 0.7)
    np.testing.assert_allclose(smoothed(flat, 16.0, 2.0, 3), 0.7, rtol=1e-12)
    rng = np.random.default_rng(1)
    bumpy = rng.uniform(0.1, 1.0, 128)
    assert smoothed(bumpy, 16.0, 2.0, 2).mean() == pytest.approx(bumpy.mean(), rel=1e-12)


def test_bulk_anisotropy_of_a_synthetic_profile() -> None:
    z = (np.arange(400) + 0.5) * 0.1
    rho = 0.2 + 0.4 * (np.tanh(z - 10.0) - np.tanh(z - 30.0))
    normal = np.full_like(z, 100.0)
    tangential = np.where(rho > 0.6, 100.0 - 7.0, 100.0 + 3.0)
    d_v, d_l, liquid = bulk_anisotropy(z, normal, tangential, rho, 40.0, 3.0)
    assert d_v == pytest.approx(-3.0) and d_l == pytest.approx(7.0)
    assert liquid == pytest.approx(20.0, rel=1e-4)


def test_drop_state_has_the_drop_and_the_vapour() -> None:
    setup = DropSetup(radius=4.0, box=18.0, temperature=0.7)
    model = make_simulation(setup.numerics(), 1).model
    state = drop_state(setup, model)
    rho_v, rho_l, _ = thermo.binodal(water(), 0.7)
    r = np.linalg.norm(state.x - 9.0, axis=1)
    n_liquid = round(4 / 3 * np.pi * 4.0**3 * rho_l / 0.4)
    assert np.count_nonzero(r < 4.0 + 0.2) == pytest.approx(n_liquid, abs=0.02 * n_liquid)
    assert np.count_nonzero(r > 5.5) * 0.4 / (18.0**3 - 4 / 3 * np.pi * 5.5**3) == \
        pytest.approx(rho_v, rel=0.25)
    np.testing.assert_allclose(drop_centre(state), 9.0, atol=0.05)


def test_stiffness_case_finds_the_mean_field_only_where_the_liquid_is_stiff(tmp_path) -> None:
    from validation.stiffness import stiffness

    result = stiffness(Context("test", tmp_path, 1, verbose=False))
    assert [c.passed for c in result.checks] == [True, True]
    assert result.headline["stiffness ratio (H/h at K(rho_l) = 0)"] == pytest.approx(1.81,
                                                                                     abs=0.01)
