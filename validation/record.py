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

from benchmarks.record import Context, Result, Table, _cell, _plain, markdown_table, save_figure

__all__ = [
    "LEVELS",
    "Context",
    "Check",
    "CaseResult",
    "Table",
    "save_figure",
    "write_case_json",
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


def _checks_table(checks: list[Check]) -> Table:
    t = Table("Checks against theory",
              ["check", "measured", "theory", "error", "tolerance", "kind", "pass"])
    for c in checks:
        t.add(c.name, c.measured, c.expected, c.error, c.tolerance,
              "relative" if c.relative else "absolute", c.passed)
    return t


def write_case_json(result: CaseResult, machine: dict[str, Any], out: Path) -> Path:
    """Write ``<out>/<name>.json``; returns its path."""
    doc = {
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
    }
    path = out / f"{result.name}.json"
    path.write_text(json.dumps(_plain(doc), indent=1) + "\n")
    return path


def write_report(results: list[CaseResult], machine: dict[str, Any], out: Path) -> Path:
    """Write ``<out>/report.md``: an overview of every check, then each case in full."""
    lines = ["# vdwsph validation report", ""]
    lines += [f"- {key}: {_cell(value)}" for key, value in machine.items()]
    lines += ["", "## Overview", ""]
    overview = Table("Cases", ["case", "level", "checks passed", "status", "time (s)"])
    for r in results:
        n_ok = sum(c.passed for c in r.checks)
        overview.add(r.name, r.level, f"{n_ok}/{len(r.checks)}", r.status, r.elapsed_s)
    lines += [markdown_table(overview), ""]
    for r in results:
        lines += [f"## {r.title} (`{r.name}`)", "",
                  f"status {r.status}, level {r.level}, {r.elapsed_s:.1f} s", ""]
        if r.error:
            lines += ["```", r.error.strip(), "```", ""]
        if r.headline:
            lines += [f"- {key}: {_cell(value)}" for key, value in r.headline.items()] + [""]
        if r.checks:
            lines += [markdown_table(_checks_table(r.checks)), ""]
            lines += [f"- {c.name}: {c.detail}" for c in r.checks if c.detail] + [""]
        for t in r.tables:
            lines += [f"**{t.title}**", "", markdown_table(t), ""]
        for note in r.notes:
            lines += [f"> {note}", ""]
        for fig in r.figures:
            lines += [f"![{fig}]({fig})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
