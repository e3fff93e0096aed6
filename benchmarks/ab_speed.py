"""Speed of two installs of vdwsph compared in one sitting, their runs taking turns.

A change of the engine that must not cost speed is measured by running the
same cases with the old and the new install alternately, so that both see
the same spells of a noisy machine, and comparing each case's best block:

    python -m benchmarks.ab_speed --a OLD_PYTHON:OLD_TREE --b NEW_PYTHON:NEW_TREE \
        --rounds 6 --out benchmarks/results/ab_speed

Each install runs in its own process from its own source tree (so each uses
its own API), through the scene API only.  The cases:

- ``peer``: the peer problem of benchmarks/peer.py (LAMMPS's sph/idealgas as a
  scene: a = b = M = 0, no viscosity or conduction, Monaghan alpha = 0.1,
  8000 particles of mass 0.4 at density 1, h = 2, cell list, kick-drift-kick,
  dt = 1e-4), 1 and 2 threads;
- ``paper``: the paper's 3D quench (the bundled ``quench`` scene with the
  paper's fixed step), 2 threads.

Both on the Fortran and the Cython backend.  A round runs every case once
per install (A then B, then B then A in the next round); a case's block is
``steps`` steps after a warm-up.  The table gives each install's best and
median ms per step and the ratio B/A of the bests.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import textwrap
from pathlib import Path

PEER = """
[domain]
dimension = 3
box = 20.0
boundary = "periodic"
[fluid]
preset = "custom"
a = 0.0
b = 0.0
M = 0.0
k_b = {k_b}
c_v = {c_v}
eta = 0.0
eta_v = 0.0
conductivity = 0.0
[particles]
init = "lattice"
count = 8000
mass = 0.4
jitter = 0.1
seed = 1
temperature = 1.0
[numerics]
h = 2.0
H = 2.5                    # unused: without cohesion the model's cutoff is h
dt = 1e-4
integrator = "{kdk}"
neighbours = "cells"
skin = 0.3
backend = "{backend}"
threads = {threads}
hard_collision = 0.0
av_alpha = 0.1
[[stage]]
steps = 100000
"""

# Runs inside the install under test: prints one JSON line of block times (s).
CHILD = textwrap.dedent("""
    import json, sys, time, warnings
    warnings.simplefilter("ignore")
    import vdwsph
    from vdwsph import integrate, load_scene, simulation_from_scene, water
    from vdwsph.scene import parse_scene
    case, backend, threads, steps, blocks = sys.argv[1:6]
    threads, steps, blocks = int(threads), int(steps), int(blocks)
    kdk = "kick_drift_kick" if "kick_drift_kick" in integrate.INTEGRATORS else "verlet"
    if case == "peer":
        w = water()
        text = sys.stdin.read().format(k_b=w.k_b, c_v=w.k_b / 0.4, kdk=kdk,
                                       backend=backend, threads=threads)
        scene = parse_scene(text, "peer.toml")
    else:
        scene = load_scene("quench", [f"numerics.backend='{backend}'",
                                      f"numerics.threads={threads}",
                                      "numerics.adaptive_dt=false"])
    sim = simulation_from_scene(scene)
    sim.run(10)
    times = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        sim.run(steps)
        times.append(time.perf_counter() - t0)
    print(json.dumps({"block_s": times, "steps": steps}))
""")

CASES = [("peer", "fortran", 1), ("peer", "fortran", 2), ("peer", "cython", 1),
         ("peer", "cython", 2), ("paper", "fortran", 2), ("paper", "cython", 2)]


def _run(install: tuple[str, str], case: str, backend: str, threads: int, steps: int,
         blocks: int) -> list[float]:
    python, tree = install
    out = subprocess.run([python, "-c", CHILD, case, backend, str(threads), str(steps),
                          str(blocks)], input=PEER, capture_output=True, text=True, cwd=tree,
                         check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{python} {case} {backend} {threads}: {out.stderr[-2000:]}")
    data = json.loads(out.stdout.strip().splitlines()[-1])
    return [t / data["steps"] * 1e3 for t in data["block_s"]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--a", required=True, help="PYTHON:TREE of the baseline install")
    p.add_argument("--b", required=True, help="PYTHON:TREE of the install under test")
    p.add_argument("--rounds", type=int, default=6)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--blocks", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/ab_speed"))
    p.add_argument("--only", default="", metavar="CASE-BACKEND-THREADS,...",
                   help="run only these cases, e.g. paper-fortran-2")
    args = p.parse_args(argv)
    cases = [c for c in CASES if not args.only
             or f"{c[0]}-{c[1]}-{c[2]}" in args.only.split(",")]
    installs = {"A": tuple(args.a.split(":", 1)), "B": tuple(args.b.split(":", 1))}
    ms: dict[tuple[str, str, str, int], list[float]] = {}
    for r in range(args.rounds):
        order = "AB" if r % 2 == 0 else "BA"
        for case, backend, threads in cases:
            for who in order:
                got = _run(installs[who], case, backend, threads, args.steps, args.blocks)
                ms.setdefault((who, case, backend, threads), []).extend(got)
            a, b = (min(ms[(w, case, backend, threads)]) for w in "AB")
            print(f"round {r + 1} {case:5s} {backend:7s} {threads}t  A {a:8.3f}  "
                  f"B {b:8.3f} ms/step  B/A {b / a:.3f}", flush=True)
    rows = []
    for case, backend, threads in cases:
        a, b = ms[("A", case, backend, threads)], ms[("B", case, backend, threads)]
        rows.append({"case": case, "backend": backend, "threads": threads,
                     "A best ms/step": min(a), "A median": statistics.median(a),
                     "B best ms/step": min(b), "B median": statistics.median(b),
                     "B/A best": min(b) / min(a),
                     "B/A median": statistics.median(b) / statistics.median(a),
                     "blocks each": len(a)})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(
        {"a": args.a, "b": args.b, "rounds": args.rounds, "steps": args.steps,
         "rows": rows}, indent=1))
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        lines.append("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v)
                                       for v in row.values()) + " |")
    args.out.with_suffix(".md").write_text(
        f"# Speed of B against A, alternating ({args.rounds} rounds)\n\n"
        f"A: `{args.a}`  \nB: `{args.b}`\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
