"""Thermodynamics of the van der Waals fluid against closed-form theory and each other."""

from decimal import Decimal, getcontext

import numpy as np
import pytest
from scipy.integrate import quad, simpson, solve_bvp
from scipy.optimize import brentq

from vdwsph import thermo, units
from vdwsph.fluid import Fluid, water, water_paper

WATER = water()
T_C, RHO_C, P_C = thermo.critical_point(WATER)
TEMPS = np.array([0.3, 0.5, 0.8, 1.0, 1.1])


def dp_drho(fluid, rho, T):
    """Closed-form derivative of the equation of state."""
    return fluid.k_b * T / (1 - rho * fluid.b) ** 2 - 2 * fluid.a * rho


# ------------------------------------------------------------------- equation of state


def test_free_energy_is_consistent_with_pressure_energy_and_potential():
    rng = np.random.default_rng(1)
    rho = rng.uniform(0.01, 0.95, 50) / WATER.b
    T = rng.uniform(0.2, 2.0, 50)
    f = thermo.helmholtz_density(WATER, rho, T)
    mu = thermo.chemical_potential(WATER, rho, T)
    p = thermo.pressure(WATER, rho, T)
    # p = rho mu - f, to round-off of the largest term
    np.testing.assert_allclose(rho * mu - f, p, rtol=0, atol=1e-12 * np.abs(rho * mu).max())
    # mu = df/drho and u = -T^2 d(f/T)/dT / rho, by central differences
    e = 1e-6
    fd_mu = (thermo.helmholtz_density(WATER, rho * (1 + e), T)
             - thermo.helmholtz_density(WATER, rho * (1 - e), T)) / (2 * e * rho)
    np.testing.assert_allclose(fd_mu, mu, rtol=0, atol=1e-7 * np.abs(mu).max())
    f_over_t = lambda t: thermo.helmholtz_density(WATER, rho, t) / t  # noqa: E731
    fd_u = -(T**2) * (f_over_t(T * (1 + e)) - f_over_t(T * (1 - e))) / (2 * e * T) / rho
    u = thermo.internal_energy(WATER, rho, T)
    np.testing.assert_allclose(fd_u, u, rtol=0, atol=1e-6 * np.abs(u).max())


def test_temperature_inverts_internal_energy_and_broadcasts():
    rho = np.linspace(0.1, 1.6, 7)[:, None]
    T = np.array([0.4, 1.0, 1.7])[None, :]
    u = thermo.internal_energy(WATER, rho, T)
    assert u.shape == (7, 3)
    np.testing.assert_allclose(thermo.temperature(WATER, u, rho), np.broadcast_to(T, (7, 3)),
                               rtol=1e-13)
    assert np.ndim(thermo.pressure(WATER, 1.0, 0.5)) == 0


def test_ideal_gas_limit():
    gas = Fluid(a=0.0, b=0.0, k_b=2.0)
    assert thermo.pressure(gas, 3.0, 5.0) == pytest.approx(3.0 * 2.0 * 5.0, rel=1e-15)


# ------------------------------------------------------------------------ critical point


def test_critical_temperature_of_water_about_646_kelvin():
    assert abs(T_C * units.unit("temperature") - 646) < 2


def test_critical_point_is_the_inflection_of_the_critical_isotherm():
    scale = P_C / RHO_C
    second = 2 * WATER.k_b * T_C * WATER.b / (1 - RHO_C * WATER.b) ** 3 - 2 * WATER.a
    assert abs(dp_drho(WATER, RHO_C, T_C)) < 1e-12 * scale
    assert abs(second) < 1e-12 * scale / RHO_C
    # the same from the pressure function by central differences (error ~ e^2 d3p/drho3)
    e = 1e-4 * RHO_C
    p = lambda r: thermo.pressure(WATER, r, T_C)  # noqa: E731
    assert p(RHO_C) == pytest.approx(P_C, rel=1e-13)
    assert abs((p(RHO_C + e) - p(RHO_C - e)) / (2 * e)) < 1e-6 * scale
    assert abs((p(RHO_C + e) - 2 * p(RHO_C) + p(RHO_C - e)) / e**2) < 1e-4 * scale / RHO_C
    assert p(RHO_C - 0.1) < P_C < p(RHO_C + 0.1)


