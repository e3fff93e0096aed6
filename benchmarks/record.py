"""Results of a benchmark, and how they are written: JSON per benchmark, one Markdown summary.

Every ``<name>.json`` has the same top-level keys (:data:`JSON_KEYS`):
``schema``, ``name``, ``title``, ``level`` ("smoke", "quick" or "full"),
``status`` ("ok", "skipped" or "error"), ``error``, ``date_utc``,
``elapsed_s``, ``machine``, ``parameters``, ``headline`` (the few numbers
that matter), ``tables`` (each ``{"title", "columns", "rows"}``), ``notes``
and ``figures`` (PNG file names next to the JSON).
"""

from __future__ import annotations

import datetime
import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "SCHEMA",
    "JSON_KEYS",
    "LEVELS",
    "Context",
    "Table",
    "Result",
    "write_json",
    "read_result",
    "write_summary",
    "markdown_table",
    "save_figure",
]

SCHEMA = "vdwsph-benchmark/1"
JSON_KEYS = (
    "schema", "name", "title", "level", "status", "error", "date_utc", "elapsed_s", "machine",
    "parameters", "headline", "tables", "notes", "figures",
)
LEVELS = ("smoke", "quick", "full")


@dataclass
class Context:
    """What a benchmark is asked to do: the size ``level``, the output folder, repeats.

    ``smoke`` runs tiny sizes only to exercise the machinery (its numbers mean
    nothing); ``quick`` is the few-minute suite; ``full`` the hour-long one.
    """

    level: str
    out: Path
    repeats: int
    verbose: bool = True

    def log(self, message: str) -> None:
        if self.verbose:
            stamp = datetime.datetime.now(datetime.UTC).strftime("%H:%M:%S")
            print(f"[{stamp}] {message}", file=sys.stderr, flush=True)

    def pick(self, sizes: dict[str, Any]) -> Any:
        """The entry of ``sizes`` for this level."""
        return sizes[self.level]


@dataclass
class Table:
    """A table of results: column names and rows of numbers or strings."""

    title: str
    columns: list[str]
    rows: list[list[Any]] = field(default_factory=list)

    def add(self, *row: Any) -> None:
        if len(row) != len(self.columns):
            raise ValueError(f"row of {len(row)} values for {len(self.columns)} columns")
        self.rows.append(list(row))


@dataclass
class Result:
    """Everything one benchmark reports."""

    name: str
    title: str
    parameters: dict[str, Any] = field(default_factory=dict)
    headline: dict[str, Any] = field(default_factory=dict)
    tables: list[Table] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    status: str = "ok"
    error: str | None = None
    elapsed_s: float = 0.0
    level: str = "full"

    def table(self, title: str, columns: Sequence[str]) -> Table:
        """A new table appended to the result."""
        t = Table(title, list(columns))
        self.tables.append(t)
        return t


