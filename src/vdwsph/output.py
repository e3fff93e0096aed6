"""Writers that a run fires on triggers: HDF5 frames, the observables log, checkpoints.

:func:`attach_output` connects a :class:`~vdwsph.simulation.Simulation` to a
run file: frames every ``frame_every`` steps, the log of conserved and mean
quantities every ``log_every`` steps, checkpoints every ``checkpoint_every``
steps, and on a stability failure a last frame, log entry and checkpoint of
the last good state, so that nothing written is lost.  The last step of every
stage is logged and written as a frame whatever the intervals are, and
:meth:`RunOutput.close` keeps the state the run ended at (interrupted or not)
as a frame and a checkpoint.

The log is buffered (:data:`LOG_BUFFER` entries or :data:`LOG_FLUSH_SECONDS`
wall seconds, see :class:`~vdwsph.io.RunWriter`): the held entries are written
before every frame and every checkpoint, on a stability failure and on close,
so a run file holds the log up to its last frame and a resumed run continues
the log of its checkpoint without a gap or a repeated entry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vdwsph.io import RunWriter, save_checkpoint, write_xdmf
from vdwsph.io.safety import remove_leftovers
from vdwsph.model import StabilityError
from vdwsph.simulation import OBSERVABLE_NAMES, Simulation, Trigger, every_trigger

if TYPE_CHECKING:
    from vdwsph.scene import Output

__all__ = ["FrameWriter", "LogWriter", "CheckpointWriter", "RunOutput", "attach_output",
           "checkpoint_extra"]

FRAME_FIELDS = ("position", "velocity", "density", "internal_energy", "temperature")
LOG_BUFFER = 64
"""Log entries the run file holds in memory before writing them as one block."""
LOG_FLUSH_SECONDS = 5.0
"""Held log entries are also written once the oldest is this many wall seconds old."""


def frame_options(spec: Output | None, frame_every: int) -> dict[str, Any]:
    """:class:`~vdwsph.io.RunWriter` arguments for a scene's [output] frame keys."""
    if spec is None:
        return {"fields": FRAME_FIELDS}
    return {
        "fields": tuple(spec.fields),
        "dtypes": {name: "float32" for name in spec.float32},
        "intervals": {name: every // frame_every for name, every in spec.field_every.items()
                      if frame_every > 0},
        "compression": None if spec.compression == "none" else spec.compression,
        "compression_level": spec.compression_level,
        "chunk_particles": spec.chunk_particles,
    }


def checkpoint_extra(sim: Simulation) -> dict[str, Any]:
    """Controller values a resumed run needs to continue with the same numbers:
    :meth:`Simulation.state_dict <vdwsph.simulation.Simulation.state_dict>`."""
    return sim.state_dict()


@dataclass
class FrameWriter:
    """Appends a frame (positions, velocities, densities, energies, temperatures).

    The frame's number is the protocol position over ``every`` (so a resumed
    run numbers its frames as the uninterrupted one); fields written every few
    frames only (the run file's ``intervals``) are written when it is a multiple.
    ``full`` frames (the last good state of a failed run) hold every field.
    """

    run: RunWriter
    every: int
    last_step: int = -1
    at_stage_ends: bool = True

    @property
    def trigger(self) -> Trigger:
        """Every ``every`` steps, and at stage ends with ``at_stage_ends``."""
        return every_trigger(self.every, bool(self.at_stage_ends))

    def __call__(self, sim: Simulation, full: bool = False) -> None:
        f = sim.fields()
        number = math.floor(sim.position / self.every + 1e-9) if self.every > 0 else 0
        given = {"density": f.rho, "temperature": f.temperature}
        self.run.frame(sim.state, {k: v for k, v in given.items() if k in self.run.fields},
                       number=number, full=full)
        self.last_step = sim.state.step


@dataclass
class LogWriter:
    """Appends the observables of :func:`vdwsph.simulation.observables`."""

    run: RunWriter
    every: int
    last_step: int = -1
    at_stage_ends: bool = True

    @property
    def trigger(self) -> Trigger:
        """Every ``every`` steps, and at stage ends with ``at_stage_ends``."""
        return every_trigger(self.every, bool(self.at_stage_ends))

    def __call__(self, sim: Simulation) -> None:
        self.run.log(sim.state.step, sim.state.time, sim.observables())
        self.last_step = sim.state.step


@dataclass
class CheckpointWriter:
    """Writes a checkpoint (atomically replacing the previous one).

    With ``run``, its held log entries are written first, so the run file
    holds the log up to the checkpoint a resumed run starts from, and the
    checkpoint records that run file's path and run id.
    """

    path: Path
    scene_text: str
    every: int
    run: RunWriter | None = None
    last_step: int = -1

    @property
    def trigger(self) -> Trigger:
        """Every ``every`` steps."""
        return every_trigger(self.every)

    def __call__(self, sim: Simulation) -> None:
        run_id, run_file = "", None
        if self.run is not None:
            self.run.flush()
            run_id, run_file = self.run.run_id, self.run.path
        save_checkpoint(self.path, sim.state, sim.state_dict(), self.scene_text,
                        run_id=run_id, run_file=run_file)
        self.last_step = sim.state.step


