"""Run files: HDF5 in the spirit of H5MD, written so that a killed run leaves a readable file.

Layout of a run file (``N`` particles in ``d`` dimensions, scaled units)::

    /h5md                        attrs version = [1, 1]; groups author, creator (name, version)
    /particles/fluid/
        position/                step (F,) int64, time (F,) float64, value (F, N, d)
        velocity/                ... value (F, N, d)
        density/                 ... value (F, N)      short summation density
        internal_energy/         ... value (F, N)      specific internal energy u
        temperature/             ... value (F, N)
        mass                     (N,) fixed
        box/                     attrs dimension, boundary ("periodic" or "none" per axis)
            edges/               step, time, value (F, d): the box may change during a run
    /observables/<name>/         step (L,), time (L,), value (L,) or (L, d)
    /parameters/scene            the scene text (TOML) the run was started from
    /parameters/resumed/<k>      scene text of the k-th resumption, attrs step

Frame fields are float64 unless the writer was given ``dtypes`` (float32 per
field); with ``compression`` ("gzip" or "lzf", with the shuffle filter) their
``value`` datasets are chunked along particles (``chunk_particles`` per chunk).
A field may be written every k-th frame only (``intervals``; its group then
has ``interval = k`` and its own, shorter step/time); :meth:`RunFile.frame`
gives the fields a frame holds, always as float64.

Every ``value`` (and ``time``) dataset carries ``unit``, the unit string of the H5MD
units module for the scaled unit (``"2.81 nm"``, ``"ns"``, ``"562 kg m-3"``: a factor
times SI units; ``/h5md/modules/units`` declares the module, system "SI"),
``dimension`` (``"mass length^-3"``), ``si_unit`` and ``si_factor`` (multiply by it to
get SI) when the quantity is known; ``/units`` holds the four base units as
attributes.  H5MD's own string attributes (author and creator names, version, box
boundary, units system) are fixed-length ASCII; ``unit`` strings are ASCII stored
variable-length, which MDAnalysis needs.  The file attributes give
the vdwsph version and the creation date.

The writer uses HDF5's single-writer/multiple-reader (SWMR) mode: all groups
and datasets exist before the first frame and every frame is flushed, so
readers may follow a running simulation and a run that is killed leaves a file
holding every frame it wrote.  Log entries may be held in memory
(``log_buffer``, ``log_flush_seconds`` of :class:`RunWriter`) and written as one
block per dataset; the held entries are written and flushed before every frame,
on :meth:`RunWriter.flush` and on close, so the log on disk is complete up to
the last frame.  A killed run loses at most the log entries still held, that
is logged since the last frame or flush: fewer than ``log_buffer`` of them,
and with ``log_flush_seconds`` only entries logged less than that many seconds
before the latest :meth:`RunWriter.log` call (the age is checked when an entry
is logged; there is no timer).  The default ``log_buffer = 1`` writes and flushes
every entry.  Such a file can be opened for reading only in SWMR mode
(``RunFile`` does that); resuming it in append mode first copies it into a
clean file.
"""

from __future__ import annotations

import datetime as _dt
import errno
import functools
import os
import re
import time as _time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import h5py
import numpy as np
from numpy.typing import NDArray

from vdwsph import units
from vdwsph.io.safety import (
    RunFileError,
    RunLock,
    ensure_space,
    is_run_file,
    new_file_mode,
    truncation,
)
from vdwsph.state import State

__all__ = ["DEFAULT_FIELDS", "DEFAULT_OBSERVABLES", "RunWriter", "RunFile", "unit_attributes",
           "h5md_unit", "repair"]

DEFAULT_FIELDS: tuple[str, ...] = (
    "position", "velocity", "density", "internal_energy", "temperature",
)
"""Per-particle fields written in every frame unless the caller chooses others."""

DEFAULT_OBSERVABLES: tuple[str, ...] = (
    "mass", "momentum", "kinetic_energy", "thermal_energy", "cohesive_energy", "total_energy",
    "mean_temperature", "mean_pressure", "min_density", "max_density",
)
"""Observables logged unless the caller chooses others; ``momentum`` is a d-vector."""

# Fields taken from the State itself; the others come from the caller's dict.
_STATE_FIELDS = {"position": "x", "velocity": "v", "internal_energy": "u"}
_VECTORS = {"position", "velocity", "momentum"}

