"""Output at scale: frame size and write time of each [output] choice, and the share of a run.

Two parts:

1. Synthetic frames of N particles (10^6 at the full level) through
   :class:`vdwsph.io.RunWriter` for each choice of what a frame holds: size on
   disk per frame (and for 100 frames), write time per frame (minimum and
   median over the frames).  Positions are a jittered lattice in particle
   order, as a run starts; velocities, energies and temperatures are random
   about a smooth two-phase density field, different in every frame.  Random
   digits compress worse than a real run's fields, so these sizes are upper
   bounds for the compressed choices.
2. A short real run of the paper's fluid at 10^6 particles (full level; a
   lattice of the quench scene grown to a box of 100): steps and frames with
   the default frame and the smallest useful one, timing the step and the
   frame writer (which includes bringing the frame's fields up to date,
   :meth:`vdwsph.Simulation.fields`: the EOS and gradient passes after a
   kick-drift-kick step); the share of writing is then given for frames
   every 100 steps (the bundled scenes' interval) and every 10.  Each real run
   is a process of its own, whose peak resident memory is the run's.

Target (issue 21): 100 frames of 10^6 particles in under 3 GB with writing
under 10% of the run time, memory under 2 KB per particle.
"""

from __future__ import annotations

import multiprocessing
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.record import Context, Result
from vdwsph import lattice
from vdwsph.io import RunWriter
from vdwsph.output import frame_options
from vdwsph.scene import parse_scene
from vdwsph.state import State

NAME = "output"
TITLE = "Output at scale: frame size and write time per [output] choice"

SIZES = {
    "smoke": {"side": 10, "frames": 2, "real_side": 0, "real_steps": 0},
    "quick": {"side": 50, "frames": 3, "real_side": 0, "real_steps": 0},
    "full": {"side": 100, "frames": 5, "real_side": 100, "real_steps": 4},
}
CHOICES = {
    "default (5 fields, float64)": "",
    "float32": "float32 = true",
    "float32, gzip 4": 'float32 = true\ncompression = "gzip"',
    "float32, lzf": 'float32 = true\ncompression = "lzf"',
    "float64, gzip 4": 'compression = "gzip"',
    "float32, gzip, v and u every 10th frame": (
        'float32 = true\ncompression = "gzip"\n'
        "field_every = { velocity = 1000, internal_energy = 1000 }"),
    "smallest useful: x, rho, T float32, gzip": (
        'fields = ["position", "density", "temperature"]\nfloat32 = true\ncompression = "gzip"'),
}
SCENE = """
[domain]
box = {box}
[particles]
count = {count}
mass = 0.4
jitter = 0.1
[numerics]
neighbours = "cells"
integrator = "kick_drift_kick"
threads = 2
[[stage]]
steps = {steps}
thermostat = "rescale"
temperature = 0.5
[output]
frame_every = 100
{extra}
"""


def _scene(side: int, extra: str, steps: int = 100):
    return parse_scene(SCENE.format(box=float(side), count=side**3, steps=steps, extra=extra),
                       "output.toml")


def _synthetic(side: int, rng: np.random.Generator) -> tuple[State, dict[str, np.ndarray]]:
    x = lattice.sites((side,) * 3, 1.0)
    x += rng.normal(0.0, 0.1, x.shape)
    np.mod(x, side, out=x)
    rho = 0.8 + 0.6 * np.tanh(4.0 * np.cos(2 * np.pi * x[:, 0] / side))
    rho += rng.normal(0.0, 0.02, len(x))
    temperature = 0.5 + rng.normal(0.0, 0.05, len(x))
    v = rng.normal(0.0, 30.0, x.shape)
    u = 3.3e4 * temperature - 7.4e4 * rho
    state = State(x, v, u, np.full(len(x), 0.4), np.full(3, float(side)), np.ones(3, bool))
    return state, {"density": rho, "temperature": temperature}


def _write_synthetic(side: int, frames: int, extra: str, folder: Path) -> tuple[float, list]:
    scene = _scene(side, extra)
    rng = np.random.default_rng(1)
    state, given = _synthetic(side, rng)
    path = folder / "synthetic.h5"
    options = frame_options(scene.output, scene.output.frame_every)
    times = []
    with RunWriter(path, state, scene.to_toml(), **options) as run:
        for k in range(frames):
            state.step = 100 * k
            state.x += rng.normal(0.0, 0.01, state.x.shape)
            np.mod(state.x, side, out=state.x)
            state.v *= 1.0 + rng.normal(0.0, 0.01, state.v.shape)
            for value in given.values():
                value *= 1.0 + rng.normal(0.0, 0.001, value.shape)
            t0 = time.perf_counter()
            run.frame(state, given, number=k)
            times.append(time.perf_counter() - t0)
    size = path.stat().st_size
    path.unlink()
    return size, times


