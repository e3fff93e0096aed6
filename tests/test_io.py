"""Run files, their XDMF sidecar and checkpoints: round trips, a killed writer, atomic saves."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from vdwsph import units
from vdwsph.io import (
    DEFAULT_OBSERVABLES,
    RunFile,
    RunWriter,
    load_checkpoint,
    save_checkpoint,
    write_xdmf,
)
from vdwsph.state import State

SCENE = "[[stage]]\nsteps = 3\n# scene text\n"


def make_state(n: int = 50, dim: int = 3, seed: int = 0) -> State:
    rng = np.random.default_rng(seed)
    box = np.full(dim, 10.0)
    periodic = np.ones(dim, dtype=bool)
    periodic[-1] = dim == 2
    return State(rng.uniform(0, 10, (n, dim)), rng.normal(size=(n, dim)),
                 rng.uniform(-1e4, 1e4, n), rng.uniform(0.3, 0.5, n), box, periodic)


def per_particle(state: State, k: int) -> dict[str, np.ndarray]:
    return {"density": 0.4 + 0.01 * k + np.arange(state.n) * 1e-3,
            "temperature": np.full(state.n, 1.5 - 0.1 * k)}


def observables(state: State, k: int) -> dict[str, object]:
    values: dict[str, object] = {name: float(k) + i for i, name in enumerate(DEFAULT_OBSERVABLES)}
    values["momentum"] = np.arange(state.dim) * 0.5 + k
    return values


def write_run(path, n_frames: int = 4, dim: int = 3) -> list[State]:
    """Frames every 10 steps with a growing box; one log entry per frame."""
    state = make_state(dim=dim)
    frames = []
    with RunWriter(path, state, SCENE) as w:
        for k in range(n_frames):
            state.step, state.time = 10 * k, 1e-3 * k
            state.x = (state.x + 0.1) % state.box
            state.box = state.box * 1.01
            w.frame(state, per_particle(state, k))
            w.log(state.step, state.time, observables(state, k))
            frames.append(state.copy())
    return frames


def test_writer_reader_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    frames = write_run(path)
    with RunFile(path) as run:
        assert run.n_frames == len(frames)
        assert run.scene_text == SCENE
        np.testing.assert_array_equal(run.steps, [s.step for s in frames])
        np.testing.assert_array_equal(run.times, [s.time for s in frames])
        for k, ref in enumerate(frames):
            fr = run.frame(k)
            np.testing.assert_array_equal(fr["position"], ref.x)
            np.testing.assert_array_equal(fr["velocity"], ref.v)
            np.testing.assert_array_equal(fr["internal_energy"], ref.u)
            np.testing.assert_array_equal(fr["box"], ref.box)
            np.testing.assert_array_equal(fr["density"], per_particle(ref, k)["density"])
            st = run.state(k)
            for name in ("x", "v", "u", "m", "box", "periodic"):
                np.testing.assert_array_equal(getattr(st, name), getattr(ref, name))
            assert (st.step, st.time) == (ref.step, ref.time)
        np.testing.assert_array_equal(run.frame(-1)["position"], frames[-1].x)
        with pytest.raises(IndexError):
            run.frame(len(frames))
        log = run.log()
        np.testing.assert_array_equal(log["step"], [s.step for s in frames])
        np.testing.assert_array_equal(log["momentum"][2], observables(frames[2], 2)["momentum"])
        assert log["total_energy"].shape == (len(frames),)
        assert run.attrs["vdwsph_version"]
        assert "created" in run.attrs


def test_units_are_attributes_in_scaled_and_si(tmp_path):
    for dim in (2, 3):
        path = tmp_path / f"run{dim}.h5"
        write_run(path, n_frames=1, dim=dim)
        with h5py.File(path, "r") as f:
            rho = f["particles/fluid/density/value"].attrs
            assert rho["dimension"] == f"mass length^-{dim}"
            # the H5MD unit string: the SI factor, then kg and m with integer powers
            number, *symbols = rho["unit"].split()
            assert symbols == ["kg", f"m-{dim}"]
            assert float(number) == pytest.approx(rho["si_factor"], rel=1e-11)
            assert rho["si_factor"] == pytest.approx(units.MASS / units.LENGTH**dim, rel=1e-14)
            pos = f["particles/fluid/position/value"].attrs
            assert pos["si_factor"] == units.unit("length")
            energy = f["observables/total_energy/value"].attrs
            assert energy["si_factor"] == pytest.approx(units.unit("energy"), rel=1e-14)
            assert f["particles/fluid/position/time"].attrs["si_factor"] == units.unit("time")
            assert list(f["h5md"].attrs["version"]) == [1, 1]


def test_writer_rejects_inconsistent_frames(tmp_path):
    state = make_state()
    with RunWriter(tmp_path / "r.h5", state, SCENE) as w:
        with pytest.raises(ValueError, match="missing the field 'temperature'"):
            w.frame(state, {"density": np.zeros(state.n)})
        with pytest.raises(ValueError, match="not declared"):
            w.frame(state, {**per_particle(state, 0), "pressure": np.zeros(state.n)})
        with pytest.raises(ValueError, match="shape"):
            w.frame(state, {"density": np.zeros(3), "temperature": np.zeros(state.n)})
        with pytest.raises(ValueError, match="undeclared"):
            w.log(0, 0.0, {**observables(state, 0), "enthalpy": 1.0})
    with pytest.raises(ValueError, match="mode"):
        RunWriter(tmp_path / "q.h5", state, SCENE, mode="x")


def test_append_mode_drops_frames_after_the_resumed_step(tmp_path):
    path = tmp_path / "run.h5"
    frames = write_run(path, n_frames=5)  # steps 0, 10, ..., 40
    resumed = frames[2].copy()  # a checkpoint at step 20
    with RunWriter(path, resumed, SCENE + "# longer\n", mode="a") as w:
        for k in (3, 4, 5):
            resumed.step, resumed.time = 10 * k, 1e-3 * k
            w.frame(resumed, per_particle(resumed, k))
            w.log(resumed.step, resumed.time, observables(resumed, k))
    with RunFile(path) as run:
        np.testing.assert_array_equal(run.steps, [0, 10, 20, 30, 40, 50])
        np.testing.assert_array_equal(run.frame(2)["position"], frames[2].x)
        np.testing.assert_array_equal(run.log()["step"], [0, 10, 20, 30, 40, 50])
        assert run.scene_text == SCENE
        assert run.h5["parameters/resumed/0"].asstr()[()] == SCENE + "# longer\n"
    with pytest.raises(ValueError, match="holds"):
        RunWriter(path, make_state(n=7), SCENE, mode="a")


# The writer scripts run in a subprocess that the tests kill; each prints the
# step of a frame once that frame and its log entry are written.
_WRITER_PRELUDE = textwrap.dedent(
    """
    import sys
    import numpy as np
    from vdwsph.io import RunWriter
    from vdwsph.state import State

    n = int(sys.argv[2])
    x = np.zeros((n, 3)); box = np.full(3, 10.0)
    state = State(x, np.zeros((n, 3)), np.zeros(n), np.full(n, 0.4), box, np.ones(3, bool))
    names = ("kinetic_energy", "momentum")

    def log(w, k):
        w.log(k, 1e-4 * k, {"kinetic_energy": 2.0 * k, "momentum": np.full(3, k)})

    def frame(w, k):
        state.step, state.time = k, 1e-4 * k
        state.x[:] = k
        w.frame(state, {"density": np.full(n, k), "temperature": np.full(n, -k)})
    """
)

KILLED_WRITER = _WRITER_PRELUDE + textwrap.dedent(
    """
    with RunWriter(sys.argv[1], state, "scene", observables=names) as w:
        for k in range(100000):
            frame(w, k)
            log(w, k)
            print(k, flush=True)
    """
)


class _WriterProcess:
    """A writer script running in a subprocess, followed through the steps it prints."""

    def __init__(self, script: str, path, n: int) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", script, str(path), str(n)],
                                     stdout=subprocess.PIPE, text=True)
        self.deadline = time.monotonic() + 120

    def wait_for(self, step: int) -> int:
        """The first reported frame step >= ``step`` (the writer must still be running)."""
        reported = -1
        while reported < step:
            line = self.proc.stdout.readline()
            assert line, "writer exited early"
            reported = int(line)
            assert time.monotonic() < self.deadline
        return reported

    def kill(self) -> None:
        """SIGKILL the writer and reap it."""
        self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()


def test_killed_writer_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.h5"
    writer = _WriterProcess(KILLED_WRITER, path, 200)
    try:
        seen = writer.wait_for(5)
        with RunFile(path) as live:  # a reader following the running writer
            before = live.n_frames
            assert before >= seen + 1
            seen = writer.wait_for(seen + 10)
            live.refresh()
            assert live.n_frames >= seen + 1 > before
        reported = writer.wait_for(seen + 10)
    finally:
        writer.kill()
    assert writer.proc.returncode == -signal.SIGKILL
    with RunFile(path) as run:
        n = run.n_frames
        assert n >= reported + 1  # every frame reported as written is there
        np.testing.assert_array_equal(run.steps, np.arange(n))
        for k in (0, n // 2, n - 1):
            fr = run.frame(k)
            assert np.all(fr["position"] == k) and np.all(fr["temperature"] == -k)
        log = run.log()
        assert len(log["step"]) >= reported + 1
        np.testing.assert_array_equal(log["kinetic_energy"], 2.0 * log["step"])
    # a resumed run continues the killed file
    state = RunFile(path).state(-1)
    with RunWriter(path, state, "scene", observables=("kinetic_energy", "momentum"),
                   mode="a") as w:
        state.step += 1
        w.frame(state, {"density": np.zeros(state.n), "temperature": np.zeros(state.n)})
    with h5py.File(path, "r") as f:  # closed cleanly now: opens without SWMR
        assert f["particles/fluid/position/step"][-1] == n


def log_on_disk(run: RunFile) -> list[int]:
    """Steps of the complete log entries a running writer has written so far."""
    run.refresh()
    return [int(k) for k in run.log()["step"]]


def write_log_sequence(w: RunWriter, state: State, steps) -> None:
    for k in steps:
        w.log(k, 1e-4 * k, observables(state, k))


def test_buffered_log_is_written_when_full_and_on_flush_frame_and_close(tmp_path):
    state = make_state()
    plain, held = tmp_path / "plain.h5", tmp_path / "held.h5"
    with RunWriter(plain, state, SCENE) as w:  # the default: every entry at once
        with RunFile(plain) as live:
            for k in range(11):
                w.log(k, 1e-4 * k, observables(state, k))
                assert log_on_disk(live) == list(range(k + 1))
                if k == 4:
                    w.frame(state, per_particle(state, 0))
    w = RunWriter(held, state, SCENE, log_buffer=4)
    try:
        with RunFile(held) as live:
            write_log_sequence(w, state, range(3))
            assert log_on_disk(live) == []
            w.flush()
            assert log_on_disk(live) == [0, 1, 2]
            write_log_sequence(w, state, range(3, 5))
            assert log_on_disk(live) == [0, 1, 2]
            w.frame(state, per_particle(state, 0))
            assert log_on_disk(live) == [0, 1, 2, 3, 4]
            assert live.n_frames == 1
            write_log_sequence(w, state, range(5, 8))
            assert log_on_disk(live) == [0, 1, 2, 3, 4]
            write_log_sequence(w, state, [8])  # the fourth held entry: a full buffer
            assert log_on_disk(live) == list(range(9))
            w.flush()  # nothing held: no change
            assert log_on_disk(live) == list(range(9))
            write_log_sequence(w, state, range(9, 11))
            assert log_on_disk(live) == list(range(9))
            w.close()
            assert log_on_disk(live) == list(range(11))
    finally:
        w.close()
    with RunFile(held) as run:
        assert log_on_disk(run) == list(range(11))
    with h5py.File(plain, "r") as a, h5py.File(held, "r") as b:
        for name in DEFAULT_OBSERVABLES:
            for ds in ("step", "time", "value"):
                key = f"observables/{name}/{ds}"
                assert a[key].dtype == b[key].dtype
                np.testing.assert_array_equal(a[key][()], b[key][()], err_msg=key)


def test_buffered_log_checks_entries_at_once_and_copies_them(tmp_path):
    state = make_state()
    with RunWriter(tmp_path / "r.h5", state, SCENE, log_buffer=10) as w:
        with pytest.raises(ValueError, match="'momentum' has shape"):
            w.log(0, 0.0, {**observables(state, 0), "momentum": np.zeros(2)})
        with pytest.raises(ValueError, match="missing \\['mass'\\]"):
            w.log(0, 0.0, {k: v for k, v in observables(state, 0).items() if k != "mass"})
        values = observables(state, 0)
        w.log(0, 0.0, values)
        values["momentum"][:] = -1.0  # the caller reuses its array while the entry is held
    with RunFile(tmp_path / "r.h5") as run:
        log = run.log()
        assert list(log["step"]) == [0]  # the rejected entries left nothing behind
        np.testing.assert_array_equal(log["momentum"][0], observables(state, 0)["momentum"])
    for bad in ({"log_buffer": 0}, {"log_buffer": 2.5}, {"log_flush_seconds": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RunWriter(tmp_path / "q.h5", state, SCENE, **bad)


def test_log_time_limit_writes_old_entries(tmp_path):
    state = make_state()
    path = tmp_path / "run.h5"
    with RunWriter(path, state, SCENE, log_buffer=1000, log_flush_seconds=0.0) as w:
        with RunFile(path) as live:
            for k in range(5):
                w.log(k, 1e-4 * k, observables(state, k))
                assert log_on_disk(live) == list(range(k + 1))
    path = tmp_path / "slow.h5"
    with RunWriter(path, state, SCENE, log_buffer=1000, log_flush_seconds=0.05) as w:
        with RunFile(path) as live:
            w.log(0, 0.0, observables(state, 0))
            assert log_on_disk(live) == []
            time.sleep(0.1)
            w.log(1, 1e-4, observables(state, 1))  # the held entry is now too old
            assert log_on_disk(live) == [0, 1]


KILLED_BUFFERED_WRITER = _WRITER_PRELUDE + textwrap.dedent(
    """
    with RunWriter(sys.argv[1], state, "scene", observables=names, log_buffer=10**6) as w:
        for k in range(10**6):
            log(w, k)
            if k % 7 == 0:
                frame(w, k)
                print(k, flush=True)
    """
)


def test_killed_buffered_writer_keeps_the_log_up_to_the_last_frame(tmp_path):
    path = tmp_path / "killed.h5"
    writer = _WriterProcess(KILLED_BUFFERED_WRITER, path, 100)
    try:
        reported = writer.wait_for(7 * 40)
    finally:
        writer.kill()
    assert writer.proc.returncode == -signal.SIGKILL
    with RunFile(path) as run:
        last = int(run.steps[-1])
        assert last >= reported
        log = run.log()
        n = len(log["step"])
        assert n >= last + 1  # complete up to the last frame on disk
        assert n <= last + 7 + 1  # held entries after it are lost, no more
        np.testing.assert_array_equal(log["step"], np.arange(n))
        np.testing.assert_array_equal(log["time"], 1e-4 * np.arange(n))
        np.testing.assert_array_equal(log["kinetic_energy"], 2.0 * np.arange(n))
        np.testing.assert_array_equal(log["momentum"], np.repeat(np.arange(n), 3).reshape(n, 3))
        state = run.state(-1)
    # a resumed run drops the entries after its state and continues without a repeat
    with RunWriter(path, state, "scene", observables=("kinetic_energy", "momentum"),
                   mode="a", log_buffer=100) as w:
        for k in range(last + 1, last + 4):
            w.log(k, 1e-4 * k, {"kinetic_energy": 2.0 * k, "momentum": np.full(3, k)})
    with RunFile(path) as run:
        np.testing.assert_array_equal(run.log()["step"], np.arange(last + 4))


KILLED_RUN = textwrap.dedent(
    """
    import os, signal, sys
    from pathlib import Path
    from vdwsph.output import attach_output
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import parse_scene

    scene = parse_scene(Path(sys.argv[1]).read_text(), "tiny.toml")
    sim = simulation_from_scene(scene)
    attach_output(sim, sys.argv[2], scene.to_toml(), 5, 2, 4, sys.argv[3])
    sim.run(9)  # log at 0, 2, ..., 8; frames at 0, 5 and 6 (end of a stage); checkpoints 4, 8
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def test_killed_and_resumed_run_has_the_log_of_a_straight_run(tmp_path):
    from scenes_for_tests import TINY_SCENE

    from vdwsph.output import attach_output
    from vdwsph.runner import resume, simulation_from_scene
    from vdwsph.scene import parse_scene

    text = TINY_SCENE.format(backend="numpy", integrator="kick_drift_kick")
    (tmp_path / "tiny.toml").write_text(text)
    scene = parse_scene(text, "tiny.toml")
    straight = simulation_from_scene(scene)
    out = attach_output(straight, tmp_path / "straight.h5", scene.to_toml(), 5, 2, 4,
                        tmp_path / "straight.checkpoint.h5")
    straight.run_protocol()
    out.close()

    path, ckpt = tmp_path / "part.h5", tmp_path / "part.checkpoint.h5"
    killed = subprocess.run([sys.executable, "-c", KILLED_RUN, str(tmp_path / "tiny.toml"),
                             str(path), str(ckpt)], timeout=120)
    assert killed.returncode == -signal.SIGKILL
    with RunFile(path) as run:  # the checkpoints wrote the entries held since frame 0
        assert list(run.steps) == [0, 5, 6]
        assert list(run.log()["step"]) == [0, 2, 4, 6, 8]
    sim, _ = resume(ckpt)
    assert sim.state.step == 8
    out = attach_output(sim, path, scene.to_toml(), 5, 2, 4, ckpt, append=True)
    sim.run_protocol()
    out.close()
    with RunFile(tmp_path / "straight.h5") as full, RunFile(path) as part:
        assert list(part.steps) == list(full.steps) == [0, 5, 6, 10, 12]
        a, b = full.log(), part.log()
        assert list(b["step"]) == list(range(0, 13, 2))
        for name in a:
            np.testing.assert_array_equal(b[name], a[name], err_msg=name)


