"""Property test: generated scene files, valid and invalid, never make ``sph-run`` fail badly.

Scenes are the tiny test scene with some keys replaced by generated values
(in and out of range, of the wrong type), removed, or joined by unknown keys,
and now and then text that is not TOML at all.  For each, ``sph-run --dry-run``
must return a documented status (0 accepted, 2 refused with a message, 3
unstable) without an exception escaping, and every accepted scene must run
its first steps.
"""

from __future__ import annotations

import contextlib
import io
import tomllib
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from scenes_for_tests import TINY_SCENE  # noqa: E402

BASE = tomllib.loads(TINY_SCENE.format(backend="numpy", integrator="heun"))

numbers = st.one_of(
    st.integers(-3, 400), st.sampled_from([0, 1, 10**9, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(0.01, 20.0),
)
anything = st.one_of(numbers, st.booleans(), st.text(max_size=8),
                     st.lists(st.floats(0.5, 12.0), max_size=4))

KEYS = {
    ("domain", "dimension"): st.one_of(st.sampled_from([2, 3]), anything),
    ("domain", "box"): st.one_of(st.floats(4.0, 9.0), anything),
    ("domain", "boundary"): st.one_of(st.sampled_from(["periodic", "wall"]), anything),
    ("fluid", "preset"): st.one_of(st.sampled_from(["water", "water-paper", "custom"]), anything),
    ("particles", "init"): st.one_of(st.sampled_from(["lattice", "random", "slab"]), anything),
    ("particles", "count"): st.one_of(st.integers(1, 300), anything),
    ("particles", "mass"): st.one_of(st.floats(0.05, 1.0), anything),
    ("particles", "jitter"): st.one_of(st.floats(0.0, 0.3), anything),
    ("numerics", "h"): st.one_of(st.floats(0.5, 1.5), anything),
    ("numerics", "H"): st.one_of(st.floats(1.0, 2.5), anything),
    ("numerics", "dt"): st.one_of(st.floats(1e-6, 1e-3), anything),
    ("numerics", "integrator"): st.one_of(
        st.sampled_from(["heun", "kick_drift_kick", "verlet"]), anything),
    ("numerics", "neighbours"): st.one_of(
        st.sampled_from(["all_pairs", "cells", "verlet"]), anything),
    ("numerics", "backend"): st.one_of(st.sampled_from(["numpy", "cython"]), anything),
    ("numerics", "threads"): st.one_of(st.integers(1, 2), anything),
    ("output", "frame_every"): st.one_of(st.integers(0, 5), anything),
}
KEY_LIST = sorted(KEYS)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


def _dump(doc: dict) -> str:
    out = []
    for table, body in doc.items():
        if isinstance(body, list):
            for entry in body:
                out.append(f"[[{table}]]")
                out += [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
        else:
            out.append(f"[{table}]")
            out += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
    return "\n".join(out) + "\n"


@st.composite
def scenes(draw) -> str:
    if draw(st.integers(0, 19)) == 0:  # now and then, not TOML at all
        return draw(st.text(max_size=40))
    doc = {k: (list(map(dict, v)) if isinstance(v, list) else dict(v)) for k, v in BASE.items()}
    for key in draw(st.lists(st.sampled_from(KEY_LIST), max_size=4, unique=True)):
        table, name = key
        action = draw(st.integers(0, 9))
        if action == 0:
            doc[table].pop(name, None)
        else:
            doc[table][name] = draw(KEYS[key])
    if draw(st.integers(0, 9)) == 0:
        doc["numerics"][draw(st.sampled_from(["dtt", "cores", "h2"]))] = 1
    steps = draw(st.one_of(st.integers(0, 8), st.sampled_from([-1, 10**9 + 1, 2**63 - 1])))
    doc["stage"][0]["steps"] = steps
    return _dump(doc)


def _run_main(args: list[str]) -> tuple[int, str]:
    from vdwsph.cli import run_main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = run_main(args)  # an exception escaping here is the traceback a user sees
    return status, err.getvalue()


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(text=scenes())
def test_generated_scenes_are_refused_cleanly_or_run(tmp_path_factory, text: str) -> None:
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import load_scene

    tmp = tmp_path_factory.mktemp("scene")
    path = tmp / "scene.toml"
    path.write_text(text)
    status, err = _run_main([str(path), "--dry-run", "-o", str(tmp / "run.h5")])
    assert status in (0, 2, 3), (status, err)
    event(f"sph-run status {status}")
    if status == 2:
        assert err.startswith("sph-run:") and len(err.strip()) > len("sph-run:"), err
    if status != 0:
        return
    assert not (tmp / "run.h5").exists()  # a dry run writes nothing
    sim = simulation_from_scene(load_scene(Path(path)))
    first = min(2, sim.total_steps)
    from vdwsph.model import StabilityError

    try:
        sim.run(first)
    except StabilityError:
        return  # refused by the stability guard: a documented outcome (status 3)
    assert sim.state.step == first
