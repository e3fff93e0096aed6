"""Figures of a run file: the paper's figures 4 and 5 and the time series of the log.

- :func:`positions_figure` (figure 4): particle positions projected on the
  coordinate planes for a few frames, coloured on one density scale shared by
  all frames, beside each frame's normalised density histogram drawn in the
  same colours.
- :func:`density_distributions` (figure 5, left and middle): the initial and
  final particle density distributions with the binodal and spinodal densities.
- :func:`density_render` (figure 5, right): the interpolated density field
  (:mod:`vdwsph.grid`) as a slice and, in 3D, as density isosurfaces
  (marching cubes from scikit-image).
- :func:`time_series`: energies, mean temperature, mean pressure, density range
  and total momentum against time.

Figures are built on the Agg canvas (no display needed), ``DPI`` dots per inch,
at fixed sizes (saved without trimming).  ``main`` is the ``sph-plot`` command.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from numpy.typing import NDArray

from vdwsph import analysis, kernels, thermo, units
from vdwsph.fluid import Fluid
from vdwsph.io import RunFile
from vdwsph.scene import Scene, parse_scene

__all__ = [
    "RunError",
    "DPI",
    "FIGURES",
    "positions_figure",
    "density_distributions",
    "density_render",
    "time_series",
    "write_figures",
    "main",
]

DPI = 150
FIGURES = ("positions", "distributions", "render", "series")
"""Names accepted by ``sph-plot --which``; each writes ``<run stem>_<name>.png``."""

_CMAP = colormaps["viridis"]
_AXES = "xyz"
_K = units.TEMPERATURE
_SUPERSCRIPTS = {"^-1": "\u207b\u00b9", "^-2": "\u207b\u00b2", "^-3": "\u207b\u00b3",
                 "^2": "\u00b2", "^3": "\u00b3"}
_SI_NAMES = {"kg m^2 s^-2": "J", "kg m^-1 s^-2": "Pa", "kg m s^-2": "N", "kg s^-2": "N m^-1"}


# ------------------------------------------------------------------ helpers


class RunError(ValueError):
    """A run file that cannot be drawn (missing, not a run, no frames, frame out of range)."""


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path | None) -> Figure:
    if path is not None:
        fig.savefig(path, dpi=DPI)
    return fig


def _si(value: float) -> str:
    return f"{value:.4g}"


def _unit_text(run: RunFile, dataset: str) -> str:
    """'(scaled; 1 = 562 kg m^-3)' from the unit attributes the run file stores."""
    attrs = run.h5[dataset].attrs
    if "si_factor" not in attrs:
        return "(scaled)"
    si = _SI_NAMES.get(str(attrs["si_unit"]), str(attrs["si_unit"]))
    for power, superscript in _SUPERSCRIPTS.items():
        si = si.replace(power, superscript)
    return f"(scaled; 1 = {_si(float(attrs['si_factor']))} {si})"


def _density_label(run: RunFile) -> str:
    return f"density \u03c1 {_unit_text(run, 'particles/fluid/density/value')}"


def _length_label(axis: str) -> str:
    return f"{axis} (scaled; 1 = {units.LENGTH * 1e9:g} nm)"


def _scene(run: RunFile) -> Scene:
    return parse_scene(run.scene_text, source=str(run.path))


def _frame_index(run: RunFile, k: int) -> int:
    n = run.n_frames
    if n == 0:
        raise RunError(f"{run.path}: the run file holds no frames")
    if not -n <= k < n:
        raise RunError(f"frame {k} out of range: {run.path} holds {n} frames (0..{n - 1})")
    return k % n


def _mean_temperature(run: RunFile, frame: dict[str, Any]) -> float:
    m = run.mass
    return float(np.dot(m, frame["temperature"]) / m.sum())


def _coexistence(fluid: Fluid, T: float) -> tuple[float, float, float, float] | None:
    """(rho_v, rho_l, spinodal low, spinodal high) at T, or None above T_c."""
    try:
        rho_v, rho_l, _ = thermo.binodal(fluid, T)
        s_lo, s_hi = thermo.spinodal(fluid, T)
    except ValueError:
        return None
    return float(rho_v), float(rho_l), float(s_lo), float(s_hi)


def _critical_temperature(fluid: Fluid) -> float:
    try:
        return float(thermo.critical_point(fluid)[0])
    except ValueError:
        return float("inf")


def _frame_title(frame: dict[str, Any], T: float) -> str:
    return (f"step {frame['step']}, t = {frame['time']:.4g} ns, "
            f"T = {T:.3g} ({T * _K:.0f} K)")


def _mark_binodal(ax: Axes, coex: tuple[float, float, float, float] | None, T: float,
                  legend: bool, values: bool = True) -> None:
    """Spinodal band and binodal lines at T; labelled for a legend when ``legend``."""
    if coex is None:
        return
    rho_v, rho_l, s_lo, s_hi = coex
    where = f"at T = {T:.3g}" if values else "at the frame's T"
    ax.axvspan(s_lo, s_hi, color="0.85", zorder=0,
               label=f"spinodal region {where}" if legend else None)
    for rho, name, style in ((rho_v, "vapour", "--"), (rho_l, "liquid", "-.")):
        text = f"binodal {name} \u03c1 = {rho:.3g}" if values else f"binodal {name} {where}"
        ax.axvline(rho, color="C3", ls=style, lw=1.2, label=text if legend else None)


# ------------------------------------------------------------------ figure 4


def _frames_arg(run: RunFile, frames: Sequence[int] | None) -> list[int]:
    n = run.n_frames
    chosen = (0, n // 2, -1) if frames is None else tuple(frames)
    out: list[int] = []
    for k in chosen:
        i = _frame_index(run, int(k))
        if i not in out:
            out.append(i)
    return out


def positions_figure(run: RunFile, frames: Sequence[int] | None = None,
                     path: str | Path | None = None) -> Figure:
    """Figure 4: positions projected on xy, xz, yz (2D: the plane), one row per frame.

    All panels share one density colour scale (the range over the chosen
    frames); the right-hand column is each frame's normalised histogram of
    particle densities, its bars in the same colours, with the binodal and
    spinodal densities at the frame's mean temperature.  ``frames`` defaults to
    (first, middle, last).
    """
    idx = _frames_arg(run, frames)
    data = [run.frame(k) for k in idx]
    fluid = _scene(run).fluid
    dim = len(data[0]["box"])
    pairs = [(0, 1), (0, 2), (1, 2)] if dim == 3 else [(0, 1)]
    lo = min(float(np.min(d["density"])) for d in data)
    hi = max(float(np.max(d["density"])) for d in data)
    if hi <= lo:
        hi = lo + 1e-6 * max(abs(lo), 1.0)
    norm = Normalize(lo, hi)
    n = run.mass.size
    size = float(np.clip(4000.0 / n, 0.5, 25.0))
    fig = _new_figure(3.6 * len(pairs) + 4.4, 3.4 * len(idx) + 0.3)
    grid = fig.add_gridspec(len(idx), len(pairs) + 1,
                            width_ratios=[1.0] * len(pairs) + [1.15])
    maps = []
    bins = np.linspace(lo, hi, 41)
    centres = 0.5 * (bins[1:] + bins[:-1])
    # Histogram axes also reach the binodal densities at the frames' temperatures.
    span_lo, span_hi = lo, hi
    for frame in data:
        coex = _coexistence(fluid, _mean_temperature(run, frame))
        if coex is not None:
            span_lo, span_hi = min(span_lo, coex[0]), max(span_hi, coex[1])
    margin = 0.03 * (span_hi - span_lo)
    span = (span_lo - margin, span_hi + margin)
    t_c = _critical_temperature(fluid)
    legend_pending = True
    for row, frame in enumerate(data):
        box = np.asarray(frame["box"])
        x = np.asarray(frame["position"])
        x = np.where(run.periodic, np.mod(x, box), x)
        rho = np.asarray(frame["density"])
        T = _mean_temperature(run, frame)
        for col, (a, b) in enumerate(pairs):
            ax = fig.add_subplot(grid[row, col])
            depth = 3 - a - b if dim == 3 else None
            order = np.argsort(x[:, depth]) if depth is not None else np.argsort(rho)
            maps.append(ax.scatter(x[order, a], x[order, b], c=rho[order], s=size, norm=norm,
                                   cmap=_CMAP, linewidths=0))
            ax.set_xlim(0, box[a])
            ax.set_ylim(0, box[b])
            ax.set_aspect("equal")
            ax.set_xlabel(_length_label(_AXES[a]), fontsize=8)
            ax.set_ylabel(_length_label(_AXES[b]), fontsize=8)
            ax.tick_params(labelsize=8)
            name = f"{_AXES[a]}{_AXES[b]} projection"
            ax.set_title(name if dim == 2 else f"{name} (along {_AXES[depth]})", fontsize=9)
        hist_ax = fig.add_subplot(grid[row, len(pairs)])
        counts, _ = np.histogram(rho, bins=bins, density=True)
        hist_ax.bar(centres, counts, width=bins[1] - bins[0], color=_CMAP(norm(centres)),
                    edgecolor="none")
        coex = _coexistence(fluid, T)
        _mark_binodal(hist_ax, coex, T, legend=coex is not None and legend_pending,
                      values=False)
        if coex is None:
            hist_ax.text(0.97, 0.95, f"T above T_c = {t_c:.3g}:\nno coexistence",
                         transform=hist_ax.transAxes, ha="right", va="top", fontsize=8)
        else:
            legend_pending = False
        hist_ax.set_xlim(*span)
        hist_ax.set_xlabel(_density_label(run), fontsize=8)
        hist_ax.set_ylabel("probability density (1/\u03c1)", fontsize=8)
        hist_ax.tick_params(labelsize=8)
        hist_ax.set_title(_frame_title(frame, T), fontsize=9)
    bar = fig.colorbar(ScalarMappable(norm, _CMAP), ax=fig.axes[: len(pairs) * len(idx)],
                       shrink=0.8, pad=0.01, aspect=40)
    bar.set_label(_density_label(run) + ", same scale in every frame", fontsize=8)
    bar.ax.tick_params(labelsize=8)
    handles, labels = [], []
    for ax in fig.axes:
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=len(handles), fontsize=8)
    fig.suptitle(f"Particle positions coloured by density: {run.path.name}", fontsize=11)
    return _save(fig, path)


# ------------------------------------------------------------------ figure 5


def density_distributions(run: RunFile, path: str | Path | None = None) -> Figure:
    """Figure 5, left and middle: initial and final particle density distributions.

    Both panels share bins and axes; the binodal (dashed) and spinodal
    (grey band) are drawn at the final frame's mean temperature, the
    measured phase densities (medians, from :func:`vdwsph.analysis.phase_split`)
    as dotted lines.
    """
    scene = _scene(run)
    fluid = scene.fluid
    first, last = run.frame(0), run.frame(_frame_index(run, -1))
    T = _mean_temperature(run, last)
    coex = _coexistence(fluid, T)
    values = [np.asarray(first["density"]), np.asarray(last["density"])]
    rho_box = first["box"]
    lo = min(float(v.min()) for v in values)
    hi = max(float(v.max()) for v in values)
    if coex is not None:
        lo, hi = min(lo, coex[0]), max(hi, coex[1])
    pad = 0.04 * (hi - lo) if hi > lo else 0.01
    bins = np.linspace(lo - pad, hi + pad, 61)
    fig = _new_figure(12.0, 5.4)
    axes = fig.subplots(1, 2, sharex=True)
    for ax, frame, rho, name in zip(axes, (first, last), values, ("initial", "final"),
                                    strict=True):
        ax.hist(rho, bins=bins, density=True, color="C0", alpha=0.8, label="particle densities")
        _mark_binodal(ax, coex, T, legend=True)
        own = float(np.mean(run.mass)) * float(
            kernels.value(0.0, scene.numerics.h, len(rho_box), scene.numerics.kernel))
        ax.axvline(own, color="0.35", lw=1.0,
                   label=f"lowest SPH density, a lone particle: m W(0, h) = {own:.3g}")
        if name == "final" and coex is not None:
            try:
                split = analysis.phase_split(rho, run.mass)
            except ValueError:  # too few particles or densities too alike to split
                split = None
            if split is not None and split.two_phase and split.vapour and split.liquid:
                ax.axvline(split.vapour.peak, color="k", ls=":", lw=1.2,
                           label=f"measured peaks: vapour {split.vapour.peak:.3g}, "
                           f"liquid {split.liquid.peak:.3g}")
                ax.axvline(split.liquid.peak, color="k", ls=":", lw=1.2)
        ax.set_title(f"{name}: {_frame_title(frame, _mean_temperature(run, frame))}",
                     fontsize=10)
        ax.set_xlabel(_density_label(run))
        ax.set_ylabel("probability density (1/\u03c1)")
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=9)
    axes[0].set_xlim(bins[0], bins[-1])
    fig.suptitle(f"Particle density distributions: {run.path.name}"
                 + (f" (binodal at T = {T:.3g}, {T * _K:.0f} K)" if coex else ""),
                 fontsize=11)
    return _save(fig, path)


def _render_data(run: RunFile, k: int) -> tuple[dict[str, Any], Any, Any, Any]:
    frame = run.frame(k)
    scene = _scene(run)
    field = analysis.frame_field(frame, run.mass, scene.numerics.h, run.periodic,
                                 scene.numerics.kernel)
    split = analysis.phase_split(np.asarray(frame["density"]), run.mass)
    shape = None
    if split.two_phase:
        shape = analysis.liquid_shape(field, analysis.shape_threshold(field, split))
    return frame, field, split, shape


def _slice_axis(shape: analysis.LiquidShape | None) -> int:
    """Slice normal to a cylinder's axis, along a slab's normal, else normal to z."""
    if shape is not None and shape.kind == "cylinder" and shape.wraps:
        return int(np.argmax(np.abs(shape.wraps[0])))
    if shape is not None and shape.normal is not None:
        return 0 if shape.normal == 2 else 2
    return 2


def _periodic_pad(values: NDArray[np.float64], periodic: Sequence[bool]) -> NDArray[np.float64]:
    """One wrapped layer on each side of the periodic axes, so surfaces reach the faces."""
    pad = [(1, 1) if p else (0, 0) for p in periodic]
    wrapped = np.pad(values, pad, mode="wrap")
    return np.pad(wrapped, [(0, 0) if p else (1, 1) for p in periodic], mode="edge")


def _isosurfaces(ax: Any, field: Any, levels: Sequence[float], norm: Normalize) -> list[str]:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from skimage.measure import marching_cubes

    padded = _periodic_pad(np.asarray(field.values), field.periodic)
    spacing = field.spacing
    drawn = []
    for level, alpha in zip(levels, (0.35, 0.8, 0.9), strict=False):
        if not padded.min() < level < padded.max():
            continue
        verts, faces, _, _ = marching_cubes(padded, level=level, spacing=tuple(spacing))
        # Padded index i sits at (i - 1/2) spacing; clip the half cell beyond each face.
        verts = np.clip(verts - 0.5 * spacing, 0.0, field.box)
        triangles = verts[faces]
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
        # Lambert shading from a fixed light, so the surfaces read as shapes.
        light = np.array([-0.4, -0.5, 0.77]) / np.linalg.norm([-0.4, -0.5, 0.77])
        shade = 0.35 + 0.65 * np.abs(normals @ light)
        colours = np.array(_CMAP(norm(level)))[None, :].repeat(len(faces), axis=0)
        colours[:, :3] *= shade[:, None]
        colours[:, 3] = alpha
        mesh = Poly3DCollection(triangles, facecolors=colours, edgecolors="none")
        ax.add_collection3d(mesh)
        drawn.append(f"\u03c1 = {level:.3g}")
    return drawn


def _box_edges(ax: Any, box: NDArray[np.float64]) -> None:
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) * box
    for p in range(8):
        for q in range(p + 1, 8):
            if np.count_nonzero(corners[p] != corners[q]) == 1:
                ax.plot(*zip(corners[p], corners[q], strict=True), color="0.4", lw=0.6)


def density_render(run: RunFile, frame: int = -1, path: str | Path | None = None) -> Figure:
    """Figure 5, right: the interpolated density field of one frame.

    3D: a slice through the box centre (normal to a cylinder's axis or within a
    slab's normal, else normal to z), with the mid-density contour, and the
    isosurfaces at the mid density and 60 % of the way from it to the field's
    liquid density (:func:`vdwsph.analysis.field_phase_densities`), rendered
    from marching cubes.  2D: the field with the mid-density
    contour.  The field is the SPH density sum with the run's h on a grid of
    spacing h/4, periodic images included.
    """
    k = _frame_index(run, frame)
    fr, field, split, shape = _render_data(run, k)
    values = np.asarray(field.values)
    dim = field.dim
    norm = Normalize(float(values.min()), float(values.max()))
    T = _mean_temperature(run, fr)
    threshold = shape.threshold if shape is not None else None
    kind = f"; liquid shape: {shape.kind}" if shape is not None else "; single phase"
    title = f"Density field of {run.path.name}, {_frame_title(fr, T)}{kind}"
    fig = _new_figure(13.0 if dim == 3 else 7.0, 5.8)
    if dim == 3:
        left = fig.add_subplot(1, 2, 1)
    else:
        left = fig.add_subplot(1, 1, 1)
    normal = _slice_axis(shape) if dim == 3 else None
    plane = [a for a in range(dim) if a != normal]
    if dim == 3:
        index = values.shape[normal] // 2
        cut = np.take(values, index, axis=normal)
        where = field.axis(normal)[index]
        left.set_title(f"slice {_AXES[normal]} = {where:.3g}", fontsize=10)
    else:
        cut = values
        left.set_title("density field", fontsize=10)
    a, b = plane
    extent = (0.0, float(field.box[a]), 0.0, float(field.box[b]))
    image = left.imshow(cut.T, origin="lower", extent=extent, cmap=_CMAP, norm=norm,
                        interpolation="bilinear")
    if threshold is not None and cut.min() < threshold < cut.max():
        # Contour a periodically padded copy so that lines run on to the box faces.
        flags = [field.periodic[a], field.periodic[b]]
        padded = _periodic_pad(cut, flags)
        coords = [np.r_[-0.5, np.arange(field.cells[i]) + 0.5, field.cells[i] + 0.5]
                  * field.spacing[i] for i in (a, b)]
        left.contour(coords[0], coords[1], padded.T, levels=[threshold], colors="w",
                     linewidths=1.0)
        left.set_xlim(extent[0], extent[1])
        left.set_ylim(extent[2], extent[3])
    left.set_xlabel(_length_label(_AXES[a]))
    left.set_ylabel(_length_label(_AXES[b]))
    bar = fig.colorbar(image, ax=left, shrink=0.85)
    bar.set_label(_density_label(run) + (f"; white: \u03c1 = {threshold:.3g}"
                                         if threshold is not None else ""))
    if dim == 3:
        ax3 = fig.add_subplot(1, 2, 2, projection="3d")
        if threshold is not None:
            liquid = analysis.field_phase_densities(field, split)[1]
            levels = [threshold, threshold + 0.6 * (liquid - threshold)]
        else:
            levels = [float(np.median(values))]
        drawn = _isosurfaces(ax3, field, levels, norm)
        _box_edges(ax3, field.box)
        ax3.set_xlim(0, field.box[0])
        ax3.set_ylim(0, field.box[1])
        ax3.set_zlim(0, field.box[2])
        ax3.set_box_aspect(tuple(field.box), zoom=0.85)
        for axis_name, setter in zip(_AXES, (ax3.set_xlabel, ax3.set_ylabel, ax3.set_zlabel),
                                     strict=True):
            setter(f"{axis_name} (1 = {units.LENGTH * 1e9:g} nm)", fontsize=8)
        ax3.tick_params(labelsize=7)
        ax3.set_title("isosurfaces " + (", ".join(drawn) if drawn else "(none in range)"),
                      fontsize=10)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


# ------------------------------------------------------------------ log


def _stage_times(run: RunFile, log: dict[str, NDArray]) -> list[tuple[str, float]]:
    """(name, start time) of each stage that began within the log, from the scene."""
    try:
        stages = _scene(run).stages
    except ValueError:
        return []
    out, start = [], 0
    for stage in stages:
        if len(log["step"]) and log["step"][0] <= start <= log["step"][-1]:
            out.append((stage.name, float(np.interp(start, log["step"], log["time"]))))
        start += stage.steps
    return out


def time_series(run: RunFile, path: str | Path | None = None) -> Figure:
    """Energies, mean temperature, mean pressure, density range and |momentum| against time.

    Stage boundaries of the scene's protocol are marked; the energies are totals
    over the particles (thermal + cohesive = sum m u).
    """
    log = run.log()
    if len(log["step"]) == 0:
        raise RunError(f"{run.path}: the run file holds no log entries")
    t = log["time"]
    fig = _new_figure(12.0, 10.0)
    axes = fig.subplots(3, 2, sharex=True)
    obs = "observables/{}/value"

    def have(*names: str) -> bool:
        return all(name in log for name in names)

    ax = axes[0, 0]
    if have("thermal_energy", "cohesive_energy", "total_energy"):
        for name, colour in (("thermal_energy", "C3"), ("cohesive_energy", "C0"),
                             ("total_energy", "k")):
            ax.plot(t, log[name], color=colour, label=name.replace("_", " "))
        ax.set_ylabel(f"energy {_unit_text(run, obs.format('total_energy'))}")
        ax.legend(fontsize=8)
    ax.set_title("thermal, cohesive and total energy", fontsize=10)
    ax = axes[0, 1]
    if have("kinetic_energy"):
        ax.plot(t, log["kinetic_energy"], color="C2")
        ax.set_ylabel(f"kinetic energy {_unit_text(run, obs.format('kinetic_energy'))}")
    ax.set_title("kinetic energy", fontsize=10)
    ax = axes[1, 0]
    if have("mean_temperature"):
        ax.plot(t, log["mean_temperature"], color="C3")
        ax.set_ylabel("mean temperature T (scaled)")
        side = ax.secondary_yaxis("right", functions=(lambda x: x * _K, lambda x: x / _K))
        side.set_ylabel("K")
    ax.set_title("mass-weighted mean temperature", fontsize=10)
    ax = axes[1, 1]
    if have("mean_pressure"):
        ax.plot(t, log["mean_pressure"], color="C4")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_ylabel(f"mean pressure {_unit_text(run, obs.format('mean_pressure'))}")
    ax.set_title("mean particle pressure", fontsize=10)
    ax = axes[2, 0]
    if have("min_density", "max_density"):
        ax.plot(t, log["max_density"], color="C1", label="max")
        ax.plot(t, log["min_density"], color="C0", label="min")
        ax.fill_between(t, log["min_density"], log["max_density"], color="C1", alpha=0.15)
        ax.set_ylabel(f"density {_unit_text(run, obs.format('max_density'))}")
        ax.legend(fontsize=8)
    ax.set_title("particle density range", fontsize=10)
    ax = axes[2, 1]
    if have("momentum"):
        p = np.linalg.norm(np.atleast_2d(log["momentum"]).reshape(len(t), -1), axis=1)
        if np.any(p > 0):
            ax.semilogy(t, np.where(p > 0, p, np.nan), color="k")
        else:
            ax.plot(t, p, color="k")
        ax.set_ylabel(f"|P| {_unit_text(run, obs.format('momentum'))}")
    ax.set_title("total momentum (conserved by the pair forces)", fontsize=10)
    stages = _stage_times(run, log)
    for ax in axes.ravel():
        for _name, start in stages[1:] if stages and stages[0][1] <= t[0] else stages:
            ax.axvline(start, color="0.5", ls=":", lw=1.0)
    for ax in axes[-1]:
        ax.set_xlabel("time t (ns)")
    ends = [start for _, start in stages[1:]] + [float(t[-1])]
    spans = ", ".join(f"{name} {start:.3g}-{end:.3g} ns"
                      for (name, start), end in zip(stages, ends, strict=True))
    fig.suptitle(f"Run log of {run.path.name}"
                 + (f"\nstages (dotted lines): {spans}" if spans else ""), fontsize=11)
    return _save(fig, path)


# ------------------------------------------------------------------ command


def write_figures(run: RunFile, outdir: str | Path, which: Sequence[str] = FIGURES,
                  frames: Sequence[int] | None = None,
                  on_skip: Callable[[str, str], None] | None = None) -> list[Path]:
    """Write the chosen figures as ``<outdir>/<run stem>_<name>.png``; return their paths.

    With ``on_skip``, a figure the run file cannot give (too few particles, frames or
    log entries for it) is skipped and ``on_skip(name, reason)`` called; without, the
    ValueError is raised.
    """
    unknown = sorted(set(which) - set(FIGURES))
    if unknown:
        raise ValueError(f"unknown figure {unknown[0]!r}; choose from {', '.join(FIGURES)}")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    stem = run.path.stem
    paths = []
    for name in which:
        target = outdir / f"{stem}_{name}.png"
        try:
            if name == "positions":
                positions_figure(run, frames, target)
            elif name == "distributions":
                density_distributions(run, target)
            elif name == "render":
                density_render(run, -1 if not frames else frames[-1], target)
            else:
                time_series(run, target)
        except (ValueError, IndexError, ZeroDivisionError) as exc:
            if on_skip is None or isinstance(exc, RunError):
                raise
            on_skip(name, str(exc) or type(exc).__name__)
            continue
        paths.append(target)
    return paths


def _open_run(path: Path) -> RunFile:
    if not path.is_file():
        raise RunError(f"{path}: no such file")
    try:
        run = RunFile(path)
    except (OSError, KeyError) as exc:
        reason = "not an HDF5 file" if isinstance(exc, OSError) else "not a vdwsph run file"
        raise RunError(f"{path}: {reason}") from None
    if "density" not in run.fields or "position" not in run.fields:
        run.close()
        raise RunError(f"{path}: the frames hold no positions and densities to plot")
    return run


def _parse_frames(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise RunError(f"--frames takes comma-separated frame numbers, got {text!r}") from None


def main(argv: Sequence[str] | None = None) -> int:
    """``sph-plot RUN.h5 [--outdir DIR] [--frames 0,15,-1] [--which ...]``."""
    parser = argparse.ArgumentParser(
        prog="sph-plot",
        description="Draw the figures of a vdwsph run file: particle positions coloured by "
        "density (positions), initial and final density distributions (distributions), the "
        "interpolated density field with isosurfaces (render) and the run log (series).",
    )
    parser.add_argument("run", help="run file (HDF5) written by sph-run")
    parser.add_argument("--outdir", help="directory for the PNG files (default: next to the run)")
    parser.add_argument("--frames", help="frames for the positions figure, e.g. 0,15,-1 "
                        "(negative counts from the end; the last one is rendered)")
    parser.add_argument("--which", default=",".join(FIGURES),
                        help=f"comma-separated figures to draw: {', '.join(FIGURES)}")
    args = parser.parse_args(argv)
    which = [w.strip() for w in args.which.split(",") if w.strip()]
    unknown = sorted(set(which) - set(FIGURES))
    if unknown or not which:
        parser.error(f"--which takes some of {', '.join(FIGURES)}, got {args.which!r}")
    path = Path(args.run)
    try:
        frames = _parse_frames(args.frames)
        run = _open_run(path)
    except RunError as exc:
        print(f"sph-plot: {exc}", file=sys.stderr)
        return 2
    with run:
        try:
            if frames is not None:
                for k in frames:
                    _frame_index(run, k)
            paths = write_figures(run, args.outdir or path.parent, which, frames, on_skip=(
                lambda name, why: print(f"sph-plot: {path}: cannot draw the {name} figure: "
                                        f"{why}", file=sys.stderr)))
        except RunError as exc:
            print(f"sph-plot: {exc}", file=sys.stderr)
            return 2
    for p in paths:
        print(p)
    return 0 if paths else 2


if __name__ == "__main__":
    raise SystemExit(main())
