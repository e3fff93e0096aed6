"""Interface theory of the SPH model: kernel moments and transforms, gradient coefficients,
the planar mean-field solver."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from vdwsph import interface_theory as it
from vdwsph import kernels, thermo, water


@pytest.mark.parametrize("dim, closed_form", [(1, 2 / 21), (2, 5 / 28), (3, 1 / 4)])
def test_kernel_second_moment_closed_forms(dim: int, closed_form: float) -> None:
    # <r^2> = int r^2 W d^d r of Lucy's kernel, by hand: h^2 times 2/21, 5/28, 1/4
    for h in (1.0, 4.0):
        assert it.kernel_second_moment(h, dim) == pytest.approx(closed_form * h * h, rel=1e-12)


def test_cohesive_coefficient_is_a_h2_over_12_in_3d() -> None:
    f = water()
    assert it.cohesive_gradient_coefficient(f, 4.0, 3) == pytest.approx(f.a * 16 / 12)
    assert it.effective_gradient_coefficient(f, 4.0, 3) == pytest.approx(f.M + f.a * 16 / 12)
    assert it.cohesive_gradient_coefficient(f, 4.0, 2) == pytest.approx(5 * f.a * 16 / 56)


def test_repulsive_coefficient() -> None:
    f = water()
    rho, T = 0.8, 1.0
    expected = -(4.0 / 12) * f.k_b * T * f.b / (1 - rho * f.b) ** 2  # <r^2>_h / 3 = h^2 / 12
    assert it.repulsive_gradient_coefficient(f, rho, T, 2.0, 3) == pytest.approx(expected)


def _projected_transform(k: float, support: float, dim: int) -> float:
    """int Wbar(s) cos(k s) ds with the kernel projected on one axis, in real space."""
    def projected(s: float) -> float:
        if dim == 3:
            return quad(lambda r: 2 * np.pi * r * float(kernels.lucy(r, support, 3)), s,
                        support, epsabs=1e-13)[0]
        top = np.sqrt(max(support**2 - s * s, 0.0))
        return 2 * quad(lambda y: float(kernels.lucy(np.hypot(s, y), support, 2)), 0.0, top,
                        epsabs=1e-13)[0]

    return 2 * quad(lambda s: projected(s) * np.cos(k * s), 0.0, support, limit=200,
                    epsabs=1e-12)[0]


@pytest.mark.parametrize("dim", [2, 3])
def test_fourier_transform_is_the_transform_of_the_projected_kernel(dim: int) -> None:
    assert kernels.fourier_transform(0.0, 2.0, dim) == pytest.approx(1.0, rel=1e-12)
    for k in (0.7, 3.1):
        assert kernels.fourier_transform(k, 2.0, dim) == pytest.approx(
            _projected_transform(k, 2.0, dim), abs=1e-8)


def test_lucy_kernel_is_positive_definite_only_in_1d() -> None:
    assert it.kernel_first_zero(2.0, 1) == np.inf
    k = np.linspace(0.01, 40, 400)
    assert np.all(kernels.fourier_transform(k, 1.0, 1) > 0)
    for dim, zero in ((2, 15.79), (3, 9.56)):
        k0 = it.kernel_first_zero(2.0, dim)
        assert k0 * 2.0 == pytest.approx(zero, abs=0.01)
        below, above = kernels.fourier_transform(np.array([0.99, 1.01]) * k0, 2.0, dim)
        assert below > 0 > above


def test_local_theory_with_m_total_is_thermo() -> None:
    f = water()
    total = f.replace(M=it.effective_gradient_coefficient(f, 4.0, 3))
    for T in (0.8, 1.0):
        assert it.local_tension(f, T, 4.0, 3) == pytest.approx(
            float(thermo.surface_tension(total, T)), rel=1e-8)
        assert it.local_width(f, T, 4.0, 3) == pytest.approx(
            float(thermo.interface_width(total, T)), rel=1e-8)
    # the repulsion's K_h lowers both
    assert it.local_tension(f, 1.0, 4.0, 3, h=2.0) < it.local_tension(f, 1.0, 4.0, 3)
    assert it.local_width(f, 1.0, 4.0, 3, h=2.0) < it.local_width(f, 1.0, 4.0, 3)


@pytest.fixture(scope="module")
def planar_1() -> it.PlanarProfile:
    return it.solve_planar(water(), 1.0, 2.0, 4.0, 3, 64.0)


def test_planar_solution_satisfies_its_equations(planar_1: it.PlanarProfile) -> None:
    p, f = planar_1, water()
    dz = p.length / len(p.z)
    rho_v, rho_l, p_coex = thermo.binodal(f, 1.0)
    assert p.rho.sum() * dz == pytest.approx(0.5 * (rho_v + rho_l) * p.length, rel=1e-12)
    np.testing.assert_allclose(p.rho, p.rho[::-1], rtol=1e-10)        # mirror symmetric
    assert p.residual < 1e-7 * f.k_b                                     # Euler-Lagrange
    # bulk phases of a box wide compared with the width are at coexistence
    # (to the finite box's shift off coexistence, a few 1e-4)
    assert p.rho[0] == pytest.approx(rho_v, rel=5e-4)
    assert p.rho[len(p.z) // 2] == pytest.approx(rho_l, rel=5e-4)
    assert p.pressure == pytest.approx(p_coex, rel=5e-4)
    assert p.pressure_vapour == pytest.approx(p.pressure, rel=1e-6)
    # smoothed fields are wider than the mass density
    half = p.z < 0.5 * p.length
    widths = [it.ten_ninety_width(p.z[half], r[half], r[0], r[len(r) // 2])
              for r in (p.rho, p.rho_short, p.rho_long)]
    assert widths[0] < widths[1] < widths[2]


def test_planar_tension_is_converged_in_grid_box_and_band(planar_1: it.PlanarProfile) -> None:
    f = water()
    fine = it.solve_planar(f, 1.0, 2.0, 4.0, 3, 64.0, dz=0.05)
    longer = it.solve_planar(f, 1.0, 2.0, 4.0, 3, 80.0)
    assert fine.tension == pytest.approx(planar_1.tension, rel=1e-4)
    assert longer.tension == pytest.approx(planar_1.tension, rel=1e-4)
    band = it._BAND
    try:
        it._BAND = 0.4
        narrow = it.solve_planar(f, 1.0, 2.0, 4.0, 3, 64.0)
    finally:
        it._BAND = band
    assert narrow.tension == pytest.approx(planar_1.tension, rel=1e-4)


def test_planar_tension_derivative_in_m_is_the_gradient_energy(
        planar_1: it.PlanarProfile) -> None:
    # sigma is stationary in the profile: d sigma / d M = (1/2) int (rho_L')^2 dz per interface
    f, dm = water(), 200.0
    up = it.solve_planar(f.replace(M=f.M + dm), 1.0, 2.0, 4.0, 3, 64.0).tension
    down = it.solve_planar(f.replace(M=f.M - dm), 1.0, 2.0, 4.0, 3, 64.0).tension
    k = 2 * np.pi * np.fft.rfftfreq(len(planar_1.z), planar_1.length / len(planar_1.z))
    grad = np.fft.irfft(1j * k * np.fft.rfft(planar_1.rho_long), n=len(planar_1.z))
    dz = planar_1.length / len(planar_1.z)
    expected = 0.5 * 0.5 * float((grad**2).sum() * dz)   # two interfaces in the box
    assert (up - down) / (2 * dm) == pytest.approx(expected, rel=1e-3)


def test_mean_field_joins_the_local_theory_near_the_critical_point() -> None:
    f = water()
    T = 1.13
    wide = it.solve_planar(f, T, 2.0, 4.0, 3, 200.0, dz=0.2)
    assert wide.tension == pytest.approx(it.local_tension(f, T, 4.0, 3, h=2.0), rel=5e-3)
    # ... and stays below square-gradient theory with M_total by the repulsion's share
    assert wide.tension < 0.95 * it.local_tension(f, T, 4.0, 3)


def test_ten_ninety_width_of_a_tanh() -> None:
    z = np.linspace(-20, 20, 4001)
    rho = 0.2 + 0.4 * (1 + np.tanh(z / 1.7))
    assert it.ten_ninety_width(z, rho, 0.2, 1.0) == pytest.approx(2 * np.arctanh(0.8) * 1.7,
                                                                   rel=1e-5)


@pytest.mark.parametrize("kernel", ["lucy", "wendland_c4"])
def test_stiffness_vanishes_at_the_stiffness_ratio(kernel: str) -> None:
    f = water()
    for T in (0.7, 0.9):
        rho_l = thermo.binodal(f, T)[1]
        ratio = it.stiffness_ratio(f, T, 2.0, 3, kernel)
        scale = it.cohesive_gradient_coefficient(f, 2.0 * ratio, 3, kernel)
        assert float(it.gradient_stiffness(f, rho_l, T, 2.0, 2.0 * ratio, 3, kernel)) == (
            pytest.approx(0.0, abs=1e-10 * scale))
        assert float(it.gradient_stiffness(f, rho_l, T, 2.0, 2.1 * ratio, 3, kernel)) > 0
        assert float(it.gradient_stiffness(f, rho_l, T, 2.0, 1.9 * ratio, 3, kernel)) < 0


def test_stiffness_ratio_is_the_closed_form() -> None:
    # without M the ratio is sqrt(k_b T b / (a (1 - rho_l b)^2)), whatever the kernel
    f = water().replace(M=0.0)
    T = 0.8
    rho_l = thermo.binodal(f, T)[1]
    closed = np.sqrt(f.k_b * T * f.b / (f.a * (1 - rho_l * f.b) ** 2))
    for kernel in ("lucy", "wendland_c2", "wendland_c4"):
        assert it.stiffness_ratio(f, T, 1.5, 3, kernel) == pytest.approx(closed, rel=1e-12)
    # the ratio rises as T falls (the liquid is denser, its repulsion stiffer)
    assert it.stiffness_ratio(f, 0.6, 1.5, 3) > it.stiffness_ratio(f, 0.8, 1.5, 3)


def test_planar_failure_names_a_negative_stiffness() -> None:
    # Wendland C4 at h = 2.2, H = 3 (H/h 1.36 < 1.81 at T = 0.7): no smooth planar profile
    with pytest.raises(RuntimeError, match=r"gradient stiffness K\(rho_l\).*< 0"):
        it.solve_planar(water(), 0.7, 2.2, 3.0, 3, 30.0, kernel="wendland_c4", max_iter=15)
    # with H/h = 2 it converges, to the binodal's pressure in both phases
    p = it.solve_planar(water(), 0.7, 2.2, 4.4, 3, 30.0, kernel="wendland_c4")
    assert p.pressure_vapour == pytest.approx(p.pressure, rel=1e-6)
