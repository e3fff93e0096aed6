"""Study: does a 2D slab reach the binodal from both sides, against the ratio H / h?

``python -m validation.attractor_stiffness`` runs 2D slabs of the attractor case
(validation.attractor: variable h, eta 1.9, h_min 1.2, mass 0.25, slab 8, collisions at
0.35, every particle's temperature held) at T = 0.7 from below and above, for several
H / h on both sides of the ratio at which the liquid's gradient stiffness vanishes
(:func:`vdwsph.interface_theory.stiffness_ratio`, 1.81 at T = 0.7; the same in 2D and 3D
for one kernel shape on both scales).  Each run is stored (and continued when asked for
more steps) in ``<out>/attractor_stiffness_runs``; the table goes to
``<out>/attractor_stiffness_T<T>.json`` and to the terminal.  A few minutes on one core each.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from validation.attractor import SIDES, SlabStart, stored_run
from vdwsph import interface_theory, thermo, water

__all__ = ["RATIOS", "setup", "main"]

TEMPERATURE = 0.7
RATIOS = (1.5, 1.8, 2.0, 2.4)


def setup(ratio: float, side: str, steps: int, T: float = TEMPERATURE) -> SlabStart:
    """The 2D slab of the study with H / h = ``ratio``."""
    return SlabStart(T, side, dim=2, eta=1.9, mass=0.25, slab=8.0, steps=steps, every=100,
                     h_min=1.2, hard=0.35, ratio=ratio, thermostat="local", backend="fortran",
                     threads=1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m validation.attractor_stiffness")
    p.add_argument("--steps", type=int, default=12000)
    p.add_argument("--T", type=float, default=TEMPERATURE)
    p.add_argument("--ratios", type=float, nargs="+", default=list(RATIOS))
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = p.parse_args(argv)
    out = Path(args.out)
    fluid = water()
    rho_l = float(thermo.binodal(fluid, args.T)[1])
    rows = []
    for ratio in args.ratios:
        for side in SIDES:
            s = setup(ratio, side, args.steps, args.T)
            run = stored_run(s, out / "attractor_stiffness_runs", log=lambda _: None)
            h = s.h_min  # the liquid's h: eta (m / rho_l)^(1/2) = 0.83 is clamped there
            k = float(interface_theory.gradient_stiffness(fluid, rho_l, args.T, h, ratio * h, 2))
            m_total = interface_theory.effective_gradient_coefficient(fluid, ratio * h, 2)
            (v, v_err), (l_, l_err) = run.end("vapour_mass"), run.end("liquid_mass")
            rows.append({"H/h": ratio, "side": side, "N": run.n, "steps": run.steps_done,
                         "K(rho_l)/M_total": k / m_total,
                         "vapour / binodal": v, "vapour error": v_err,
                         "liquid / binodal": l_, "liquid error": l_err,
                         "vapour start": run.vapour_mass[0] / s.binodal[0]})
            print(f"H/h {ratio:g} {side:5s}: N {run.n}, vapour {rows[-1]['vapour start']:.3f} -> "
                  f"{v:.3f} +- {v_err:.3f}, liquid {l_:.4f} of the binodal", flush=True)
    ratio_0 = interface_theory.stiffness_ratio(fluid, args.T, 1.2, 2)
    doc = {"temperature": args.T, "stiffness_ratio": ratio_0, "steps": args.steps, "rows": rows}
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"attractor_stiffness_T{args.T:g}.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"K(rho_l) = 0 at H/h = {ratio_0:.3f} (h = 1.2); written {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
