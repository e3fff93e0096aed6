"""Scaled units: the exponent table, dimensional consistency and round trips."""

import numpy as np
import pytest

from vdwsph import units

U = units.unit


@pytest.mark.parametrize("quantity", units.quantities())
def test_round_trip_to_round_off(quantity):
    values = np.array([1e-30, 3.7, -2.5e12, 0.0])
    back = units.to_si(units.to_scaled(values, quantity), quantity)
    np.testing.assert_allclose(back, values, rtol=1e-15, atol=0)


def test_scalar_in_scalar_out_and_shape_kept():
    assert np.ndim(units.to_scaled(1.0, "density")) == 0
    assert units.to_si(np.ones((2, 3)), "pressure").shape == (2, 3)


def test_base_units():
    assert U("length") == units.LENGTH
    assert U("mass") == units.MASS
    assert U("time") == units.TIME
    assert U("temperature") == units.TEMPERATURE


def test_derived_units_are_dimensionally_consistent():
    length, mass, time, temp = U("length"), U("mass"), U("time"), U("temperature")
    rel = {"rtol": 1e-14}
    np.testing.assert_allclose(U("density"), mass / length**3, **rel)
    np.testing.assert_allclose(U("velocity"), length / time, **rel)
    np.testing.assert_allclose(U("force"), mass * U("acceleration"), **rel)
    np.testing.assert_allclose(U("energy"), U("force") * length, **rel)
    np.testing.assert_allclose(U("specific_energy"), U("energy") / mass, **rel)
    np.testing.assert_allclose(U("pressure"), U("energy") / U("volume"), **rel)
    np.testing.assert_allclose(U("viscosity"), U("pressure") * time, **rel)
    np.testing.assert_allclose(U("diffusivity"), U("viscosity") / U("density"), **rel)
    # conductivity: power per (length * temperature); heat flux = conductivity * T / length
    np.testing.assert_allclose(U("thermal_conductivity"), U("energy") / (time * length * temp),
                               **rel)
    np.testing.assert_allclose(U("heat_flux"), U("thermal_conductivity") * temp / length, **rel)
    np.testing.assert_allclose(U("surface_tension"), U("energy") / U("area"), **rel)
    np.testing.assert_allclose(U("specific_volume"), 1 / U("density"), **rel)


def test_van_der_waals_parameter_units_match_the_equation_of_state():
    # p = rho k_b T / (1 - rho b) - a rho^2 and the gradient energy (M/2)|grad rho|^2
    rel = {"rtol": 1e-14}
    np.testing.assert_allclose(U("b") * U("density"), 1.0, **rel)
    np.testing.assert_allclose(U("density") * U("k_b") * U("temperature"), U("pressure"), **rel)
    np.testing.assert_allclose(U("a") * U("density") ** 2, U("pressure"), **rel)
    np.testing.assert_allclose(U("M") * (U("density") / U("length")) ** 2, U("pressure"), **rel)
    assert U("c_v") == U("k_b") == U("specific_heat")


def test_unknown_quantity_names_itself_and_lists_valid_ones():
    with pytest.raises(ValueError, match="'densty'") as info:
        units.to_scaled(1.0, "densty")
    assert "density" in str(info.value) and "viscosity" in str(info.value)
    with pytest.raises(ValueError, match="unknown quantity"):
        units.to_si(1.0, "furlong")
