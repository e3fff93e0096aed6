"""``python -m benchmarks [--quick] [--only NAME,...] [--out DIR]``: run the benchmark suite.

Writes ``<name>.json`` for each benchmark as soon as it finishes and
``summary.md`` (every table, plots linked) after each, so an interrupted
suite keeps what it measured; the summary keeps the sections of benchmarks
run before (from their JSON files in the folder), each dated.  A benchmark
that fails is recorded with status "error" and its traceback; the others
still run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import traceback
from pathlib import Path

from benchmarks import BENCHMARKS
from benchmarks.machine import machine_info
from benchmarks.record import Context, Result, write_json, write_summary

REPEATS = {"smoke": 2, "quick": 3, "full": 5}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="small sizes: a few minutes in all")
    p.add_argument("--smoke", action="store_true",
                   help="tiny sizes that only exercise the machinery (numbers mean nothing)")
    p.add_argument("--only", default="", metavar="NAME,...",
                   help="comma-separated benchmarks to run: " + ", ".join(BENCHMARKS))
    p.add_argument("--out", default=str(Path(__file__).parent / "results"),
                   help="output folder (default: benchmarks/results)")
    p.add_argument("--repeats", type=int, help="repeats of each timing (default 5, quick 3)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages")
    return p


def select(only: str) -> list[str]:
    """Benchmark names from a comma-separated list (all when empty); ValueError if unknown."""
    names = [n.strip() for n in only.split(",") if n.strip()] or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise ValueError(f"unknown benchmark(s) {', '.join(unknown)}; "
                         f"choose from {', '.join(BENCHMARKS)}")
    return names


def run_one(name: str, ctx: Context) -> Result:
    """Run benchmark ``name``; a failure becomes a Result with status "error"."""
    t0 = time.perf_counter()
    try:
        module = importlib.import_module(BENCHMARKS[name])
        result = module.run(ctx)
    except Exception:  # a failed benchmark must not stop the suite
        result = Result(name, name, status="error", error=traceback.format_exc())
        ctx.log(f"{name} failed:\n{result.error}")
    result.name = name
    result.level = ctx.level
    result.elapsed_s = time.perf_counter() - t0
    return result


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns 0 when every benchmark ran (or was skipped), 1 otherwise."""
    args = _parser().parse_args(argv)
    try:
        names = select(args.only)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    level = "smoke" if args.smoke else "quick" if args.quick else "full"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(level, out, args.repeats or REPEATS[level], verbose=not args.quiet)
    machine = machine_info()
    machine["suite_level"] = level
    results: list[Result] = []
    for name in names:
        ctx.log(f"--- {name} ({level})")
        result = run_one(name, ctx)
        results.append(result)
        write_json(result, machine, out)
        write_summary(results, machine, out, order=list(BENCHMARKS))
        ctx.log(f"--- {name}: {result.status} in {result.elapsed_s:.1f} s")
    return 0 if all(r.status != "error" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
