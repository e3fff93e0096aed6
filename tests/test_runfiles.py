"""Run files that nothing can lose: resume, locks, overwrite, the end kept, signals, damage.

Each test drives ``sph-run`` as a user would (a subprocess) on the tiny scene,
or the run file API directly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph.io import RunFile, RunWriter
from vdwsph.io.checkpoint import previous_path, read_checkpoint
from vdwsph.io.safety import CheckpointError, LockedError, lock_path


def sph_run(*args: str, cwd: Path, timeout: float = 300, **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vdwsph.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, **kw)


def write_scene(tmp_path: Path, name: str = "tiny.toml", **replace: str) -> Path:
    text = TINY_SCENE.format(backend="numpy", integrator="heun")
    for old, new in replace.items():
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


def clean(result: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in result.stderr, result.stderr
    assert "Traceback" not in result.stdout


def last_state(path: Path) -> dict[str, np.ndarray]:
    with RunFile(path) as run:
        return {k: v for k, v in run.frame(-1).items() if isinstance(v, np.ndarray)} | {
            "step": run.frame(-1)["step"]}


def interrupted_run(tmp_path: Path, steps: int = 6, name: str = "part") -> tuple[Path, Path]:
    """A run of the tiny scene stopped after ``steps`` steps, as the API leaves it."""
    from vdwsph.output import attach_output
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import load_scene

    scene = load_scene(write_scene(tmp_path))
    sim = simulation_from_scene(scene)
    run, ckpt = tmp_path / f"{name}.h5", tmp_path / f"{name}.checkpoint.h5"
    out = attach_output(sim, run, scene.to_toml(), 3, 2, 6, ckpt)
    sim.run(steps)
    out.close()
    return run, ckpt


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny scene run straight through to its end (step 12)."""
    tmp = tmp_path_factory.mktemp("full")
    result = sph_run(str(write_scene(tmp)), "-o", "full.h5", "-q", cwd=tmp)
    assert result.returncode == 0, result.stderr
    return tmp / "full.h5"


# -- 1. resume: safe and explicit -----------------------------------------------------------

