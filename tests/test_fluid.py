"""The Fluid parameter set, its validation and the water presets."""

import dataclasses

import numpy as np
import pytest

from vdwsph import units
from vdwsph.fluid import WATER_SI, Fluid, water, water_paper


def test_water_preset_is_the_si_set_converted():
    fluid = water()
    for name, value in WATER_SI.items():
        assert getattr(fluid, name) == pytest.approx(units.to_scaled(value, name), rel=1e-15, abs=0)
        assert fluid.to_si()[name] == pytest.approx(value, rel=1e-14, abs=0)


@pytest.mark.parametrize("name", ["a", "b", "k_b", "M"])
def test_water_preset_within_0p2_percent_of_paper_values(name):
    converted, quoted = getattr(water(), name), getattr(water_paper(), name)
    assert abs(converted / quoted - 1) < 2e-3


def test_heat_capacity_defaults_to_gas_constant_and_can_be_set():
    assert water().c_v == water().k_b
    assert water_paper().c_v == water_paper().k_b
    fluid = water(c_v=1.5 * water().k_b)
    assert fluid.c_v == 1.5 * fluid.k_b
    assert fluid.replace(eta=3.0).c_v == fluid.c_v
    reset = fluid.replace(k_b=2.0, c_v=None)
    assert reset.c_v == 2.0


def test_transport_defaults_and_overrides():
    fluid = water(eta=5.0, eta_v=1.0, conductivity=2.0)
    assert (fluid.eta, fluid.eta_v, fluid.conductivity) == (5.0, 1.0, 2.0)
    si = water().to_si()
    assert si["eta"] == pytest.approx(water().eta * units.unit("viscosity"), rel=1e-15)
    assert si["conductivity"] == pytest.approx(
        water().conductivity * units.unit("thermal_conductivity"), rel=1e-15
    )


def test_from_si_converts_every_field():
    si = dict(WATER_SI, c_v=700.0, eta=1e-3, eta_v=2e-3, conductivity=0.6)
    fluid = Fluid.from_si(**si)
    assert fluid.eta == pytest.approx(1e-3 / units.unit("viscosity"))
    assert fluid.conductivity == pytest.approx(0.6 / units.unit("thermal_conductivity"))
    assert fluid.c_v == pytest.approx(700.0 / units.unit("c_v"))
    back = fluid.to_si()
    for name, value in si.items():
        assert back[name] == pytest.approx(value, rel=1e-14, abs=0)


def test_from_si_rejects_unknown_names():
    with pytest.raises(ValueError, match="viscosity_bulk"):
        Fluid.from_si(a=1.0, b=1e-3, k_b=400.0, viscosity_bulk=1.0)


@pytest.mark.parametrize("name", ["a", "b", "k_b", "M", "c_v", "eta", "eta_v", "conductivity"])
def test_negative_parameter_rejected_with_its_name(name):
    good = water()
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        good.replace(**{name: -1.0})


@pytest.mark.parametrize("name", ["k_b", "c_v"])
def test_zero_gas_constant_or_heat_capacity_rejected(name):
    with pytest.raises(ValueError, match=name):
        water().replace(**{name: 0.0})


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "1.0", True])
def test_non_numbers_rejected(bad):
    with pytest.raises(ValueError, match="a "):
        Fluid(a=bad, b=0.5, k_b=1.0)


def test_ideal_gas_allowed_and_cohesion_flag():
    ideal = Fluid(a=0.0, b=0.0, k_b=1.0)
    assert not ideal.has_cohesion
    assert Fluid(a=0.0, b=0.0, k_b=1.0, M=1.0).has_cohesion
    assert water().has_cohesion
    assert isinstance(ideal.a, float) and isinstance(Fluid(a=np.int64(2), b=0, k_b=1).a, float)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        water().a = 1.0  # type: ignore[misc]
