"""A Markdown report of one run: scene, figures, phase analysis against theory, conservation.

:func:`write_report` writes ``<run stem>_report.md`` with the figures of
:mod:`vdwsph.runplots` beside it (linked relatively, so the folder can be moved
or viewed on a code host), the phase analysis of the last frame
(:func:`vdwsph.analysis.analyse_run`) set against the Maxwell binodal, and a
summary of the conserved quantities from the run log.  ``sph-run --report``
calls it after a run.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vdwsph import analysis, runplots, units
from vdwsph.analysis import PhaseStats, RunAnalysis
from vdwsph.io import RunFile
from vdwsph.scene import Scene, SceneError, parse_scene

__all__ = ["write_report", "conservation_summary"]

_CAPTIONS = {
    "positions": "Particle positions projected on the coordinate planes, coloured on one "
                 "density scale shared by all frames, with each frame's density histogram "
                 "(the paper's figure 4).",
    "distributions": "Initial and final particle density distributions with the binodal and "
                     "spinodal densities (the paper's figure 5, left and middle).",
    "render": "Interpolated density field of the last frame: a slice and density "
              "isosurfaces (the paper's figure 5, right).",
    "series": "Energies, mean temperature, mean pressure, density range and total momentum "
              "against time.",
}


def _fmt(x: float, digits: int = 4) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def _pm(value: float, error: float) -> str:
    return f"{_fmt(value)} ± {_fmt(error, 2)}"


def _percent(value: float, error: float) -> str:
    return f"{value:+.1%} ± {error:.1%}"


def conservation_summary(log: dict[str, NDArray], scene: Scene | None) -> list[str]:
    """Markdown lines: mass, total energy (whole run and per stage) and momentum.

    Relative energy changes are (E_end - E_start) / |E_start|.  The largest
    |total momentum| is also given relative to sum(m) times the largest rms
    speed of the run, the momentum the particles would carry if they all moved
    together.
    """
    steps = np.asarray(log["step"])
    if len(steps) < 2:
        return ["The log holds fewer than two entries: nothing to compare."]
    lines = []
    if "mass" in log:
        mass = np.asarray(log["mass"], dtype=float)
        drift = float(np.max(np.abs(mass - mass[0])) / abs(mass[0]))
        lines.append(f"- Mass: largest relative change {drift:.2e}.")
    if "total_energy" in log:
        energy = np.asarray(log["total_energy"], dtype=float)
        drift = (energy[-1] - energy[0]) / abs(energy[0])
        lines.append(f"- Total energy: relative change over the run {drift:+.3e} "
                     f"(step {steps[0]} to {steps[-1]}).")
        if scene is not None:
            lines += ["", "| stage | steps | thermostat | relative change of total energy |",
                      "|---|---|---|---|"]
            start = 0
            for stage in scene.stages:
                end = start + stage.steps
                inside = np.flatnonzero((steps >= start) & (steps <= end))
                change = "n/a (not logged)"
                if len(inside) >= 2:
                    e0, e1 = energy[inside[0]], energy[inside[-1]]
                    change = f"{(e1 - e0) / abs(e0):+.3e}"
                lines.append(f"| {stage.name} | {start}-{end} | {stage.thermostat} | {change} |")
                start = end
            lines += ["", "A thermostatted stage changes the energy by design (the thermostat "
                      "resets the thermal energy every step); only a stage without thermostat "
                      "tests energy conservation, where the change measures the time-step "
                      "error."]
    if "momentum" in log:
        p = np.linalg.norm(np.asarray(log["momentum"], dtype=float).reshape(len(steps), -1),
                           axis=1)
        text = f"- Total momentum: largest |P| = {p.max():.3e} (scaled units)"
        if "kinetic_energy" in log and "mass" in log:
            total_mass = float(np.asarray(log["mass"])[0])
            v_rms = math.sqrt(2 * float(np.max(log["kinetic_energy"])) / total_mass)
            if v_rms > 0:
                text += (f", {p.max() / (total_mass * v_rms):.2e} of sum(m) times the largest "
                         "rms speed")
        lines.insert(1 if lines else 0, text + ".")
    return lines


def _phase_rows(result: RunAnalysis) -> list[str]:
    split, comp = result.split, result.comparison
    rows = []
    if not split.two_phase:
        single = split.single
        assert single is not None
        rows += ["| phase | median ± SE | histogram peak ± SE | spread | particles |",
                 "|---|---|---|---|---|",
                 f"| single phase | {_pm(single.median, single.median_se)} | "
                 f"{_pm(single.peak, single.peak_se)} | {_fmt(single.spread, 3)} | "
                 f"{single.count} |"]
        return rows
    t_text = f"T = {_fmt(comp.T)}" if comp is not None else "T"
    rows += [f"| phase | median ± SE | histogram peak ± SE | binodal at {t_text} | "
             "deviation of median | deviation of peak | spread | particles |",
             "|---|---|---|---|---|---|---|---|"]
    for name in ("vapour", "liquid"):
        stats: PhaseStats | None = getattr(split, name)
        assert stats is not None
        if comp is not None:
            theory = comp.rho_v_theory if name == "vapour" else comp.rho_l_theory
            dev_m = _percent(*comp.deviation(name, "median"))
            dev_p = _percent(*comp.deviation(name, "peak"))
            theory_text = _fmt(theory)
        else:
            theory_text = dev_m = dev_p = "n/a"
        rows.append(f"| {name} | {_pm(stats.median, stats.median_se)} | "
                    f"{_pm(stats.peak, stats.peak_se)} | {theory_text} | {dev_m} | {dev_p} | "
                    f"{_fmt(stats.spread, 3)} | {stats.count} |")
    return rows


def _analysis_section(result: RunAnalysis) -> list[str]:
    split = result.split
    density_unit = units.unit("density") if result.dim == 3 else None
    lines = [
        f"Frame {result.frame} (step {result.step}, t = {_fmt(result.time)} ns), "
        f"mass-weighted mean temperature {_fmt(result.mean_temperature)} "
        f"({result.mean_temperature * units.TEMPERATURE:.1f} K), mean density "
        f"{_fmt(result.mean_density)}"
        + (f" ({result.mean_density * density_unit:.4g} kg m⁻³)." if density_unit else "."),
        "",
        "Densities in scaled units" + (" (1 = 562 kg m⁻³)" if density_unit else "")
        + "; SE is a bootstrap standard error of the particle densities, which are "
        "correlated over the kernel support, so the true uncertainty is larger.",
        "",
        *_phase_rows(result),
        "",
    ]
    if split.two_phase:
        lines += [
            f"- Vapour/liquid threshold: ρ = {_fmt(split.threshold)} (the valley of the "
            f"smoothed log-density histogram, depth ratio {split.valley:.2f}).",
            f"- Liquid fraction: {split.liquid_mass_fraction:.3f} by mass, "
            f"{split.liquid_volume_fraction:.3f} by volume (sum of m/ρ over the particles)"
            + (f", {result.shape.liquid_fraction:.3f} of the interpolated field above its mid "
               f"density {_fmt(result.shape.threshold)}" if result.shape is not None else "")
            + ".",
        ]
        vapour_field, liquid_field = analysis.field_phase_densities(result.grid, split)
        lines.append(f"- Interpolated field (volume averages, medians over the grid cells on "
                     f"either side of the threshold): vapour {_fmt(vapour_field)}, liquid "
                     f"{_fmt(liquid_field)}.")
        if result.comparison is not None:
            comp = result.comparison
            lever = ((result.mean_density - comp.rho_v_theory)
                     / (comp.rho_l_theory - comp.rho_v_theory))
            lines.append(f"- Lever rule with the binodal densities: liquid volume fraction "
                         f"{lever:.3f}.")
    else:
        lines.append(f"- One phase: the smoothed density histogram has no valley deeper than "
                     f"half its peak (depth ratio {split.valley:.2f}).")
    if result.shape is not None:
        details = str(result.shape).split(": ", 1)[-1]
        lines.append(f"- Shape of the liquid: **{result.shape.kind}**; {details}.")
    if result.slab is not None:
        lines.append(f"- Slab profile fit: {result.slab}.")
    lines += [f"- {note[0].upper()}{note[1:]}." for note in result.notes]
    return lines


def write_report(run_path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None
                 ) -> Path:
    """Write ``<out_dir>/<run stem>_report.md`` and its figures; return the report's path.

    ``out_dir`` defaults to the run file's folder.  The figures are the PNGs of
    :func:`vdwsph.runplots.write_figures`, named ``<run stem>_<figure>.png``.
    """
    run_path = Path(run_path)
    outdir = Path(out_dir) if out_dir is not None else run_path.parent
    outdir.mkdir(parents=True, exist_ok=True)
    with RunFile(run_path) as run:
        if run.n_frames == 0:
            raise ValueError(f"{run_path}: the run file holds no frames")
        skipped: list[tuple[str, str]] = []
        figures = runplots.write_figures(run, outdir,
                                         on_skip=lambda name, why: skipped.append((name, why)))
        log = run.log()
        scene_text = run.scene_text
        attrs = run.attrs
        n_frames, last_step, last_time = run.n_frames, int(run.steps[-1]), float(run.times[-1])
        n, dim = run.mass.size, len(run.frame(0)["box"])
        box_edges = run.frame(-1)["box"]
    try:
        scene: Scene | None = parse_scene(scene_text, source=str(run_path))
    except SceneError:
        scene = None
    try:
        result: analysis.RunAnalysis | None = analysis.analyse_run(run_path)
    except ValueError as exc:  # too few particles to tell phases apart
        result, why_not = None, str(exc)
    box = " × ".join(f"{b:g}" for b in (result.box if result is not None else box_edges))
    lines = [
        f"# Run report: {run_path.name}",
        "",
        f"- Run file: `{run_path.name}`, written by vdwsph {attrs.get('vdwsph_version', '?')} "
        f"on {attrs.get('created', '?')}.",
        f"- {n} particles in {dim}D, box {box} (scaled length; 1 = "
        f"{units.LENGTH * 1e9:g} nm), {n_frames} frames up to step {last_step} "
        f"(t = {_fmt(last_time)} ns).",
        "",
        "## Figures",
        "",
    ]
    for path in figures:
        name = path.stem.removeprefix(f"{run_path.stem}_")
        rel = Path(os.path.relpath(path, outdir)).as_posix()
        lines += [f"![{name}]({rel})", "", _CAPTIONS.get(name, ""), ""]
    for name, why in skipped:
        lines += [f"The {name} figure cannot be drawn from this run file: {why.rstrip('.')}.",
                  ""]
    phases = (_analysis_section(result) if result is not None else
              [f"- No phase analysis for this run file: {why_not.rstrip('.')}."])
    lines += ["## Phase analysis against theory", "", *phases, "",
              "## Conservation", "", *conservation_summary(log, scene), "",
              "## Scene", "", "```toml", scene_text.rstrip("\n"), "```", ""]
    target = outdir / f"{run_path.stem}_report.md"
    target.write_text("\n".join(lines), encoding="utf-8")
    return target
