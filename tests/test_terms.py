"""The term registry: one declaration feeds the scene tables, the scene docs and the dry run."""

from __future__ import annotations

import contextlib
import inspect
import io
import warnings
from dataclasses import replace

import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import choices, scene, terms
from vdwsph.fluid import water, water_paper
from vdwsph.integrate import make_integrator
from vdwsph.model import Model, Terms
from vdwsph.scene import SceneError, parse_scene
from vdwsph.simulation import Simulation

# The keys each table accepted before the registry (vdwsph 0.1.0, scene._TABLES).
OLD_TABLES = {
    "domain": {"dimension", "box", "boundary"},
    "fluid": {"preset", "a", "b", "k_b", "M", "c_v", "eta", "eta_v", "conductivity", "si"},
    "fluid.si": {"a", "b", "k_b", "M", "c_v", "eta", "eta_v", "conductivity"},
    "particles": {"init", "count", "spacing", "mass", "temperature", "seed", "jitter",
                  "min_separation", "file", "frame", "liquid_density", "vapour_density",
                  "slab_width", "axis", "glass"},
    "numerics": {"h", "H", "dt", "adaptive_dt", "cfl", "dt_max", "integrator", "neighbours",
                 "skin", "backend", "threads", "hard_collision", "av_alpha", "av_beta",
                 "kernel", "smoothing", "eta", "h_min", "h_max", "shifting",
                 "shifting_every"},
    "stage": {"name", "steps", "thermostat", "temperature", "tau", "box_scale"},
    "output": {"file", "frame_every", "log_every", "checkpoint_every", "checkpoint_file",
               "fields", "float32", "field_every", "compression", "compression_level",
               "chunk_particles"},
}

BASE = """
[[stage]]
steps = 10
thermostat = "rescale"
temperature = 0.9
"""


def tiny(integrator: str = "heun", backend: str = "numpy") -> str:
    return TINY_SCENE.format(integrator=integrator, backend=backend)


def dry_run(text: str, tmp_path, *args: str) -> tuple[int, str, str]:
    from vdwsph.cli import run_main

    path = tmp_path / "scene.toml"
    path.write_text(text)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = run_main([str(path), "--dry-run", "-o", str(tmp_path / "run.h5"), *args])
    return status, out.getvalue(), err.getvalue()


def terms_line(stdout: str) -> list[str]:
    line = next(x for x in stdout.splitlines() if x.startswith("terms "))
    return [t.strip() for t in line.removeprefix("terms").split(",")]


# ------------------------------------------------------------------ tables and docs


def test_generated_tables_accept_the_old_keys_and_only_declared_new_ones():
    tables = scene._tables()
    assert set(tables) == set(OLD_TABLES)
    declared = {k.dotted for t in terms.TERMS for k in t.keys}
    for table, names in tables.items():
        assert len(names) == len(set(names)), f"{table} declares a key twice"
        assert OLD_TABLES[table] <= set(names), f"{table} lost a key users write"
        for name in set(names) - OLD_TABLES[table]:
            assert f"{table.replace('.si', '')}.{name}" in declared, (table, name)


def test_every_declared_key_is_documented_with_its_default():
    doc = scene.__doc__
    assert doc is not None and "drag" not in doc
    assert "integrator" in help_text()
    for table, declared in scene._keys().items():
        assert f"``[{table}]``" in doc or table == "stage"
        for key in declared:
            assert f"    {key.name} " in doc or f"    {key.name}\n" in doc, key.dotted
    assert 'default "all_pairs"' in doc and 'default "heun"' in doc
    for term in terms.TERMS:
        assert term.label in doc


def help_text() -> str:
    import pydoc

    return pydoc.getdoc(scene)


def test_defaults_of_choices_are_those_of_vdwsph_choices():
    n = parse_scene(BASE).numerics
    assert n.backend == choices.DEFAULTS["backend"]
    assert n.integrator == choices.DEFAULTS["integrator"]
    assert n.neighbours == choices.DEFAULTS["neighbour_method"]
    assert n.threads == choices.DEFAULTS["threads"]
    assert n.hard_collision == choices.DEFAULTS["hard_collision"]
    numerics = {k.name: k for k in terms.keys("numerics")}
    assert numerics["backend"].choices == choices.BACKENDS
    assert numerics["integrator"].choices == choices.INTEGRATORS
    assert numerics["neighbours"].choices == choices.NEIGHBOUR_METHODS


