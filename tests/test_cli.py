"""sph-run end to end: exit codes, messages without tracebacks, output files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import backends
from vdwsph.io import RunFile


def sph_run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "vdwsph.cli", *args], cwd=cwd, capture_output=True, text=True,
        timeout=300,
    )


def write_scene(tmp_path: Path, backend: str = "numpy", **replace: str) -> Path:
    text = TINY_SCENE.format(backend=backend, integrator="heun")
    for old, new in replace.items():
        text = text.replace(old, new)
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("backend", backends.available())
def test_tiny_scene_runs_end_to_end(tmp_path: Path, backend: str) -> None:
    scene = write_scene(tmp_path, backend)
    result = sph_run(str(scene), "-o", "out.h5", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with RunFile(tmp_path / "out.h5") as run:
        assert list(run.steps) == [0, 3, 6, 9, 12]
        log = run.log()
        assert np.isfinite(log["total_energy"]).all()
        assert "quench" in run.scene_text
    assert (tmp_path / "out.xdmf").is_file()
    assert (tmp_path / "out.checkpoint.h5").is_file()


@pytest.mark.parametrize(
    ("args", "replace", "expected"),
    [
        ((), {"[numerics]": "[numerics]\ndtt = 1.0"}, "numerics.dtt: unknown key"),
        ((), {"h = 1.0": "h = 3.0"}, "numerics.H"),
        ((), {"mass = 0.4": "mass = -1.0"}, "particles.mass"),
        ((), {"[domain]": "[domain"}, "line"),
        (("--set", "numerics.nope=1"), {}, "numerics.nope"),
        (("--set", "stage.9.steps=1"), {}, "stage"),
        (("--threads", "0"), {}, "--threads"),
    ],
)
def test_bad_input_exits_2_with_a_message_and_no_traceback(
    tmp_path: Path, args: tuple[str, ...], replace: dict[str, str], expected: str
) -> None:
    scene = write_scene(tmp_path, **replace)
    result = sph_run(str(scene), *args, cwd=tmp_path)
    assert result.returncode == 2
    assert expected in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "tiny.h5").exists()


def test_missing_scene_and_checkpoint_are_clear_errors(tmp_path: Path) -> None:
    for args in (("nowhere.toml",), ("--resume", "nowhere.h5"), ()):
        result = sph_run(*args, cwd=tmp_path)
        assert result.returncode == 2, args
        assert "Traceback" not in result.stderr
        assert result.stderr.startswith("sph-run:")


def test_dry_run_describes_the_work_and_writes_nothing(tmp_path: Path) -> None:
    scene = write_scene(tmp_path)
    result = sph_run(str(scene), "--dry-run", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "216 in 3D" in result.stdout
    assert "estimate" in result.stdout and "steps" in result.stdout
    assert "cohesion" in result.stdout and "heat conduction" in result.stdout
    assert not (tmp_path / "tiny.h5").exists()


def test_old_names_run_with_a_warning_line_and_no_traceback(tmp_path: Path) -> None:
    scene = write_scene(tmp_path, **{"threads = 1": 'threads = 1\nneighbours = "verlet"'})
    result = sph_run(str(scene), "--dry-run", "--set", "numerics.integrator=verlet",
                     cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    warned = [line for line in result.stderr.splitlines() if "is now called" in line]
    assert len(warned) == 2 and all(w.startswith("sph-run: warning: ") for w in warned)
    assert "kick_drift_kick integrator, all_pairs neighbour list" in result.stdout
    bad = sph_run(str(scene), "--dry-run", "--set", "numerics.integrator=leapfrog",
                  cwd=tmp_path)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "numerics.integrator: unknown value 'leapfrog'" in bad.stderr
    assert "'heun', 'kick_drift_kick'" in bad.stderr


def test_unstable_run_exits_3_and_keeps_what_was_written(tmp_path: Path) -> None:
    # Far too large a time step for the resolved sound speed: refused at the start.
    scene = write_scene(tmp_path, **{"dt = 1e-4": "dt = 0.02"})
    result = sph_run(str(scene), "-q", cwd=tmp_path)
    assert result.returncode == 3
    assert "stability" in result.stderr and "numerics.dt" in result.stderr
    assert "Traceback" not in result.stderr
    with RunFile(tmp_path / "tiny.h5") as run:
        assert run.n_frames >= 1


def test_resume_continues_to_the_same_end_state(tmp_path: Path) -> None:
    from vdwsph.output import attach_output
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import load_scene

    scene_path = write_scene(tmp_path)
    assert sph_run(str(scene_path), "-o", "full.h5", "-q", cwd=tmp_path).returncode == 0
    # An interrupted run: six steps, then its checkpoint is all that is left.
    scene = load_scene(scene_path)
    sim = simulation_from_scene(scene)
    out = attach_output(sim, tmp_path / "part.h5", scene.to_toml(), 3, 2, 6,
                        tmp_path / "part.checkpoint.h5")
    sim.run(6)
    out.close()
    result = sph_run("--resume", "part.checkpoint.h5", "-o", "part.h5", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with RunFile(tmp_path / "full.h5") as full, RunFile(tmp_path / "part.h5") as part:
        assert list(part.steps) == list(full.steps)
        for name in ("position", "velocity", "internal_energy"):
            np.testing.assert_array_equal(part.frame(-1)[name], full.frame(-1)[name])
