"""Checks of a validation case, and the report: JSON per case, one Markdown report.

A case reuses the benchmark suite's :class:`benchmarks.record.Result` (tables,
notes, figures, JSON) and adds :class:`Check` rows: a measured value, the
theory it is compared with, and the tolerance it must meet.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.record import (
    Context,
    Result,
    Table,
    _cell,
    _plain,
    markdown_table,
    save_figure,
    saved_figure,
)

__all__ = [
    "LEVELS",
    "Context",
    "Check",
    "CaseResult",
    "Table",
    "save_figure",
    "saved_figure",
    "case_document",
    "write_case_json",
    "read_cases",
    "write_report",
]

LEVELS = ("test", "quick", "full")
"""``test``: the reduced form of the fast tests (seconds); ``quick``: minutes; ``full``."""


@dataclass
class Check:
    """One comparison with theory.

    ``passed`` is |measured - expected| <= tolerance (absolute), or
    <= tolerance * |expected| when ``relative``.  ``detail`` says where the
    theory value comes from.
    """

    name: str
    measured: float
    expected: float
    tolerance: float
    relative: bool = True
    unit: str = ""
    detail: str = ""

    @property
    def error(self) -> float:
        """measured - expected, relative to |expected| when ``relative``."""
        diff = self.measured - self.expected
        return diff / abs(self.expected) if self.relative else diff

    @property
    def passed(self) -> bool:
        return math.isfinite(self.measured) and abs(self.error) <= self.tolerance

    def describe(self) -> str:
        kind = "relative" if self.relative else "absolute"
        return (f"{self.name}: measured {self.measured:.6g}, theory {self.expected:.6g}, "
                f"{kind} error {self.error:.3g} (tolerance {self.tolerance:.3g})")


@dataclass
class CaseResult(Result):
    """A benchmark-style result with checks against theory."""

    checks: list[Check] = field(default_factory=list)

    def check(self, name: str, measured: float, expected: float, tolerance: float,
              relative: bool = True, unit: str = "", detail: str = "") -> Check:
        """Record a comparison; returns it."""
        c = Check(name, float(measured), float(expected), float(tolerance), relative, unit,
                  detail)
        self.checks.append(c)
        return c

    @property
    def passed(self) -> bool:
        return self.status == "ok" and all(c.passed for c in self.checks)

    def failures(self) -> list[str]:
        """Descriptions of the checks that failed (for test assertions)."""
        return [c.describe() for c in self.checks if not c.passed]


def _checks_table(checks: list[dict[str, Any]]) -> Table:
    t = Table("Checks against theory",
              ["check", "measured", "theory", "error", "tolerance", "kind", "pass"])
    for c in checks:
        t.add(c["name"], c["measured"], c["expected"], c["error"], c["tolerance"],
              "relative" if c["relative"] else "absolute", c["passed"])
    return t


def case_document(result: CaseResult, machine: dict[str, Any]) -> dict[str, Any]:
    """The JSON-ready record of a case."""
    return _plain({
        "schema": "vdwsph-validation/1",
        "name": result.name,
        "title": result.title,
        "level": result.level,
        "status": result.status,
        "passed": result.passed,
        "error": result.error,
        "elapsed_s": result.elapsed_s,
        "machine": machine,
        "parameters": result.parameters,
        "headline": result.headline,
        "checks": [asdict(c) | {"error": c.error, "passed": c.passed} for c in result.checks],
        "tables": [{"title": t.title, "columns": t.columns, "rows": t.rows}
                   for t in result.tables],
        "notes": result.notes,
        "figures": result.figures,
    })


def write_case_json(result: CaseResult, machine: dict[str, Any], out: Path) -> Path:
    """Write ``<out>/<name>.json``; returns its path."""
    path = out / f"{result.name}.json"
    path.write_text(json.dumps(case_document(result, machine), indent=1) + "\n")
    return path


def read_cases(out: Path, order: list[str]) -> list[dict[str, Any]]:
    """The case documents in ``out``, in ``order`` (cases without a JSON file are left out)."""
    docs = []
    for name in order:
        path = out / f"{name}.json"
        if path.exists():
            docs.append(json.loads(path.read_text()))
    return docs


def write_report(docs: list[dict[str, Any]], out: Path) -> Path:
    """Write ``<out>/report.md`` from case documents: an overview, then each case in full.

    Cases may come from separate invocations (``--only``): each records its
    own machine line, date and level.
    """
    lines = ["# vdwsph validation report", "",
             "Regenerate with `python -m validation` (all cases) or "
             "`python -m validation --only NAME` (one case; the report is rebuilt from every "
             "case's JSON in the folder).", "", "## Overview", ""]
    overview = Table("Cases", ["case", "level", "checks passed", "status", "date (UTC)",
                               "load at start", "time (s)"])
    for d in docs:
        n_ok = sum(c["passed"] for c in d["checks"])
        overview.add(d["name"], d["level"], f"{n_ok}/{len(d['checks'])}", d["status"],
                     d["machine"].get("date_utc"), d["machine"].get("load_average_1min_at_start"),
                     d["elapsed_s"])
    lines += [markdown_table(overview), ""]
    if docs:
        machine = {k: v for k, v in docs[0]["machine"].items()
                   if k not in ("date_utc", "load_average_1min_at_start")}
        lines += [f"- {key}: {_cell(value)}" for key, value in machine.items()] + [""]
    for d in docs:
        lines += [f"## {d['title']} (`{d['name']}`)", "",
                  f"status {d['status']}, level {d['level']}, {d['elapsed_s']:.1f} s", ""]
        if d["error"]:
            lines += ["```", d["error"].strip(), "```", ""]
        if d["headline"]:
            lines += [f"- {key}: {_cell(value)}" for key, value in d["headline"].items()] + [""]
        if d["checks"]:
            lines += [markdown_table(_checks_table(d["checks"])), ""]
            lines += [f"- {c['name']}: {c['detail']}" for c in d["checks"] if c["detail"]] + [""]
        for t in d["tables"]:
            lines += [f"**{t['title']}**", "",
                      markdown_table(Table(t["title"], t["columns"], t["rows"])), ""]
        for note in d["notes"]:
            lines += [f"> {note}", ""]
        for fig in d["figures"]:
            lines += [f"![{fig}]({fig})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