def test_paper_parameters_give_nearly_the_same_critical_point():
    ours, paper = thermo.critical_point(WATER), thermo.critical_point(water_paper())
    np.testing.assert_allclose(ours, paper, rtol=5e-3)


# ----------------------------------------------------------------- spinodal and binodal


def test_spinodal_is_where_the_isotherm_is_flat():
    low, high = thermo.spinodal(WATER, TEMPS)
    assert low.shape == high.shape == TEMPS.shape
    assert np.all((0 < low) & (low < RHO_C) & (RHO_C < high) & (high < 1 / WATER.b))
    scale = WATER.k_b * TEMPS
    for rho in (low, high):
        assert np.all(np.abs(dp_drho(WATER, rho, TEMPS)) < 1e-9 * scale)
    # unstable (dp/drho < 0) strictly between the spinodal densities
    mid = 0.5 * (low + high)
    assert np.all(dp_drho(WATER, mid, TEMPS) < 0)


def test_binodal_equal_pressure_and_chemical_potential():
    rho_v, rho_l, p = thermo.binodal(WATER, TEMPS)
    assert rho_v.shape == TEMPS.shape
    # the liquid pressure is a difference of terms of size a rho_l^2: round-off is relative to it
    cohesion = WATER.a * rho_l**2
    for rho in (rho_v, rho_l):
        np.testing.assert_allclose(thermo.pressure(WATER, rho, TEMPS), p, rtol=1e-10,
                                   atol=1e-13 * float(cohesion.max()))
    mu_v = thermo.chemical_potential(WATER, rho_v, TEMPS)
    mu_l = thermo.chemical_potential(WATER, rho_l, TEMPS)
    assert np.all(np.abs(mu_v - mu_l) < 1e-10 * WATER.k_b * TEMPS)


@pytest.mark.parametrize("T", [0.3, 0.5, 1.0])
def test_equal_area_residual_vanishes_by_quadrature(T):
    rho_v, rho_l, p = (float(x) for x in thermo.binodal(WATER, T))
    excess = lambda v: float(thermo.pressure(WATER, 1 / v, T)) - p  # noqa: E731
    v_mid = brentq(excess, *(1 / np.array(thermo.spinodal(WATER, T))))
    below, _ = quad(excess, 1 / rho_l, v_mid, epsabs=0, epsrel=1e-12, limit=200)
    above, _ = quad(excess, v_mid, 1 / rho_v, epsabs=0, epsrel=1e-12, limit=200)
    assert below < 0 < above
    assert abs(above + below) < 1e-9 * above


def test_spinodal_lies_strictly_inside_the_binodal():
    temps = np.linspace(0.25, 0.999 * T_C, 40)
    rho_v, rho_l, _ = thermo.binodal(WATER, temps)
    low, high = thermo.spinodal(WATER, temps)
    assert np.all((rho_v < low) & (low < high) & (high < rho_l))
    # the coexistence pressure rises with temperature towards p_c
    _, _, p = thermo.binodal(WATER, temps)
    assert np.all(np.diff(p) > 0) and p[-1] < P_C


@pytest.mark.parametrize("t", [1e-2, 1e-4, 1e-6])
def test_branches_meet_at_the_critical_point_as_mean_field_theory_says(t):
    # Near T_c the vdW binodal obeys (rho_l - rho_v)/rho_c = 4 sqrt(t) (1 + O(t)) and
    # p/p_c = 1 - 4t + O(t^2), with t = 1 - T/T_c; the spinodal gap is 1/sqrt(3) of it.
    T = T_C * (1 - t)
    rho_v, rho_l, p = thermo.binodal(WATER, T)
    low, high = thermo.spinodal(WATER, T)
    assert (rho_l - rho_v) / RHO_C / (4 * np.sqrt(t)) == pytest.approx(1, abs=0.5 * t)
    assert (high - low) / (rho_l - rho_v) == pytest.approx(1 / np.sqrt(3), abs=t)
    assert (1 - p / P_C) / (4 * t) == pytest.approx(1, abs=2 * t)
    assert 0.5 * (rho_v + rho_l) / RHO_C == pytest.approx(1, abs=2 * t)