def _plain(value: Any) -> Any:
    """JSON-ready value: NumPy scalars and arrays become Python ones, NaN/inf become None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(result: Result, machine: dict[str, Any], out: Path) -> Path:
    """Write ``<out>/<name>.json``; returns its path."""
    doc = {
        "schema": SCHEMA,
        "name": result.name,
        "title": result.title,
        "level": result.level,
        "status": result.status,
        "error": result.error,
        "date_utc": machine.get("date_utc"),
        "elapsed_s": result.elapsed_s,
        "machine": machine,
        "parameters": result.parameters,
        "headline": result.headline,
        "tables": [{"title": t.title, "columns": t.columns, "rows": t.rows}
                   for t in result.tables],
        "notes": result.notes,
        "figures": result.figures,
    }
    path = out / f"{result.name}.json"
    path.write_text(json.dumps(_plain(doc), indent=1) + "\n")
    return path


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return "-"
        if v == 0:
            return "0"
        if 1e-3 <= abs(v) < 1e5:
            return f"{v:.4g}"
        return f"{v:.3e}"
    return str(value).replace("|", "\\|")


def markdown_table(table: Table) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(c.replace("|", "\\|") for c in table.columns) + " |",
             "|" + "|".join("---" for _ in table.columns) + "|"]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in table.rows]
    return "\n".join(lines)


def _headline_lines(headline: dict[str, Any]) -> list[str]:
    return [f"- {key}: {_cell(value)}" for key, value in headline.items()]


def read_result(path: Path) -> tuple[Result, dict[str, Any]] | None:
    """The result and machine of a ``<name>.json`` that :func:`write_json` wrote (else None)."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        return None
    result = Result(doc["name"], doc["title"], doc.get("parameters") or {},
                    doc.get("headline") or {},
                    [Table(t["title"], t["columns"], t["rows"]) for t in doc.get("tables", [])],
                    doc.get("notes") or [], doc.get("figures") or [], doc.get("status", "ok"),
                    doc.get("error"), doc.get("elapsed_s") or 0.0, doc.get("level", "full"))
    return result, doc.get("machine") or {}


def write_summary(results: list[Result], machine: dict[str, Any], out: Path,
                  order: Sequence[str] = ()) -> Path:
    """Write ``<out>/summary.md``: the machine, every headline, table and figure.

    The benchmarks of this run come with ``machine``; those of earlier runs
    whose ``<name>.json`` is in ``out`` are kept (a run of a few benchmarks
    does not drop the others), each section with the date and load of its own
    run.  Sections follow ``order`` (the suite's), then the rest by name.
    """
    runs: dict[str, tuple[Result, dict[str, Any]]] = {}
    for path in sorted(out.glob("*.json")):
        earlier = read_result(path)
        if earlier is not None and earlier[0].name == path.stem:
            runs[path.stem] = earlier
    runs.update({r.name: (r, machine) for r in results})
    rank = {name: k for k, name in enumerate(order)}
    names = sorted(runs, key=lambda n: (rank.get(n, len(rank)), n))
    lines = ["# vdwsph benchmarks", "",
             "The machine of the latest run; each section names the date and the load of "
             "its own run.", ""]
    lines += [f"- {key}: {_cell(value)}" for key, value in machine.items()]
    lines.append("")
    for name in names:
        r, m = runs[name]
        when = m.get("date_utc") or "date unknown"
        load = m.get("load_average_1min_at_start")
        lines += [f"## {r.title} (`{r.name}`)", "",
                  f"status {r.status}, level {r.level}, {r.elapsed_s:.1f} s; run {when}"
                  + ("" if load is None else f", load {_cell(load)} at its start"), ""]
        if r.error:
            lines += ["```", r.error.strip(), "```", ""]
        if r.headline:
            lines += _headline_lines(r.headline) + [""]
        for t in r.tables:
            lines += [f"**{t.title}**", "", markdown_table(t), ""]
        for note in r.notes:
            lines += [f"> {note}", ""]
        for fig in r.figures:
            lines += [f"![{fig}]({fig})", ""]
    path = out / "summary.md"
    path.write_text("\n".join(lines))
    return path


@contextmanager
def saved_figure(path: Path, nrows: int = 1, ncols: int = 1,
                 **subplots: Any) -> Iterator[tuple[Any, Any]]:
    """A new figure and its axes (``plt.subplots``); laid out and saved to ``path`` on exit.

    The figure is closed whether or not drawing succeeded; it is saved only if
    it did.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, **subplots)
    try:
        yield fig, axes
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def save_figure(out: Path, name: str, draw: Callable[[Any], None],
                size: tuple[float, float] = (6.4, 4.4)) -> str:
    """Draw with ``draw(ax)`` on a new figure and save ``<out>/<name>.png``; returns the name."""
    with saved_figure(out / f"{name}.png", figsize=size) as (_, ax):
        draw(ax)
    return f"{name}.png"
