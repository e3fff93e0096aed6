"""Hashes of the state after a few steps of every shipped scene, per backend and thread count.

A refactor of the engine that must keep results bit for bit is checked by
running this before and after, with each install, and comparing the JSON:

    python -m benchmarks.result_hashes --steps 20 --out before.json
    python -m benchmarks.result_hashes --steps 20 --out after.json --compare before.json

Each entry is the SHA-256 of x, v and u (float64 bytes) after ``steps``
steps of a scene from ``examples/`` or the bundled scenes, with each
integrator and neighbour search the scene may name, on 1 and 2 threads and
on the Fortran and Cython backends.  Where two hashes differ, the largest
relative difference of the arrays is printed beside them (kept in ``.npz``
files next to the JSON).  Only the public scene API is used, so the script
runs unchanged on old and new installs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

# Small variants that exercise the terms the shipped scenes leave off, on a
# small box so that every case takes seconds.
VARIANTS: dict[str, list[str]] = {
    "plain": [],
    "heun": ["numerics.integrator='heun'", "numerics.adaptive_dt=false"],
    "kdk": ["numerics.integrator='{kdk}'", "numerics.adaptive_dt=false"],
    "no_collisions": ["numerics.hard_collision=0"],
    "variable_h": ["numerics.smoothing='adaptive'"],
    "cells": ["numerics.neighbours='cells'"],
    "av": ["numerics.av_alpha=0.5", "numerics.av_beta=0.5"],
    "wendland_c4": ["numerics.kernel='wendland_c4'"],
}


def _scenes() -> dict[str, Path]:
    from vdwsph import scene as scene_module

    found = {f"examples/{p.name}": p for p in sorted((ROOT / "examples").glob("*.toml"))}
    texts = {p.read_text() for p in found.values()}
    for name in scene_module.bundled_scenes():
        path = scene_module.find_scene(name)
        if path.read_text() not in texts:  # a bundled copy of an example is run once
            found[f"bundled/{name}"] = path
    return found


def _kdk_name() -> str:
    from vdwsph import integrate

    names = getattr(integrate, "INTEGRATORS", {})
    return "kick_drift_kick" if "kick_drift_kick" in names else "verlet"


def _run(path: Path, overrides: list[str], backend: str, threads: int, steps: int
         ) -> dict[str, np.ndarray]:
    from vdwsph import load_scene, simulation_from_scene

    sets = [*overrides, f"numerics.backend='{backend}'", f"numerics.threads={threads}"]
    scene = load_scene(path, sets)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulation_from_scene(scene)
        sim.run(steps)
    s = sim.state
    return {"x": s.x.copy(), "v": s.v.copy(), "u": s.u.copy()}


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in ("x", "v", "u"):
        h.update(np.ascontiguousarray(arrays[key], dtype=np.float64).tobytes())
    return h.hexdigest()


def collect(steps: int, count: int, out: Path) -> dict[str, str]:
    """Run every case; returns {case: hash} and keeps the arrays in ``out``.npz."""
    kdk = _kdk_name()
    hashes, arrays = {}, {}
    for label, path in _scenes().items():
        for vname, sets in VARIANTS.items():
            sets = [s.format(kdk=kdk) for s in sets]
            small = [f"particles.count={count}"] if count else []
            for backend in ("fortran", "cython"):
                for threads in (1, 2):
                    case = f"{label}|{vname}|{backend}|{threads}"
                    try:
                        result = _run(path, small + sets, backend, threads, steps)
                    except Exception:  # a variant the scene cannot take: tried again without
                        try:
                            result = _run(path, sets, backend, threads, steps)
                        except Exception as exc:
                            hashes[case] = f"error: {type(exc).__name__}: {exc}"[:200]
                            continue
                    hashes[case] = _digest(result)
                    for key, a in result.items():
                        arrays[f"{case}|{key}"] = a
                    print(f"{case:70s} {hashes[case][:16]}", flush=True)
    np.savez_compressed(out.with_suffix(".npz"), **arrays)
    return hashes


def compare(new: dict[str, str], old: dict[str, str], new_npz: Path, old_npz: Path) -> int:
    """Print the cases whose hash changed (with their largest relative difference)."""
    a, b = np.load(new_npz), np.load(old_npz)
    changed = 0
    for case in sorted(set(new) | set(old)):
        if new.get(case) == old.get(case):
            continue
        changed += 1
        worst = ""
        for key in ("x", "v", "u"):
            k = f"{case}|{key}"
            if k in a and k in b and a[k].shape == b[k].shape:
                scale = np.maximum(np.abs(b[k]), 1e-300)
                worst += f" {key}:{np.max(np.abs(a[k] - b[k]) / scale):.2e}"
        print(f"CHANGED {case}: {old.get(case, '-')[:16]} -> {new.get(case, '-')[:16]}{worst}")
    same = len(set(new) & set(old)) - changed + len(set(new) ^ set(old))
    print(f"{len(new)} cases, {changed} changed, {same} the same bits")
    return 1 if changed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--count", type=int, default=0,
                        help="particles per scene (0: the scene's own count)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path)
    args = parser.parse_args(argv)
    hashes = collect(args.steps, args.count, args.out)
    args.out.write_text(json.dumps(hashes, indent=1, sort_keys=True))
    if args.compare:
        old = json.loads(args.compare.read_text())
        return compare(hashes, old, args.out.with_suffix(".npz"),
                       args.compare.with_suffix(".npz"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
