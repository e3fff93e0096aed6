"""Scene keys of the variable smoothing length, and the model a scene builds from them."""

from __future__ import annotations

import numpy as np
import pytest

from vdwsph.adaptive_model import AdaptiveModel
from vdwsph.model import Model
from vdwsph.runner import model_from_scene
from vdwsph.scene import SceneError, parse_scene

BASE = """
[domain]
dimension = 3
box = [24.0, 20.0, 30.0]
boundary = "periodic"

[numerics]
h = 1.5
H = 3.0
backend = "numpy"

[[stage]]
steps = 10
thermostat = "rescale"
temperature = 0.7
"""


def parse(*overrides: str):
    return parse_scene(BASE, source="adaptive.toml", overrides=overrides)


def test_fixed_is_the_default_and_builds_the_fixed_model() -> None:
    scene = parse()
    n = scene.numerics
    assert n.smoothing == "fixed" and not n.adaptive
    assert (n.eta, n.h_min, n.h_max) == (None, None, None)
    model = model_from_scene(scene)
    assert type(model) is Model


def test_adaptive_defaults_follow_h_and_the_box() -> None:
    scene = parse("numerics.smoothing='adaptive'")
    n = scene.numerics
    assert n.eta == 2.0 and n.h_min == n.h == 1.5
    # the shortest periodic length, 20, allows supports up to 10 - skin: h_max H/h = 9.7
    assert n.h_max * n.H / n.h == pytest.approx(0.5 * 20.0 - 0.3)
    assert n.longest_support == pytest.approx(9.7)
    model = model_from_scene(scene)
    assert isinstance(model, AdaptiveModel)
    assert (model.eta, model.eta_long) == (2.0, 4.0)
    assert model.support_max == pytest.approx(9.7)
    again = parse_scene(scene.to_toml(), source="again.toml")
    assert again.numerics == n


def test_box_shrinking_in_a_stage_lowers_the_default_h_max() -> None:
    n = parse("numerics.smoothing='adaptive'", "stage.1.box_scale=0.8").numerics
    assert n.longest_support == pytest.approx(0.5 * 16.0 - 0.3)


@pytest.mark.parametrize("overrides, key, reason", [
    (["numerics.eta=1.5"], "numerics.eta", "only used with smoothing"),
    (["numerics.smoothing='adaptive'", "numerics.eta=0"], "numerics.eta", "positive"),
    (["numerics.smoothing='adaptive'", "numerics.h_min=0.5"], "numerics.h_min",
     "hard-collision"),
    (["numerics.smoothing='adaptive'", "numerics.h_max=0.7"], "numerics.h_max",
     "at least h_min"),
    (["numerics.smoothing='adaptive'", "numerics.h_max=6"], "domain.box",
     "2 (h_max H / h + skin)"),
    (["numerics.smoothing='variable'"], "numerics.smoothing", "adaptive"),
])
def test_bad_adaptive_keys_name_the_key_and_the_reason(overrides, key, reason) -> None:
    with pytest.raises(SceneError) as info:
        parse(*overrides)
    assert key in str(info.value) and reason in str(info.value), str(info.value)


ATTRACTOR = """
[domain]
dimension = 2
box = [13.0, 30.0]
boundary = "periodic"

[fluid]
preset = "water"

[particles]
init = "slab"
mass = 0.4
axis = "y"
slab_width = 10.0
liquid_density = {liquid}
vapour_density = {vapour}
jitter = 0.05
seed = 3

[numerics]
h = 1.0
H = 1.5
dt = 2e-4
integrator = "kick_drift_kick"
backend = "numpy"
hard_collision = 0.4
smoothing = "adaptive"
eta = 1.9
h_min = 0.6

[[stage]]
steps = {steps}
thermostat = "rescale"
temperature = {temperature}

[output]
frame_every = 0
"""


def far_vapour(state, fields, slab: float, margin: float) -> tuple[float, float]:
    """Far-field vapour: mass per area beyond slab/2 + margin from the slab's centre
    (the box centre, where it starts; momentum is zero), and the median SPH density there."""
    Ly, W = state.box[1], state.box[0]
    d = np.abs((state.x[:, 1] - Ly / 2 + Ly / 2) % Ly - Ly / 2)
    far = d > slab / 2 + margin
    area = W * (Ly - 2 * (slab / 2 + margin))
    return float(state.m[far].sum() / area), float(np.median(fields.rho[far]))


def test_vapour_at_half_the_binodal_moves_towards_it() -> None:
    """2D slab at T = 1 (binodal 0.204 / 1.001), the vapour started at half the binodal:
    after 400 steps (0.08 ns) both the far-field mass density and the SPH density there
    have closed a good part of the gap, and neither overshoots."""
    from vdwsph import thermo
    from vdwsph.fluid import water
    from vdwsph.runner import simulation_from_scene

    T = 1.0
    rho_v, rho_l, _ = thermo.binodal(water(), T)
    scene = parse_scene(ATTRACTOR.format(liquid=rho_l, vapour=0.5 * rho_v, steps=400,
                                         temperature=T), source="attractor.toml")
    sim = simulation_from_scene(scene)
    mass0, sph0 = far_vapour(sim.state, sim.fields(), 10.0, 3.0)
    assert mass0 < 0.5 * rho_v and sph0 < 0.6 * rho_v
    sim.run(400)
    mass1, sph1 = far_vapour(sim.state, sim.fields(), 10.0, 3.0)
    assert (mass1 - mass0) > 0.2 * (rho_v - mass0), (mass0, mass1)
    assert (sph1 - sph0) > 0.2 * (rho_v - sph0), (sph0, sph1)
    assert mass1 < 1.1 * rho_v and sph1 < 1.1 * rho_v