_QUANTITY = {
    "position": "length",
    "velocity": "velocity",
    "density": "density",
    "long_density": "density",
    "min_density": "density",
    "max_density": "density",
    "internal_energy": "specific_energy",
    "temperature": "temperature",
    "mean_temperature": "temperature",
    "pressure": "pressure",
    "mean_pressure": "pressure",
    "sound_speed": "velocity",
    "mass": "mass",
    "momentum": "momentum",
    "kinetic_energy": "energy",
    "thermal_energy": "energy",
    "cohesive_energy": "energy",
    "total_energy": "energy",
    "time": "time",
    "box": "length",
}
# Quantities per unit volume: in d dimensions their length exponent is raised by 3 - d.
_PER_VOLUME = {"density", "pressure"}
_BASE_NAMES = ("length", "mass", "time", "temperature")
_SI_NAMES = ("m", "kg", "s", "K")
_BASE_VALUES = (units.LENGTH, units.MASS, units.TIME, units.TEMPERATURE)

_STR = h5py.string_dtype()
_CREATOR = "vdwsph"
_LIBVER = ("v110", "v114")
"""HDF5 file format bounds: SWMR needs 1.10 objects; at most 1.14's keeps the files readable
by older HDF5 libraries (VTK and ParaView bundle one), whatever the h5py build."""
_CHECKSUM = {"fletcher32": True}
"""Filter options of every time series dataset: a Fletcher32 checksum per chunk."""


def _version() -> str:
    from vdwsph import __version__

    return __version__


def _exponents(quantity: str, dim: int) -> tuple[int, ...]:
    if quantity == "momentum":
        exps = [1, 1, -1, 0]
    else:
        exps = list(units.DIMENSIONS[quantity])
    if quantity in _PER_VOLUME:
        exps[0] += 3 - dim
    return tuple(exps)


def _unit_string(names: Sequence[str], exps: Sequence[int]) -> str:
    parts = [n if e == 1 else f"{n}^{e}" for n, e in zip(names, exps, strict=True) if e != 0]
    return " ".join(parts) if parts else "1"


def h5md_unit(exps: Sequence[int], factor: float) -> str:
    """The H5MD units-module string of a unit ``factor`` times SI with exponents ``exps``
    (length, mass, time, temperature): a numerical factor, then unit symbols with
    integer powers, e.g. ``"2.81 nm"``, ``"ns"``, ``"2.81 nm ns-1"``, ``"562 kg m-3"``.

    Lengths, times and their products use nm and ns (so the time unit is exactly
    ``"ns"``); everything else kg, m, s and K.
    """
    length, mass, time, temperature = exps
    if mass == 0 and temperature == 0 and (length or time):
        scale = factor / (1e-9**length * 1e-9**time)
        parts = [("nm", length), ("ns", time)]
    else:
        scale = factor
        parts = [("kg", mass), ("m", length), ("s", time), ("K", temperature)]
    symbols = " ".join(s if e == 1 else f"{s}{e}" for s, e in parts if e)
    number = f"{scale:.12g}"
    if number == "1":
        return symbols or "1"
    return f"{number} {symbols}".strip()


def unit_attributes(name: str, dim: int) -> dict[str, object]:
    """``unit``, ``dimension``, ``si_unit`` and ``si_factor`` attributes of a field or
    observable name.

    ``unit`` is the H5MD units-module string of the scaled unit (:func:`h5md_unit`;
    ASCII, stored as a variable-length string because MDAnalysis's H5MD reader
    compares it with Python strings), ``dimension`` the quantity in base dimensions
    (``"mass length^-3"``).  Empty for a name whose quantity is not known.
    ``si_factor`` converts a value in scaled units to SI (``value * si_factor``).
    """
    quantity = _QUANTITY.get(name)
    if quantity is None:
        return {}
    exps = _exponents(quantity, dim)
    factor = 1.0
    for base, e in zip(_BASE_VALUES, exps, strict=True):
        factor *= base**e
    # Mass before length reads more naturally: "mass length^-3", "kg m^-3".
    order = (1, 0, 2, 3)
    return {
        "unit": h5md_unit(exps, factor),
        "dimension": _unit_string([_BASE_NAMES[i] for i in order], [exps[i] for i in order]),
        "si_unit": _unit_string([_SI_NAMES[i] for i in order], [exps[i] for i in order]),
        "si_factor": factor,
    }


