"""Smoke tests of the benchmark suite's machinery (tiny sizes; no timing is ever asserted)."""

from __future__ import annotations

import json
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from benchmarks import BENCHMARKS
from benchmarks.__main__ import main
from benchmarks.neighbour_search import _crossover
from benchmarks.record import (
    JSON_KEYS,
    SCHEMA,
    Result,
    Table,
    markdown_table,
    read_result,
    write_json,
    write_summary,
)
from benchmarks.systems import (
    lattice_state,
    make_model,
    pairs_within,
    paper_fluid,
    set_temperature,
)
from benchmarks.timing import TimedBackend, measure
from vdwsph import backends
from vdwsph.backends import _checks as chk


def test_a_run_of_one_benchmark_keeps_the_others_in_the_summary(tmp_path: Path) -> None:
    machine = {"date_utc": "2026-01-01T00:00:00+00:00", "load_average_1min_at_start": 0.5}
    earlier = Result("alpha", "Alpha benchmark", headline={"x": 1.5})
    earlier.table("Alpha table", ["a", "b"]).add(1, 2.5)
    write_json(earlier, machine, tmp_path)
    (tmp_path / "notes.json").write_text('{"not": "a result"}')
    now = {"date_utc": "2026-02-02T00:00:00+00:00"}
    write_summary([Result("beta", "Beta benchmark", headline={"y": 2.0})], now, tmp_path,
                  order=["beta", "alpha"])
    text = (tmp_path / "summary.md").read_text()
    assert text.index("(`beta`)") < text.index("(`alpha`)")
    assert "run 2026-01-01T00:00:00+00:00, load 0.5 at its start" in text
    assert "**Alpha table**" in text and "| 1 | 2.5 |" in text and "- x: 1.5" in text
    assert "notes" not in text
    assert read_result(tmp_path / "notes.json") is None


def test_smoke_suite_writes_json_tables_and_summary(tmp_path: Path) -> None:
    assert main(["--smoke", "--quiet", "--out", str(tmp_path)]) == 0
    summary = (tmp_path / "summary.md").read_text()
    for name in BENCHMARKS:
        doc = json.loads((tmp_path / f"{name}.json").read_text())
        assert set(doc) == set(JSON_KEYS)
        assert doc["schema"] == SCHEMA and doc["name"] == name and doc["level"] == "smoke"
        assert doc["status"] in ("ok", "skipped"), doc["error"]
        assert doc["machine"]["cpu_model"] and doc["machine"]["logical_cores"] >= 1
        assert doc["machine"]["python"] == sys.version.split()[0]
        assert f"(`{name}`)" in summary
        if doc["status"] == "ok":
            assert doc["tables"] and doc["headline"]
        for table in doc["tables"]:
            assert table["rows"], table["title"]
            assert all(len(row) == len(table["columns"]) for row in table["rows"])
            assert f"**{table['title']}**" in summary
            assert "| " + " | ".join(c.replace("|", "\\|") for c in table["columns"]) + " |" in (
                summary)
        for fig in doc["figures"]:
            assert (tmp_path / fig).stat().st_size > 0


def test_unknown_benchmark_is_refused(tmp_path: Path) -> None:
    assert main(["--smoke", "--quiet", "--only", "paper,nonesuch", "--out", str(tmp_path)]) == 2
    assert not list(tmp_path.iterdir())


def test_failing_benchmark_is_recorded_and_the_rest_still_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    broken = types.ModuleType("benchmarks._broken_for_test")

    def run(ctx):
        raise RuntimeError("deliberate failure")

    broken.run = run
    monkeypatch.setitem(sys.modules, broken.__name__, broken)
    monkeypatch.setitem(BENCHMARKS, "broken", broken.__name__)
    assert main(["--smoke", "--quiet", "--only", "broken,overhead", "--out", str(tmp_path)]) == 1
    doc = json.loads((tmp_path / "broken.json").read_text())
    assert doc["status"] == "error" and "deliberate failure" in doc["error"]
    assert json.loads((tmp_path / "overhead.json").read_text())["status"] == "ok"


def test_measure_calls_the_function_as_documented() -> None:
    calls = []
    t = measure(lambda: calls.append(1), repeats=3, warmup=False)
    assert len(calls) == 3 and t.loops == 1 and t.best <= t.median
    calls.clear()
    t = measure(lambda: calls.append(1), repeats=3, min_sample=1e-3)
    assert len(calls) == 1 + t.repeats * t.loops