def test_liquid_density_at_the_quench_temperature():
    _, rho_l, _ = thermo.binodal(WATER, 0.5)
    assert 1.40 < rho_l < 1.50


# ------------------------------------------------------------------- planar interface


def _euler_lagrange_interface(fluid, T):
    """Independent planar interface: solve M rho'' = mu(rho) - mu_coex as two BVPs.

    The half-lines z < 0 and z > 0 are solved separately with rho(0) at the mean
    density (a single BVP through the whole interface is nearly singular: it may
    translate freely).  Returns sigma = M int rho'^2 dz, the slopes rho'(0-) and
    rho'(0+), and the solution callables (of z) of the two halves.
    """
    rho_v, rho_l, _ = (float(x) for x in thermo.binodal(fluid, T))
    mu = float(thermo.chemical_potential(fluid, rho_v, T))
    span, width = rho_l - rho_v, float(thermo.interface_width(fluid, T))

    def rhs(s, y):  # y = ((rho - rho_v)/span, its derivative) in s = z / width
        rho = np.clip(rho_v + span * y[0], 1e-3 * rho_v, (1 - 1e-9) / fluid.b)
        return np.vstack([y[1], width**2 / (fluid.M * span)
                          * (thermo.chemical_potential(fluid, rho, T) - mu)])

    sigma, slopes, halves = 0.0, [], []
    for a, b, phi_a, phi_b in ((-4.0, 0.0, 0.0, 0.5), (0.0, 4.0, 0.5, 1.0)):
        s = np.linspace(a, b, 201)
        guess = np.vstack([0.5 * (1 + np.tanh(2 * s)), 1 / np.cosh(2 * s) ** 2])
        sol = solve_bvp(rhs, lambda ya, yb, pa=phi_a, pb=phi_b: np.array([ya[0] - pa, yb[0] - pb]),
                        s, guess, tol=1e-8, max_nodes=50000)
        assert sol.status == 0, sol.message
        fine = np.linspace(a, b, 40001)
        sigma += fluid.M * span**2 / width * simpson(sol.sol(fine)[1] ** 2, x=fine)
        slopes.append(span / width * sol.sol(0.0)[1])
        halves.append(lambda z, sol=sol: rho_v + span * sol.sol(z / width)[0])
    return sigma, slopes, halves


@pytest.mark.parametrize("T", [0.3, 0.5, 0.9, 1.1])
def test_surface_tension_matches_euler_lagrange_solution(T):
    sigma_bvp, (slope_minus, slope_plus), halves = _euler_lagrange_interface(WATER, T)
    assert thermo.surface_tension(WATER, T) == pytest.approx(sigma_bvp, rel=1e-6)
    # the two halves join smoothly only because the coexistence state is right
    assert slope_minus == pytest.approx(slope_plus, rel=1e-8)
    width = float(thermo.interface_width(WATER, T))
    rho_v, rho_l, _ = thermo.binodal(WATER, T)
    for sign, half in ((-1, halves[0]), (1, halves[1])):
        z = sign * np.linspace(0, 4 * width, 60)
        profile = thermo.interface_profile(WATER, T, z)
        np.testing.assert_allclose(profile, half(z), rtol=0, atol=1e-7 * (rho_l - rho_v))


def test_profile_limits_monotonicity_and_centre():
    rho_v, rho_l, _ = thermo.binodal(WATER, 0.5)
    z = np.linspace(-200, 200, 4001)
    rho = thermo.interface_profile(WATER, 0.5, z)
    assert np.all(np.diff(rho) >= 0)
    assert rho[0] == pytest.approx(rho_v, abs=1e-14) and rho[-1] == pytest.approx(rho_l, abs=1e-14)
    assert thermo.interface_profile(WATER, 0.5, 0.0) == pytest.approx(0.5 * (rho_v + rho_l))