def _ascii(text: str) -> np.bytes_:
    """A fixed-length ASCII string attribute, as H5MD asks for its own attributes."""
    return np.bytes_(text.encode("ascii"))


def _shapes(
    spec: Sequence[str] | Mapping[str, tuple[int, ...]], dim: int
) -> dict[str, tuple[int, ...]]:
    """Trailing (per-entry) shape of each name: d for the known vectors, scalar otherwise."""
    if isinstance(spec, Mapping):
        return {str(k): tuple(int(s) for s in v) for k, v in spec.items()}
    if isinstance(spec, str):
        raise TypeError("give a sequence of names, not a single string")
    return {name: (dim,) if name in _VECTORS else () for name in spec}


def _time_series(
    group: h5py.Group, trailing: tuple[int, ...], chunk: int, attrs: Mapping[str, object],
    dtype: type | np.dtype = np.float64, layout: Mapping[str, object] | None = None,
) -> None:
    """The step / time / value triple of an H5MD time-dependent element, empty and extendable.

    ``layout`` (frame fields only): ``chunks`` of the value dataset and its
    ``compression`` / ``compression_opts`` / ``shuffle`` filters.  Every chunk carries
    HDF5's Fletcher32 checksum (:data:`_CHECKSUM`): a damaged chunk is refused on
    reading instead of giving other numbers.
    """
    group.create_dataset("step", shape=(0,), maxshape=(None,), chunks=(chunk,), dtype=np.int64,
                         **_CHECKSUM)
    group.create_dataset("time", shape=(0,), maxshape=(None,), chunks=(chunk,), dtype=np.float64,
                         **_CHECKSUM)
    options: dict[str, object] = {"chunks": (chunk, *trailing), **_CHECKSUM}
    options.update(layout or {})
    value = group.create_dataset(
        "value", shape=(0, *trailing), maxshape=(None, *trailing), dtype=dtype, **options,
    )
    value.attrs.update(attrs)
    group["time"].attrs.update(unit_attributes("time", 3))


Series = tuple[h5py.Dataset, h5py.Dataset, h5py.Dataset]
"""The value, step and time datasets of one time-dependent element, in writing order."""


def _series(group: h5py.Group) -> Series:
    # Opened once per writer: an h5py lookup by name costs as much as a write.
    return group["value"], group["step"], group["time"]


def _append(series: Series, step: int, time: float, value: NDArray[np.float64]) -> None:
    # value first, then step and time: a reader counts an entry as complete when all three
    # datasets reach it, so a frame cut short by a kill is not mistaken for a whole one.
    k = series[0].shape[0]
    for ds, data in zip(series, (value, step, time), strict=True):
        ds.resize(k + 1, axis=0)
        ds[k] = data


def _extend(
    series: Series, steps: NDArray[np.int64], times: NDArray[np.float64],
    values: NDArray[np.float64],
) -> None:
    """Append a block of entries: one resize and one slice write per dataset, as :func:`_append`."""
    k = series[0].shape[0]
    end = k + len(steps)
    for ds, data in zip(series, (values, steps, times), strict=True):
        ds.resize(end, axis=0)
        ds[k:end] = data


def _length(group: h5py.Group) -> int:
    return min(group[name].shape[0] for name in ("step", "time", "value"))


def _truncate(group: h5py.Group, keep_up_to_step: int) -> None:
    """Drop incomplete entries and every entry with a step later than ``keep_up_to_step``."""
    n = _length(group)
    later = np.flatnonzero(group["step"][:n] > keep_up_to_step)
    keep = int(later[0]) if later.size else n
    for name in ("step", "time", "value"):
        group[name].resize(keep, axis=0)


def _frame_layout(n: int, compression: str | None, level: int, chunk_particles: int
                  ) -> dict[str, object]:
    """Chunking and filters of the frame fields (the particle count of a chunk in ``chunks``)."""
    if compression not in (None, "gzip", "lzf"):
        raise ValueError(f"compression must be None, 'gzip' or 'lzf', got {compression!r}")
    if chunk_particles < 0:
        raise ValueError(f"chunk_particles must be >= 0, got {chunk_particles}")
    layout: dict[str, object] = {}
    if chunk_particles:
        layout["chunks"] = min(int(chunk_particles), max(n, 1))
    if compression is not None:
        layout["compression"] = compression
        layout["shuffle"] = True
        if compression == "gzip":
            if not 0 <= level <= 9:
                raise ValueError(f"gzip compression level must be 0-9, got {level}")
            layout["compression_opts"] = int(level)
    return layout