def _real_alone(side: int, steps: int, extra: str, folder: Path) -> dict:
    """:func:`_real` in a process of its own (spawned), so that its peak memory is the run's
    (with the interpreter and its imports) and not that of the synthetic frames before it."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(_real, (side, steps, extra, folder))


def _real(side: int, steps: int, extra: str, folder: Path) -> dict:
    from vdwsph.output import attach_output
    from vdwsph.runner import simulation_from_scene

    scene = _scene(side, extra, steps)
    sim = simulation_from_scene(scene)
    path = folder / "real.h5"
    out = attach_output(sim, path, scene.to_toml(), 2, 0, 0, None, frames=scene.output)
    writer = next(w for w in sim.writers if type(w).__name__ == "FrameWriter")
    spent: list[float] = []

    def timed(s, full=False, _call=writer.__call__):
        t0 = time.perf_counter()
        _call(s, full)
        spent.append(time.perf_counter() - t0)

    sim.writers[sim.writers.index(writer)] = timed
    timed.every = 2  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    sim.run(steps)
    total = time.perf_counter() - t0
    out.close()
    frames_written = len(spent)
    size = path.stat().st_size
    path.unlink()
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    step_s = (total - sum(spent)) / steps
    frame_s = float(np.median(spent))
    return {"n": sim.state.n, "step_s": step_s, "frame_s": frame_s,
            "bytes_per_frame": size / (frames_written + 1),
            "rss_bytes_per_particle": rss_kb * 1024 / sim.state.n}


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    n = cfg["side"] ** 3
    res = Result(NAME, TITLE, parameters={"particles": n, **cfg})
    table = res.table(f"Synthetic frames of {n} particles through RunWriter", [
        "choice", "MB per frame", "GB per 100 frames", "write s per frame (min)",
        "write s per frame (median)", "size / default"])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        default_size = None
        for name, extra in CHOICES.items():
            size, times = _write_synthetic(cfg["side"], cfg["frames"], extra, folder)
            per_frame = size / cfg["frames"]
            default_size = default_size or per_frame
            table.add(name, per_frame / 1e6, 100 * per_frame / 1e9, min(times),
                      float(np.median(times)), per_frame / default_size)
            ctx.log(f"{NAME}: {name}: {per_frame / 1e6:.1f} MB/frame, "
                    f"{min(times):.3f} s/frame")
            res.headline[f"GB per 100 frames, {name}"] = 100 * per_frame / 1e9
        if cfg["real_side"]:
            real = res.table(f"A real run of {cfg['real_side'] ** 3} particles "
                             f"({cfg['real_steps']} steps, a frame every 2)", [
                "choice", "step s", "frame write s", "MB per frame", "GB per 100 frames",
                "write share, frames every 100 steps", "write share, every 10",
                "peak memory bytes per particle"])
            for name in ("default (5 fields, float64)",
                         "smallest useful: x, rho, T float32, gzip"):
                r = _real_alone(cfg["real_side"], cfg["real_steps"], CHOICES[name], folder)
                share100 = r["frame_s"] / (r["frame_s"] + 100 * r["step_s"])
                share10 = r["frame_s"] / (r["frame_s"] + 10 * r["step_s"])
                real.add(name, r["step_s"], r["frame_s"], r["bytes_per_frame"] / 1e6,
                         100 * r["bytes_per_frame"] / 1e9, share100, share10,
                         r["rss_bytes_per_particle"])
                ctx.log(f"{NAME}: real {name}: step {r['step_s']:.2f} s, frame "
                        f"{r['frame_s']:.2f} s, {r['bytes_per_frame'] / 1e6:.1f} MB/frame")
                res.headline[f"real run: write share at 100 steps/frame, {name}"] = share100
                res.headline[f"real run: GB per 100 frames, {name}"] = (
                    100 * r["bytes_per_frame"] / 1e9)
                res.headline["real run: peak memory bytes per particle"] = (
                    r["rss_bytes_per_particle"])
    res.notes.append("Synthetic fields carry random digits, which compress worse than a real "
                     "run's; the real-run table gives the real frames' size.")
    res.notes.append("The machine (2 cores) was shared with other work; the disk is the "
                     "machine's local disk (the write times include HDF5's flush per frame).")
    res.notes.append("Peak memory is the maximum resident set of the real run's own process "
                     "(spawned: the interpreter, its imports and the run), divided by N.")
    return res