@dataclass
class RunOutput:
    """The writers of one run file; :meth:`close` also writes the XDMF sidecar."""

    run: RunWriter
    path: Path
    writers: list[Any] = field(default_factory=list)
    sim: Simulation | None = None
    frames: FrameWriter | None = None
    log: LogWriter | None = None
    checkpoint: CheckpointWriter | None = None

    @property
    def run_id(self) -> str:
        """The run file's identity, also recorded in its checkpoints."""
        return self.run.run_id

    def keep_end(self) -> None:
        """Write the current state as a log entry, a frame and a checkpoint, each unless
        already written at this step (a state that cannot be evaluated is skipped)."""
        sim = self.sim
        if sim is None:
            return
        step = sim.state.step
        try:
            if self.frames is not None and self.frames.last_step != step:
                if self.log is not None and self.log.last_step != step:
                    self.log(sim)
                self.frames(sim)
        except StabilityError:
            pass  # the state itself cannot be evaluated; the checkpoint below holds it
        if self.checkpoint is not None and self.checkpoint.last_step != step:
            self.checkpoint(sim)

    def close(self, keep_end: bool = True) -> None:
        """Keep the end state (see :meth:`keep_end`), write the held log entries, close
        the run file and write its XDMF sidecar.

        ``keep_end=False`` skips the end state: after an interruption in the middle
        of a step the state is not one of the run's.
        """
        try:
            if keep_end:
                self.keep_end()
        finally:
            self.run.close()  # flushes the log buffer first
        write_xdmf(self.path)


def attach_output(
    sim: Simulation,
    path: str | Path,
    scene_text: str,
    frame_every: int,
    log_every: int,
    checkpoint_every: int = 0,
    checkpoint_path: str | Path | None = None,
    append: bool = False,
    frames: Output | None = None,
    run_id: str | None = None,
) -> RunOutput:
    """Open the run file and register frame, log and checkpoint writers on ``sim``.

    With ``append`` the file of an interrupted run is continued from the
    current step (later entries are dropped, as they are about to be redone);
    ``run_id`` is then the identity the file must have (the checkpoint's).
    Otherwise it is created and the current state is written as its first frame.
    ``frames``: a scene's [output] for what a frame holds (fields, float32,
    field_every, compression, chunk_particles); default all fields in float64.
    An empty ``scene_text`` (a run scripted with the Python API) is replaced
    by :func:`vdwsph.describe.model_scene` of the simulation, so the file still
    says which fluid, model and box it holds.
    """
    path = Path(path)
    if not scene_text.strip():
        from vdwsph.describe import model_scene

        scene_text = model_scene(sim, path)
    run = RunWriter(path, sim.state, scene_text, observables=OBSERVABLE_NAMES,
                    mode="a" if append else "w", author="vdwsph", log_buffer=LOG_BUFFER,
                    log_flush_seconds=LOG_FLUSH_SECONDS, run_id=run_id,
                    **frame_options(frames, frame_every))
    out = RunOutput(run, path, sim=sim)
    # The log before the frames: a frame writes the held log entries, its own step's included.
    frame, log = FrameWriter(run, frame_every), LogWriter(run, log_every)
    out.writers += [log, frame]
    ckpt: CheckpointWriter | None = None
    if checkpoint_every > 0 or checkpoint_path is not None:
        ckpt_path = Path(checkpoint_path) if checkpoint_path else path.with_suffix(".checkpoint.h5")
        ckpt = CheckpointWriter(ckpt_path, scene_text, checkpoint_every, run)
        out.writers.append(ckpt)
        remove_leftovers(path, ckpt_path)  # the lock is ours: these are a killed run's
    else:
        remove_leftovers(path)
    out.frames, out.log, out.checkpoint = frame, log, ckpt
    if not append:
        try:
            log(sim)
            frame(sim)
        except BaseException:
            run.close()
            raise
    for writer in out.writers:
        sim.operations.add(writer)

    def save_last_good(sim: Simulation, err: StabilityError) -> None:
        # The state is the last good one: keep it as a frame and a checkpoint, and
        # leave every logged entry on disk.
        try:
            if ckpt is not None:
                ckpt(sim)
            if frame.last_step != sim.state.step:
                try:
                    if log.last_step != sim.state.step:  # not twice at one step
                        log(sim)
                    frame(sim, full=True)
                except StabilityError:
                    pass  # the state itself cannot be evaluated; the checkpoint holds it
        finally:
            run.flush()

    sim.on_failure.append(save_last_good)
    return out
