"""Lucy's kernel: moments by quadrature, derivatives, and the compiled copies."""

import importlib

import numpy as np
import pytest
from scipy import integrate

from vdwsph import kernels

DIMS = (1, 2, 3)
H = 1.7  # any support radius; nothing below depends on its value


def sphere_area(r, dim):
    """Measure of the sphere of radius r in dim dimensions (2 points in 1D)."""
    return {1: 2.0, 2: 2 * np.pi * r, 3: 4 * np.pi * r**2}[dim]


def radial_integral(func, dim, h=H):
    """Integral over R^dim of a radial function given as func(r).

    Inside its support the kernel is a polynomial in r, so 20-point Gauss-Legendre
    quadrature is exact up to round-off (also for integrals that vanish).
    """
    value, _ = integrate.fixed_quad(lambda r: func(r) * sphere_area(r, dim), 0.0, h, n=20)
    return value


@pytest.mark.parametrize("dim", DIMS)
def test_kernel_integrates_to_one(dim):
    assert radial_integral(lambda r: kernels.lucy(r, H, dim), dim) == pytest.approx(1, abs=1e-12)


@pytest.mark.parametrize("dim", DIMS)
def test_x_dwdx_integrates_to_minus_one_per_axis(dim):
    # x_a dW/dx_a = (x_a^2 / r) W'(r); averaged over directions this is r W'(r) / dim.
    value = radial_integral(lambda r: r * kernels.lucy_dwdr(r, H, dim) / dim, dim)
    assert value == pytest.approx(-1, abs=1e-12)


@pytest.mark.parametrize("dim", DIMS)
def test_laplacian_integrates_to_zero_and_its_second_moment_to_2d(dim):
    lap = lambda r: kernels.lucy_laplacian(r, H, dim)  # noqa: E731
    scale, _ = integrate.quad(lambda r: abs(lap(r)) * sphere_area(r, dim), 0.0, H)
    assert abs(radial_integral(lap, dim)) < 1e-13 * scale
    # integral r^2 lap W = integral W lap(r^2) = 2 dim (two integrations by parts)
    assert radial_integral(lambda r: r**2 * lap(r), dim) == pytest.approx(2 * dim, rel=1e-12)


def test_cartesian_moments_in_two_dimensions():
    """Off-centre kernel in Cartesian quadrature: zeroth moment 1, first moment its centre."""
    centre = np.array([0.3, -0.2])

    def moment(weight):
        def f(y, x):
            r = np.hypot(x - centre[0], y - centre[1])
            return weight(x, y) * kernels.lucy(r, H, 2)

        value, _ = integrate.dblquad(
            f, centre[0] - H, centre[0] + H,
            lambda x: centre[1] - np.sqrt(max(H**2 - (x - centre[0]) ** 2, 0.0)),
            lambda x: centre[1] + np.sqrt(max(H**2 - (x - centre[0]) ** 2, 0.0)),
            epsabs=1e-11, epsrel=1e-11,
        )
        return value

    assert moment(lambda x, y: 1.0) == pytest.approx(1.0, abs=1e-9)
    assert moment(lambda x, y: x) == pytest.approx(centre[0], abs=1e-9)
    assert moment(lambda x, y: y) == pytest.approx(centre[1], abs=1e-9)


@pytest.mark.parametrize("dim", DIMS)
def test_derivatives_match_finite_differences(dim):
    r = np.linspace(0.05, 0.95, 37) * H
    step = 1e-5 * H
    fd_w = (kernels.lucy(r + step, H, dim) - kernels.lucy(r - step, H, dim)) / (2 * step)
    fd_dw = (kernels.lucy_dwdr(r + step, H, dim) - kernels.lucy_dwdr(r - step, H, dim)) / (2 * step)
    dw, d2w = kernels.lucy_dwdr(r, H, dim), kernels.lucy_d2wdr2(r, H, dim)
    scale_1, scale_2 = np.abs(dw).max(), np.abs(d2w).max()
    np.testing.assert_allclose(dw, fd_w, rtol=0, atol=1e-8 * scale_1)
    np.testing.assert_allclose(d2w, fd_dw, rtol=0, atol=1e-8 * scale_2)
    lap = kernels.lucy_laplacian(r, H, dim)
    np.testing.assert_allclose(lap, fd_dw + (dim - 1) * dw / r, rtol=0, atol=1e-8 * scale_2)


@pytest.mark.parametrize("dim", DIMS)
def test_compact_support_and_continuity_at_the_edge(dim):
    r = np.array([H, 1.5 * H, 10 * H])
    for func in (kernels.lucy, kernels.lucy_dwdr, kernels.lucy_d2wdr2, kernels.lucy_laplacian):
        assert np.all(func(r, H, dim) == 0)
    just_inside = H * (1 - 1e-7)
    assert abs(kernels.lucy(just_inside, H, dim)) < 1e-12 * kernels.lucy(0.0, H, dim)
    assert abs(kernels.lucy_dwdr(just_inside, H, dim)) < 1e-12 * abs(
        kernels.lucy_dwdr(H / 3, H, dim)
    )


