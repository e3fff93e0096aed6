"""``python -m validation [--quick] [--only NAME,...] [--out DIR]``: run the validation suite.

Writes ``<name>.json`` for each case as soon as it finishes and rebuilds
``report.md`` from every case's JSON in the folder after each, so an
interrupted suite keeps what it measured and cases can be rerun one at a time.  A case that
raises is recorded with status "error" and its traceback; the others still
run.  The exit status is 0 when every check of every case passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path

from benchmarks.machine import machine_info
from validation import CASES, runner
from validation.record import CaseResult, Context, read_cases, write_case_json, write_report


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m validation", description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="reduced sizes: minutes in all")
    p.add_argument("--test", action="store_true",
                   help="the reduced forms the fast tests run (seconds per case)")
    p.add_argument("--only", default="", metavar="NAME,...",
                   help="comma-separated cases to run: " + ", ".join(CASES))
    p.add_argument("--out", default=str(Path(__file__).parent / "results"),
                   help="output folder (default: validation/results)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages")
    return p


def select(only: str) -> list[str]:
    """Case names from a comma-separated list (all when empty); ValueError if unknown."""
    names = [n.strip() for n in only.split(",") if n.strip()] or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise ValueError(f"unknown case(s) {', '.join(unknown)}; choose from {', '.join(CASES)}")
    return names


def run_case(name: str, ctx: Context) -> CaseResult:
    """Run case ``name``; an exception becomes a CaseResult with status "error"."""
    t0 = time.perf_counter()
    try:
        result = runner(name)(ctx)
    except Exception:  # a failed case must not stop the suite
        result = CaseResult(name, name, status="error", error=traceback.format_exc())
        ctx.log(f"{name} failed:\n{result.error}")
    result.name = name
    result.level = ctx.level
    result.elapsed_s = time.perf_counter() - t0
    return result


def main(argv: list[str] | None = None) -> int:
    """Entry point; 0 when every check passed, 1 when one failed, 2 on bad arguments."""
    args = _parser().parse_args(argv)
    try:
        names = select(args.only)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    level = "test" if args.test else "quick" if args.quick else "full"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(level, out, 1, verbose=not args.quiet)
    machine = machine_info()
    machine["suite_level"] = level
    results: list[CaseResult] = []
    for name in names:
        ctx.log(f"--- {name} ({level})")
        result = run_case(name, ctx)
        results.append(result)
        write_case_json(result, machine, out)
        write_report(read_cases(out, list(CASES)), out)
        n_ok = sum(c.passed for c in result.checks)
        ctx.log(f"--- {name}: {result.status}, {n_ok}/{len(result.checks)} checks passed "
                f"in {result.elapsed_s:.1f} s")
        for failure in result.failures():
            ctx.log(f"    FAILED {failure}")
    return 0 if all(r.passed for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
