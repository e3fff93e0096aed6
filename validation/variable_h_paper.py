"""The paper's 3D quench with a variable smoothing length (issue 19, item 4).

``python -m validation.variable_h_paper [--steps N] [--eta 2.0] [--box L] [--h-min H]
[--out DIR]``

The bundled ``quench`` scene (1000 particles, mass 0.4, periodic cube of side
10, 50 steps at T = 1.5 then the quench to T = 0.5) run with
``numerics.smoothing = "adaptive"``, against the same scene with fixed h:
the vapour and liquid densities by :func:`vdwsph.analysis.phase_split`
(summation densities, median and histogram peak), the largest density, the
far vapour as mass per volume (particles with rho < the split threshold,
counted per box volume outside the liquid's share, a rough measure in a box
this small), against the binodal at T = 0.5; and the time per step of both.
``--box L`` runs the same protocol in a cube of side L with L^3 particles (the
same mean density, spacing and mass), so that the vapour's long support fits
the minimum image (a resolved vapour at T = 0.5 needs L >= 2 H_v);
``--h-min`` clamps h from below (the liquid then keeps that fixed h).
Writes ``variable_h_paper[_L<box>].json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks.machine import machine_info
from vdwsph import analysis, thermo
from vdwsph.fluid import water
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import load_scene


def run(adaptive: bool, steps: int, eta: float, box: float = 10.0, h_min: float | None = None,
        backend: str = "cython", threads: int = 1, extra: tuple[str, ...] = ()
        ) -> dict[str, object]:
    overrides = [f"numerics.backend={backend}", f"numerics.threads={threads}",
                 f"stage.2.steps={steps}", *extra]
    if box != 10.0:
        overrides += [f"domain.box={box}", f"particles.count={round(box) ** 3}"]
    if adaptive:
        overrides += ["numerics.smoothing='adaptive'", f"numerics.eta={eta}"]
        if h_min is not None:
            overrides.append(f"numerics.h_min={h_min}")
    scene = load_scene("quench", overrides=overrides)
    sim = simulation_from_scene(scene)
    t0 = time.perf_counter()
    sim.run(scene.total_steps)
    per_step = (time.perf_counter() - t0) / scene.total_steps
    f = sim.fields()
    split = analysis.phase_split(f.rho, sim.state.m, seed=0)
    out: dict[str, object] = {
        "adaptive": adaptive, "eta": eta if adaptive else None, "steps": scene.total_steps,
        "box": box, "n": sim.state.n, "h_min": h_min if adaptive else None,
        "seconds_per_step": per_step, "max_density": float(f.rho.max()),
        "two_phase": split.two_phase, "threshold": split.threshold,
    }
    if split.two_phase:
        liquid = f.rho >= split.threshold
        out |= {"vapour_median": split.vapour.median, "liquid_median": split.liquid.median,
                "liquid_peak": split.liquid.peak,
                "vapour_particles": int((~liquid).sum()),
                "liquid_volume_share": float(np.sum(sim.state.m[liquid] / f.rho[liquid])
                                             / np.prod(sim.state.box))}
        vapour_volume = np.prod(sim.state.box) * (1 - out["liquid_volume_share"])
        out["vapour_mass_density"] = float(sim.state.m[~liquid].sum() / vapour_volume)
    if f.h is not None:
        out["h_range"] = [float(f.h.min()), float(f.h.max())]
        out["clamped_at_h_max"] = int(np.sum(f.h >= sim.model.h_max * (1 - 1e-9)))
    return out


def _label(r: dict[str, object]) -> str:
    if not r["adaptive"]:
        return "fixed"
    clamp = f", h_min = {r['h_min']:g}" if r["h_min"] is not None else ""
    return f"adaptive, eta = {r['eta']:g}{clamp}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m validation.variable_h_paper")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--eta", type=float, default=2.0)
    p.add_argument("--box", type=float, default=10.0)
    p.add_argument("--h-min", type=float, default=None)
    p.add_argument("--backend", default="cython")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="further scene overrides for both runs (as sph-run --set)")
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = p.parse_args(argv)
    rho_v, rho_l, _ = thermo.binodal(water(), 0.5)
    runs = [run(adaptive, args.steps, args.eta, args.box, args.h_min, args.backend,
                args.threads, tuple(args.set)) for adaptive in (True, False)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "variable_h_paper" if args.box == 10.0 else f"variable_h_paper_L{args.box:g}"
    doc = {"machine": machine_info(), "binodal": [rho_v, rho_l], "overrides": args.set,
           "runs": runs}
    (out / f"{stem}.json").write_text(json.dumps(doc, indent=1))
    lines = ["# The paper's quench with variable h", "",
             f"Binodal at T = 0.5: vapour {rho_v:.4f}, liquid {rho_l:.4f}.  Cube of side "
             f"{args.box:g}, {runs[0]['n']} particles, {args.backend} on {args.threads} "
             f"thread(s); overrides: {' '.join(args.set) or 'none'}.", "",
             "| smoothing | steps | s/step | max rho | liquid median | liquid peak | "
             "vapour median (SPH) | vapour mass/volume | vapour particles | h range |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(
            f"| {_label(r)} | "
            f"{r['steps']} | {r['seconds_per_step']:.3f} | {r['max_density']:.3f} | "
            f"{r.get('liquid_median', float('nan')):.3f} | "
            f"{r.get('liquid_peak', float('nan')):.3f} | "
            f"{r.get('vapour_median', float('nan')):.4f} | "
            f"{r.get('vapour_mass_density', float('nan')):.4f} | "
            f"{r.get('vapour_particles', '')} | {r.get('h_range', '')} |")
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
