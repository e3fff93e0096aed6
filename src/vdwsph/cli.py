"""``sph-run``: run a scene from a TOML file (or a bundled scene by name).

Exit status (see docs/running.md):

    0    the run finished (its last step is a frame and a checkpoint)
    2    bad input: scene, command line, an output that may not be written
         (exists without --overwrite, not a vdwsph file, locked by another
         run, a directory, in a missing directory), a foreign or damaged
         checkpoint, a scene beyond the limits
    3    the stability guard stopped the run (the last good frame and
         checkpoint are kept)
    4    an I/O failure while writing (disk full, file too large, ...): what was
         written before is kept and readable
    129, 130, 143  stopped by SIGHUP, SIGINT (Ctrl-C), SIGTERM: the step in
         progress is finished, then a frame, a checkpoint and the XDMF are written

``run_main`` may be called in-process (the sweep runner does, from worker
threads): it returns the status and never exits the interpreter; it installs
its signal handlers only in the main thread and restores the previous ones.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from vdwsph import choices, terms
from vdwsph.describe import backend_name, backend_threads, current_name
from vdwsph.model import StabilityError
from vdwsph.scene import SceneError, bundled_scenes, load_scene
from vdwsph.threads import wait_policy

__all__ = ["run_main", "main"]

EPILOG = """\
examples:
  sph-run quench                        the paper's 3D quench (a bundled scene)
  sph-run examples/slab.toml -o slab.h5
  sph-run quench --set numerics.dt=5e-5 --set stage.2.steps=6000
  sph-run quench --dry-run              validate, show the work and a time estimate
  sph-run --resume quench.checkpoint.h5 continue an interrupted run exactly
  sph-run --resume quench.checkpoint.h5 --set stage.3.steps=2000
                                        ... extending its protocol (the last stage)
  sph-run --repair quench.h5            make a killed run's file readable by any HDF5 tool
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
    p.add_argument("--backend", choices=choices.BACKENDS,
                   help="compute backend (default: the scene's)")
    p.add_argument("--threads", type=int,
                   help="OpenMP threads; wins over OMP_NUM_THREADS, which wins over the "
                   "scene's numerics.threads (a default, lowered to the usable cores)")
    p.add_argument("--resume", metavar="CHECKPOINT",
                   help="continue the run stored in this checkpoint file, in the run file it "
                   "records (or in -o); a scene or --set may only extend the protocol")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing run file (never a file vdwsph did not write)")
    p.add_argument("--repair", metavar="RUN_FILE",
                   help="rewrite a run file left by a killed run so that any HDF5 reader "
                   "opens it, and exit")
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
        done = round(sim.position) if sim.adaptive_dt else sim.state.step
        if self.tty and now - self._last_print < 0.25 and done < self.total:
            return
        if (not self.tty and (sim.adaptive_dt or done % max(self.total // 20, 1))
                and done < self.total):
            if not sim.adaptive_dt or now - self._last_print < 5.0:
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
        adaptive = f" (step {sim.state.step}, dt = {sim.dt:.3g})" if sim.adaptive_dt else ""
        line = (f"[{bar}] {done}/{self.total}{adaptive} {stage.name if stage else ''} "
                f"{rate:6.1f} steps/s, {left:6.0f} s left, "
                f"T = {obs['mean_temperature']:.4f}, max rho = {obs['max_density']:.4f}")
        end = "\r" if self.tty and done < self.total else "\n"
        self.stream.write(line + end)
        self.stream.flush()


def _describe(sim, scene, out_path: Path) -> str:
    m, st = sim.model, sim.state
    values = terms.values(scene.fluid, scene.numerics)
    on, passes = terms.computed(values), terms.passes(values)
    integrator = current_name("integrator", sim.integrator.name)
    method = current_name("neighbour_method", m.neighbours.method)
    lines = [
        f"scene      {scene.source}",
        f"particles  {st.n} in {st.dim}D, box {st.box.tolist()}, periodic {st.periodic.tolist()}",
        f"fluid      {_fluid_text(scene.fluid)}",
        f"terms      {', '.join(on)}",
        f"passes     {', '.join(passes)} (besides the neighbour list and the per-particle "
        "passes)",
        f"numerics   h = {m.h}, H = {m.H}, dt = {sim.dt:g}"
        f"{_adaptive(sim)}, {integrator} integrator, "
        f"{method} neighbour list, backend {backend_name(m.backend)}",
        "protocol   " + (f"(in steps of {sim.dt_reference:g} of simulated time) "
                         if sim.adaptive_dt else "") + "; ".join(
            f"{s.name}: steps {s.start}-{s.end}"
            f"{'' if s.thermostat is None else ', thermostat'}" for s in sim.stages),
        f"threads    {backend_threads(m.backend)} ({_thread_source(sim)}), "
        f"wait policy {wait_policy()}",
        f"output     {out_path}",
    ]
    from vdwsph.limits import format_bytes, machine_memory, memory_estimate

    need = memory_estimate(scene)
    if need is not None:
        total, available = machine_memory()
        have = "" if total is None else f" of {format_bytes(total)}" + (
            "" if available is None else f" ({format_bytes(available)} available)")
        lines.append(f"memory     about {format_bytes(need)}{have}")
    return "\n".join(lines)


def _thread_source(sim) -> str:
    source = getattr(sim.model, "threads_source", "explicit")
    return {"explicit": "--threads", "scene": "the scene's numerics.threads"}.get(source, source)


def _adaptive(sim) -> str:
    if not sim.adaptive_dt:
        return ""
    bound = "" if sim.dt_max == float("inf") else f", at most {sim.dt_max:g}"
    return f" (first step; adaptive at {sim.cfl:g} of the limit{bound})"


def _limits(sim) -> tuple[str, str]:
    """The initial stability limits against dt, and a flag when a fixed dt is above one."""
    limits = sim.model.stable_time_step(sim.state, sim.fields())
    cause, limit = min(limits.items(), key=lambda kv: kv[1])
    values = ", ".join(f"{k} {v:.3g}" for k, v in limits.items())
    ratio = sim.dt / limit
    if sim.adaptive_dt:
        first = sim.next_dt()
        return (f"limits     {values} at the start; first step {first:.3g}, then "
                f"{sim.cfl:g} x the smallest limit of each step", "")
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
    if sim.adaptive_dt:
        limits = sim.model.stable_time_step(sim.state, sim.fields())
        dt = min(sim.cfl * min(limits.values()), sim.dt_max)
        steps = int(max(sim.total_steps - sim.position, 0) * sim.dt_reference / dt) + 1
        return (f"estimate   {pairs} listed pairs; one evaluation {per_eval * 1e3:.1f} ms, "
                f"about {per_step * steps:.0f} s for about {steps} steps at the initial "
                "limit (more as the limit falls)")
    return (f"estimate   {pairs} listed pairs; one evaluation {per_eval * 1e3:.1f} ms, "
            f"about {per_step * steps:.0f} s for {steps} steps")


def _fluid_text(fluid) -> str:
    """The fluid's parameters and critical point, readable (scaled units)."""
    from vdwsph import thermo

    text = ", ".join(f"{key.name} = {getattr(fluid, key.name):g}"
                     for key in terms.term_keys("fluid")) + " (scaled units)"
    try:
        T_c, rho_c, p_c = thermo.critical_point(fluid)
        text += f"\n           critical point T_c = {T_c:.4g}, rho_c = {rho_c:.4g}, p_c = {p_c:.4g}"
    except (ValueError, ZeroDivisionError):
        pass
    return text


class Stopped(Exception):
    """A stop signal arrived; raised between steps so the state is a whole step's."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _StopCheck:
    """Writer fired after every step (placed last): raises :class:`Stopped` when asked."""

    every = 1

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, sim) -> None:
        if self.signum is not None:
            raise Stopped(self.signum)


STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


class _Signals:
    """SIGINT, SIGTERM and SIGHUP ask the run to stop after the current step.

    A second signal stops at once (KeyboardInterrupt).  Installed only in the
    main thread; the previous handlers are restored on exit.  SIGXFSZ (file size
    limit) is ignored meanwhile, so that a write beyond the limit fails with an
    error the run reports instead of killing the process.
    """

    def __init__(self, check: _StopCheck) -> None:
        self.check = check
        self.previous: dict[int, object] = {}

    def _handler(self, signum: int, frame) -> None:
        if self.check.signum is not None:
            raise KeyboardInterrupt
        self.check.signum = signum

    def __enter__(self) -> _Signals:
        if threading.current_thread() is not threading.main_thread():
            return self
        wanted = [(getattr(signal, name, None), self._handler) for name in STOP_SIGNALS]
        wanted.append((getattr(signal, "SIGXFSZ", None), signal.SIG_IGN))
        for sig, handler in wanted:
            if sig is None:
                continue
            try:
                self.previous[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):  # an embedding that keeps signals to itself
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous.clear()


def _err(message: str) -> None:
    print(f"sph-run: {message}", file=sys.stderr)


def _io_message(err: OSError, doing: str) -> str:
    reason = err.strerror or str(err)
    name = getattr(err, "filename", None)
    where = f" ({name})" if name and str(name) not in doing else ""
    return f"I/O error while {doing}{where}: {reason}"


def _check_target(path: Path, what: str) -> str | None:
    """Why ``path`` cannot be written as a new file (None if it can)."""
    if path.is_dir():
        return f"{path}: is a directory; give a file name for the {what}"
    parent = path.parent
    if not parent.exists():
        return f"{path}: the directory {parent} does not exist"
    if not parent.is_dir():
        return f"{path}: {parent} is not a directory"
    if path.exists():
        if not os.access(path, os.W_OK):
            return f"{path}: the file is not writable"
        return None
    probe = parent / f".{path.name}.{os.getpid()}.probe"
    try:  # the one sure test: create a file there (os.access says yes to root in /proc)
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        probe.unlink()
    except OSError as err:
        return f"{path}: files cannot be written in {parent} ({err.strerror})"
    return None


_NEEDS_OVERWRITE = "exists; give --overwrite to replace it, or another -o"


def _output_problem(out_path: Path, ckpt_path: Path, overwrite: bool, append: bool) -> str | None:
    """Why this run may not write ``out_path`` and ``ckpt_path`` (None if it may)."""
    from vdwsph.io.safety import is_checkpoint, is_run_file, lock_holder

    for path, what in ((out_path, "run file"), (ckpt_path, "checkpoint")):
        problem = _check_target(path, what)
        if problem:
            return problem
    holder = lock_holder(out_path)
    if holder is not None:
        return f"{out_path} is being written by {holder}; wait for that run to end or stop it"
    if append:
        return None
    if out_path.exists():
        if not is_run_file(out_path):
            return (f"{out_path}: exists and is not a vdwsph run file; it is never replaced, "
                    "choose another output file (-o)")
        if not overwrite:
            return f"{out_path}: {_NEEDS_OVERWRITE}"
    if ckpt_path.exists() and not is_checkpoint(ckpt_path):
        return (f"{ckpt_path}: exists and is not a vdwsph checkpoint; it is never replaced, "
                "choose another output file")
    return None


def _resume_target(args, ckpt, scene) -> tuple[Path, Path, bool, str]:
    """(run file, checkpoint path, append?, note) of a resumed run."""
    given = Path(args.resume)
    if args.output is not None:
        out = Path(args.output)
    elif ckpt.run_file:
        out = Path(ckpt.run_file)
        if not out.exists() and (given.parent / out.name).exists():
            out = given.parent / out.name  # the run and its checkpoint moved together
    else:  # a checkpoint written before run files were recorded in it
        out = Path(scene.output.file)
    recorded = bool(ckpt.run_file) and out.resolve() == Path(ckpt.run_file).resolve()
    same_dir = out.resolve().parent == given.resolve().parent
    if args.output is None or recorded or (same_dir and out.exists()):
        ckpt_path = given
    else:
        ckpt_path = out.with_suffix(".checkpoint.h5")
    if out.exists():
        return out, ckpt_path, True, f"continuing {out} from step {ckpt.state.step}"
    if args.output is None:
        from vdwsph.io.safety import RunFileError

        raise RunFileError(
            f"{out}: the run file of checkpoint {given} is missing; give -o NEW.h5 to "
            f"continue the run from step {ckpt.state.step} in a new run file"
        )
    return out, out.with_suffix(".checkpoint.h5"), False, (
        f"a new run file {out}, starting at step {ckpt.state.step} of checkpoint {given}")


def _repair(path: str) -> int:
    from vdwsph.io.h5md import repair
    from vdwsph.io.safety import RunFileError

    try:
        needed = repair(path)
    except RunFileError as err:
        _err(str(err))
        return 2
    except OSError as err:
        _err(_io_message(err, "repairing"))
        return 4
    print(f"repaired   {path}" if needed else f"nothing to repair: {path} opens in any "
          "HDF5 reader")
    return 0


def run_main(argv: list[str] | None = None) -> int:
    """Entry point of ``sph-run``; returns the exit status (never exits the interpreter)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help, or a command line argparse refused (it printed why)
        return exc.code if isinstance(exc.code, int) else 2
    if args.repair:
        return _repair(args.repair)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        # an old spelling in a scene (numerics.integrator = "verlet") is shown, not a traceback
        warnings.filterwarnings("default", category=DeprecationWarning, module=r"vdwsph\.")
        stop = _StopCheck()
        with _Signals(stop):
            return _run(args, stop)


def _run(args, stop: _StopCheck) -> int:
    from vdwsph.io.safety import RunFileError
    from vdwsph.limits import LimitError, check_scene
    from vdwsph.output import attach_output
    from vdwsph.runner import check_extension, open_checkpoint, resume, simulation_from_scene
    from vdwsph.scene import parse_scene

    if args.threads is not None and args.threads < 1:
        _err(f"--threads must be at least 1, got {args.threads}")
        return 2
    notes: list[str] = []
    ckpt = None
    try:
        if args.resume:
            ckpt = open_checkpoint(args.resume)
            new_scene = None
            if args.scene or args.overrides:
                old = parse_scene(ckpt.scene_text, source=str(ckpt.path))
                if args.scene:
                    new_scene = load_scene(args.scene, overrides=args.overrides)
                else:
                    new_scene = parse_scene(ckpt.scene_text, source=str(ckpt.path),
                                            overrides=args.overrides)
                added = check_extension(old, new_scene, ckpt.state.step)
                notes.append("resume     protocol extended: " + ("; ".join(added) or
                                                                  "nothing changes"))
            for warning in check_scene(new_scene or parse_scene(ckpt.scene_text), args.threads):
                _err(f"warning: {warning}")
            sim, scene = resume(ckpt, args.backend, args.threads, scene=new_scene)
            damaged = Path(args.resume)
            if ckpt.path != damaged and not args.dry_run and damaged.exists():
                # fell back to the previous checkpoint: keep the damaged one aside, so that
                # the next save does not make it the previous one
                kept = damaged.with_name(f"{damaged.stem}.damaged{damaged.suffix}")
                os.replace(damaged, kept)
                notes.append(f"resume     the damaged checkpoint is kept as {kept}")
            out_path, ckpt_path, append, note = _resume_target(args, ckpt, scene)
            notes.append(f"resume     {note}")
        elif args.scene:
            scene = load_scene(args.scene, overrides=args.overrides)
            for warning in check_scene(scene, args.threads):
                _err(f"warning: {warning}")
            sim = simulation_from_scene(scene, args.backend, args.threads)
            out_path = Path(args.output or scene.output.file)
            ckpt_path = Path(scene.output.checkpoint_file)
            if args.output is not None:
                ckpt_path = out_path.with_suffix(".checkpoint.h5")
            append = False
        else:
            _err("give a scene (file or bundled name) or --resume CHECKPOINT; "
                 f"bundled scenes: {', '.join(bundled_scenes())}")
            return 2
    except (SceneError, RunFileError, LimitError, ValueError) as err:
        _err(str(err))
        return 2
    except StabilityError as err:
        _err(f"the initial state is unstable: {err}")
        return 3
    except OSError as err:
        _err(_io_message(err, "reading the input"))
        return 4

    print(_describe(sim, scene, out_path))
    for note in notes:
        print(note)
    problem = _output_problem(out_path, ckpt_path, args.overwrite, append)
    if args.dry_run:
        try:
            line, flag = _limits(sim)
            print(line)
            print(_estimate(sim))
        except StabilityError as err:
            _err(f"the initial state is unstable: {err}")
            return 3
        if problem is not None and problem.endswith(_NEEDS_OVERWRITE):
            # the scene is fine and only the flag is missing: the dry run succeeds
            print(f"note       {out_path} exists: the run would stop (exit 2) unless "
                  "--overwrite is given")
            problem = None
        elif out_path.exists() and not append and problem is None:
            print(f"note       {out_path} exists and would be replaced (--overwrite)")
        if problem is not None:
            _err(f"the run would stop here: {problem}")
            return 2
        if flag:
            print(flag, file=sys.stderr)
            return 3
        return 0
    if problem is not None:
        _err(problem)
        return 2

    o = scene.output
    try:
        output = attach_output(sim, out_path, scene.to_toml(), o.frame_every, o.log_every,
                               o.checkpoint_every, ckpt_path, append=append,
                               run_id=(ckpt.run_id or None) if append and ckpt else None,
                               frames=o)
    except RunFileError as err:
        _err(str(err))
        return 2
    except OSError as err:
        _err(_io_message(err, f"creating {out_path}"))
        return 4
    except StabilityError as err:
        _err(f"the initial state is unstable: {err}")
        return 3

    def warn(sim, message: str) -> None:
        print(f"\nsph-run: warning: {message}", file=sys.stderr)

    sim.on_warning.append(warn)
    if not args.quiet:
        sim.writers.append(Progress(sim, sim.total_steps, 1))
    sim.writers.append(stop)
    status, keep_end = 0, True
    try:
        if stop.signum is not None:  # arrived while the run was being set up
            raise Stopped(stop.signum)
        sim.run_protocol()
    except StabilityError as err:
        print(f"\nsph-run: stopped by the stability guard: {err}\n"
              f"sph-run: the last good state is frame {sim.state.step} of {out_path}"
              f" and checkpoint {ckpt_path}", file=sys.stderr)
        status = 3
    except Stopped as sig:
        status = 128 + sig.signum
        print(f"\nsph-run: stopped by {sig} at step {sim.state.step}; its frame, checkpoint "
              f"{ckpt_path} and the XDMF are written, resume with "
              f"sph-run --resume {ckpt_path}", file=sys.stderr)
    except KeyboardInterrupt:
        status, keep_end = 128 + (stop.signum or signal.SIGINT), False
        print(f"\nsph-run: interrupted in step {sim.state.step + 1}; {out_path} holds every "
              f"frame written, {ckpt_path} the last checkpoint", file=sys.stderr)
    except OSError as err:
        status, keep_end = 4, False
        print("\nsph-run: " + _io_message(err, f"writing {out_path}") + "; the frames and "
              "checkpoints written before are kept", file=sys.stderr)
    try:
        output.close(keep_end=keep_end)
    except OSError as err:
        if status != 4:
            _err(_io_message(err, f"closing {out_path}") + "; the frames written before "
                 "are kept")
        status = 4
        try:
            output.run.close()
        except OSError:
            pass
    if status == 0:
        obs = sim.observables()
        print(f"done       {sim.state.step} steps in {sim.wall_time:.2f} s; "
              f"mean T = {obs['mean_temperature']:.4f}, density {obs['min_density']:.4f}"
              f" - {obs['max_density']:.4f}; wrote {out_path}")
        if args.report:
            from vdwsph.report import write_report

            print(f"report     {write_report(out_path)}")
    return status


def main() -> None:
    """The ``sph-run`` command: :func:`run_main`, then exit with its status.

    After an I/O failure (status 4) the process ends without the interpreter's
    clean-up: HDF5 would try again to write to the file that failed, and may crash.
    """
    status = run_main()
    if status == 4:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":
    main()
