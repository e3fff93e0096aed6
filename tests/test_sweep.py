"""Sweeps on Dask: sweep files, a LocalCluster, a real scheduler, resume, failures, bits."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")

from vdwsph.cli import run_main  # noqa: E402
from vdwsph.io import RunFile  # noqa: E402
from vdwsph.sweep import SweepError, load_sweep, make_sweep, parse_sweep, run_sweep  # noqa: E402
from vdwsph.sweep.cli import main as sweep_main  # noqa: E402
from vdwsph.sweep.results import collect, read_json  # noqa: E402

# A 2D scene small enough that a member runs in a fraction of a second.
SCENE = """
[domain]
dimension = 2
box = 8.0

[particles]
init = "lattice"
count = 256
mass = 0.1
jitter = 0.1
seed = 7

[numerics]
h = 1.0
H = 2.0
dt = 1e-4
integrator = "kick_drift_kick"
backend = "fortran"
threads = 1
hard_collision = 0.2

[[stage]]
name = "hot"
steps = 20
thermostat = "rescale"
temperature = 1.5

[[stage]]
name = "quench"
steps = 100
thermostat = "rescale"
temperature = 0.5

[output]
file = "tiny.h5"
frame_every = 40
log_every = 10
checkpoint_every = 40
"""

AXES = {"particles.seed": [1, 2], "stage.2.temperature": [0.5, 0.7]}
RESULT_COLUMNS = ["member", "key", "particles.seed", "stage.2.temperature", "status", "steps",
                  "n", "T_mean", "rho_mean", "two_phase", "liquid_mass_fraction", "shape",
                  "lever_fraction", "lever_shape"]


@pytest.fixture()
def scene_file(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(SCENE, encoding="utf-8")
    return path


def _frames_equal(a: Path, b: Path) -> None:
    with RunFile(a) as ra, RunFile(b) as rb:
        assert list(ra.steps) == list(rb.steps)
        for k in range(ra.n_frames):
            fa, fb = ra.frame(k), rb.frame(k)
            for name in ("position", "velocity", "internal_energy", "density"):
                np.testing.assert_array_equal(fa[name], fb[name])


# ------------------------------------------------------------------ bad sweep files


def _errors(text: str, tmp_path: Path) -> list[str]:
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    with pytest.raises(SweepError) as info:
        load_sweep(tmp_path / "s.toml")
    return info.value.errors


def test_bad_sweep_files_list_every_error_with_member_and_key(
        tmp_path: Path, scene_file: Path) -> None:
    head = '[sweep]\nscene = "tiny.toml"\n'
    # An unknown key and a value of the wrong type, reported together.
    errors = _errors(head + '[axes]\n"numerics.dtt" = [1e-4]\n"particles.seed" = ["a", "b"]\n',
                     tmp_path)
    text = "\n".join(errors)
    assert "numerics.dtt" in text and "unknown key" in text
    assert "particles.seed" in text
    assert "members 1, 2" in text or "all members" in text
    # Per-member errors name the member: only member 2 has an impossible value.
    errors = _errors(head + '[axes]\n"stage.2.temperature" = [0.5, -1.0]\n', tmp_path)
    assert len(errors) == 1 and "member 2" in errors[0] and "stage.2.temperature" in errors[0]
    # Empty axes, no members, a non-list axis, an unknown table.
    assert any("empty list" in e for e in _errors(head + '[axes]\n"particles.seed" = []\n',
                                                  tmp_path))
    assert any("no members" in e for e in _errors(head, tmp_path))
    assert any("expected a list" in e
               for e in _errors(head + '[axes]\n"particles.seed" = 3\n', tmp_path))
    assert any("axis" in e for e in _errors(head + '[axis]\n"particles.seed" = [1]\n', tmp_path))
    assert any("sweep.scene" in e for e in _errors('[axes]\n"particles.seed" = [1]\n', tmp_path))


def test_sph_sweep_reports_bad_files_with_exit_2(tmp_path: Path, scene_file: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nscene = "tiny.toml"\n[axes]\n"numerics.dtt" = [1]\n'
                   '"stage.9.steps" = [1]\n', encoding="utf-8")
    assert sweep_main([str(bad), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "numerics.dtt" in err and "stage.9" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_unreachable_scheduler_is_a_clear_error_within_seconds(
        tmp_path: Path, scene_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[sweep]\nscene = "tiny.toml"\n[axes]\n"particles.seed" = [1]\n',
                          encoding="utf-8")
    t0 = time.perf_counter()
    status = sweep_main([str(sweep_file), "-o", str(tmp_path / "out"), "-q",
                         "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "2"])
    assert status == 2
    assert time.perf_counter() - t0 < 15
    err = capsys.readouterr().err
    assert "cannot connect" in err and str(port) in err and "Traceback" not in err
    assert sweep_main([str(sweep_file), "-o", str(tmp_path / "out"), "-q",
                       "--scheduler-file", str(tmp_path / "no.json")]) == 2
    assert not (tmp_path / "out").exists()  # nothing written before the cluster answers


def test_members_are_the_product_of_axes_crossed_with_member_tables(scene_file: Path) -> None:
    sweep = make_sweep(scene_file, axes={"particles.seed": [1, 2, 3]},
                       members=[{"stage.2.temperature": 0.5}, {"stage.2.temperature": 0.7}])
    assert len(sweep.members) == 6
    temps = sorted((m.scene.particles.seed, m.scene.stages[1].temperature)
                   for m in sweep.members)
    assert temps == sorted((s, t) for s in (1, 2, 3) for t in (0.5, 0.7))
    assert len({m.key for m in sweep.members}) == 6
    # The hash follows the resolved scene, not how a value was written.
    again = parse_sweep(f'[sweep]\nscene = "{scene_file}"\n[axes]\n"particles.seed" = [1]\n'
                        '"stage.2.temperature" = [5e-1]\n')
    assert again.members[0].key in {m.key for m in sweep.members}
    with pytest.raises(SweepError, match="same scene"):
        make_sweep(scene_file, axes={"particles.seed": [1, 1]})


def test_a_fixed_dt_above_the_initial_limits_is_refused_before_running(
        tmp_path: Path, scene_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vdwsph.sweep.stability import check_limits, initial_limits

    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(
        '[sweep]\nscene = "tiny.toml"\n'
        '[[member]]\n"particles.seed" = 1\n'
        '[[member]]\n"particles.seed" = 2\n"numerics.dt" = 0.02\n'  # 130 x conductive
        '[[member]]\n"particles.seed" = 3\n"numerics.dt" = 0.02\n'
        '"numerics.adaptive_dt" = true\n',  # adaptive: its steps follow the limits
        encoding="utf-8")
    sweep = load_sweep(sweep_file)
    limits = initial_limits(sweep)
    assert [m.refused for m in limits] == [False, True, False]
    assert limits[1].cause == "conductive" and limits[1].ratio > 100
    assert limits[2].adaptive and limits[2].first_step < limits[2].limit * 1.000001
    # The dry run lists every member's limits, then refuses member 2 by its key.
    assert sweep_main([str(sweep_file), "--dry-run", "--workers", "1"]) == 2
    captured = capsys.readouterr()
    assert captured.out.count("    limits cfl") == 3
    assert "ABOVE: refused" in captured.out and "adaptive, first step" in captured.out
    err = captured.err
    assert "member 2: numerics.dt: 0.02 is above the conductive stability limit" in err
    assert "member 1" not in err and "member 3" not in err and "Traceback" not in err
    # Running it is refused the same way, before any folder or cluster exists.
    out = tmp_path / "out"
    assert sweep_main([str(sweep_file), "-o", str(out), "-q", "--workers", "1"]) == 2
    assert "member 2: numerics.dt" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SweepError, match="member 2: numerics.dt"):
        run_sweep(sweep, out, progress=None)
    with pytest.raises(SweepError) as info:
        check_limits(sweep)
    assert len(info.value.errors) == 1
    # Without the refused member the sweep passes (and its dry run exits 0).
    good = make_sweep(scene_file, members=[{"particles.seed": 1},
                                           {"particles.seed": 3, "numerics.dt": 0.02,
                                            "numerics.adaptive_dt": True}])
    assert [m.refused for m in check_limits(good)] == [False, False]
    sweep_file.write_text('[sweep]\nscene = "tiny.toml"\n[axes]\n"particles.seed" = [1]\n',
                          encoding="utf-8")
    assert sweep_main([str(sweep_file), "--dry-run"]) == 0
    assert "dt 0.0001 = 0.6" in capsys.readouterr().out


# ------------------------------------------------------------------ local cluster


def test_local_cluster_table_bits_and_resume(tmp_path: Path, scene_file: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from vdwsph.output import attach_output
    from vdwsph.runner import simulation_from_scene
    from vdwsph.scene import load_scene

    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the workers must not inherit it
    sweep = make_sweep(scene_file, axes=AXES, name="tiny")
    out = tmp_path / "out"
    run = run_sweep(sweep, out, workers=2, progress=None)
    assert run.exit_status == 0 and sorted(run.ran) == [1, 2, 3, 4]
    table = run.table
    assert list(table["member"]) == [1, 2, 3, 4]
    assert (table["status"] == "ok").all() and (table["steps"] == 120).all()
    assert (table["wall_s"] > 0).all() and (table["cpu_s"] > 0).all()  # each member's costs
    assert sorted(zip(table["particles.seed"], table["stage.2.temperature"], strict=True)) == [
        (1, 0.5), (1, 0.7), (2, 0.5), (2, 0.7)]
    np.testing.assert_allclose(table["T_mean"], table["stage.2.temperature"], rtol=1e-4)
    assert (out / "results.parquet").is_file() and (out / "results.csv").is_file()
    groups = pd.read_csv(out / "groups.csv")
    assert list(groups["count"]) == [2, 2]  # two seeds per temperature
    # Workers ran the members, not this process; with two processes.
    records = [read_json(out / "members" / k / "result.json") for k in table["key"]]
    assert all(not r["worker"].endswith(f":{os.getpid()}") for r in records)
    assert {r["omp_num_threads"] for r in records} == {"1"}  # one OpenMP thread per member
    # --collect rebuilds the same table from the run files.
    rebuilt = collect(out, write=False)
    pd.testing.assert_frame_equal(rebuilt[RESULT_COLUMNS], table[RESULT_COLUMNS])

    # A member gives the bits sph-run gives its resolved scene (same backend, threads).
    first = out / "members" / table["key"][0]
    assert run_main([str(first / "scene.toml"), "-o", str(tmp_path / "alone.h5"),
                     "--threads", "1", "--backend", "fortran", "-q"]) == 0
    _frames_equal(first / "run.h5", tmp_path / "alone.h5")

    # Interrupt: member 2 lost its record after finishing, member 3 stopped at step 40
    # (its checkpoint and the frames up to it are all that is left).
    two, three = (out / "members" / table["key"][i] for i in (1, 2))
    shutil.copy(three / "run.h5", tmp_path / "three_full.h5")
    (two / "result.json").unlink()
    for name in ("result.json", "run.h5", "run.checkpoint.h5", "run.xdmf"):
        (three / name).unlink(missing_ok=True)
    scene = load_scene(three / "scene.toml")
    sim = simulation_from_scene(scene, threads=1)  # a member's threads, not OMP_NUM_THREADS
    part = attach_output(sim, three / "run.h5", scene.to_toml(), 40, 10, 40,
                         three / "run.checkpoint.h5")
    sim.run(40)
    part.close()
    again = run_sweep(sweep, out, workers=2, progress=None)
    assert again.exit_status == 0
    assert sorted(again.skipped) == [1, 4] and sorted(again.ran) == [2, 3]
    assert read_json(three / "result.json")["mode"] == "resumed"
    pd.testing.assert_frame_equal(again.table[RESULT_COLUMNS], table[RESULT_COLUMNS])
    _frames_equal(three / "run.h5", tmp_path / "three_full.h5")
    # Nothing left to do: a third run skips everything.
    assert sorted(run_sweep(sweep, out, progress=None).skipped) == [1, 2, 3, 4]


def _kill_member_workers(folder: Path, stop: threading.Event, killed: list[int]) -> None:
    """Kill the worker process running the member in ``folder`` each time it starts."""
    while not stop.is_set():
        info = read_json(folder / "running.json")
        if info and info["pid"] not in killed:
            killed.append(info["pid"])
            try:
                os.kill(info["pid"], signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.05)


def test_failures_are_recorded_and_exit_4(tmp_path: Path, scene_file: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(
        '[sweep]\nscene = "tiny.toml"\n'
        '[[member]]\n"particles.seed" = 1\n'
        # Within the initial limits, it trips the stability guard once heated (step 12).
        '[[member]]\n"particles.seed" = 2\n"numerics.dt" = 1.4e-4\n'
        '"particles.temperature" = 0.5\n"stage.1.temperature" = 100.0\n'
        '[[member]]\n"particles.seed" = 3\n"stage.2.steps" = 40000\n',  # its worker is killed
        encoding="utf-8")
    sweep = load_sweep(sweep_file)
    out = tmp_path / "out"
    victim = out / "members" / sweep.members[2].key
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_member_workers, args=(victim, stop, killed))
    killer.start()
    try:
        status = sweep_main([str(sweep_file), "-o", str(out), "--workers", "2", "-q"])
    finally:
        stop.set()
        killer.join()
    assert status == 4
    assert len(killed) == 2  # killed, retried once on a fresh worker, killed again
    err = capsys.readouterr().err
    assert "member 2" in err and "member 3" in err and "member 1" not in err
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["status"]) == ["ok", "failed", "failed"]
    assert list(table["exit_status"]) == [0, 3, -1]
    assert "stability" in table["message"][1]
    assert "worker" in table["message"][2] and "died" in table["message"][2]


# ------------------------------------------------------------------ a real scheduler


def _start(args: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL,
                            stderr=open(log, "w"), env=env, start_new_session=True)


def test_real_scheduler_and_two_workers_on_loopback(tmp_path: Path, scene_file: Path) -> None:
    from distributed import Client

    sched_file = tmp_path / "scheduler.json"
    procs = [_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(sched_file)],
                    tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 60
        while read_json(sched_file) is None:
            assert time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.2)
        address = read_json(sched_file)["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(_start(["distributed.cli.dask_worker", address, "--nthreads", "1",
                                 "--no-dashboard", "--no-nanny", "--host", "127.0.0.1"],
                                tmp_path / f"worker{i}.log"))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        sweep = make_sweep(scene_file, axes={"particles.seed": [1, 2, 3]}, name="remote")
        run = run_sweep(sweep, tmp_path / "out", scheduler=address, progress=None)
        assert run.exit_status == 0
        assert list(run.table["status"]) == ["ok"] * 3
        workers = {read_json(tmp_path / "out" / "members" / k / "result.json")["worker"]
                   for k in run.table["key"]}
        pids = {int(w.rsplit(":", 1)[1]) for w in workers}
        assert pids <= {p.pid for p in procs[1:]}  # the two worker processes ran them
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


# ------------------------------------------------------------------ lever rule and plots


def test_lever_shape_picks_the_least_interface_area() -> None:
    from vdwsph.sweep.results import lever_shape

    def areas3(phi: float) -> dict[str, float]:  # per L^2, periodic unit cube
        psi = min(phi, 1 - phi)
        sphere = 4 * np.pi * (3 * psi / (4 * np.pi)) ** (2 / 3)
        cyl = 2 * np.sqrt(np.pi * psi)
        inner = phi <= 0.5
        return {"drop" if inner else "bubble": sphere,
                "cylinder" if inner else "vapour cylinder": cyl, "slab": 2.0}

    def areas2(phi: float) -> dict[str, float]:
        psi = min(phi, 1 - phi)
        return {"drop" if phi <= 0.5 else "bubble": 2 * np.sqrt(np.pi * psi), "slab": 2.0}

    for phi in np.linspace(0.01, 0.99, 197):
        for dim, areas in ((3, areas3), (2, areas2)):
            a = areas(float(phi))
            best = min(a, key=a.get)
            if sorted(a.values())[1] - a[best] > 1e-9:  # not at a tie
                assert lever_shape(float(phi), dim) == best, (dim, phi)
    assert lever_shape(0.0, 3) == "vapour" and lever_shape(1.0, 3) == "liquid"


def test_plots_of_a_sweep_folder(tmp_path: Path, scene_file: Path) -> None:
    from vdwsph import thermo
    from vdwsph.scene import load_scene
    from vdwsph.sweep import prepare
    from vdwsph.sweep.plots import plot_sweep
    from vdwsph.sweep.results import lever_shape, write_tables

    sweep = make_sweep(scene_file, axes={"particles.count": [196, 256],
                                         "stage.2.temperature": [0.5, 0.7],
                                         "particles.seed": [1, 2]})
    out = tmp_path / "out"
    prepare(sweep, out)
    fluid = load_scene(scene_file).fluid
    rows = []
    for m in sweep.members:  # rows as a sweep of two-phase members would have them
        T = m.scene.stages[-1].temperature
        rv, rl, _ = thermo.binodal(fluid, T)
        rho = m.values["particles.count"] * 0.1 / 64.0
        phi = (rho - rv) / (rl - rv)
        rows.append({"member": m.index, "key": m.key, **m.values, "status": "ok",
                     "T_target": T, "T_mean": T, "dim": 2, "rho_mean": rho, "two_phase": True,
                     "rho_v": rv * (1 + 0.01 * m.index), "rho_l": rl * (1 - 0.001 * m.index),
                     "shape": lever_shape(phi, 2), "lever_shape": lever_shape(phi, 2)})
    write_tables(pd.DataFrame(rows), out, list(sweep.axes))
    paths = plot_sweep(out)
    names = sorted(p.name for p in paths)
    assert names == ["morphology.png", "numerics_particles_count.png", "phase_diagram.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert sweep_main(["--plot", str(tmp_path / "nowhere")]) == 2


def test_settings_against_the_reference_with_seed_scatter(scene_file: Path) -> None:
    from vdwsph.sweep.results import against_reference, seed_groups

    rng = np.random.default_rng(3)
    rows, member = [], 0
    shifts = {5e-5: 0.0, 1e-4: 0.001, 2e-4: 0.05}  # only the last is far beyond the scatter
    for dt, shift in shifts.items():
        for seed in range(1, 5):
            member += 1
            rows.append({"member": member, "numerics.dt": dt, "particles.seed": seed,
                         "status": "ok", "rho_l": 1.40 + shift + 0.01 * rng.standard_normal(),
                         "wall_s": 10.0 * 5e-5 / dt})
    df = pd.DataFrame(rows)
    groups = seed_groups(df, ["numerics.dt", "particles.seed"])
    acc = against_reference(groups, {"numerics.dt": 5e-5})
    for dt in shifts:
        got = acc[acc["numerics.dt"] == dt].iloc[0]
        ref, this = (df[df["numerics.dt"] == d]["rho_l"].to_numpy() for d in (5e-5, dt))
        diff = this.mean() - ref.mean()
        scatter = np.hypot(this.std(ddof=1) / 2, ref.std(ddof=1) / 2)
        assert got["rho_l_diff"] == pytest.approx(diff, abs=1e-12)
        assert got["rho_l_scatter"] == pytest.approx(scatter, rel=1e-12)
        assert bool(got["rho_l_as_accurate"]) == (abs(diff) <= scatter)
        assert got["speed_vs_reference"] == pytest.approx(dt / 5e-5)
    assert not bool(acc[acc["numerics.dt"] == 2e-4]["rho_l_as_accurate"].iloc[0])
    with pytest.raises(SweepError, match="sweep.reference"):
        make_sweep(scene_file, axes={"particles.seed": [1, 2]},
                   reference={"numerics.dt": 1e-4})


def test_list_valued_axis_values_are_written_as_toml_text() -> None:
    from vdwsph.sweep.results import _axis_value

    assert _axis_value([7.0, 7.0, 30.0]) == "[7.0, 7.0, 30.0]"
    assert _axis_value(0.5) == 0.5


class _FakeSlabRun:
    """A run file of three frames of a slab along z: liquid of density 1.4 within 5 of
    z = 12 (the centre moves), vapour of density 0.02 elsewhere, in a 6 x 6 x 40 box."""

    def __init__(self, path: object) -> None:
        rng = np.random.default_rng(5)
        self.box = np.array([6.0, 6.0, 40.0])
        m = 0.05
        n_l, n_v = round(1.4 * 36 * 10 / m), round(0.02 * 36 * 30 / m)
        self.mass = np.full(n_l + n_v, m)
        self.steps = [0, 500, 1000]
        self.n_frames = 3
        self._frames = []
        for k, centre in enumerate((12.0, 12.5, 13.0)):
            z_l = centre - 5.0 + 10.0 * rng.random(n_l)
            z_v = (centre + 5.0 + 30.0 * rng.random(n_v)) % 40.0
            x = np.column_stack([6.0 * rng.random(n_l + n_v), 6.0 * rng.random(n_l + n_v),
                                 np.concatenate([z_l, z_v]) % 40.0])
            rho = np.concatenate([np.full(n_l, 1.4), np.full(n_v, 0.25)])
            self._frames.append({"step": self.steps[k], "box": self.box, "position": x,
                                 "density": rho})

    def frame(self, k: int) -> dict:
        return self._frames[k]

    def __enter__(self) -> _FakeSlabRun:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def test_slab_bulk_densities_are_mass_per_volume_of_core_and_far_vapour(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import types

    import vdwsph.io
    from vdwsph.sweep.results import slab_bulk_densities

    monkeypatch.setattr(vdwsph.io, "RunFile", _FakeSlabRun)
    fit = types.SimpleNamespace(axis=2, z1=8.0, z2=18.0)  # thickness 10 (last frame's)
    got = slab_bulk_densities("run.h5", fit, rho_c=0.57)
    assert got["bulk_frames"] == 2  # the second half of the run: steps 500 and 1000
    assert got["bulk_rho_l"] == pytest.approx(1.4, rel=0.03)
    assert got["bulk_rho_v"] == pytest.approx(0.02, rel=0.15)  # ~ 216 vapour particles
    assert got["bulk_vapour_n"] == pytest.approx(0.02 * 36 * 15 / 0.05, rel=0.2)
    assert np.isfinite(got["bulk_rho_l_err"]) and np.isfinite(got["bulk_rho_v_err"])


def test_bundled_speed_accuracy_sweep_covers_the_same_time_within_the_limits() -> None:
    from vdwsph.sweep.stability import check_limits

    for quick in (False, True):
        sweep = load_sweep("speed_accuracy", quick=quick)
        assert sweep.reference == {"numerics.dt": 5e-5}
        for m in sweep.members:
            n = m.scene.numerics
            reference_dt = n.dt
            assert sum(st.steps for st in m.scene.stages) * reference_dt == pytest.approx(
                0.305, rel=1e-9)
            assert m.scene.output.frame_every == m.scene.total_steps
        fixed = sorted({m.scene.numerics.dt for m in sweep.members
                        if not m.scene.numerics.adaptive_dt})
        assert fixed[0] == 5e-5 and fixed[-1] == 6.25e-4
        assert any(m.scene.numerics.adaptive_dt for m in sweep.members)
    # Every fixed step starts within the limits of its initial state (quick variant).
    limits = check_limits(load_sweep("speed_accuracy", quick=True))
    assert all(not m.refused for m in limits)
    assert max(m.ratio for m in limits if not m.adaptive) < 1.0
