"""Validation cases sound, shear, heat and sod (reduced form), and their theory helpers.

The helpers are tested against what they must satisfy, not against numbers
typed in: the Riemann solver against the Rankine-Hugoniot conditions, the
isentrope and the continuity at the contact; the lattice wave theory against
the engine's own linear response and against its continuum limit.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from validation import terms
from validation.record import Context
from validation.riemann import (
    SOD_LEFT,
    SOD_RIGHT,
    GasState,
    RiemannSolution,
    solve_riemann,
)
from validation.waves import (
    LatticeWaves,
    adiabatic_sound_speed,
    continuum_sound_omega,
    fit_decay,
    fit_oscillation,
    lattice_sums,
    mode_amplitude,
)
from vdwsph import Fluid, kernels, lattice, water
from vdwsph.backends import _checks as chk

GAMMA = 1.4


# ------------------------------------------------------------------ the cases, reduced


@pytest.mark.parametrize("case", ["sound", "shear", "heat", "sod"])
def test_case_passes_at_test_level(case: str, tmp_path: Path) -> None:
    result = getattr(terms, case)(Context("test", tmp_path, 1, verbose=False))
    assert result.passed, result.failures()
    assert result.checks and result.tables
    for fig in result.figures:
        assert (tmp_path / fig).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("case", ["sound", "shear", "heat", "sod"])
def test_case_passes_at_quick_level(case: str, tmp_path: Path) -> None:
    result = getattr(terms, case)(Context("quick", tmp_path, 1, verbose=False))
    assert result.passed, result.failures()


# ------------------------------------------------------------------ Riemann solver


def _flux_in_frame(state: GasState, speed: float, gamma: float) -> np.ndarray:
    """Mass, momentum and energy fluxes through a surface moving at ``speed``."""
    w = state.u - speed
    energy = state.p / (gamma - 1.0) + 0.5 * state.rho * w * w
    return np.array([state.rho * w, state.rho * w * w + state.p, (energy + state.p) * w])


def _states_across(sol: RiemannSolution, speed: float, eps: float = 1e-7) -> tuple[GasState, ...]:
    rho, u, p = sol.sample([speed - eps, speed + eps])
    return GasState(rho[0], u[0], p[0]), GasState(rho[1], u[1], p[1])


PROBLEMS = {
    "sod": (SOD_LEFT, SOD_RIGHT),
    "two shocks": (GasState(1.0, 2.0, 1.0), GasState(0.5, -1.5, 0.4)),
    "two rarefactions": (GasState(1.0, -2.0, 0.4), GasState(1.0, 2.0, 0.4)),
    "strong shock": (GasState(1.0, 0.0, 1000.0), GasState(1.0, 0.0, 0.01)),
}


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_riemann_shocks_satisfy_rankine_hugoniot(name: str) -> None:
    sol = solve_riemann(*PROBLEMS[name], GAMMA)
    for key in ("left shock", "right shock"):
        if key in sol.speeds:
            speed = sol.speeds[key]
            before, after = _states_across(sol, speed)
            f0, f1 = _flux_in_frame(before, speed, GAMMA), _flux_in_frame(after, speed, GAMMA)
            scale = np.abs(f0) + np.abs(f1) + 1e-300
            assert np.all(np.abs(f0 - f1) <= 1e-9 * scale.max()), (key, f0, f1)
            assert after.rho != pytest.approx(before.rho, rel=1e-3)  # a real jump


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_riemann_rarefactions_are_isentropic_simple_waves(name: str) -> None:
    sol = solve_riemann(*PROBLEMS[name], GAMMA)
    sp = sol.speeds
    for side, state, sign in (("left", sol.left, -1.0), ("right", sol.right, 1.0)):
        if f"{side} head" not in sp:
            continue
        xi = np.linspace(sp[f"{side} head"], sp[f"{side} tail"], 9)
        rho, u, p = sol.sample(xi)
        c = np.sqrt(GAMMA * p / rho)
        np.testing.assert_allclose(p / rho**GAMMA, state.p / state.rho**GAMMA, rtol=1e-10)
        invariant = u - sign * 2.0 * c / (GAMMA - 1.0)
        c0 = state.sound_speed(GAMMA)
        np.testing.assert_allclose(invariant, state.u - sign * 2.0 * c0 / (GAMMA - 1.0),
                                   rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(u + sign * c, xi, rtol=1e-10, atol=1e-12)  # characteristics


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_riemann_contact_carries_pressure_and_velocity(name: str) -> None:
    sol = solve_riemann(*PROBLEMS[name], GAMMA)
    before, after = _states_across(sol, sol.u_star)
    assert before.p == pytest.approx(after.p, rel=1e-12)
    assert before.u == pytest.approx(after.u, rel=1e-12, abs=1e-12)
    assert before.rho == pytest.approx(sol.rho_star_left, rel=1e-12)
    assert after.rho == pytest.approx(sol.rho_star_right, rel=1e-12)


def test_riemann_far_field_is_the_initial_states() -> None:
    sol = solve_riemann(SOD_LEFT, SOD_RIGHT, GAMMA)
    rho, u, p = sol.sample([-10.0, 10.0])
    assert (rho[0], u[0], p[0]) == (SOD_LEFT.rho, SOD_LEFT.u, SOD_LEFT.p)
    assert (rho[1], u[1], p[1]) == (SOD_RIGHT.rho, SOD_RIGHT.u, SOD_RIGHT.p)
    assert sol.left_wave == "rarefaction" and sol.right_wave == "shock"


def test_riemann_symmetric_collision_has_zero_star_velocity() -> None:
    state = GasState(1.0, 1.0, 1.0)
    sol = solve_riemann(state, GasState(1.0, -1.0, 1.0), GAMMA)
    assert abs(sol.u_star) < 1e-12
    assert sol.left_wave == sol.right_wave == "shock"


def test_riemann_rejects_vacuum() -> None:
    with pytest.raises(ValueError, match="vacuum"):
        solve_riemann(GasState(1.0, -10.0, 0.1), GasState(1.0, 10.0, 0.1), GAMMA)


# ------------------------------------------------------------------ wave theory


def test_adiabatic_sound_speed_matches_closed_form() -> None:
    f = water()
    for rho, T in ((0.5, 1.5), (1.45, 0.5)):
        free = 1.0 - rho * f.b
        c2 = (1.0 + f.k_b / f.c_v) * f.k_b * T / free**2 - 2.0 * f.a * rho
        assert adiabatic_sound_speed(f, rho, T) == pytest.approx(math.sqrt(c2), rel=1e-7)


def test_adiabatic_sound_speed_rejects_spinodal_states() -> None:
    with pytest.raises(ValueError, match="not mechanically stable"):
        adiabatic_sound_speed(water(), 0.8, 0.5)


@pytest.mark.parametrize("dim", [2, 3])
def test_lattice_sums_tend_to_the_continuum(dim: int) -> None:
    """A -> -rho k W^, B -> rho k k^T W^ as the spacing falls at fixed h."""
    h, rho, spacing = 2.0, 1.0, 0.1 if dim == 2 else 0.2
    k = np.zeros(dim)
    k[0] = 0.7
    s = lattice_sums(k, spacing, rho * spacing**dim, h, dim)
    w = kernels.fourier_transform(0.7, h, dim)
    assert s.rho == pytest.approx(rho, rel=1e-3)
    assert s.A[0] == pytest.approx(-rho * 0.7 * w, rel=1e-3)
    assert s.B[0, 0] == pytest.approx(rho * 0.49 * w, rel=1e-2)
    assert abs(s.B[1, 1]) < 1e-2 * abs(s.B[0, 0])


def test_lattice_sound_tends_to_the_continuum_dispersion() -> None:
    f = terms.SOUND_FLUID
    k = 0.3
    fine = LatticeWaves(f, 1.45, 0.5, 0.11, 2, 2.0, 4.0)
    assert fine.sound_omega(k) == pytest.approx(
        continuum_sound_omega(f, 1.45, 0.5, k, 2.0, 4.0, 2), rel=2e-3)
    assert continuum_sound_omega(f, 1.45, 0.5, 1e-3, 2.0, 4.0, 2) / 1e-3 == pytest.approx(
        adiabatic_sound_speed(f, 1.45, 0.5), rel=1e-5)


def _displaced_lattice_response(fluid: Fluid, spacing: float, n: int, rho: float, T: float,
                                k: np.ndarray, polarisation: np.ndarray, eps: float = 1e-7):
    """Acceleration of the engine for a lattice displaced by eps e cos(k.X), u on the adiabat."""
    state = lattice.lattice_state((n, n), spacing, rho * spacing**2)
    model = terms.make_model(fluid, 2.0, 4.0, 1)
    x0 = state.x.copy()

    def densities(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        be = model.backend
        nl = be.neighbours(chk.neighbour_inputs(x, state.box, state.periodic, 4.3, "cells"))
        rho_s, rho_l, _, _ = be.densities(chk.density_inputs(
            x, state.m, state.box, state.periodic, *nl, 2.0, 4.0, True, False))
        return rho_s, rho_l

    rho_s0, rho_l0 = densities(x0)
    xi = eps * np.cos(x0 @ k)[:, None] * polarisation[None, :]
    rho_s, rho_l = densities(x0 + xi)
    p_s = rho_s0 * fluid.k_b * T / (1.0 - rho_s0 * fluid.b)
    theory = LatticeWaves(fluid, rho, T, spacing, 2, 2.0, 4.0)
    lap0 = theory.sums(k, long=True).lap
    p_l = -fluid.a * rho_l0**2 - fluid.M * rho_l0 * lap0
    state.x[:] = x0 + xi
    state.u[:] = (fluid.c_v * T - fluid.a * rho_l0 + p_s / rho_s0**2 * (rho_s - rho_s0)
                  + p_l / rho_l0**2 * (rho_l - rho_l0))
    return model.evaluate(state).acc, -(xi @ theory.dynamical_matrix(k).T)


@pytest.mark.parametrize("mode", [(1, 0), (3, 2), (9, 4)])
def test_dynamical_matrix_is_the_engines_linear_response(mode: tuple[int, int]) -> None:
    """xi'' = -D xi: the engine's acceleration of a displaced lattice (with M, on the
    adiabat of the energy equation) equals -D xi to O(eps)."""
    fluid = terms.SOUND_FLUID
    spacing, n = 0.45, 27
    k = 2 * np.pi / (n * spacing) * np.array(mode, dtype=float)
    for e in np.eye(2):
        acc, predicted = _displaced_lattice_response(fluid, spacing, n, 0.5, 1.5, k, e)
        scale = np.abs(predicted).max()
        assert np.abs(acc - predicted).max() <= 1e-5 * scale


def test_lattice_of_water_is_unstable() -> None:
    rate, k = LatticeWaves(terms.SOUND_FLUID, 1.45, 0.5, 0.45, 2, 2.0, 4.0).max_growth_rate(8)
    assert rate > 10.0 and np.all(k > 0)


def test_quiet_fluid_has_negligible_lattice_rigidity() -> None:
    f = terms.quiet_fluid(eta=terms.SHEAR_ETA)
    theory = LatticeWaves(f, 1.0, 1.0, 0.5, 2, 2.0, 2.0)
    k = 2 * np.pi / 40
    # the rigidity shifts the decay rate by about w_T^2 / rate^2: far below the 1% tolerance
    assert theory.transverse_omega2(k) < 1e-3 * theory.shear_rate(np.array([k, 0.0])) ** 2


def test_diffusion_rates_tend_to_the_continuum() -> None:
    f = terms.quiet_fluid(eta=1.0, conductivity=1.0)
    theory = LatticeWaves(f, 1.0, 1.0, 0.1, 2, 2.0, 2.0)
    k = np.array([0.5, 0.0])
    w2 = kernels.fourier_transform(0.5, 2.0, 2) ** 2
    assert theory.shear_rate(k) == pytest.approx(0.25 * w2, rel=2e-3)
    assert theory.heat_rate(k) == pytest.approx(0.25 * w2 / f.c_v, rel=2e-3)


def test_fits_recover_synthetic_parameters() -> None:
    t = np.linspace(0.0, 1.0, 400)
    osc = fit_oscillation(t, 0.3 * np.cos(17.0 * t + 0.4))
    assert osc.omega == pytest.approx(17.0, rel=1e-9)
    assert osc.amplitude == pytest.approx(0.3, rel=1e-9) and osc.residual < 1e-9
    dec = fit_decay(t, 2.0 * np.exp(-3.0 * t))
    assert dec.rate == pytest.approx(3.0, rel=1e-9) and dec.amplitude == pytest.approx(2.0)
    cut = fit_decay(t, np.exp(-10.0 * t), floor=0.05)
    assert cut.t_end <= math.log(20.0) / 10.0 + t[1]


def test_mode_amplitude_ignores_a_uniform_background() -> None:
    x = np.stack([np.arange(40) * 0.5 + 0.1, np.zeros(40)], axis=1)
    k = 2 * np.pi / 20.0
    values = 7.0 + 0.2 * np.sin(k * x[:, 0]) + 0.1 * np.cos(k * x[:, 0])
    assert mode_amplitude(x, values, k) == pytest.approx(0.2, rel=1e-12)


def test_support_check_rejects_sites_on_the_kernel_edge() -> None:
    with pytest.raises(ValueError, match="support"):
        terms.check_off_support(0.5, 2, 4.0)
    terms.check_off_support(0.45, 2, 2.0, 4.0)


# ------------------------------------------------------------------ Sod set-up


def test_sod_state_has_equal_masses_and_sods_densities() -> None:
    setup = terms.SodSetup(2)
    state = terms.sod_state(setup)
    assert np.all(state.m == state.m[0])
    half = terms.SOD_LENGTH / 2
    area = half * setup.width
    dense = state.x[:, 0] < half
    assert state.m[dense].sum() / area == pytest.approx(SOD_LEFT.rho, rel=1e-12)
    assert state.m[~dense].sum() / area == pytest.approx(SOD_RIGHT.rho, rel=1e-12)
    p = (GAMMA - 1.0) * state.u * np.where(dense, SOD_LEFT.rho, SOD_RIGHT.rho)
    assert np.allclose(p, np.where(dense, SOD_LEFT.p, SOD_RIGHT.p))
    assert setup.width >= 2 * (setup.h + setup.skin)


def test_sod_exact_is_mirror_symmetric() -> None:
    x = np.linspace(0.01, 0.49, 50)
    rho_a, v_a, p_a = terms.sod_exact(1.0 + x, terms.SOD_TIME)
    rho_b, v_b, p_b = terms.sod_exact(np.mod(-x, terms.SOD_LENGTH), terms.SOD_TIME)
    np.testing.assert_allclose(rho_a, rho_b)
    np.testing.assert_allclose(p_a, p_b)
    np.testing.assert_allclose(v_a, -v_b)


def test_sod_smeared_l1_is_linear_in_width() -> None:
    assert terms.smeared_l1(0.2) == pytest.approx(2 * terms.smeared_l1(0.1), rel=1e-12)
    assert terms.kernel_floor_l1(0.05, terms.SOD_TIME) < terms.smeared_l1(6 * 0.05)