def test_widths_agree_with_the_profile():
    T = 0.7
    rho_v, rho_l, _ = thermo.binodal(WATER, T)
    span, w = rho_l - rho_v, float(thermo.interface_width(WATER, T))
    at = lambda frac: brentq(  # noqa: E731
        lambda z: thermo.interface_profile(WATER, T, z) - rho_v - frac * span, -5 * w, 5 * w,
        xtol=1e-13)
    assert at(0.9) - at(0.1) == pytest.approx(w, rel=1e-8)
    z = np.linspace(-2 * w, 2 * w, 20001)
    steepest = np.gradient(thermo.interface_profile(WATER, T, z), z).max()
    assert span / steepest == pytest.approx(thermo.interface_width(WATER, T, "slope"), rel=1e-6)


def test_tension_and_width_scale_as_square_root_of_gradient_coefficient():
    stiff = WATER.replace(M=4 * WATER.M)
    ratio_sigma = thermo.surface_tension(stiff, 0.6) / thermo.surface_tension(WATER, 0.6)
    ratio_width = thermo.interface_width(stiff, 0.6) / thermo.interface_width(WATER, 0.6)
    assert ratio_sigma == pytest.approx(2, rel=1e-10)
    assert ratio_width == pytest.approx(2, rel=1e-10)


def test_tension_falls_to_zero_at_the_critical_point():
    # mean-field theory: sigma ~ (1 - T/T_c)^(3/2), width ~ (1 - T/T_c)^(-1/2)
    t = np.array([1e-3, 1e-4])
    sigma = thermo.surface_tension(WATER, T_C * (1 - t))
    width = thermo.interface_width(WATER, T_C * (1 - t))
    assert np.log(sigma[0] / sigma[1]) / np.log(10) == pytest.approx(1.5, abs=0.01)
    assert np.log(width[1] / width[0]) / np.log(10) == pytest.approx(0.5, abs=0.01)


def test_grand_potential_excess_matches_direct_subtraction():
    T = 0.5
    rho_v, rho_l, _ = thermo.binodal(WATER, T)
    rho = np.linspace(rho_v, rho_l, 101)
    mu = thermo.chemical_potential(WATER, rho_v, T)
    direct = (thermo.helmholtz_density(WATER, rho, T) - thermo.helmholtz_density(WATER, rho_v, T)
              - mu * (rho - rho_v))
    excess = thermo.grand_potential_excess(WATER, rho, T)
    f_scale = np.abs(thermo.helmholtz_density(WATER, rho, T)).max()
    np.testing.assert_allclose(excess, direct, rtol=0, atol=1e-12 * f_scale)
    assert excess[0] == 0 and abs(excess[-1]) < 1e-9 * excess.max()
    assert np.all(excess[1:-1] > 0)


def test_grand_potential_excess_is_quadratic_at_coexistence_densities():
    # dOmega = (1/2) f''(rho_e) (rho - rho_e)^2 + ..., with f'' = (dp/drho) / rho
    T = 0.5
    for rho_e in thermo.binodal(WATER, T)[:2]:
        curvature = dp_drho(WATER, rho_e, T) / rho_e
        for rel in (1e-9, 1e-6, -1e-6, 1e-3):
            rho = rho_e + rel * rho_e
            ratio = thermo.grand_potential_excess(WATER, rho, T) / (rho - rho_e) ** 2
            # the next term, f''' eps / 6, is below 10 |rel| of the leading one here
            assert ratio == pytest.approx(curvature / 2, rel=10 * abs(rel) + 1e-9)