def _open_swmr_read(path: str | os.PathLike[str]) -> h5py.File:
    try:
        return h5py.File(path, "r", libver=_LIBVER, swmr=True)
    except OSError:
        return h5py.File(path, "r")


def _recover(path: Path) -> None:
    """Copy a file left open by a killed SWMR writer into a clean file at the same path."""
    with _open_swmr_read(path) as src:
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        try:
            os.chmod(tmp, new_file_mode(path))
            with h5py.File(tmp, "w", libver=_LIBVER) as dst:
                dst.attrs.update(src.attrs)
                for key in src:
                    src.copy(src[key], dst, name=key)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _as_os_error(method):
    """HDF5 reports a failed write (disk full, file too large) as RuntimeError; raise it as
    the OSError it is, with its errno, so callers can tell I/O failures from bugs."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except RuntimeError as err:
            text = str(err)
            if "write failed" not in text and "errno" not in text:
                raise
            found = re.search(r"errno = (\d+)", text)
            code = int(found.group(1)) if found else errno.EIO
            raise OSError(code, os.strerror(code), str(self.path)) from err

    return wrapper


def repair(path: str | os.PathLike[str]) -> bool:
    """Make the run file of a killed run readable by any HDF5 reader; True if it was needed.

    A run killed while writing leaves the file marked as open by a writer (the
    SWMR superblock flags), which only SWMR readers (:class:`RunFile`) accept.
    This copies it into a clean file at the same path (same permissions), under
    the run file's lock.  A file that plain ``h5py.File(path, "r")`` opens is left
    alone.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"{path}: no such run file")
    cut = truncation(path)
    if cut:
        raise RunFileError(f"{cut}; what is missing cannot be repaired")
    if not is_run_file(path):
        raise RunFileError(f"{path}: not a vdwsph run file")
    with RunLock(path):
        try:
            h5py.File(path, "r").close()
            return False
        except OSError:
            pass
        _recover(path)
    return True


