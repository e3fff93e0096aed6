"""Checkpoints: a state and the controllers' values, stored bit for bit, written atomically.

A checkpoint is a small HDF5 file::

    /state/x, v, u, m, box, periodic     the State arrays, exact float64 (periodic bool)
    /state attrs step, time
    /state/extra/<name>                  State.extra arrays
    /extra/...                           the caller's dict (controller values), see below:
                                         a run's is Simulation.state_dict() (dt, the
                                         integrator's own state under /extra/integrator,
                                         the named operations' under /extra/operations)
    /scene                               the scene text
    attrs format, vdwsph_version, run_id, run_file

Every dataset carries a ``sha256`` attribute, the SHA-256 of its bytes;
:func:`load_checkpoint` verifies each and raises :class:`CheckpointError`
naming the damaged dataset.  ``run_id`` and ``run_file`` (absolute path) name
the run file the checkpoint belongs to (empty when written without one).
Saving keeps the checkpoint it replaces as ``<name>.prev.h5``
(:func:`previous_path`), so one damaged checkpoint never loses the run.

``extra`` may hold ints, floats, bools, strings, NumPy arrays, lists or tuples
of numbers or of strings, and nested dicts of those; each comes back with its
type (a tuple comes back as a list).  The file is first written under a
temporary name in the same directory (with the permissions the replaced
file had), synced, then moved over ``path`` with ``os.replace``, so a crash
while saving never leaves a half-written checkpoint in its place.
"""

from __future__ import annotations

import hashlib
import os
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vdwsph.io.safety import CheckpointError, ensure_space, new_file_mode
from vdwsph.state import State

__all__ = ["save_checkpoint", "load_checkpoint", "read_checkpoint", "previous_path",
           "Checkpoint", "FORMAT"]

FORMAT = "vdwsph-checkpoint-2"
"""Format tag stored in every checkpoint; :func:`load_checkpoint` refuses others."""
_OLD_FORMATS = ("vdwsph-checkpoint-1",)
"""Earlier formats still read (without checksums or run identity)."""

_STR = h5py.string_dtype()
_ARRAYS = ("x", "v", "u", "m", "box", "periodic")


def _write_value(group: h5py.Group, key: str, value: Any, where: str) -> None:
    if isinstance(value, Mapping):
        sub = group.create_group(key, track_order=True)
        sub.attrs["kind"] = "dict"
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"checkpoint extra {where}: keys must be strings, got {k!r}")
            _write_value(sub, k, v, f"{where}.{k}")
        return
    if isinstance(value, str):
        ds, kind = group.create_dataset(key, data=value, dtype=_STR), "str"
    elif isinstance(value, bool | np.bool_):
        ds, kind = group.create_dataset(key, data=np.bool_(value)), "bool"
    elif isinstance(value, int | np.integer):
        ds, kind = group.create_dataset(key, data=np.int64(value)), "int"
    elif isinstance(value, float | np.floating):
        ds, kind = group.create_dataset(key, data=np.float64(value)), "float"
    elif isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"checkpoint extra {where}: arrays must be numeric or bool")
        ds, kind = group.create_dataset(key, data=value), "array"
    elif isinstance(value, list | tuple):
        if all(isinstance(v, str) for v in value) and value:
            ds = group.create_dataset(key, data=np.array(value, dtype=object), dtype=_STR)
        else:
            arr = np.asarray(value)
            if arr.dtype.kind not in "biuf":
                raise TypeError(
                    f"checkpoint extra {where}: lists must hold numbers or strings only"
                )
            ds = group.create_dataset(key, data=arr)
        kind = "list"
    else:
        raise TypeError(
            f"checkpoint extra {where}: cannot store {type(value).__name__}; use numbers, "
            "strings, arrays, lists or dicts"
        )
    ds.attrs["kind"] = kind


def _read_value(obj: h5py.Group | h5py.Dataset) -> Any:
    kind = obj.attrs["kind"]
    if kind == "dict":
        return {k: _read_value(obj[k]) for k in obj}
    if kind == "str":
        return obj.asstr()[()]
    if kind == "bool":
        return bool(obj[()])
    if kind == "int":
        return int(obj[()])
    if kind == "float":
        return float(obj[()])
    if kind == "array":
        return obj[()]
    if obj.dtype.kind == "O" or h5py.check_string_dtype(obj.dtype):
        return list(obj.asstr()[()])
    return obj[()].tolist()


def _digest(ds: h5py.Dataset) -> str:
    data = ds[()]
    if isinstance(data, bytes):
        raw = data
    elif isinstance(data, str):
        raw = data.encode()
    elif isinstance(data, np.ndarray) and data.dtype.kind == "O":
        raw = b"\0".join(v if isinstance(v, bytes) else str(v).encode() for v in data.ravel())
    else:
        raw = np.ascontiguousarray(data).tobytes()
    return hashlib.sha256(raw).hexdigest()