def test_grand_potential_excess_against_60_digit_arithmetic():
    """dOmega near each coexistence density, where double precision cancels badly.

    Reference: f_c(rho) - f_c(rho_e) - f_c'(rho_e)(rho - rho_e) in 60-digit decimals,
    f_c = rho k_b T [ln(rho/(1 - rho b)) - 1] - a rho^2 (terms linear in rho drop out).
    """
    getcontext().prec = 60
    T = 0.5
    kt, a, b = (Decimal(x) for x in (WATER.k_b * T, WATER.a, WATER.b))

    def f_c(r):
        return r * kt * ((r / (1 - r * b)).ln() - 1) - a * r * r

    def df_c(r):
        return kt * ((r / (1 - r * b)).ln() + r * b / (1 - r * b)) - 2 * a * r

    for rho_e, sign in zip(thermo.binodal(WATER, T)[:2], (1, -1), strict=True):
        for rel in (1e-8, 1e-6, 1.7e-5, 1.9e-5, 9e-5, 1.1e-4, 1e-3, 0.1):
            rho = float(rho_e) * (1 + sign * rel)
            e, r = Decimal(float(rho_e)), Decimal(rho)
            reference = float(f_c(r) - f_c(e) - df_c(e) * (r - e))
            value = float(thermo.grand_potential_excess(WATER, rho, T))
            assert value == pytest.approx(reference, rel=1e-11, abs=0), (rho_e, rel)


def test_sharp_interface_without_gradient_term():
    sharp = WATER.replace(M=0.0)
    rho_v, rho_l, _ = thermo.binodal(sharp, 0.5)
    assert thermo.surface_tension(sharp, 0.5) == 0
    assert thermo.interface_width(sharp, 0.5) == 0
    np.testing.assert_array_equal(thermo.interface_profile(sharp, 0.5, [-1e-9, 0.0, 1e-9]),
                                  [rho_v, 0.5 * (rho_v + rho_l), rho_l])


def test_vectorised_tension_and_width_match_scalar_calls():
    temps = np.array([[0.4, 0.6], [0.8, 1.0]])
    sigma = thermo.surface_tension(WATER, temps)
    width = thermo.interface_width(WATER, temps, "slope")
    assert sigma.shape == width.shape == (2, 2)
    assert sigma[1, 0] == thermo.surface_tension(WATER, 0.8)
    assert width[0, 1] == thermo.interface_width(WATER, 0.6, "slope")
    assert np.all(np.diff(sigma.ravel()) < 0)


# ------------------------------------------------------------------------------ errors


@pytest.mark.parametrize(
    "call",
    [
        lambda T: thermo.binodal(WATER, T),
        lambda T: thermo.spinodal(WATER, T),
        lambda T: thermo.surface_tension(WATER, T),
        lambda T: thermo.interface_width(WATER, T),
        lambda T: thermo.interface_profile(WATER, T, 0.0),
    ],
)
def test_no_coexistence_at_or_above_critical_temperature(call):
    for T in (T_C, 1.2, [0.5, 1.3]):
        with pytest.raises(ValueError, match="at or above the critical temperature T_c"):
            call(T)


@pytest.mark.parametrize("T", [0.0, -0.5, float("nan"), float("inf")])
def test_bad_temperature(T):
    with pytest.raises(ValueError, match="temperature must be positive"):
        thermo.pressure(WATER, 1.0, T)
    with pytest.raises(ValueError, match="temperature must be positive"):
        thermo.binodal(WATER, T)


@pytest.mark.parametrize("rho", [0.0, -1.0, 1 / WATER.b, 2.0, float("nan")])
def test_density_outside_allowed_range(rho):
    for func in (thermo.pressure, thermo.chemical_potential, thermo.internal_energy,
                 thermo.helmholtz_density):
        with pytest.raises(ValueError, match=r"outside \(0, 1/b"):
            func(WATER, [0.5, rho], 0.5)


def test_other_bad_input():
    with pytest.raises(ValueError, match="internal energy too low"):
        thermo.temperature(WATER, -WATER.a * 2.0, 1.0)
    ideal = Fluid(a=0.0, b=0.0, k_b=1.0)
    for call in (thermo.critical_point, lambda f: thermo.binodal(f, 0.5)):
        with pytest.raises(ValueError, match="needs a > 0 and b > 0"):
            call(ideal)
    with pytest.raises(ValueError, match="width kind"):
        thermo.interface_width(WATER, 0.5, "fwhm")
    with pytest.raises(ValueError, match="finite"):
        thermo.interface_profile(WATER, 0.5, [0.0, np.inf])