def test_simulation_defaults_agree_with_the_scene():
    sim = inspect.signature(Simulation).parameters
    assert sim["hard_collision"].default == choices.DEFAULTS["hard_collision"]
    assert sim["integrator"].default == choices.DEFAULTS["integrator"]


def test_model_defaults_agree_with_the_scene():
    from vdwsph.describe import backend_threads, current_name

    model = Model(water(), 1.0, 2.0, backend="numpy")
    assert backend_threads(model.backend) == choices.DEFAULTS["threads"]
    assert model.neighbours.method == choices.DEFAULTS["neighbour_method"]
    assert current_name("neighbour_method", model.neighbours.method) == \
        parse_scene(BASE).numerics.neighbours
    integrator = inspect.signature(make_integrator).parameters
    assert integrator["hard_collision"].default == choices.DEFAULTS["hard_collision"]


def test_model_and_scene_take_the_same_smoothing_lengths():
    """H = h (one scale) is accepted by both, H < h refused by both."""
    assert parse_scene(BASE, overrides=["numerics.h=2.0", "numerics.H=2.0"]).numerics.H == 2.0
    assert Model(water(), 2.0, 2.0, backend="numpy").H == 2.0
    with pytest.raises(SceneError, match=r"numerics\.H: .*must be at least h"):
        parse_scene(BASE, overrides=["numerics.h=2.0", "numerics.H=1.5"])
    with pytest.raises(ValueError, match="H must be at least h"):
        Model(water(), 2.0, 1.5, backend="numpy")


def test_a_key_out_of_its_declared_bounds_is_named():
    with pytest.raises(SceneError, match=r"numerics\.av_alpha: must not be negative"):
        parse_scene(BASE, overrides=["numerics.av_alpha=-1"])
    with pytest.raises(SceneError, match=r"numerics\.av_alph: unknown key.*'av_alpha'"):
        parse_scene(BASE + "\n[numerics]\nav_alph = 1.0\n")
    with pytest.raises(SceneError, match=r"fluid\.si\.conductivty: unknown key.*'conductivity'"):
        parse_scene(BASE + "\n[fluid.si]\nconductivty = 1.0\n")


# ------------------------------------------------------------------ old spellings


@pytest.mark.parametrize(("key", "old", "new"), [("integrator", "verlet", "kick_drift_kick"),
                                                 ("neighbours", "verlet", "all_pairs")])
def test_old_spellings_warn_and_resolve(key: str, old: str, new: str):
    with pytest.warns(DeprecationWarning, match=rf"numerics\.{key}: .*'{old}' is now called "
                      rf"'{new}'"):
        n = parse_scene(BASE, overrides=[f"numerics.{key}={old}"]).numerics
    assert getattr(n, key) == new
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert getattr(parse_scene(BASE, overrides=[f"numerics.{key}={new}"]).numerics,
                       key) == new


def test_old_spellings_run_from_the_command_line_with_a_warning(tmp_path):
    text = tiny("verlet").replace("threads = 1", 'threads = 1\nneighbours = "verlet"')
    status, out, err = dry_run(text, tmp_path)
    assert status == 0, err
    assert "Traceback" not in err
    assert "sph-run: warning:" in err and "'kick_drift_kick'" in err and "'all_pairs'" in err
    assert "kick_drift_kick integrator, all_pairs neighbour list" in out


# ------------------------------------------------------------------ which terms are on


@pytest.mark.parametrize("fluid", [water(), water_paper(), water().replace(M=0.0, eta=0.0),
                                   water().replace(a=0.0, M=0.0, conductivity=0.0),
                                   water().replace(eta_v=0.0)])
@pytest.mark.parametrize("av", [(0.0, 0.0), (0.5, 0.0), (0.0, 1.0)])
def test_flags_are_the_models_terms(fluid, av):
    numerics = {"av_alpha": av[0], "av_beta": av[1]}
    assert Terms(**terms.flags(fluid, numerics)) == Terms.for_fluid(fluid, *av)