def test_checkpoint_round_trip_is_bit_exact(tmp_path):
    state = make_state(n=64, seed=3)
    state.x[0, 0] = np.nextafter(0.0, 1.0)  # a subnormal
    state.v[1, 1] = -0.0
    state.u[2] = np.nan
    state.step, state.time = 12345, 1.2345678901234567
    state.extra["rho_long"] = np.random.default_rng(5).random(64)
    extra = {
        "thermostat_target": 0.5, "stage": 2, "adaptive": True, "stage_name": "quench",
        "rng": np.arange(5, dtype=np.uint64) * (2**60), "temperatures": [1.5, 0.5],
        "names": ["equilibrate", "quench"],
        "box": {"reference": np.array([10.0, 10.0, 10.0]), "scale": 1.0000000000000002},
    }
    path = tmp_path / "run.checkpoint.h5"
    save_checkpoint(path, state, extra, SCENE)
    loaded, extra2, text = load_checkpoint(path)
    for name in ("x", "v", "u", "m", "box", "periodic"):
        a, b = getattr(state, name), getattr(loaded, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes(), name
    assert (loaded.step, loaded.time) == (state.step, state.time)
    assert loaded.extra["rho_long"].tobytes() == state.extra["rho_long"].tobytes()
    assert text == SCENE
    assert list(extra2) == list(extra)
    for key in ("thermostat_target", "stage", "adaptive", "stage_name", "temperatures", "names"):
        assert extra2[key] == extra[key] and type(extra2[key]) is type(extra[key])
    assert extra2["rng"].dtype == np.uint64
    np.testing.assert_array_equal(extra2["rng"], extra["rng"])
    assert extra2["box"]["scale"] == extra["box"]["scale"]


def test_checkpoint_save_is_atomic(tmp_path):
    path = tmp_path / "c.h5"
    first = make_state(seed=1)
    save_checkpoint(path, first, {"k": 1}, SCENE)
    with pytest.raises(TypeError, match="cannot store object"):
        save_checkpoint(path, make_state(seed=2), {"k": object()}, SCENE)
    # the failed save left the earlier checkpoint in place and no temporary file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.h5"]
    loaded, extra, _ = load_checkpoint(path)
    assert loaded.x.tobytes() == first.x.tobytes() and extra == {"k": 1}
    second = make_state(seed=2)
    save_checkpoint(path, second, {"k": 2}, SCENE)
    assert load_checkpoint(path)[0].x.tobytes() == second.x.tobytes()
    # the replaced checkpoint is kept as the previous one, nothing else is left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.h5", "c.prev.h5"]
    assert load_checkpoint(tmp_path / "c.prev.h5")[0].x.tobytes() == first.x.tobytes()
    with pytest.raises(ValueError, match="not a vdwsph checkpoint"):
        load_checkpoint_of_run(tmp_path)


def load_checkpoint_of_run(tmp_path):
    write_run(tmp_path / "run.h5", n_frames=1)
    return load_checkpoint(tmp_path / "run.h5")


@pytest.mark.parametrize("dim", [2, 3])
def test_xdmf_references_existing_datasets(tmp_path, dim):
    path = tmp_path / "run.h5"
    write_run(path, n_frames=3, dim=dim)
    out = write_xdmf(path)
    assert out == tmp_path / "run.xdmf"
    root = ET.parse(out).getroot()
    assert root.tag == "Xdmf" and root.attrib["Version"] == "3.0"
    series = root.find("Domain/Grid")
    assert series.attrib["CollectionType"] == "Temporal"
    grids = series.findall("Grid")
    with RunFile(path) as run, h5py.File(path, "r") as f:
        assert len(grids) == run.n_frames
        for k, grid in enumerate(grids):
            assert float(grid.find("Time").attrib["Value"]) == run.times[k]
            topo = grid.find("Topology")
            assert topo.attrib["TopologyType"] == "Polyvertex"
            assert int(topo.attrib["NumberOfElements"]) == 50
            geometry = grid.find("Geometry")
            assert geometry.attrib["GeometryType"] == ("XYZ" if dim == 3 else "XY")
            names = {a.attrib["Name"] for a in grid.findall("Attribute")}
            expected = {"density", "temperature", "internal_energy"}
            expected |= {"velocity"} if dim == 3 else {"velocity_x", "velocity_y"}
            assert names == expected
            for slab in grid.iter("DataItem"):
                if slab.attrib.get("ItemType") != "HyperSlab":
                    continue
                selection, data = slab.findall("DataItem")
                file_name, dataset = data.text.strip().split(":")
                assert (tmp_path / file_name).resolve() == path.resolve()
                shape = tuple(int(v) for v in data.attrib["Dimensions"].split())
                assert f[dataset].shape == shape
                start, stride, count = np.array(selection.text.split(), int).reshape(3, -1)
                assert start[0] == k and count[0] == 1 and np.all(stride == 1)
                assert np.all(start + count <= shape)
                picked = f[dataset][tuple(slice(a, a + c) for a, c in zip(start, count,
                                                                         strict=True))]
                assert picked.size == np.prod([int(v) for v in slab.attrib["Dimensions"].split()])