def test_timed_backend_replays_the_model_calls_exactly() -> None:
    name = backends.available()[-1]
    tb = TimedBackend(backends.create(name, threads=1), keep_args=True)
    model = make_model(paper_fluid(), tb, method="all_pairs")
    state = set_temperature(lattice_state(10, 0.4), model, 1.5)
    fields = model.evaluate(state)
    assert tb.calls["densities"] == 2 and tb.calls["rates"] == 1  # long_density + evaluate
    acc, dudt = tb.replay("rates")()
    np.testing.assert_array_equal(acc, fields.acc)
    np.testing.assert_array_equal(dudt, fields.dudt)
    assert tb.calls["rates"] == 1  # a replay calls the raw backend, not the counter


def test_timed_backend_wraps_an_instance_and_its_thread_count() -> None:
    be = backends.create("numpy", threads=1)
    tb = TimedBackend(be)
    model = make_model(paper_fluid(), tb, method="all_pairs", threads=2)
    assert model.backend is tb and tb.name == be.name == "numpy"
    assert be.threads == tb.threads == 2  # the model set the wrapped instance's count
    tb.threads = 1
    assert be.threads == 1
    model.evaluate(set_temperature(lattice_state(10, 0.4), model, 1.5))
    assert tb.calls["neighbours"] >= 1 and tb.calls["rates"] == 1 and tb.seconds["rates"] > 0


def test_pairs_within_counts_like_all_pairs() -> None:
    state = lattice_state(10, 0.4)
    be = backends.create("numpy")
    offsets, nbrs = be.neighbours(chk.neighbour_inputs(state.x, state.box, state.periodic, 4.3,
                                                       "all_pairs"))
    d = state.x[:, None, :] - state.x[None, :, :]
    d -= state.box * np.rint(d / state.box)
    r2 = np.einsum("ijk,ijk->ij", d, d)
    brute = int(np.count_nonzero(np.triu(r2 < 4.0, k=1)))
    assert pairs_within(state, offsets, nbrs, 2.0, chunk=1000) == brute


def test_crossover_interpolates_in_log_log() -> None:
    assert _crossover([1000, 8000], [0.5, 2.0]) == pytest.approx(math.sqrt(1000 * 8000))
    assert _crossover([1000, 8000], [0.5, 0.9]) is None
    assert _crossover([1000, 8000], [1.5, 0.9]) is None
    assert _crossover([1000, 8000], [1.5, 3.0]) == "<= 1000"


def test_markdown_table_escapes_pipes() -> None:
    t = Table("t", ["|dE|", "n"])
    t.add("a|b", 3)
    lines = markdown_table(t).splitlines()
    assert all(line.replace("\\|", "").count("|") == 3 for line in lines)


def test_crossover_takes_the_last_upward_crossing() -> None:
    # faster, slower, faster again: the cell list stays faster only beyond the second crossing
    n = _crossover([1000, 2000, 4000, 8000], [0.5, 1.5, 0.8, 3.2])
    assert 4000 < n < 8000


# Modules that may still spell the old names: result_hashes.py and ab_speed.py run
# against installs older than the renaming; accuracy.py's sweep settings name the
# integrator as its stored sweep results do.
OLD_NAMES_ALLOWED = {"result_hashes.py", "ab_speed.py"}


def test_benchmarks_and_validation_use_the_new_names() -> None:
    """No string of the benchmarks or validation spells "verlet" (now all_pairs and
    kick_drift_kick), in Python or in the scene text they write."""
    import io
    import tokenize

    root = Path(__file__).resolve().parents[1]
    found = []
    for path in sorted([*root.glob("benchmarks/*.py"), *root.glob("validation/*.py")]):
        if path.name in OLD_NAMES_ALLOWED:
            continue
        tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
        found += [f"{path.relative_to(root)}:{t.start[0]}" for t in tokens
                  if t.type == tokenize.STRING and _spells_verlet(t.string)]
    assert not found, found


def _spells_verlet(literal: str) -> bool:
    """A string literal that is "verlet" or holds it quoted (scene text)."""
    return literal.strip("'\"") == "verlet" or '"verlet"' in literal.replace("'", '"')