def _datasets(f: h5py.File) -> list[tuple[str, h5py.Dataset]]:
    out: list[tuple[str, h5py.Dataset]] = []
    f.visititems(lambda name, obj: out.append((name, obj)) if isinstance(obj, h5py.Dataset)
                 else None)
    return out


def previous_path(path: str | os.PathLike[str]) -> Path:
    """Where :func:`save_checkpoint` keeps the checkpoint it replaced: ``<stem>.prev.h5``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.prev{p.suffix}")


def save_checkpoint(
    path: str | os.PathLike[str], state: State, extra: Mapping[str, Any], scene_text: str,
    run_id: str = "", run_file: str | os.PathLike[str] | None = None, keep_previous: bool = True,
) -> None:
    """Write ``state``, ``extra`` and ``scene_text`` to ``path`` atomically.

    ``run_id`` and ``run_file`` record the run file the checkpoint belongs to.
    With ``keep_previous`` the checkpoint replaced is kept as
    :func:`previous_path`.  Raises ``TypeError`` naming the entry of ``extra``
    that cannot be stored.
    """
    path = Path(path)
    size = sum(np.asarray(getattr(state, n)).nbytes for n in _ARRAYS) + len(scene_text)
    size += sum(np.asarray(a).nbytes for a in state.extra.values())
    ensure_space(path, 3 * size + 64 * 1024, current=0)  # the extras are about as big again
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    try:
        os.chmod(tmp, new_file_mode(path))
        with h5py.File(tmp, "w") as f:
            from vdwsph import __version__

            f.attrs["format"] = FORMAT
            f.attrs["vdwsph_version"] = __version__
            f.attrs["run_id"] = str(run_id)
            f.attrs["run_file"] = "" if run_file is None else str(Path(run_file).resolve())
            g = f.create_group("state")
            for name in _ARRAYS:
                g.create_dataset(name, data=getattr(state, name))
            g.attrs["step"] = np.int64(state.step)
            g.attrs["time"] = np.float64(state.time)
            se = g.create_group("extra", track_order=True)
            for name, arr in state.extra.items():
                se.create_dataset(name, data=np.asarray(arr))
            e = f.create_group("extra", track_order=True)
            for key, value in extra.items():
                if not isinstance(key, str):
                    raise TypeError(f"checkpoint extra: keys must be strings, got {key!r}")
                _write_value(e, key, value, key)
            f.create_dataset("scene", data=scene_text, dtype=_STR)
            for _, ds in _datasets(f):
                ds.attrs["sha256"] = _digest(ds)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        if keep_previous and path.is_file():
            os.replace(path, previous_path(path))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint as read back: the state, the controllers' values, the scene, the run."""

    path: Path
    state: State
    extra: dict[str, Any]
    scene_text: str
    run_id: str
    run_file: str


def read_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Read and verify a checkpoint; :class:`CheckpointError` names what is wrong.

    Every dataset's SHA-256 is checked against the one stored when it was written.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path}: is a directory, not a checkpoint")
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        with h5py.File(path, "r") as f:
            return _read(f, path)
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as err:
        raise CheckpointError(
            f"{path}: the checkpoint cannot be read (truncated or damaged?): {err}"
        ) from None


def _read(f: h5py.File, path: Path) -> Checkpoint:
    fmt = f.attrs.get("format")
    if fmt != FORMAT and fmt not in _OLD_FORMATS:
        raise CheckpointError(f"{path}: not a vdwsph checkpoint (format {fmt!r})")
    if fmt == FORMAT:
        for name, ds in _datasets(f):
            stored = ds.attrs.get("sha256")
            if stored is None:
                raise CheckpointError(f"{path}: dataset {name!r} has no checksum")
            if _digest(ds) != stored:
                raise CheckpointError(
                    f"{path}: dataset {name!r} is damaged (its SHA-256 checksum does not match)"
                )
    state, extra, scene_text = _contents(f)
    return Checkpoint(path, state, extra, scene_text, str(f.attrs.get("run_id", "")),
                      str(f.attrs.get("run_file", "")))


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[State, dict[str, Any], str]:
    """Read a checkpoint written by :func:`save_checkpoint`: ``(state, extra, scene_text)``.

    Raises :class:`CheckpointError` (a ``ValueError``) if it is damaged.
    """
    c = read_checkpoint(path)
    return c.state, c.extra, c.scene_text


def _contents(f: h5py.File) -> tuple[State, dict[str, Any], str]:
    g = f["state"]
    arrays = {name: g[name][()] for name in _ARRAYS}
    state = State(
        **arrays,
        step=int(g.attrs["step"]),
        time=float(g.attrs["time"]),
        extra={k: g["extra"][k][()] for k in g["extra"]},
    )
    extra = {k: _read_value(f["extra"][k]) for k in f["extra"]}
    scene_text = f["scene"].asstr()[()]
    return state, extra, scene_text
