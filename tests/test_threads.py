"""OpenMP threads: which count wins, the cap at the usable cores, the wait policy."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import backends
from vdwsph.runner import model_from_scene
from vdwsph.scene import parse_scene
from vdwsph.threads import (
    SPIN_COUNT,
    ThreadsWarning,
    configure_wait_policy,
    resolve_threads,
    usable_cores,
)


def test_explicit_wins_over_the_environment_which_wins_over_the_scene() -> None:
    env = {"OMP_NUM_THREADS": "3"}
    assert resolve_threads(1, 2, env, cores=4) == (1, "explicit")
    assert resolve_threads(None, 2, env, cores=4) == (3, "OMP_NUM_THREADS")
    assert resolve_threads(None, 2, {}, cores=4) == (2, "scene")
    assert resolve_threads(None, 2, {"OMP_NUM_THREADS": "4,2"}, cores=4) == (4, "OMP_NUM_THREADS")
    assert resolve_threads(None, 2, {"OMP_NUM_THREADS": "junk"}, cores=4) == (2, "scene")


def test_the_scene_default_is_lowered_to_the_cores_an_explicit_count_warns() -> None:
    assert resolve_threads(None, 8, {}, cores=2) == (2, "scene")
    with pytest.warns(ThreadsWarning, match="4 OpenMP threads asked for .* 2 usable"):
        assert resolve_threads(4, 1, {}, cores=2) == (4, "explicit")
    with pytest.warns(ThreadsWarning, match="OMP_NUM_THREADS"):
        assert resolve_threads(None, 1, {"OMP_NUM_THREADS": "3"}, cores=2)[0] == 3


def test_usable_cores_follow_the_affinity() -> None:
    assert usable_cores() == len(os.sched_getaffinity(0))


def test_wait_policy_keeps_what_the_environment_chose() -> None:
    for given in ({"OMP_WAIT_POLICY": "active"}, {"GOMP_SPINCOUNT": "1"}):
        env = dict(given)
        assert configure_wait_policy(env, load=0.0, cores=2) == {}
        assert env == given
    env: dict[str, str] = {}
    assert configure_wait_policy(env, load=0.0, cores=2) == {"GOMP_SPINCOUNT": str(SPIN_COUNT)}
    env = {}
    # One busy process on two cores: no second core for a second thread.
    assert configure_wait_policy(env, load=1.0, cores=2) == {"OMP_WAIT_POLICY": "passive"}
    assert env == {"OMP_WAIT_POLICY": "passive"}
    assert configure_wait_policy({}, load=1.0, cores=8) == {"GOMP_SPINCOUNT": str(SPIN_COUNT)}


def test_the_policy_is_set_before_the_compiled_modules_load() -> None:
    # A fresh interpreter: importing vdwsph sets the policy, and libgomp (loaded by
    # the compiled modules afterwards) sees it; an explicit one is left alone.
    code = ("import os, vdwsph; from vdwsph.threads import wait_policy; "
            "print(os.environ.get('OMP_WAIT_POLICY'), os.environ.get('GOMP_SPINCOUNT'), "
            "wait_policy())")
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "VDWSPH_KEEP_OMP_ENV")}
    out = subprocess.run([sys.executable, "-c", code], env=clean, capture_output=True,
                         text=True, check=True).stdout.split()
    assert (out[0] == "passive") != (out[1] == str(SPIN_COUNT))
    assert "set by vdwsph" in " ".join(out)
    kept = subprocess.run([sys.executable, "-c", code], env={**clean, "GOMP_SPINCOUNT": "7"},
                          capture_output=True, text=True, check=True).stdout.split()
    assert kept[:2] == ["None", "7"]


def test_model_from_scene_takes_the_environment_over_the_scene(monkeypatch) -> None:
    fast = "fortran" if "fortran" in backends.available() else "cython"
    scene = parse_scene(TINY_SCENE.format(backend=fast, integrator="heun"), "t.toml")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    model = model_from_scene(scene)
    assert model.backend.threads == 1 and model.threads_source == "OMP_NUM_THREADS"
    monkeypatch.delenv("OMP_NUM_THREADS")
    model = model_from_scene(scene, threads=1)
    assert model.threads_source == "explicit"
