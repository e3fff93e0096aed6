"""Scene files: validation errors name the key, defaults, overrides, bundled scenes, round trip."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from vdwsph import thermo, units
from vdwsph.fluid import water, water_paper
from vdwsph.scene import (
    Scene,
    SceneError,
    bundled_scenes,
    find_scene,
    load_scene,
    parse_scene,
)

SRC = "base.toml"

BASE = """
[[stage]]
name = "hot"
steps = 10
thermostat = "rescale"
temperature = 1.5

[[stage]]
name = "cold"
steps = 20
thermostat = "rescale"
temperature = 0.5
"""

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def parse(*overrides: str, text: str = BASE) -> Scene:
    return parse_scene(text, source=SRC, overrides=overrides)


def error(*overrides: str, text: str = BASE) -> str:
    with pytest.raises(SceneError) as info:
        parse(*overrides, text=text)
    return str(info.value)


def same_scene(a: Scene, b: Scene) -> bool:
    skip = {"text", "source", "overrides"}
    return all(
        getattr(a, f.name) == getattr(b, f.name)
        for f in dataclasses.fields(Scene) if f.name not in skip
    )


# ------------------------------------------------------------------ defaults and bundled


def test_defaults_are_the_papers_3d_scene():
    scene = parse()
    n = scene.numerics
    assert (n.h, n.H, n.dt, n.integrator, n.neighbours, n.skin) == (2, 4, 1e-4, "heun",
                                                                     "all_pairs", 0.3)
    assert (n.backend, n.threads, n.hard_collision, n.av_alpha, n.av_beta) == ("fortran", 2,
                                                                               0.6, 0, 0)
    assert scene.domain.box == (10.0,) * 3 and scene.domain.periodic == (True,) * 3
    p = scene.particles
    # a unit-spacing lattice of the 10^3 box at mass 0.4: mean density 0.4
    assert p.init == "lattice" and p.count == 1000 and p.mass == 0.4 and p.jitter == 0.1
    assert p.temperature == scene.stages[0].temperature  # starts at the first target
    assert scene.fluid == water()
    assert scene.total_steps == 30
    assert scene.output.file == "base.h5"
    assert scene.output.checkpoint_file == "base.checkpoint.h5"


def test_bundled_scenes_load_by_name_and_match_the_example_links():
    names = bundled_scenes()
    assert {"quench", "volume_quench_2d", "slab"} <= set(names)
    for name in names:
        by_name = load_scene(name)
        link = EXAMPLES / f"{name}.toml"
        # The installed copy (site-packages, or the source tree when editable).
        assert link.read_text() == find_scene(name).read_text()
        assert same_scene(by_name, load_scene(link))


def test_quench_scene_is_unstable_after_the_quench():
    scene = load_scene("quench")
    d = scene.domain
    rho = scene.particles.mass * scene.particles.count / math.prod(d.box)
    t_c = thermo.critical_point(scene.fluid)[0]
    first, last = scene.stages[0], scene.stages[-1]
    assert first.temperature > t_c  # equilibrated as a supercritical fluid
    low, high = thermo.spinodal(scene.fluid, last.temperature)
    assert low < rho < high
    assert (d.dimension, scene.particles.jitter) == (3, 0.1)


def test_volume_quench_expands_from_stable_into_unstable():
    scene = load_scene("volume_quench_2d")
    d, p = scene.domain, scene.particles
    assert d.dimension == 2
    rho0 = p.mass * p.count / math.prod(d.box)
    scale = math.prod(s.box_scale for s in scene.stages)
    rho1 = rho0 / scale**2
    temperatures = {s.temperature for s in scene.stages}
    assert len(temperatures) == 1
    (t,) = temperatures
    assert t < thermo.critical_point(scene.fluid)[0]
    rho_v, rho_l, _ = thermo.binodal(scene.fluid, t)
    low, high = thermo.spinodal(scene.fluid, t)
    assert rho0 > rho_l  # a stable liquid before the expansion
    assert low < rho1 < high


def test_slab_scene_starts_at_the_binodal():
    scene = load_scene("slab")
    p = scene.particles
    rho_v, rho_l, _ = thermo.binodal(scene.fluid, p.temperature)
    assert (p.vapour_density, p.liquid_density) == (float(rho_v), float(rho_l))
    assert scene.domain.box[p.axis] == max(scene.domain.box)


def test_to_toml_parses_back_to_the_same_scene():
    scenes = [load_scene(n) for n in bundled_scenes()]
    scenes.append(parse("numerics.dt=2e-4", "particles.spacing=1.25",
                        "fluid.si.eta=1e-3", "stage.1.temperature=[2.0, 1.5]"))
    scenes.append(parse("particles.init='file'", "particles.file='earlier.h5'"))
    scenes.append(parse("particles.init='random'", "particles.count=300",
                        "domain.boundary=['wall', 'periodic', 'periodic']",
                        "stage.2.thermostat='relax'", "stage.2.tau=0.01"))
    for scene in scenes:
        again = parse_scene(scene.to_toml(), source="again.toml")
        assert same_scene(scene, again), scene.source


def test_unknown_scene_name_suggests_a_bundled_one():
    with pytest.raises(SceneError, match="did you mean 'quench'"):
        find_scene("quenh")


# ------------------------------------------------------------------ fluid


def test_fluid_presets_and_overrides():
    assert parse("fluid.preset='water-paper'").fluid == water_paper()
    fluid = parse("fluid.M=0", "fluid.si.conductivity=0.6").fluid
    assert fluid.M == 0
    assert fluid.conductivity == pytest.approx(
        float(units.to_scaled(0.6, "thermal_conductivity")), rel=1e-15)
    assert fluid.a == water().a  # untouched values keep every bit
    # c_v follows k_b unless given
    assert parse("fluid.k_b=3e4").fluid.c_v == 3e4
    assert parse("fluid.k_b=3e4", "fluid.c_v=4.5e4").fluid.c_v == 4.5e4


def test_custom_fluid_needs_every_parameter():
    msg = error("fluid.preset='custom'", "fluid.a=1", "fluid.b=0.5", "fluid.k_b=1")
    assert msg.startswith(f"{SRC}: fluid.preset:") and "M, eta, eta_v, conductivity" in msg
    values = dict(a=7e4, b=0.58, k_b=3.3e4, M=0, eta=1, eta_v=0, conductivity=0)
    fluid = parse("fluid.preset='custom'", *(f"fluid.{k}={v}" for k, v in values.items())).fluid
    assert fluid.c_v == fluid.k_b and fluid.a == 7e4


def test_fluid_key_in_both_tables_is_rejected():
    text = BASE + "\n[fluid]\na = 7e4\n[fluid.si]\na = 1000.0\n"
    assert error(text=text).startswith(f"{SRC}: fluid.si.a: also given as fluid.a")


# ------------------------------------------------------------------ error classes


@pytest.mark.parametrize(
    "text, key, suggestion",
    [
        ("[numerics]\ndtt = 1e-4\n", "numerics.dtt", "dt"),
        ("[numeric]\ndt = 1e-4\n", "numeric", "numerics"),
        ("[particles]\njiter = 0.1\n", "particles.jiter", "jitter"),
        ("[fluid.si]\netta = 1.0\n", "fluid.si.etta", "eta"),
        ("[output]\nframes_every = 5\n", "output.frames_every", "frame_every"),
    ],
)
def test_unknown_key_names_the_closest_valid_one(text, key, suggestion):
    msg = error(text=BASE + text)
    assert msg.startswith(f"{SRC}: {key}: unknown")
    assert msg.endswith(f"did you mean {suggestion!r}?")


def test_a_table_key_holding_a_value_is_a_type_error():
    msg = error(text=BASE + "\n[fluid]\nsi = 3\n")
    assert msg.startswith(f"{SRC}: fluid.si: expected a table, got integer 3")


def test_unknown_key_in_a_stage_gives_the_stage_number():
    text = BASE + "\n[[stage]]\nstpes = 4\n"
    assert error(text=text).startswith(f"{SRC}: stage.3.stpes: unknown key; did you mean 'steps'")


@pytest.mark.parametrize(
    "override, key, expected",
    [
        ("numerics.dt='abc'", "numerics.dt", "a number, got string 'abc'"),
        ("numerics.threads=2.5", "numerics.threads", "an integer, got number 2.5"),
        ("numerics.adaptive_dt=1", "numerics.adaptive_dt", "true or false, got integer 1"),
        ("numerics.backend=3", "numerics.backend", "a string, got integer 3"),
        ("stage.1.steps=true", "stage.1.steps", "an integer, got boolean true"),
        ("domain.box='ten'", "domain.box", "a number or a list of 3 numbers"),
        ("particles.mass=[1]", "particles.mass", "a number, got array"),
    ],
)
def test_wrong_type_names_the_expected_type(override, key, expected):
    msg = error(override)
    assert msg.startswith(f"{SRC}: {key}: expected {expected}")


@pytest.mark.parametrize(
    "overrides, key, reason",
    [
        (["numerics.h=5"], "numerics.H", "must be at least h"),
        (["numerics.h=5", "numerics.H=4.9"], "numerics.H", "must be at least h"),
        (["numerics.h=0"], "numerics.h", "positive"),
        (["numerics.dt=0"], "numerics.dt", "positive"),
        (["numerics.dt=-1e-4"], "numerics.dt", "positive"),
        (["numerics.threads=0"], "numerics.threads", "at least 1"),
        (["numerics.skin=-0.1"], "numerics.skin", "negative"),
        (["numerics.cfl=1.5"], "numerics.cfl", "(0, 1]"),
        (["numerics.hard_collision=2"], "numerics.hard_collision", "below h"),
        (["numerics.av_beta=-1"], "numerics.av_beta", "negative"),
        (["numerics.backend='cuda'"], "numerics.backend", "'numpy', 'fortran', 'cython'"),
        (["numerics.integrator='euler'"], "numerics.integrator", "'heun', 'kick_drift_kick'"),
        (["numerics.neighbours='tree'"], "numerics.neighbours", "'all_pairs', 'cells'"),
        (["particles.init='cloud'"], "particles.init", "'lattice'"),
        (["particles.mass=0"], "particles.mass", "positive"),
        (["particles.count=0"], "particles.count", "at least 1"),
        (["particles.count=999"], "particles.count", "do not form a lattice"),
        (["particles.count=1000", "particles.spacing=1"], "particles.spacing", "not both"),
        (["particles.jitter=0.5"], "particles.jitter", "half the lattice spacing"),
        (["particles.temperature=-1"], "particles.temperature", "positive"),
        (["particles.min_separation=0.5"], "particles.min_separation", "not used with init"),
        (["particles.spacing=0.55", "particles.mass=0.05"], "particles.spacing",
         "hard-collision"),
        (["particles.mass=2"], "particles.mass", "rho b"),
        (["particles.mass=0.2"], "particles.mass", "hard-collision distance"),
        (["stage.1.steps=-1"], "stage.1.steps", "at least 0"),
        (["stage.2.temperature=0"], "stage.2.temperature", "positive"),
        (["stage.2.temperature=[1.0, -0.5]"], "stage.2.temperature", "positive"),
        (["stage.2.temperature=[1.0, 0.5, 0.2]"], "stage.2.temperature", "[start, end]"),
        (["stage.1.thermostat='berendsen'"], "stage.1.thermostat", "'rescale'"),
        (["stage.1.thermostat='relax'"], "stage.1.tau", "required"),
        (["stage.1.tau=0.01"], "stage.1.tau", "only used with thermostats 'relax' and 'local'"),
        (["stage.1.thermostat='local'"], "stage.1.tau", "required with thermostat 'local'"),
        (["stage.1.thermostat='relax'", "stage.1.tau=0"], "stage.1.tau", "positive"),
        (["stage.1.thermostat='none'"], "stage.1.temperature", "no effect"),
        (["stage.1.box_scale=0"], "stage.1.box_scale", "positive"),
        (["stage.2.box_scale=0.8"], "stage.2.box_scale", "axis x"),
        (["stage.2.name='hot'"], "stage.2.name", "already the name"),
        (["domain.dimension=4"], "domain.dimension", "2 or 3"),
        (["domain.box=[10, 10]"], "domain.box", "needs 3 lengths"),
        (["domain.box=[10, 10, -3]"], "domain.box", "positive"),
        (["domain.box=[10, 10, 8]"], "domain.box", "axis z"),
        (["domain.boundary='open'"], "domain.boundary", "'periodic' or 'wall'"),
        (["domain.boundary=['periodic', 'wall']"], "domain.boundary", "needs 3 entries"),
        (["fluid.eta=-1"], "fluid.eta", "negative"),
        (["fluid.si.conductivity=-0.6"], "fluid.si.conductivity", "negative"),
        (["fluid.k_b=0"], "fluid.k_b", "positive"),
        (["fluid.preset='steam'"], "fluid.preset", "'water'"),
        (["output.frame_every=-1"], "output.frame_every", "at least 0"),
        (["output.checkpoint_file='base.h5'"], "output.checkpoint_file", "other than"),
    ],
)
def test_impossible_values_name_the_key_and_the_reason(overrides, key, reason):
    msg = error(*overrides)
    assert msg.startswith(f"{SRC}: {key}: "), msg
    assert reason in msg


def test_periodic_check_uses_h_plus_skin():
    need = 2 * (4.0 + 0.3)
    parse(f"domain.box=[10, 10, {need}]")  # exactly enough is fine
    msg = error(f"domain.box=[10, 10, {need * 0.99}]")
    assert "axis z" in msg and f"{need:.4g}" in msg
    # walls have no minimum length
    parse(f"domain.box=[10, 10, {need * 0.99}]", "domain.boundary=['periodic', 'periodic', "
          "'wall']")


def test_compression_to_rho_b_above_one_is_rejected():
    # box 30 with 27000 particles: rho = 0.4; halving the box gives rho = 3.2, rho b > 1
    msg = error("domain.box=30", "particles.count=27000", "stage.2.box_scale=0.5")
    assert msg.startswith(f"{SRC}: stage.2.box_scale: compresses")


def test_liquid_separation_check_follows_the_binodal():
    fluid = water()
    t = 0.5
    rho_l = float(thermo.binodal(fluid, t)[1])
    m_limit = 0.6**3 * rho_l  # (m / rho_l)^(1/3) = hard-collision distance
    parse(f"particles.mass={m_limit * 1.01}", "particles.spacing=1.25")
    msg = error(f"particles.mass={m_limit * 0.99}", "particles.spacing=1.25")
    assert msg.startswith(f"{SRC}: particles.mass:")


def test_random_and_slab_keys():
    scene = parse("particles.init='random'", "particles.count=500")
    assert scene.particles.min_separation == scene.numerics.hard_collision
    assert error("particles.init='random'").startswith(f"{SRC}: particles.count: required")
    msg = error("particles.init='random'", "particles.count=20000")
    assert msg.startswith(f"{SRC}: particles.min_separation:") and "fill" in msg
    assert error("particles.init='slab'", "particles.count=10").startswith(
        f"{SRC}: particles.count: not used with init = 'slab'")
    slab = ["particles.init='slab'", "domain.box=[10, 10, 30]", "particles.temperature=0.7"]
    assert parse(*slab).particles.axis == 2
    assert error(*slab, "particles.slab_width=30").startswith(f"{SRC}: particles.slab_width:")
    assert error(*slab, "particles.liquid_density=0.5", "particles.vapour_density=0.6"
                 ).startswith(f"{SRC}: particles.vapour_density:")
    assert error(*slab, "particles.axis='w'").startswith(f"{SRC}: particles.axis:")
    assert error(*slab, "particles.temperature=1.3").startswith(
        f"{SRC}: particles.temperature:")
    assert error("particles.init='file'").startswith(f"{SRC}: particles.file: required")


def test_stage_table_errors():
    assert error(text="[numerics]\ndt = 1e-4\n").startswith(f"{SRC}: stage: at least one")
    assert error(text="[stage]\nsteps = 3\n").startswith(f"{SRC}: stage: expected an array")
    assert error(text="[[stage]]\nthermostat = 'none'\n").startswith(
        f"{SRC}: stage.1.steps: required")
    msg = error(text="[[stage]]\nsteps = 5\n")  # no thermostat: no initial temperature
    assert msg.startswith(f"{SRC}: particles.temperature: required")
    ramp = parse("stage.1.temperature=[2.0, 1.5]")
    assert ramp.stages[0].temperature_start == 2.0 and ramp.stages[0].temperature_end == 1.5
    assert ramp.particles.temperature == 2.0


def test_malformed_toml_reports_line_and_column():
    text = BASE + "\n[numerics]\ndt = = 3\n"
    line = text.splitlines().index("dt = = 3") + 1
    msg = error(text=text)
    assert msg.startswith(f"{SRC}: invalid TOML:")
    assert re.search(rf"line {line}, column \d+", msg), msg


def test_load_scene_messages_start_with_the_file_name(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(BASE + "\n[numerics]\nintegrator = 'rk4'\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value).startswith(f"{path}: numerics.integrator:")


# ------------------------------------------------------------------ overrides


def test_overrides_apply_before_validation():
    scene = parse("numerics.dt=2e-4", "stage.2.steps=100", "particles.seed=3",
                  "numerics.backend=numpy", "domain.box=[10, 10, 12]")
    assert scene.numerics.dt == 2e-4 and scene.stages[1].steps == 100
    assert scene.particles.seed == 3 and scene.numerics.backend == "numpy"
    assert scene.domain.box == (10.0, 10.0, 12.0)
    assert scene.overrides[0] == "numerics.dt=2e-4"
    assert scene.text == BASE
    assert "numerics.dt=2e-4" in scene.to_toml().splitlines()[1]


@pytest.mark.parametrize(
    "override, start, detail",
    [
        ("numerics.dtt=1", "numerics.dtt", "did you mean 'dt'?"),
        ("numeric.dt=1", "numeric", "did you mean 'numerics'?"),
        ("stage.5.steps=1", "stage.5", "no such stage"),
        ("stage.steps=1", "stage.steps", "stage number"),
        ("stage.1.stepz=1", "stage.1.stepz", "did you mean 'steps'?"),
        ("numerics.dt", "override 'numerics.dt'", "key=value"),
        ("domain.box.x=3", "domain.box.x", "no such key"),
    ],
)
def test_bad_override_paths(override, start, detail):
    msg = error(override)
    assert msg.startswith(f"{SRC}: {start}"), msg
    assert detail in msg
