"""``sph-run``: run a scene from a TOML file (or a bundled scene by name).

Exit status: 0 on success, 2 for an invalid scene or command line, 3 when the
stability guard stopped the run (the last good frame and checkpoint are kept),
130 when interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from vdwsph import backends
from vdwsph.model import StabilityError
from vdwsph.scene import SceneError, bundled_scenes, load_scene
from vdwsph.threads import wait_policy

__all__ = ["run_main"]

EPILOG = """\
examples:
  sph-run quench                        the paper's 3D quench (a bundled scene)
  sph-run examples/slab.toml -o slab.h5
  sph-run quench --set numerics.dt=5e-5 --set stage.2.steps=6000
  sph-run quench --dry-run              validate, show the work and a time estimate
  sph-run --resume quench.checkpoint.h5 continue an interrupted run exactly
  sph-run quench --report               also write quench_report.md with the figures

The scene format is documented in the vdwsph.scene module (python -m pydoc vdwsph.scene).
Bundled scenes: {scenes}.
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sph-run",
        description="Run a vdwsph scene: SPH of the van der Waals square-gradient fluid "
        "(water), writing an HDF5 run file with frames, a log of conserved quantities, "
        "checkpoints and an XDMF sidecar for ParaView.",
        epilog=EPILOG.format(scenes=", ".join(bundled_scenes())),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scene", nargs="?", help="scene file (TOML) or the name of a bundled scene")
    p.add_argument("-o", "--output", help="run file to write (default: the scene's output.file)")
    p.add_argument("--backend", choices=backends.NAMES, help="compute backend (default: scene's)")
    p.add_argument("--threads", type=int,
                   help="OpenMP threads; wins over OMP_NUM_THREADS, which wins over the "
                   "scene's numerics.threads (a default, lowered to the usable cores)")
    p.add_argument("--resume", metavar="CHECKPOINT",
                   help="continue the run stored in this checkpoint file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, e.g. numerics.dt=5e-5 or stage.2.steps=100 "
                   "(value in TOML syntax; repeatable)")
    p.add_argument("--dry-run", action="store_true",
                   help="validate the scene, print what will be computed and how long it "
                   "should take, and exit")
    p.add_argument("--report", action="store_true",
                   help="at the end, write the run report (Markdown with figures and the "
                   "phase analysis against the binodal) next to the run file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"sph-run: warning: {message}", file=sys.stderr)


class Progress:
    """Progress display: steps per second, time left, mean temperature, maximum density."""

    def __init__(self, sim, total: int, every: int, stream=sys.stderr):
        self.sim, self.total, self.every, self.stream = sim, total, max(every, 1), stream
        self.t0, self.step0, self.position0 = time.perf_counter(), sim.state.step, sim.position
        self.tty = stream.isatty()
        self._last_print = 0.0

    def __call__(self, sim) -> None:
        now = time.perf_counter()
        done = round(sim.position) if sim.adaptive else sim.state.step
        if self.tty and now - self._last_print < 0.25 and done < self.total:
            return
        if (not self.tty and (sim.adaptive or done % max(self.total // 20, 1))
                and done < self.total):
            if not sim.adaptive or now - self._last_print < 5.0:
                return
        self._last_print = now
        obs = sim.observables()
        elapsed = max(now - self.t0, 1e-9)
        rate = (sim.state.step - self.step0) / elapsed
        pace = (sim.position - self.position0) / elapsed
        left = (self.total - sim.position) / pace if pace > 0 else float("inf")
        stage = sim.stage_at(done - 1)
        frac = min(done / max(self.total, 1), 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        adaptive = f" (step {sim.state.step}, dt = {sim.dt:.3g})" if sim.adaptive else ""
        line = (f"[{bar}] {done}/{self.total}{adaptive} {stage.name if stage else ''} "
                f"{rate:6.1f} steps/s, {left:6.0f} s left, "
                f"T = {obs['mean_temperature']:.4f}, max rho = {obs['max_density']:.4f}")
        end = "\r" if self.tty and done < self.total else "\n"
        self.stream.write(line + end)
        self.stream.flush()


def _describe(sim, scene, out_path: Path) -> str:
    m, t, st = sim.model, sim.model.terms, sim.state
    backend = m.backend.__name__.rsplit(".", 1)[-1].removesuffix("_backend")
    on = [name for name, flag in (
        ("repulsion (h)", True), ("cohesion (H)", t.long_range),
        ("square gradient M", t.square_gradient), ("shear viscosity", t.shear_viscosity),
        ("bulk viscosity", t.bulk_viscosity), ("heat conduction", t.conduction),
        ("artificial viscosity", t.artificial_viscosity)) if flag]
    lines = [
        f"scene      {scene.source}",
        f"particles  {st.n} in {st.dim}D, box {st.box.tolist()}, periodic {st.periodic.tolist()}",
        f"fluid      {scene.fluid}",
        f"terms      {', '.join(on)}",
        f"numerics   h = {m.h}, H = {m.H}, dt = {sim.dt:g}"
        f"{_adaptive(sim)}, {sim.integrator.name} integrator, "
        f"{m.neighbours.method} neighbour list, backend {backend}",
        "protocol   " + (f"(in steps of {sim.dt_reference:g} of simulated time) "
                         if sim.adaptive else "") + "; ".join(
            f"{s.name}: steps {s.start}-{s.end}"
            f"{'' if s.thermostat is None else ', thermostat'}" for s in sim.stages),
        f"threads    {m.backend.get_threads()} ({_thread_source(sim)}), "
        f"wait policy {wait_policy()}",
        f"output     {out_path}",
    ]
    return "\n".join(lines)


def _thread_source(sim) -> str:
    source = getattr(sim.model, "threads_source", "explicit")
    return {"explicit": "--threads", "scene": "the scene's numerics.threads"}.get(source, source)


def _adaptive(sim) -> str:
    if not sim.adaptive:
        return ""
    bound = "" if sim.dt_max == float("inf") else f", at most {sim.dt_max:g}"
    return f" (first step; adaptive at {sim.dt_safety:g} of the limit{bound})"


def _limits(sim) -> tuple[str, str]:
    """The initial stability limits against dt, and a flag when a fixed dt is above one."""
    limits = sim.model.stable_time_step(sim.state, sim.fields())
    cause, limit = min(limits.items(), key=lambda kv: kv[1])
    values = ", ".join(f"{k} {v:.3g}" for k, v in limits.items())
    ratio = sim.dt / limit
    if sim.adaptive:
        first = sim.next_dt()
        return (f"limits     {values} at the start; first step {first:.3g}, then "
                f"{sim.dt_safety:g} x the smallest limit of each step", "")
    line = (f"limits     {values} at the start; dt = {sim.dt:g} is {ratio:.2f} x the "
            f"{cause} limit")
    if ratio > 1:
        return line, (f"sph-run: dt = {sim.dt:g} is above the {cause} stability limit "
                      f"{limit:.3g}: the run would stop at once; use a smaller numerics.dt "
                      "or numerics.adaptive_dt = true")
    if ratio > 0.5:
        line += " (the limit falls as the fluid separates: the run warns and stops if dt " \
                "crosses it; adaptive_dt follows it)"
    return line, ""


def _estimate(sim) -> str:
    """Time one evaluation and extrapolate over the protocol."""
    sim.fields()  # builds the neighbour list
    t0 = time.perf_counter()
    sim.integrator.evaluate(sim.state)
    per_eval = time.perf_counter() - t0
    per_step = per_eval * (2 if sim.integrator.name == "heun" else 1)
    steps = max(sim.total_steps - sim.state.step, 0)
    pairs = sim.model.neighbours.n_pairs
    if sim.adaptive:
        limits = sim.model.stable_time_step(sim.state, sim.fields())
        dt = min(sim.dt_safety * min(limits.values()), sim.dt_max)
        steps = int(max(sim.total_steps - sim.position, 0) * sim.dt_reference / dt) + 1
        return (f"estimate   {pairs} listed pairs; one evaluation {per_eval * 1e3:.1f} ms, "
                f"about {per_step * steps:.0f} s for about {steps} steps at the initial "
                "limit (more as the limit falls)")
    return (f"estimate   {pairs} listed pairs; one evaluation {per_eval * 1e3:.1f} ms, "
            f"about {per_step * steps:.0f} s for {steps} steps")


def run_main(argv: list[str] | None = None) -> int:
    """Entry point of ``sph-run``; returns the exit status."""
    args = _parser().parse_args(argv)
    warnings.showwarning = _show_warning
    from vdwsph.output import attach_output
    from vdwsph.runner import resume, simulation_from_scene

    if args.threads is not None and args.threads < 1:
        print(f"sph-run: --threads must be at least 1, got {args.threads}", file=sys.stderr)
        return 2
    try:
        if args.resume:
            if not Path(args.resume).is_file():
                raise SceneError(f"{args.resume}: checkpoint file not found")
            sim, scene = resume(args.resume, args.backend, args.threads)
        elif args.scene:
            scene = load_scene(args.scene, overrides=args.overrides)
            sim = simulation_from_scene(scene, args.backend, args.threads)
        else:
            print("sph-run: give a scene (file or bundled name) or --resume CHECKPOINT; "
                  f"bundled scenes: {', '.join(bundled_scenes())}", file=sys.stderr)
            return 2
    except (SceneError, ValueError) as err:
        print(f"sph-run: {err}", file=sys.stderr)
        return 2
    except StabilityError as err:
        print(f"sph-run: the initial state is unstable: {err}", file=sys.stderr)
        return 3

    out_path = Path(args.output or scene.output.file)
    print(_describe(sim, scene, out_path))
    if args.dry_run:
        try:
            line, flag = _limits(sim)
            print(line)
            print(_estimate(sim))
        except StabilityError as err:
            print(f"sph-run: the initial state is unstable: {err}", file=sys.stderr)
            return 3
        if flag:
            print(flag, file=sys.stderr)
            return 3
        return 0

    o = scene.output
    ckpt = Path(o.checkpoint_file)
    if args.output is not None:
        ckpt = out_path.with_suffix(".checkpoint.h5")
    output = attach_output(sim, out_path, scene.to_toml(), o.frame_every, o.log_every,
                           o.checkpoint_every, ckpt, append=bool(args.resume), frames=o)
    def warn(sim, message: str) -> None:
        print(f"\nsph-run: warning: {message}", file=sys.stderr)

    sim.on_warning.append(warn)
    if not args.quiet:
        sim.writers.append(Progress(sim, sim.total_steps, 1))
    status = 0
    try:
        sim.run_protocol()
    except StabilityError as err:
        print(f"\nsph-run: stopped by the stability guard: {err}\n"
              f"sph-run: the last good state is frame {sim.state.step} of {out_path}"
              f" and checkpoint {ckpt}", file=sys.stderr)
        status = 3
    except KeyboardInterrupt:
        print(f"\nsph-run: interrupted at step {sim.state.step}; {out_path} holds every "
              "frame written", file=sys.stderr)
        status = 130
    finally:
        output.close()
    if status == 0:
        obs = sim.observables()
        print(f"done       {sim.state.step} steps in {sim.wall_time:.1f} s; "
              f"mean T = {obs['mean_temperature']:.4f}, density {obs['min_density']:.4f}"
              f" - {obs['max_density']:.4f}; wrote {out_path}")
        if args.report:
            from vdwsph.report import write_report

            print(f"report     {write_report(out_path)}")
    return status


if __name__ == "__main__":
    sys.exit(run_main())
