"""Scene keys of the variable smoothing length, and the model a scene builds from them."""

from __future__ import annotations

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