@pytest.mark.parametrize("bad_h", [0.0, -1.0])
@pytest.mark.parametrize(
    "func", [kernels.lucy, kernels.lucy_dwdr, kernels.lucy_d2wdr2, kernels.lucy_laplacian]
)
def test_bad_support_radius_raises(func, bad_h):
    with pytest.raises(ValueError, match="h must be positive"):
        func(np.array([0.1]), bad_h, 3)


def test_bad_dimension_and_negative_distance_raise():
    with pytest.raises(ValueError, match="dimension"):
        kernels.lucy(0.1, 1.0, 4)
    with pytest.raises(ValueError, match="non-negative"):
        kernels.lucy(np.array([-0.1]), 1.0, 3)


def _compiled(module_name, attribute):
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        pytest.skip(f"{module_name} does not import: {exc}")
    for part in attribute.split("."):
        module = getattr(module, part)
    return module


@pytest.mark.parametrize(
    ("module_name", "attribute"),
    [("vdwsph._fortran", "kernels.lucy_kernel"), ("vdwsph._pairs", "lucy_kernel")],
)
@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("h", [0.7, 2.0, 4.0])
def test_compiled_kernels_equal_numpy(module_name, attribute, dim, h):
    lucy_kernel = _compiled(module_name, attribute)
    rng = np.random.default_rng(dim)
    r = np.sort(np.r_[0.0, h, rng.uniform(0, 1.2 * h, 2000)])
    w, dwdr = lucy_kernel(r, h, dim)
    np.testing.assert_allclose(w, kernels.lucy(r, h, dim), rtol=1e-14, atol=0)
    np.testing.assert_allclose(dwdr, kernels.lucy_dwdr(r, h, dim), rtol=1e-14, atol=0)


# ---------------------------------------------------------------- the Fourier transform


def _lucy_transform_closed_form(u, dim):
    """Lucy's hat W at u = k h: by parts, 1D (60 cos u + 120)/u^4 - 180 sin u/u^5, and
    3D = -(105/4) g'(u)/u with g the 1D cosine integral of the shape."""
    if dim == 1:
        return (60 * np.cos(u) + 120) / u**4 - 180 * np.sin(u) / u**5
    return 105 / 4 * (24 * np.sin(u) / u**5 + (168 * np.cos(u) + 192) / u**6
                      - 360 * np.sin(u) / u**7)


@pytest.mark.parametrize("dim", (1, 3))
def test_fourier_transform_of_lucy_is_the_closed_form(dim):
    u = np.array([2.0, 3.0, 9.56, 20.0, 60.0])  # cancellation spoils the closed form below
    np.testing.assert_allclose(kernels.fourier_transform(u / H, H, dim),
                               _lucy_transform_closed_form(u, dim), rtol=0, atol=1e-12)


@pytest.mark.parametrize("kernel", kernels.KERNELS)
@pytest.mark.parametrize("dim", DIMS)
def test_fourier_transform_is_one_at_zero_and_matches_adaptive_quadrature(kernel, dim):
    from scipy.special import j0

    assert kernels.fourier_transform(0.0, H, dim, kernel) == pytest.approx(1.0, abs=1e-13)
    radial = {1: lambda r, k: 2.0 * np.cos(k * r), 2: lambda r, k: 2 * np.pi * r * j0(k * r),
              3: lambda r, k: 4 * np.pi * r * r * np.sinc(k * r / np.pi)}[dim]
    for k in (0.3, 2.0, 7.0, 25.0):
        def integrand(r, k=k):
            return float(kernels.value(r, H, dim, kernel)) * radial(r, k)

        expected = integrate.quad(integrand, 0.0, H, epsabs=1e-14, epsrel=1e-13, limit=200)[0]
        assert kernels.fourier_transform(k, H, dim, kernel) == pytest.approx(expected, abs=1e-13)


@pytest.mark.parametrize("kernel", kernels.KERNELS)
@pytest.mark.parametrize("dim", DIMS)
def test_fourier_transform_at_small_k_is_the_second_moment(kernel, dim):
    k = 1e-3
    expected = k * k * kernels.second_moment(H, dim, kernel) / (2 * dim)
    assert 1.0 - kernels.fourier_transform(k, H, dim, kernel) == pytest.approx(expected, rel=1e-5)


def test_fourier_transform_keeps_the_shape_of_k():
    k = np.linspace(0.0, 5.0, 12).reshape(3, 4)
    w = kernels.fourier_transform(k, H, 3)
    assert w.shape == (3, 4)
    assert w[1, 2] == pytest.approx(kernels.fourier_transform(float(k[1, 2]), H, 3), rel=1e-14)
    assert isinstance(kernels.fourier_transform(1.0, H, 2), float)
    with pytest.raises(ValueError, match="dimension"):
        kernels.fourier_transform(1.0, H, 4)