CASES = [
    ([], ["repulsion (h)", "cohesion (H)", "square gradient M", "shear viscosity",
          "bulk viscosity", "heat conduction", "hard collisions"]),
    (["fluid.M=0", "fluid.eta=0", "numerics.hard_collision=0"],
     ["repulsion (h)", "cohesion (H)", "bulk viscosity", "heat conduction"]),
    (["fluid.a=0", "fluid.M=0", "fluid.eta_v=0", "fluid.conductivity=0",
      "numerics.av_alpha=0.5"],
     ["repulsion (h)", "shear viscosity", "artificial viscosity", "hard collisions"]),
]


@pytest.mark.parametrize(("overrides", "expected"), CASES)
def test_the_dry_run_lists_exactly_the_computed_terms(tmp_path, overrides, expected):
    sets = [x for o in overrides for x in ("--set", o)]
    status, out, err = dry_run(tiny(), tmp_path, *sets)
    assert status == 0, err
    assert terms_line(out) == expected
    line = next(x for x in out.splitlines() if x.startswith("passes "))
    listed = line.removeprefix("passes").split("(")[0].replace(",", " ").split()
    needed = {p for t in terms.TERMS if t.label in expected for p in t.passes}
    assert listed == [p for p in terms.PASSES if p in needed]
    s = parse_scene(tiny(), overrides=overrides)
    from vdwsph.runner import model_from_scene

    flags = model_from_scene(s).terms
    by_flag = {t.flag: t.label for t in terms.TERMS if t.flag}
    for flag, label in by_flag.items():  # the model computes what the dry run says
        assert getattr(flags, flag) == (label in expected), flag


def test_variable_smoothing_is_listed_when_adaptive():
    s = parse_scene(BASE, overrides=['numerics.smoothing="adaptive"'])
    assert "variable smoothing length (grad-h)" in terms.computed(
        terms.values(s.fluid, s.numerics))
    assert "variable smoothing length (grad-h)" not in terms.computed(
        terms.values(s.fluid, replace(s.numerics, smoothing="fixed")))


# ------------------------------------------------------------------ one home


DRAG = terms.Term(
    "test_drag", "test drag",
    "A linear drag -gamma v, declared only to show that one declaration is enough.",
    keys=(terms.Key("numerics", "drag_gamma", "number", "drag rate gamma of the test term, "
                    ">= 0.", default=0.0, minimum=0.0),),
    passes=("rates",), preparation="none", flag=None,
    switch=terms.positive("numerics.drag_gamma"),
)


def test_a_new_term_appears_in_the_tables_the_docs_and_the_dry_run(tmp_path, monkeypatch):
    monkeypatch.setattr(terms, "TERMS", (*terms.TERMS, DRAG))
    assert "drag_gamma" in scene._tables()["numerics"]
    reference = scene.key_reference()
    assert "drag_gamma" in reference and "drag rate gamma of the test term" in reference
    assert "test drag: A linear drag" in reference
    # parsed, checked against its bounds, and kept
    s = parse_scene(BASE, overrides=["numerics.drag_gamma=0.25"])
    assert s.numerics.extra["drag_gamma"] == 0.25
    assert parse_scene(s.to_toml()).numerics.extra["drag_gamma"] == 0.25
    with pytest.raises(SceneError, match=r"numerics\.drag_gamma: must not be negative"):
        parse_scene(BASE, overrides=["numerics.drag_gamma=-1"])
    # the dry run lists it when it is on, and only then
    status, out, err = dry_run(tiny(), tmp_path, "--set", "numerics.drag_gamma=0.25")
    assert status == 0, err
    assert terms_line(out)[-1] == "test drag"
    status, out, err = dry_run(tiny(), tmp_path)
    assert status == 0, err
    assert "test drag" not in terms_line(out)


def test_every_term_declares_known_passes_and_flags():
    fields = set(Terms.__dataclass_fields__)
    flagged = {t.flag for t in terms.TERMS if t.flag}
    assert flagged == fields  # every flag of the model has exactly one term
    names = [t.name for t in terms.TERMS]
    assert len(names) == len(set(names))
    dotted = [k.dotted for t in terms.TERMS for k in t.keys]
    assert len(dotted) == len(set(dotted))  # a key belongs to one term
    with pytest.raises(ValueError, match="unknown passes"):
        terms.Term("x", "x", "x", (), ("density",), "", None, terms.always)