def test_resume_goes_into_the_run_file_the_checkpoint_records(tmp_path, full_run):
    run, ckpt = interrupted_run(tmp_path)
    c = read_checkpoint(ckpt)
    with RunFile(run) as r:
        assert c.run_id == r.attrs["run_id"] and c.run_file == str(run.resolve())
    result = sph_run("--resume", ckpt.name, "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert not (tmp_path / "tiny.h5").exists()  # the scene's output.file is not touched
    with RunFile(full_run) as full, RunFile(run) as part:
        assert list(part.steps) == list(full.steps)
        for name in ("position", "velocity", "internal_energy"):
            np.testing.assert_array_equal(part.frame(-1)[name], full.frame(-1)[name])


def test_resume_refuses_a_run_file_of_another_run(tmp_path, full_run):
    run, ckpt = interrupted_run(tmp_path)
    other = tmp_path / "other.h5"
    other.write_bytes(full_run.read_bytes())
    before = other.read_bytes()
    result = sph_run("--resume", ckpt.name, "-o", "other.h5", "-q", cwd=tmp_path)
    assert result.returncode == 2
    clean(result)
    assert "belongs to another run" in result.stderr
    assert other.read_bytes() == before


def test_resume_into_a_new_file_with_o_and_a_missing_run_file(tmp_path, full_run):
    run, ckpt = interrupted_run(tmp_path)
    run.unlink()
    result = sph_run("--resume", ckpt.name, "-q", cwd=tmp_path)
    assert result.returncode == 2
    clean(result)
    assert "missing" in result.stderr and "-o" in result.stderr
    result = sph_run("--resume", ckpt.name, "-o", "new.h5", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with RunFile(tmp_path / "new.h5") as new, RunFile(full_run) as full:
        assert new.steps[0] == 6 and new.steps[-1] == 12
        np.testing.assert_array_equal(new.frame(-1)["position"], full.frame(-1)["position"])
    assert read_checkpoint(tmp_path / "new.checkpoint.h5").run_file == str(
        (tmp_path / "new.h5").resolve())


def test_resume_with_a_scene_or_set_only_extends_the_protocol(tmp_path):
    run, ckpt = interrupted_run(tmp_path)
    bad = write_scene(tmp_path, "changed.toml", **{"dt = 1e-4": "dt = 5e-5"})
    result = sph_run("--resume", ckpt.name, str(bad), "-q", cwd=tmp_path)
    assert result.returncode == 2
    clean(result)
    assert "only extend the protocol" in result.stderr and "numerics" in result.stderr
    result = sph_run("--resume", ckpt.name, "--set", "stage.1.steps=7", "-q", cwd=tmp_path)
    assert result.returncode == 2 and "stage 1" in result.stderr
    result = sph_run("--resume", ckpt.name, "--set", "stage.2.steps=9", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "protocol extended" in result.stdout
    with RunFile(run) as r:
        assert r.steps[-1] == 15
        resumed = r.h5["parameters/resumed"]
        assert len(resumed) == 1 and "steps = 9" in resumed["0"].asstr()[()]


# -- 2. one writer per run file; no silent overwrite -----------------------------------------

def test_second_writer_of_a_run_file_is_refused_naming_the_first(tmp_path):
    from vdwsph.state import State

    state = State(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2), np.ones(2), np.full(3, 5.0),
                  np.ones(3, bool))
    path = tmp_path / "run.h5"
    with RunWriter(path, state, "") as first:
        assert lock_path(path).is_file()
        with pytest.raises(LockedError, match=f"process {os.getpid()}"):
            RunWriter(path, state, "", mode="a")
        with pytest.raises(LockedError):  # another thread of this process alike
            errors = []
            t = threading.Thread(target=lambda: errors.append(_try_writer(path, state)))
            t.start()
            t.join()
            raise errors[0]
        assert first.run_id
    assert not lock_path(path).exists()
    RunWriter(path, state, "", mode="a").close()  # free again once the first closed


def _try_writer(path, state):
    try:
        RunWriter(path, state, "", mode="a").close()
    except LockedError as err:
        return err
    return AssertionError("second writer was not refused")


def test_existing_output_is_replaced_only_with_overwrite_and_never_a_foreign_file(
        tmp_path, full_run):
    scene = write_scene(tmp_path)
    (tmp_path / "run.h5").write_bytes(full_run.read_bytes())
    before = (tmp_path / "run.h5").read_bytes()
    result = sph_run(str(scene), "-o", "run.h5", "-q", cwd=tmp_path)
    assert result.returncode == 2 and "--overwrite" in result.stderr
    clean(result)
    assert (tmp_path / "run.h5").read_bytes() == before
    dry = sph_run(str(scene), "-o", "run.h5", "--dry-run", "--overwrite", cwd=tmp_path)
    assert dry.returncode == 0 and "would be replaced" in dry.stdout
    dry = sph_run(str(scene), "-o", "run.h5", "--dry-run", cwd=tmp_path)  # the scene is fine
    assert dry.returncode == 0 and "unless --overwrite is given" in dry.stdout
    assert (tmp_path / "run.h5").read_bytes() == before
    assert sph_run(str(scene), "-o", "run.h5", "-q", "--overwrite", cwd=tmp_path).returncode == 0
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    for extra in ((), ("--overwrite",)):
        result = sph_run(str(scene), "-o", "notes.txt", "-q", *extra, cwd=tmp_path)
        assert result.returncode == 2 and "not a vdwsph run file" in result.stderr
        clean(result)
    assert notes.read_text() == "my notes\n"


# -- 3. the end is kept -----------------------------------------------------------------------

def test_last_step_of_every_stage_is_a_frame_and_the_end_a_checkpoint(tmp_path):
    scene = write_scene(tmp_path, **{"frame_every = 3": "frame_every = 5",
                                     "checkpoint_every = 6": "checkpoint_every = 100"})
    result = sph_run(str(scene), "-o", "run.h5", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with RunFile(tmp_path / "run.h5") as run:
        assert list(run.steps) == [0, 5, 6, 10, 12]
        assert 6 in run.log()["step"] and 12 in run.log()["step"]
    assert read_checkpoint(tmp_path / "run.checkpoint.h5").state.step == 12


def test_api_close_keeps_the_end_of_the_run(tmp_path):
    run, ckpt = interrupted_run(tmp_path, steps=4)  # frames every 3: the end is step 4
    with RunFile(run) as r:
        assert list(r.steps) == [0, 3, 4]
    assert read_checkpoint(ckpt).state.step == 4


# -- 4. signals; a killed run's file ------------------------------------------------------------

LONG = {"steps = 6\nthermostat = \"rescale\"\ntemperature = 0.5":
        "steps = 100000\nthermostat = \"rescale\"\ntemperature = 0.5",
        "frame_every = 3": "frame_every = 2"}


def start_long_run(tmp_path: Path, name: str = "run.h5") -> subprocess.Popen[str]:
    scene = write_scene(tmp_path, **LONG)
    proc = subprocess.Popen([sys.executable, "-m", "vdwsph.cli", str(scene), "-o", name, "-q"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    # The frame of step 6 is written just before its checkpoint: wait for both.
    ckpt = (tmp_path / name).with_suffix(".checkpoint.h5")
    while time.monotonic() < deadline:
        if (tmp_path / name).exists() and lock_path(tmp_path / name).exists() and ckpt.exists():
            try:
                with RunFile(tmp_path / name) as run:
                    if run.n_frames >= 4:
                        return proc
            except (OSError, KeyError):
                pass
        if proc.poll() is not None:
            raise AssertionError(proc.communicate())
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("the run did not start")


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_sigterm_and_sighup_stop_like_sigint(tmp_path, sig, status):
    proc = start_long_run(tmp_path)
    # meanwhile a second run on the same file is refused, naming this one
    second = sph_run(str(tmp_path / "tiny.toml"), "-o", "run.h5", "-q", "--overwrite",
                     cwd=tmp_path)
    assert second.returncode == 2
    assert f"process {proc.pid}" in second.stderr
    clean(second)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert signal.Signals(sig).name in err and "Traceback" not in err
    with h5py.File(tmp_path / "run.h5", "r") as f:  # closed cleanly: plain h5py reads it
        steps = f["particles/fluid/position/step"][()]
    ckpt = read_checkpoint(tmp_path / "run.checkpoint.h5")
    assert ckpt.state.step == steps[-1]
    assert (tmp_path / "run.xdmf").is_file()
    assert not lock_path(tmp_path / "run.h5").exists()


def test_sigkilled_run_file_opens_in_plain_h5py_after_repair(tmp_path):
    proc = start_long_run(tmp_path)
    run = tmp_path / "run.h5"
    os.chmod(run, 0o640)
    proc.kill()
    proc.communicate(timeout=60)
    result = sph_run("--repair", "run.h5", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with h5py.File(run, "r") as f:
        n = f["particles/fluid/position/value"].shape[0]
        assert n >= 4
        assert np.isfinite(f["particles/fluid/position/value"][n - 1]).all()
    assert os.stat(run).st_mode & 0o777 == 0o640
    # the killed run can be resumed from its checkpoint into the repaired file
    result = sph_run("--resume", "run.checkpoint.h5", "--dry-run", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "continuing" in result.stdout


def test_run_main_in_a_worker_thread_leaves_signal_handlers_alone(tmp_path):
    from vdwsph.cli import run_main

    scene = write_scene(tmp_path)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    status = []
    t = threading.Thread(target=lambda: status.append(
        run_main([str(scene), "-o", str(tmp_path / "w.h5"), "-q", "--threads", "1"])))
    t.start()
    t.join()
    assert status == [0]
    assert run_main([str(scene), "-o", str(tmp_path / "m.h5"), "-q"]) == 0
    assert run_main(["--no-such-option"]) == 2  # argparse's refusal is returned, not raised
    after = {s: signal.getsignal(s) for s in before}
    assert after == before


# -- 5. integrity ---------------------------------------------------------------------------------

def flip_bytes(path: Path, dataset: str, n: int = 8) -> None:
    with h5py.File(path, "r") as f:
        offset = f[dataset].id.get_offset()
    assert offset is not None
    with open(path, "r+b") as fh:
        fh.seek(offset)
        data = bytearray(fh.read(n))
        fh.seek(offset)
        fh.write(bytes(b ^ 0xFF for b in data))


def test_a_flipped_checkpoint_is_refused_naming_the_dataset_or_the_previous_is_used(
        tmp_path, full_run):
    scene = write_scene(tmp_path)
    assert sph_run(str(scene), "-o", "run.h5", "-q", cwd=tmp_path).returncode == 0
    ckpt = tmp_path / "run.checkpoint.h5"
    assert read_checkpoint(previous_path(ckpt)).state.step == 6
    flip_bytes(ckpt, "state/u")
    with pytest.raises(CheckpointError, match="state/u"):
        read_checkpoint(ckpt)
    # falls back to the previous checkpoint (step 6) and redoes the run to the same end
    result = sph_run("--resume", "run.checkpoint.h5", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "state/u" in result.stderr and "previous checkpoint" in result.stderr
    ref, got = last_state(full_run), last_state(tmp_path / "run.h5")
    for name in ("position", "velocity", "internal_energy"):
        np.testing.assert_array_equal(got[name], ref[name])
    # with the previous one damaged too: refused, exit 2, naming the dataset
    flip_bytes(ckpt, "state/u")
    flip_bytes(previous_path(ckpt), "state/x")
    result = sph_run("--resume", "run.checkpoint.h5", "-q", cwd=tmp_path)
    assert result.returncode == 2
    clean(result)
    assert "state/u" in result.stderr and "state/x" in result.stderr


@pytest.mark.parametrize("damage", ["truncated", "empty", "text"])
def test_truncated_or_empty_checkpoints_are_refused_cleanly(tmp_path, damage):
    _, ckpt = interrupted_run(tmp_path)
    previous_path(ckpt).unlink(missing_ok=True)
    data = ckpt.read_bytes()
    ckpt.write_bytes({"truncated": data[: len(data) // 2], "empty": b"",
                      "text": b"not hdf5\n"}[damage])
    result = sph_run("--resume", ckpt.name, "-q", cwd=tmp_path)
    assert result.returncode == 2
    clean(result)
    assert ckpt.name in result.stderr


@pytest.mark.parametrize("damage", ["truncated", "empty"])
def test_truncated_or_empty_run_files_are_refused_cleanly(tmp_path, damage):
    from vdwsph.runplots import main as sph_plot

    run, ckpt = interrupted_run(tmp_path)
    data = run.read_bytes()
    run.write_bytes(data[: len(data) // 2] if damage == "truncated" else b"")
    for args in (("--resume", ckpt.name, "-q"), ("--repair", run.name)):
        result = sph_run(*args, cwd=tmp_path, timeout=120)  # HDF5 may loop on such a file
        assert result.returncode == 2, (args, result.stderr)
        clean(result)
        assert run.name in result.stderr
    assert sph_plot([str(run)]) == 2
    # the checkpoint still continues the run, into a new file
    result = sph_run("--resume", ckpt.name, "-o", "new.h5", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr


def test_run_file_chunks_carry_fletcher32_and_damage_is_detected(tmp_path, full_run):
    path = tmp_path / "run.h5"
    path.write_bytes(full_run.read_bytes())
    with h5py.File(path, "r") as f:
        assert f["particles/fluid/position/value"].fletcher32
        assert f["observables/total_energy/value"].fletcher32
        offset = f["particles/fluid/position/value"].id.get_chunk_info(1).byte_offset
    with open(path, "r+b") as fh:
        fh.seek(offset + 100)
        fh.write(b"\xff" * 8)
    with RunFile(path) as run:
        run.frame(0)
        with pytest.raises(OSError):
            run.frame(1)


# -- 6. I/O failures ------------------------------------------------------------------------

@pytest.mark.parametrize(("target", "expected"), [
    ("nowhere/run.h5", "does not exist"),
    ("/proc/run.h5", "cannot be written"),
    ("adir", "is a directory"),
])
def test_unwritable_outputs_are_clear_errors(tmp_path, target, expected):
    (tmp_path / "adir").mkdir()
    result = sph_run(str(write_scene(tmp_path)), "-o", target, "-q", cwd=tmp_path)
    assert result.returncode == 2
    clean(result)
    assert expected in result.stderr


def test_disk_full_during_a_run_exits_4_and_keeps_what_was_written(tmp_path):
    import resource

    scene = write_scene(tmp_path, **LONG)
    limit = 1_500_000  # bytes: some frames fit, not 100000 steps of them

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    result = sph_run(str(scene), "-o", "run.h5", "-q", cwd=tmp_path, preexec_fn=small_disk)
    assert result.returncode == 4, result.stderr
    clean(result)
    assert "I/O error" in result.stderr
    with RunFile(tmp_path / "run.h5") as run:
        assert run.n_frames >= 2
        assert np.isfinite(run.frame(run.n_frames - 1)["position"]).all()


def test_leftover_temporary_files_are_removed_and_modes_kept(tmp_path):
    scene = write_scene(tmp_path)
    leftover = tmp_path / ".run.checkpoint.h5.0123abcd.tmp"
    leftover.write_bytes(b"half a checkpoint")
    old_umask = os.umask(0o022)
    try:
        assert sph_run(str(scene), "-o", "run.h5", "-q", cwd=tmp_path).returncode == 0
    finally:
        os.umask(old_umask)
    assert not leftover.exists()
    ckpt = tmp_path / "run.checkpoint.h5"
    assert os.stat(ckpt).st_mode & 0o777 == 0o644  # not mkstemp's 0600
    os.chmod(ckpt, 0o640)
    result = sph_run("--resume", ckpt.name, "--set", "stage.2.steps=8", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert os.stat(ckpt).st_mode & 0o777 == 0o640


# -- 7. limits up front ---------------------------------------------------------------------

def test_limits_are_checked_before_anything_is_allocated(tmp_path):
    big = write_scene(tmp_path, "big.toml", **{"count = 216": "count = 1000000000",
                                               "box = 6.0": "box = 1000.0"})
    t0 = time.monotonic()
    result = sph_run(str(big), "--dry-run", cwd=tmp_path, timeout=60)
    assert result.returncode == 2
    clean(result)
    assert "particles.count" in result.stderr and "memory" in result.stderr
    assert time.monotonic() - t0 < 30
    many = write_scene(tmp_path, "many.toml", **{"steps = 6\nthermostat = \"rescale\"\n"
                                                  "temperature = 0.5":
                                                  "steps = 9223372036854775807\nthermostat = "
                                                  "\"rescale\"\ntemperature = 0.5"})
    result = sph_run(str(many), "--dry-run", cwd=tmp_path)
    assert result.returncode == 2 and "steps" in result.stderr
    clean(result)
    result = sph_run(str(write_scene(tmp_path)), "--dry-run", "--threads", "1000",
                     cwd=tmp_path)
    assert result.returncode == 0
    assert "warning" in result.stderr and "1000 threads" in result.stderr
    assert "critical point" in result.stdout and "k_b =" in result.stdout


# -- 8. plots and reports of any run file ---------------------------------------------------

def api_run(path: Path, n_side: int, steps: int = 7) -> None:
    """A run scripted with the Python API alone, as examples/scripted_quench.py does."""
    from vdwsph.controls import RescaleThermostat, Steps
    from vdwsph.fluid import water
    from vdwsph.model import Model
    from vdwsph.output import attach_output
    from vdwsph.simulation import Simulation
    from vdwsph.state import State

    box = max(1.5 * n_side, 5.0)
    rng = np.random.default_rng(1)
    sites = (np.arange(n_side) + 0.5) * box / n_side
    x = np.stack(np.meshgrid(sites, sites, sites, indexing="ij"), -1).reshape(-1, 3)
    x = (x + rng.uniform(-0.1, 0.1, x.shape)) % box
    n = len(x)
    state = State(x, np.zeros_like(x), np.zeros(n), np.full(n, 0.4), np.full(3, box),
                  np.ones(3, bool))
    fluid = water()
    model = Model(fluid, h=1.0, H=2.0, backend="numpy")
    state.u[:] = model.internal_energy(1.5, model.long_density(state))
    sim = Simulation(state, model, dt=1e-4)
    sim.thermostat = RescaleThermostat(fluid, Steps((0, 3), (1.5, 0.5)))
    out = attach_output(sim, path, scene_text="", frame_every=3, log_every=1)
    sim.run(steps)
    out.close()


@pytest.mark.parametrize("n_side", [4, 1])
def test_api_and_one_particle_runs_plot_what_they_can(tmp_path, n_side, capsys):
    from vdwsph.fluid import water
    from vdwsph.runplots import main as sph_plot
    from vdwsph.scene import parse_scene

    path = tmp_path / "api.h5"
    api_run(path, n_side)
    with RunFile(path) as run:
        scene = parse_scene(run.scene_text)  # the model the API was given, as a scene
        assert list(run.steps) == [0, 3, 6, 7]  # the end is kept
    assert scene.fluid == water() and scene.numerics.h == 1.0 and scene.numerics.H == 2.0
    assert scene.particles.init == "file" and scene.particles.file == "api.h5"
    which = "positions,distributions,series" + (",render" if n_side == 1 else "")
    assert sph_plot([str(path), "--which", which]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for name in ("positions", "distributions", "series"):
        assert (tmp_path / f"api_{name}.png").stat().st_size > 0
    if n_side == 1:
        assert "cannot draw the render figure" in err
        from vdwsph.report import write_report

        report = write_report(path).read_text()
        assert "render figure cannot be drawn" in report and "No phase analysis" in report
        assert "![series]" in report
