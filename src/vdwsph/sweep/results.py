"""The results of a sweep: one row per member, seed groups, Parquet and CSV tables.

A member's folder (``<sweep folder>/members/<hash>/``) holds ``scene.toml``
(its resolved scene), ``member.json`` (its number and the values it sets),
the run file ``run.h5`` and checkpoint, ``member.log`` (what ``sph-run``
printed) and, when it ended, ``result.json`` (status "ok" or "failed", exit
status, message, wall time, steps).  The phase analysis of the last frame
(:func:`vdwsph.analysis.analyse_run`) is stored in ``result.json`` by the
worker and recomputed from the run file by :func:`collect`.

Columns of the member table (densities scaled, mass / length^d; temperature
scaled, 562 K; times in wall seconds):

    member, key            number (from 1) and folder hash
    <axis keys>            the values the member sets (lists as TOML text)
    status                 "ok", "failed" or "pending" (not run yet)
    exit_status, message   of sph-run (0 ok, 2 bad input, 3 stability guard,
                           -1 exception or lost worker), and its message
    mode                   "fresh" or "resumed" (the last run)
    wall_s, steps          wall time of the last run; steps of the protocol (of a
                           stopped member: up to its last frame)
    cpu_s                  CPU time of the last run (the worker process, all threads)
    frame_step             step of the analysed (last) frame
    dim, n, T_target, rho_mean, T_mean
                           dimension, particles, the last stage's target
                           temperature, mean density, mass-weighted mean
                           temperature of the last frame
    two_phase, rho_v, rho_v_se, rho_v_peak, rho_l, rho_l_se, rho_l_peak
                           phase split: medians with bootstrap standard errors
                           and histogram peaks of each phase's particle densities
    liquid_mass_fraction, liquid_volume_fraction, valley
    shape, shape_rank      liquid shape and the number of periodic directions
                           the liquid wraps around
    slab_rho_v, slab_rho_v_err, slab_rho_l, slab_rho_l_err
                           for a slab: the tanh fit of the grid density profile
                           across it (:func:`vdwsph.analysis.fit_slab`), whose
                           vapour value is not held up by a particle's own kernel
    bulk_rho_l, bulk_rho_l_err, bulk_rho_v, bulk_rho_v_err, bulk_frames, bulk_vapour_n
                           for a slab: mass per volume of its core (the inner
                           third) and of the far vapour (the outer half of the
                           vapour on each side), averaged over the frames of the
                           run's second half, with the standard error over those
                           frames, their number and the mean number of particles
                           in the far vapour (:func:`slab_bulk_densities`; the
                           coexistence validation's measure)
    rho_v_binodal, rho_l_binodal, rho_v_dev, rho_v_dev_se, rho_l_dev, rho_l_dev_se
                           the binodal at T_mean and relative deviations
    lever_fraction, lever_shape
                           liquid volume fraction by the lever rule with the
                           binodal at T_target, and the shape of least interface
                           area for it (:func:`lever_shape`)
    notes                  analysis notes ("; "-separated)
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RESULT_FILE",
    "MEMBER_FILE",
    "SWEEP_FILE",
    "analysis_columns",
    "lever_shape",
    "slab_bulk_densities",
    "member_row",
    "collect",
    "seed_groups",
    "against_reference",
    "write_tables",
    "read_json",
    "write_json",
]

RESULT_FILE = "result.json"
MEMBER_FILE = "member.json"
SWEEP_FILE = "sweep.json"
TABLE = "results"
GROUPS = "groups"

ACCURACY_COLUMNS = ("rho_l", "rho_l_peak", "rho_v", "liquid_mass_fraction")
"""Result columns compared with the reference group by :func:`against_reference`."""
_RESULT_NUMBERS = ("rho_v", "rho_l", "rho_v_peak", "rho_l_peak", "slab_rho_v", "slab_rho_l",
                   "bulk_rho_v", "bulk_rho_l",
                   "liquid_mass_fraction",
                   "liquid_volume_fraction", "rho_v_dev", "rho_l_dev", "T_mean", "wall_s",
                   "cpu_s", "steps")


def read_json(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None if it is missing or unreadable (half written)."""
    try:
        with open(path, encoding="utf-8") as f:
            value = json.load(f)
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def write_json(path: str | os.PathLike[str], value: dict[str, Any]) -> None:
    """Write ``value`` to ``path`` atomically (a temporary file, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=1, default=_plain) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def lever_shape(phi: float, dim: int) -> str:
    """The liquid shape of least interface area in a periodic cube (square) for a
    liquid volume fraction ``phi``.

    In 3D a sphere of volume phi L^3 has the area 4 pi (3 phi / 4 pi)^(2/3) L^2,
    a cylinder along an axis 2 sqrt(pi phi) L^2 and a slab 2 L^2: the sphere
    (drop) wins below phi = 4 pi / 81, the cylinder below 1 / pi, the slab up
    to 1 - 1/pi, then the same shapes of vapour (vapour cylinder, bubble).  In
    2D a disc (perimeter 2 sqrt(pi phi) L) against a band (2 L): drop below
    1 / pi, band ("slab") to 1 - 1/pi, then a bubble.  ``phi`` <= 0 is
    "vapour", >= 1 "liquid".
    """
    if not math.isfinite(phi):
        return ""
    if phi <= 0.0:
        return "vapour"
    if phi >= 1.0:
        return "liquid"
    if dim == 2:
        cuts = ((1 / math.pi, "drop"), (1 - 1 / math.pi, "slab"), (1.0, "bubble"))
    else:
        sphere = 4 * math.pi / 81
        cuts = ((sphere, "drop"), (1 / math.pi, "cylinder"), (1 - 1 / math.pi, "slab"),
                (1 - sphere, "vapour cylinder"), (1.0, "bubble"))
    return next(name for cut, name in cuts if phi < cut)


def _nan() -> float:
    return float("nan")


def analysis_columns(run_file: str | os.PathLike[str], T_target: float | None) -> dict[str, Any]:
    """Phase analysis of the last frame of ``run_file`` as flat table columns."""
    from vdwsph import thermo
    from vdwsph.analysis import analyse_run
    from vdwsph.io import RunFile
    from vdwsph.scene import parse_scene

    a = analyse_run(run_file)
    with RunFile(run_file) as run:
        fluid_of_run = parse_scene(run.scene_text, source=str(run_file)).fluid
    s = a.split
    row: dict[str, Any] = {
        "frame_step": a.step, "dim": a.dim, "n": a.n, "T_mean": a.mean_temperature,
        "rho_mean": a.mean_density,
        "two_phase": bool(s.two_phase), "valley": s.valley,
        "liquid_mass_fraction": s.liquid_mass_fraction,
        "liquid_volume_fraction": s.liquid_volume_fraction,
    }
    for phase, stats in (("rho_v", s.vapour), ("rho_l", s.liquid)):
        row[phase] = stats.median if stats else _nan()
        row[f"{phase}_se"] = stats.median_se if stats else _nan()
        row[f"{phase}_peak"] = stats.peak if stats else _nan()
    row["shape"] = a.shape.kind if a.shape is not None else (
        "liquid" if s.liquid_mass_fraction == 1 else "vapour" if s.liquid_mass_fraction == 0
        else "")
    row["shape_rank"] = a.shape.rank if a.shape is not None else -1
    f = a.slab
    row["slab_rho_v"] = f.rho_v if f else _nan()
    row["slab_rho_v_err"] = f.rho_v_err if f else _nan()
    row["slab_rho_l"] = f.rho_l if f else _nan()
    row["slab_rho_l_err"] = f.rho_l_err if f else _nan()
    bulk = None
    if f is not None and fluid_of_run.a > 0 and fluid_of_run.b > 0:
        try:
            bulk = slab_bulk_densities(run_file, f, thermo.critical_point(fluid_of_run)[1])
        except (KeyError, ValueError):
            bulk = None
    row.update(bulk or {"bulk_rho_l": _nan(), "bulk_rho_l_err": _nan(), "bulk_rho_v": _nan(),
                        "bulk_rho_v_err": _nan(), "bulk_frames": 0, "bulk_vapour_n": _nan()})
    c = a.comparison
    row["rho_v_binodal"] = c.rho_v_theory if c else _nan()
    row["rho_l_binodal"] = c.rho_l_theory if c else _nan()
    for phase, col in (("vapour", "rho_v"), ("liquid", "rho_l")):
        dev, se = c.deviation(phase) if c else (_nan(), _nan())
        row[f"{col}_dev"], row[f"{col}_dev_se"] = dev, se
    fluid = fluid_of_run
    phi = _nan()
    if T_target is not None and fluid.a > 0 and fluid.b > 0:
        if T_target < thermo.critical_point(fluid)[0]:
            rv, rl, _ = thermo.binodal(fluid, T_target)
            phi = float(np.clip((a.mean_density - rv) / (rl - rv), 0.0, 1.0))
    row["lever_fraction"] = phi
    row["lever_shape"] = lever_shape(phi, a.dim)
    row["notes"] = "; ".join(a.notes)
    return row


def slab_bulk_densities(run_file: str | os.PathLike[str], fit: Any, rho_c: float,
                        share: float = 0.5, taper: float = 1.0) -> dict[str, float]:
    """Mass per volume of a slab's core and far vapour, averaged over frames.

    ``fit`` (:class:`vdwsph.analysis.SlabFit` of the last frame) gives the axis
    and the slab's thickness t = z2 - z1 (mod the box length L).  In each frame
    of the last ``share`` of the run the slab's centre is the circular mean of
    the positions along the axis weighted by rho - ``rho_c`` (liquid-like
    particles only); the core is within t / 6 of it, the far vapour farther than
    t / 2 + (L - t) / 4 (the outer half of the vapour on each side), as the
    coexistence validation measures them (validation/slabs.py).  The mass in
    each region over its volume is averaged over the frames; the error is the
    standard error over the frames (consecutive frames are correlated: a lower
    bound).  The regions' edges are ramped
    linearly over +-``taper`` (as the validation's), so that a whole layer of
    particles at an edge is not counted all in or all out.
    """
    from vdwsph.io import RunFile

    nan = float("nan")
    out = {"bulk_rho_l": nan, "bulk_rho_l_err": nan, "bulk_rho_v": nan, "bulk_rho_v_err": nan,
           "bulk_frames": 0, "bulk_vapour_n": nan}
    axis = int(fit.axis)
    with RunFile(run_file) as run:
        steps = np.asarray(run.steps)
        if steps.size == 0:
            return out
        mass = np.asarray(run.mass, dtype=np.float64)
        first = (1.0 - share) * float(steps[-1])
        liquid, vapour, counts = [], [], []
        for k in range(run.n_frames):
            if steps[k] < first:
                continue
            frame = run.frame(k)
            box = np.asarray(frame["box"], dtype=np.float64).reshape(-1)
            length = float(box[axis])
            area = float(np.prod(box)) / length
            thickness = (fit.z2 - fit.z1) % length
            z = np.asarray(frame["position"], dtype=np.float64)[:, axis]
            weight = np.clip(np.asarray(frame["density"], dtype=np.float64) - rho_c, 0.0, None)
            if weight.sum() <= 0.0 or not 0.0 < thickness < length:
                continue
            angle = 2.0 * np.pi * z / length
            centre = (np.angle(np.sum(weight * np.exp(1j * angle))) / (2.0 * np.pi)
                      * length) % length
            d = np.abs((z - centre + 0.5 * length) % length - 0.5 * length)
            core = max(taper, thickness / 6.0)
            far = 0.5 * thickness + 0.25 * (length - thickness)
            # Linear ramps over +-taper: whole layers of particles at a region's
            # edge are neither all in nor all out.  Each window integrates to
            # the region's nominal volume.
            inner = np.clip((core + taper - d) / (2.0 * taper), 0.0, 1.0)
            outer = np.clip((d - far + taper) / (2.0 * taper), 0.0, 1.0)
            liquid.append(float(mass @ inner) / (area * 2.0 * core))
            vapour.append(float(mass @ outer) / (area * (length - 2.0 * far)))
            counts.append(int((d > far).sum()))
    if not liquid:
        return out
    n = len(liquid)
    out.update(bulk_rho_l=float(np.mean(liquid)), bulk_rho_v=float(np.mean(vapour)),
               bulk_frames=n, bulk_vapour_n=float(np.mean(counts)))
    if n > 1:
        out["bulk_rho_l_err"] = float(np.std(liquid, ddof=1) / math.sqrt(n))
        out["bulk_rho_v_err"] = float(np.std(vapour, ddof=1) / math.sqrt(n))
    return out


def _axis_value(value: Any) -> Any:
    if isinstance(value, list | tuple):
        from vdwsph.scene import toml_value

        return toml_value(value)
    return value


def member_row(folder: str | os.PathLike[str], analyse: bool = True) -> dict[str, Any]:
    """The table row of the member in ``folder``; ``analyse`` recomputes the phase
    analysis from its run file (else the one stored in result.json is used)."""
    folder = Path(folder)
    info = read_json(folder / MEMBER_FILE) or {}
    row: dict[str, Any] = {"member": info.get("index", -1), "key": folder.name}
    for k, v in info.get("values", {}).items():
        row[k] = _axis_value(v)
    row["T_target"] = info.get("T_target", _nan())
    result = read_json(folder / "result.json")
    if result is None:
        row.update(status="pending", exit_status=None, message="", mode="")
        return row
    row.update(status=result.get("status", "failed"), exit_status=result.get("exit_status"),
               message=result.get("message", ""), mode=result.get("mode", ""),
               wall_s=result.get("wall_s", _nan()), cpu_s=result.get("cpu_s", _nan()),
               steps=result.get("steps", -1))
    if row["status"] == "ok":
        if analyse:
            row.update(analysis_columns(folder / "run.h5", info.get("T_target")))
        else:
            row.update(result.get("analysis", {}))
    return row


def _frame(rows: list[dict[str, Any]], axes: Sequence[str]):
    import pandas as pd

    df = pd.DataFrame(rows)
    if df.empty:
        return df
    df = df.sort_values("member", kind="stable").reset_index(drop=True)
    first = ["member", "key", *[a for a in axes if a in df.columns], "status"]
    return df[first + [c for c in df.columns if c not in first]]


def collect(out: str | os.PathLike[str], analyse: bool = True, write: bool = True):
    """Rebuild the member table of the sweep folder ``out`` from its member folders
    (and write it, with the seed groups, as Parquet and CSV when ``write``)."""
    out = Path(out)
    info = read_json(out / SWEEP_FILE)
    if info is None:
        raise FileNotFoundError(f"{out}: not a sweep folder (no readable {SWEEP_FILE})")
    rows = [member_row(out / "members" / m["key"], analyse=analyse) for m in info["members"]]
    df = _frame(rows, info.get("axes", []))
    if write:
        write_tables(df, out, info.get("axes", []), info.get("seed_key", "particles.seed"),
                     info.get("reference") or None)
    return df


def _stderr(values: Any) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")


def seed_groups(df: Any, axes: Iterable[str], seed_key: str = "particles.seed"):
    """Members that differ only in ``seed_key`` grouped: mean, standard error (of
    the mean, across seeds) and count of the successful members' results, the
    shapes seen, and how many failed."""
    import pandas as pd

    keys = [a for a in axes if a != seed_key and a in df.columns]
    if df.empty:
        return pd.DataFrame()
    work = df.copy()
    if "T_target" in work.columns and "T_target" not in keys:
        keys.append("T_target")
    groups = []
    for values, part in (work.groupby(keys, dropna=False, sort=True) if keys
                         else [((), work)]):
        values = values if isinstance(values, tuple) else (values,)
        g: dict[str, Any] = dict(zip(keys, values, strict=True))
        ok = part[part["status"] == "ok"]
        g["count"] = len(ok)
        g["failed"] = int((part["status"] == "failed").sum())
        g["pending"] = int((part["status"] == "pending").sum())
        for col in _RESULT_NUMBERS:
            if col in ok.columns:
                vals = pd.to_numeric(ok[col], errors="coerce")
                g[f"{col}_mean"] = float(vals.mean()) if len(ok) else float("nan")
                g[f"{col}_stderr"] = _stderr(vals)
                g[f"{col}_n"] = int(vals.notna().sum())
        for col in ("shape", "lever_shape"):
            if col in ok.columns:
                seen = Counter(str(s) for s in ok[col] if isinstance(s, str) and s)
                g[f"{col}s"] = ", ".join(f"{k}: {v}" for k, v in seen.most_common())
                g[col] = seen.most_common(1)[0][0] if seen else ""
        groups.append(g)
    return pd.DataFrame(groups)


def against_reference(groups: Any, reference: dict[str, Any],
                      columns: Sequence[str] = ACCURACY_COLUMNS):
    """Every seed group against the reference group (the one with the ``reference``
    axis values): for each result column its difference from the reference's
    mean, the seed scatter of that difference (the standard errors of both means
    added in quadrature) and whether the difference is within it ("as accurate");
    the speed as the reference's mean wall time over the group's."""
    import pandas as pd

    if groups.empty:
        return pd.DataFrame()
    mask = np.ones(len(groups), dtype=bool)
    for k, v in reference.items():
        mask &= (groups[k] == _axis_value(v)).to_numpy()
    if not mask.any():
        raise ValueError("no seed group has the reference values "
                         + ", ".join(f"{k}={v!r}" for k, v in reference.items()))
    ref = groups[mask].iloc[0]
    out = groups.copy()
    for col in columns:
        if f"{col}_mean" not in groups.columns:
            continue
        diff = groups[f"{col}_mean"] - ref[f"{col}_mean"]
        scatter = np.sqrt(groups[f"{col}_stderr"] ** 2 + ref[f"{col}_stderr"] ** 2)
        out[f"{col}_diff"] = diff
        out[f"{col}_scatter"] = scatter
        out[f"{col}_as_accurate"] = (diff.abs() <= scatter) & np.isfinite(scatter)
    if "wall_s_mean" in groups.columns:
        out["speed_vs_reference"] = ref["wall_s_mean"] / groups["wall_s_mean"]
    out["reference"] = mask
    return out


def write_tables(df: Any, out: str | os.PathLike[str], axes: Sequence[str],
                 seed_key: str = "particles.seed",
                 reference: dict[str, Any] | None = None) -> list[Path]:
    """``results.parquet``/``.csv`` (members) and ``groups.parquet``/``.csv`` in ``out``;
    with a ``reference``, also ``accuracy.parquet``/``.csv`` (:func:`against_reference`)."""
    out = Path(out)
    groups = seed_groups(df, axes, seed_key)
    written = []
    frames = [(df, TABLE), (groups, GROUPS)]
    if reference:
        frames.append((against_reference(groups, reference), "accuracy"))
    for frame, name in frames:
        frame = frame.copy()
        for col in frame.columns:  # mixed-type object columns: Parquet needs one type
            if frame[col].dtype == object:
                kinds = {type(v) for v in frame[col] if v is not None and v == v}
                if len(kinds) > 1:
                    frame[col] = frame[col].map(lambda v: "" if v is None else str(v))
        frame.to_parquet(out / f"{name}.parquet", index=False)
        frame.to_csv(out / f"{name}.csv", index=False)
        written += [out / f"{name}.parquet", out / f"{name}.csv"]
    return written
