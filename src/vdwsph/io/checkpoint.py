"""Checkpoints: a state and the controllers' values, stored bit for bit, written atomically.

A checkpoint is a small HDF5 file::

    /state/x, v, u, m, box, periodic     the State arrays, exact float64 (periodic bool)
    /state attrs step, time
    /state/extra/<name>                  State.extra arrays
    /extra/...                           the caller's dict (controller values), see below
    /scene                               the scene text
    attrs format, vdwsph_version

``extra`` may hold ints, floats, bools, strings, NumPy arrays, lists or tuples
of numbers or of strings, and nested dicts of those; each comes back with its
type (a tuple comes back as a list).  The file is first written under a
temporary name in the same directory, synced, then moved over ``path`` with
``os.replace``, so a crash while saving never leaves a half-written
checkpoint in its place.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vdwsph.state import State

__all__ = ["save_checkpoint", "load_checkpoint", "FORMAT"]

FORMAT = "vdwsph-checkpoint-1"
"""Format tag stored in every checkpoint; :func:`load_checkpoint` refuses others."""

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


def save_checkpoint(
    path: str | os.PathLike[str], state: State, extra: Mapping[str, Any], scene_text: str
) -> None:
    """Write ``state``, ``extra`` and ``scene_text`` to ``path`` atomically.

    Raises ``TypeError`` naming the entry of ``extra`` that cannot be stored.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            from vdwsph import __version__

            f.attrs["format"] = FORMAT
            f.attrs["vdwsph_version"] = __version__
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
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[State, dict[str, Any], str]:
    """Read a checkpoint written by :func:`save_checkpoint`: ``(state, extra, scene_text)``."""
    with h5py.File(path, "r") as f:
        fmt = f.attrs.get("format")
        if fmt != FORMAT:
            raise ValueError(f"{path}: not a vdwsph checkpoint (format {fmt!r})")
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