class RunWriter:
    """Appends frames and observables to a run file (see the module docstring for the layout).

    Args:
        path: the HDF5 file.
        state: the state of the first frame to come; fixes N, the dimension and the masses.
        scene_text: the scene (TOML text) stored in ``/parameters/scene``.
        fields: per-particle fields of each frame; names, or a mapping name -> per-particle
            shape.  ``position``, ``velocity`` and ``internal_energy`` come from the state,
            every other field from the dict given to :meth:`frame`.
        observables: names logged by :meth:`log` (``momentum`` a d-vector, others scalars),
            or a mapping name -> shape.  HDF5's SWMR mode cannot create datasets later,
            so all are declared here.
        mode: ``"w"`` creates (or overwrites) the file; ``"a"`` continues an existing
            one for a resumed run: its fields, observables and particle count must match,
            and every entry later than ``state.step`` is dropped (that part of the run is
            about to be redone).  An existing file that is not a vdwsph run file is never
            overwritten (:class:`~vdwsph.io.safety.RunFileError`).
        run_id: with ``"w"``, the identity stored in the file's ``run_id`` attribute (a
            new random one if None); with ``"a"``, the identity the file must have
            (checked before anything is changed; None: not checked).  The writer's
            :attr:`run_id` is the file's.
        author: the H5MD author name.
        log_buffer: log entries held in memory before they are written as one block; 1
            writes and flushes every entry.  Held entries are also written before every
            frame, by :meth:`flush` and on :meth:`close`.
        log_flush_seconds: also write the held entries when the oldest is older than this
            many wall seconds (checked when an entry is logged); None: no time limit.
        dtypes: storage type per frame field (``"float32"`` or ``"float64"``, the default).
        intervals: per frame field, write it every that many frames only (default 1);
            :meth:`frame` then writes it when called with ``full`` or when the frame's
            number is a multiple (frames are numbered by the writer from step 0 on).
        compression: ``None``, ``"gzip"`` or ``"lzf"`` for the frame fields (shuffled).
        compression_level: the gzip level, 0-9.
        chunk_particles: particles per chunk of a frame field; 0 = the whole frame.

    The writer holds the run file's lock (:class:`~vdwsph.io.safety.RunLock`) from
    before it opens the file until :meth:`close`: a second writer of the same file
    gets :class:`~vdwsph.io.safety.LockedError` naming this process.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        state: State,
        scene_text: str,
        fields: Sequence[str] | Mapping[str, tuple[int, ...]] = DEFAULT_FIELDS,
        observables: Sequence[str] | Mapping[str, tuple[int, ...]] = DEFAULT_OBSERVABLES,
        mode: str = "w",
        author: str = "unknown",
        log_buffer: int = 1,
        log_flush_seconds: float | None = None,
        dtypes: Mapping[str, str] | None = None,
        intervals: Mapping[str, int] | None = None,
        compression: str | None = None,
        compression_level: int = 4,
        chunk_particles: int = 0,
        run_id: str | None = None,
    ) -> None:
        self.dtypes = {k: np.dtype(v) for k, v in (dtypes or {}).items()}
        self.intervals = {k: int(v) for k, v in (intervals or {}).items()}
        self._layout = _frame_layout(state.n, compression, compression_level, chunk_particles)
        if int(log_buffer) != log_buffer or log_buffer < 1:
            raise ValueError(f"log_buffer must be a positive integer, got {log_buffer!r}")
        if log_flush_seconds is not None and not log_flush_seconds >= 0:
            raise ValueError(
                f"log_flush_seconds must be >= 0 or None, got {log_flush_seconds!r}"
            )
        self.log_buffer = int(log_buffer)
        self.log_flush_seconds = None if log_flush_seconds is None else float(log_flush_seconds)
        self._held_steps: list[int] = []
        self._held_times: list[float] = []
        self._held_values: dict[str, list[NDArray[np.float64]]] = {}
        self._held_since = 0.0
        self.path = Path(path)
        self.n = state.n
        self.dim = state.dim
        self.fields = _shapes(fields, self.dim)
        self.observables = _shapes(observables, self.dim)
        if mode not in ("w", "a"):
            raise ValueError(f"mode must be 'w' or 'a', got {mode!r}")
        if self.path.is_dir():
            raise RunFileError(f"{self.path}: is a directory; give a file name for the run file")
        self._lock = RunLock(self.path).acquire()
        try:
            if mode == "w":
                if self.path.exists() and not is_run_file(self.path):
                    raise RunFileError(
                        f"{self.path}: exists and is not a vdwsph run file; it is never replaced"
                    )
                self.run_id = run_id or uuid.uuid4().hex
                self._file = self._create(state, scene_text, author)
            else:
                self._file = self._reopen(state, scene_text, run_id)
            self._file.swmr_mode = True
        except BaseException:
            if getattr(self, "_file", None) is not None and self._file.id.valid:
                self._file.close()
            self._lock.release()
            raise
        particles, obs = self._file["particles/fluid"], self._file["observables"]
        self._frame_series = {name: _series(particles[name]) for name in self.fields}
        self._frame_series["box/edges"] = _series(particles["box/edges"])
        self._log_series = {name: _series(obs[name]) for name in self.observables}
        self._held_values = {name: [] for name in self.observables}

    def _create(self, state: State, scene_text: str, author: str) -> h5py.File:
        f = h5py.File(self.path, "w", libver=_LIBVER)
        try:
            f.attrs["creator"] = _CREATOR
            f.attrs["run_id"] = self.run_id
            f.attrs["vdwsph_version"] = _version()
            f.attrs["created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            h5md = f.create_group("h5md")
            h5md.attrs["version"] = np.array([1, 1], dtype=np.int32)
            h5md.create_group("author").attrs["name"] = _ascii(author)
            creator = h5md.create_group("creator")
            creator.attrs["name"] = _ascii(_CREATOR)
            creator.attrs["version"] = _ascii(_version())
            # H5MD units module: every "unit" attribute is a unit string of the SI system.
            module = h5md.create_group("modules/units")
            module.attrs["version"] = np.array([1, 0], dtype=np.int32)
            module.attrs["system"] = _ascii("SI")
            base = f.create_group("units")
            for name, si, value in zip(_BASE_NAMES, _SI_NAMES, _BASE_VALUES, strict=True):
                base.attrs[name] = f"{value!r} {si}"
            fluid = f.create_group("particles/fluid")
            for name, trailing in self.fields.items():
                shape = (self.n, *trailing)
                layout = dict(self._layout)
                if "chunks" in layout:
                    layout["chunks"] = (1, layout["chunks"], *trailing)
                group = fluid.create_group(name)
                _time_series(group, shape, 1, unit_attributes(name, self.dim),
                             self.dtypes.get(name, np.float64), layout)
                if self.intervals.get(name, 1) != 1:
                    group.attrs["interval"] = self.intervals[name]
            mass = fluid.create_dataset("mass", data=state.m)
            mass.attrs.update(unit_attributes("mass", self.dim))
            box = fluid.create_group("box")
            box.attrs["dimension"] = self.dim
            box.attrs["boundary"] = np.array(
                [b"periodic" if p else b"none" for p in state.periodic], dtype="S8"
            )
            _time_series(box.create_group("edges"), (self.dim,), 64,
                         unit_attributes("box", self.dim))
            obs = f.create_group("observables")
            for name, trailing in self.observables.items():
                _time_series(obs.create_group(name), trailing, 256,
                             unit_attributes(name, self.dim))
            params = f.create_group("parameters")
            params.create_dataset("scene", data=scene_text, dtype=_STR)
            params.create_group("resumed")
        except BaseException:
            f.close()
            raise
        return f

    def _reopen(self, state: State, scene_text: str, run_id: str | None) -> h5py.File:
        if not self.path.is_file():
            raise RunFileError(f"{self.path}: run file not found, nothing to continue")
        cut = truncation(self.path)
        if cut:
            raise RunFileError(f"{cut}; it cannot be continued (give -o NEW.h5 to continue "
                               "the run in a new file)")
        if not is_run_file(self.path):
            raise RunFileError(f"{self.path}: is not a vdwsph run file; it is not continued")
        try:
            f = h5py.File(self.path, "r+", libver=_LIBVER)
        except OSError:
            _recover(self.path)
            f = h5py.File(self.path, "r+", libver=_LIBVER)
        try:
            have = str(f.attrs.get("run_id", ""))
            if run_id is not None and have != run_id:
                raise RunFileError(
                    f"{self.path}: belongs to another run (run id {have or 'none'}, the "
                    f"checkpoint's is {run_id}); it is left as it is"
                )
            self.run_id = have or uuid.uuid4().hex
            if not have:
                f.attrs["run_id"] = self.run_id
            fluid = f["particles/fluid"]
            for name, trailing in self.fields.items():
                if name not in fluid:
                    raise ValueError(f"{self.path}: no field {name!r} to append to")
                have = fluid[name]["value"].shape[1:]
                if have != (self.n, *trailing):
                    raise ValueError(
                        f"{self.path}: field {name!r} holds {have} per frame, "
                        f"the state gives {(self.n, *trailing)}"
                    )
            for name, trailing in self.observables.items():
                if f"observables/{name}" not in f:
                    raise ValueError(f"{self.path}: no observable {name!r} to append to")
                if f[f"observables/{name}/value"].shape[1:] != trailing:
                    raise ValueError(f"{self.path}: observable {name!r} has another shape")
            groups = [fluid[name] for name in self.fields] + [fluid["box/edges"]]
            groups += [f[f"observables/{name}"] for name in self.observables]
            for group in groups:
                _truncate(group, state.step)
            if f["parameters/scene"].asstr()[()] != scene_text:
                resumed = f["parameters/resumed"]
                entry = resumed.create_dataset(str(len(resumed)), data=scene_text, dtype=_STR)
                entry.attrs["step"] = state.step
        except BaseException:
            f.close()
            raise
        return f

    @_as_os_error
    def frame(self, state: State, fields: Mapping[str, NDArray[np.float64]] | None = None,
              number: int = 0, full: bool = False) -> None:
        """Append one frame: the state's own fields, the others from ``fields``; flush.

        A field with an interval k (see ``intervals``) is written only when
        ``number`` (the frame's number, counted from step 0) is a multiple of k,
        or with ``full``.  Held log entries are written (and flushed) first, so
        the log on disk is complete up to every frame on disk.
        """
        given = dict(fields or {})
        extra = sorted(set(given) - set(self.fields))
        if extra:
            raise ValueError(f"fields {extra} were not declared when the writer was created")
        if state.n != self.n:
            raise ValueError(f"state has {state.n} particles, the file holds {self.n}")
        values = {}
        for name, trailing in self.fields.items():
            if not full and number % self.intervals.get(name, 1):
                continue
            if name in _STATE_FIELDS:
                value = getattr(state, _STATE_FIELDS[name])
            elif name in given:
                value = np.asarray(given[name], dtype=np.float64)
            else:
                raise ValueError(f"frame is missing the field {name!r}")
            if value.shape != (self.n, *trailing):
                raise ValueError(
                    f"field {name!r} has shape {value.shape}, expected {(self.n, *trailing)}"
                )
            values[name] = value
        ensure_space(self.path, 2 * sum(v.nbytes for v in values.values()) + 64 * 1024)
        self._write_log()
        for name, value in values.items():
            _append(self._frame_series[name], state.step, state.time, value)
        _append(self._frame_series["box/edges"], state.step, state.time, state.box)
        self._file.flush()

    def log(self, step: int, time: float, values: Mapping[str, object]) -> None:
        """Append one entry of every declared observable.

        The entry is checked at once; it is held in memory and written (then
        flushed) when ``log_buffer`` entries are held or the oldest is older
        than ``log_flush_seconds``, before the next frame, on :meth:`flush` or
        on :meth:`close`.  With ``log_buffer = 1`` it is written and flushed now.
        """
        missing = sorted(set(self.observables) - set(values))
        extra = sorted(set(values) - set(self.observables))
        if missing or extra:
            raise ValueError(
                f"log needs exactly the declared observables; missing {missing}, "
                f"undeclared {extra}"
            )
        entry = {}
        for name, trailing in self.observables.items():
            # a copy: the caller may change its arrays while the entry is held
            value = np.array(values[name], dtype=np.float64)
            if value.shape != trailing:
                raise ValueError(
                    f"observable {name!r} has shape {value.shape}, expected {trailing}"
                )
            entry[name] = value
        step, time = int(step), float(time)
        now = _time.monotonic()
        if not self._held_steps:
            self._held_since = now
        self._held_steps.append(step)
        self._held_times.append(time)
        for name, value in entry.items():
            self._held_values[name].append(value)
        if len(self._held_steps) >= self.log_buffer or (
            self.log_flush_seconds is not None
            and now - self._held_since >= self.log_flush_seconds
        ):
            self._write_log()

    @_as_os_error
    def _write_log(self) -> None:
        """Write the held log entries, one block per dataset, and flush; nothing if none."""
        if not self._held_steps:
            return
        steps = np.array(self._held_steps, dtype=np.int64)
        times = np.array(self._held_times, dtype=np.float64)
        held = self._held_values
        self._held_steps, self._held_times = [], []
        self._held_values = {name: [] for name in self.observables}
        for name, trailing in self.observables.items():
            values = np.stack(held[name]).reshape(len(steps), *trailing)
            _extend(self._log_series[name], steps, times, values)
        self._file.flush()

    @_as_os_error
    def flush(self) -> None:
        """Write the held log entries and flush the file."""
        if self._held_steps:
            self._write_log()
        else:
            self._file.flush()

    @_as_os_error
    def close(self) -> None:
        """Write the held log entries, close the file and release its lock."""
        try:
            if self._file.id.valid:
                try:
                    self._write_log()
                finally:
                    self._file.close()
        finally:
            self._lock.release()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class RunFile:
    """Read a run file, also while it is being written or after its writer was killed.

    ``n_frames`` counts complete frames only (each field, box, step and time present).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        cut = truncation(self.path)
        if cut:
            raise OSError(f"{cut}; HDF5 cannot read it safely")
        self._file = _open_swmr_read(self.path)
        fluid = self._file["particles/fluid"]
        self._fluid = fluid
        self.fields: tuple[str, ...] = tuple(
            k for k in fluid if isinstance(fluid[k], h5py.Group) and k != "box"
        )
        self.observables: tuple[str, ...] = tuple(self._file["observables"])
        boundary = fluid["box"].attrs["boundary"]
        self.periodic = np.array(
            [(b.decode() if isinstance(b, bytes) else str(b)) == "periodic" for b in boundary]
        )

    def refresh(self) -> None:
        """See frames a running writer appended since the file was opened."""
        for ds in self._datasets():
            ds.refresh()

    def _datasets(self) -> list[h5py.Dataset]:
        groups = [self._fluid[k] for k in self.fields] + [self._fluid["box/edges"]]
        groups += [self._file[f"observables/{k}"] for k in self.observables]
        return [g[name] for g in groups for name in ("step", "time", "value")]

    def _every_frame(self) -> list[str]:
        return [k for k in self.fields if int(self._fluid[k].attrs.get("interval", 1)) == 1]

    @property
    def n_frames(self) -> int:
        """Number of complete frames (the box, written last, and every field of every frame)."""
        groups = [self._fluid[k] for k in self._every_frame()] + [self._fluid["box/edges"]]
        return min(_length(g) for g in groups)

    def frames_with(self, *names: str) -> NDArray[np.int64]:
        """Indices of the frames that hold every field in ``names``."""
        have = np.ones(self.n_frames, dtype=bool)
        steps = self.steps
        for name in names:
            if name not in self.fields:
                return np.zeros(0, np.int64)
            own = self._fluid[name]["step"][: _length(self._fluid[name])]
            have &= np.isin(steps, own)
        return np.flatnonzero(have)

    @property
    def steps(self) -> NDArray[np.int64]:
        """Step of each frame."""
        return self._fluid["box/edges/step"][: self.n_frames]

    @property
    def times(self) -> NDArray[np.float64]:
        """Time of each frame."""
        return self._fluid["box/edges/time"][: self.n_frames]

    @property
    def mass(self) -> NDArray[np.float64]:
        """Particle masses, shape (N,)."""
        return self._fluid["mass"][()]

    @property
    def scene_text(self) -> str:
        """The scene text the run was started from."""
        return self._file["parameters/scene"].asstr()[()]

    @property
    def h5(self) -> h5py.File:
        """The open ``h5py.File`` (read-only), for direct access to the layout above."""
        return self._file

    @property
    def attrs(self) -> dict[str, object]:
        """File attributes (creator, vdwsph_version, created)."""
        return dict(self._file.attrs)

    def _index(self, k: int) -> int:
        n = self.n_frames
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range for a file with {n} frames")
        return k % n

    def frame(self, k: int) -> dict[str, object]:
        """Frame ``k`` (negative from the end): ``step``, ``time``, ``box`` and each field."""
        k = self._index(k)
        step = int(self._fluid["box/edges/step"][k])
        out: dict[str, object] = {
            "step": step,
            "time": float(self._fluid["box/edges/time"][k]),
            "box": self._fluid["box/edges/value"][k],
        }
        for name in self.fields:
            group = self._fluid[name]
            j = k
            if int(group.attrs.get("interval", 1)) != 1:  # written in some frames only
                own = group["step"][: _length(group)]
                j = int(np.searchsorted(own, step))
                if j >= len(own) or own[j] != step:
                    continue
            out[name] = np.asarray(group["value"][j], dtype=np.float64)
        return out

    def state(self, k: int) -> State:
        """The :class:`State` of frame ``k``; needs position, velocity and internal_energy."""
        missing = [f for f in _STATE_FIELDS if f not in self.fields]
        if missing:
            raise ValueError(f"{self.path}: frames lack {missing}, so they hold no full state")
        fr = self.frame(k)
        missing = [f for f in _STATE_FIELDS if f not in fr]
        if missing:
            full = self.frames_with(*_STATE_FIELDS)
            raise ValueError(
                f"{self.path}: frame {k} lacks {missing} (written every few frames only), so "
                f"it holds no full state; frames that do: {full.tolist()[-5:]} (last ones)")
        return State(
            x=fr["position"], v=fr["velocity"], u=fr["internal_energy"], m=self.mass,
            box=fr["box"], periodic=self.periodic, step=fr["step"], time=fr["time"],
        )

    def log(self) -> dict[str, NDArray]:
        """Observables as arrays, with ``step`` and ``time``, cut to the complete entries."""
        if not self.observables:
            return {"step": np.zeros(0, np.int64), "time": np.zeros(0)}
        groups = {k: self._file[f"observables/{k}"] for k in self.observables}
        n = min(_length(g) for g in groups.values())
        first = next(iter(groups.values()))
        out: dict[str, NDArray] = {"step": first["step"][:n], "time": first["time"][:n]}
        for name, g in groups.items():
            out[name] = g["value"][:n]
        return out

    def close(self) -> None:
        """Close the file."""
        if self._file.id.valid:
            self._file.close()

    def __enter__(self) -> RunFile:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
