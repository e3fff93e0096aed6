"""The attractor validation case: slabs started on both sides of the binodal (variable h)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from validation.attractor import (
    SIDES,
    SlabRun,
    SlabStart,
    attractor,
    run_slab,
    setups,
    stored_run,
)
from validation.record import Context
from vdwsph.scene import parse_scene


def test_both_starts_share_one_box_that_resolves_the_vapour() -> None:
    """The box is the same from below and above, its width holds the long support of the
    vapour at ``resolved_from`` times the binodal, and the normal leaves a far field."""
    below, above = (SlabStart(0.8, s) for s in SIDES)
    assert below.scene_text() != above.scene_text()
    assert (below.width, below.length) == (above.width, above.length)
    assert below.width >= 2 * (below.ratio * below.vapour_h(below.resolved_from) + below.skin)
    assert below.vapour_h(1.0) > below.h_min  # the binodal vapour is not clamped
    assert below.factors == (0.5, 0.95) and above.factors[1] == 1.05
    with pytest.raises(ValueError, match="side"):
        SlabStart(0.8, "left")


@pytest.fixture(scope="module")
def reduced_case(tmp_path_factory):
    out = tmp_path_factory.mktemp("attractor")
    return attractor(Context("test", out, 1, verbose=False)), out


def test_reduced_slabs_move_towards_the_binodal_from_both_sides(reduced_case) -> None:
    """2D, T = 1: from half and from 1.5 times the binodal vapour, the far-field vapour
    closes at least a third of its gap in 600 steps and does not cross to the other side
    by more than 10%; the liquid ends within 5% (the full case checks 1%)."""
    result, out = reduced_case
    runs = {r.setup.side: r for r in (SlabRun.from_json(json.loads(p.read_text()))
                                      for p in (out / "attractor_runs").glob("*.json")
                                      if not p.name.endswith(".progress.json"))}
    assert set(runs) == set(SIDES)
    for side, run in runs.items():
        rho_v, rho_l = run.setup.binodal
        start = run.vapour_mass[0] / rho_v
        end = run.end("vapour_mass")[0]
        assert abs(end - 1.0) < (1 - 1 / 3) * abs(start - 1.0), (side, start, end)
        assert (end - 1.0) * (start - 1.0) >= 0 or abs(end - 1.0) < 0.1, (side, end)
        assert abs(run.end("liquid_mass")[0] - 1.0) < 0.05, side
        # with a variable h the SPH density of the far field follows its mass density
        assert run.end("vapour_sph")[0] == pytest.approx(end, rel=0.15)
    assert len(result.checks) == 4 and result.figures == ["attractor_time.png"]
    assert (out / "attractor_time.png").exists()


def test_a_stored_run_is_reused_only_for_the_same_setup(reduced_case, tmp_path) -> None:
    _, out = reduced_case
    setup = setups("test")[0]
    calls = []
    run = stored_run(setup, out / "attractor_runs", log=calls.append)
    assert calls == [f"  T={setup.T:g} {setup.side}: stored run"]
    assert isinstance(run, SlabRun) and np.isfinite(run.seconds_per_step)
    assert SlabStart(**{**run.setup.__dict__, "threads": 2}).key == setup.key
    assert SlabStart(**{**run.setup.__dict__, "seed": 2}).key != setup.key


def test_a_longer_run_continues_a_shorter_one_to_the_samples_of_a_straight_run(tmp_path):
    """A slab run for more steps than a stored one of the same setup starts from its
    checkpoint, and its samples are those of one run straight through (the thermostat's
    stage outlasts both, so the shorter run has no step landing on a stage's end)."""
    base = replace(setups("test")[0], steps=200, every=50)
    straight = run_slab(base, log=lambda _: None)
    short = replace(base, steps=100)
    assert short.lineage == base.lineage and short.key != base.key
    run_slab(short, log=lambda _: None, folder=tmp_path)
    calls = []
    continued = run_slab(base, log=calls.append, folder=tmp_path)
    assert calls[0] == f"  T={base.T:g} {base.side}: continuing from step 100"
    assert continued.steps_done == straight.steps_done == 200
    assert np.isfinite(continued.seconds_per_step)
    # the same to round-off: a resumed variable-h run solves its h_i again from guesses
    # (docs/variable_h.md), the same roots to ~1e-13
    for series in ("vapour_mass", "liquid_mass", "time"):
        np.testing.assert_allclose(getattr(continued, series), getattr(straight, series),
                                   rtol=1e-11, err_msg=series)
    # a saved run longer than asked for is not continued: the shorter run starts afresh
    calls.clear()
    again = run_slab(short, log=calls.append, folder=tmp_path)
    assert not any("continuing" in c for c in calls) and again.steps_done == 100


def test_the_longest_stored_run_of_a_lineage_stands_for_the_shorter_ones(tmp_path):
    from validation.attractor import find_stored

    base = replace(setups("test")[0], steps=100, every=50)
    longer = replace(base, steps=150)
    stored_run(base, tmp_path, log=lambda _: None)
    stored_run(longer, tmp_path, log=lambda _: None)  # continues the 100 steps
    assert find_stored(base, tmp_path).steps_done == 150
    assert find_stored(longer, tmp_path).steps_done == 150
    assert find_stored(replace(base, steps=200), tmp_path) is None
    assert find_stored(replace(base, seed=2), tmp_path) is None


def test_a_run_the_guard_stops_is_kept_with_its_message(monkeypatch) -> None:
    """When the stability guard stops a slab, the run keeps the samples taken before,
    names why it stopped, and its checks fail instead of the case raising."""
    from vdwsph.model import StabilityError
    from vdwsph.simulation import Simulation

    run_steps = Simulation.run
    calls = []

    def run_then_stop(self, n_steps, *args, **kwargs):
        calls.append(n_steps)
        if len(calls) == 2:
            raise StabilityError("step 40: particle 7 has temperature -0.1 <= 0", (7,))
        return run_steps(self, n_steps, *args, **kwargs)

    monkeypatch.setattr(Simulation, "run", run_then_stop)
    setup = replace(setups("test")[0], steps=100, every=20)
    run = run_slab(setup, log=lambda _: None)
    assert run.stopped == "step 40: particle 7 has temperature -0.1 <= 0"
    assert len(run.time) == 2  # the start and the first 20 steps


def test_report_of_stored_runs_lists_what_was_not_run(reduced_case, tmp_path) -> None:
    """``--report`` builds the case from the stored runs only; a run of the level that is
    not stored is named in the notes and its checks fail (NaN), nothing is run."""
    import shutil

    from validation.attractor import main

    _, out = reduced_case
    shutil.copytree(out / "attractor_runs", tmp_path / "attractor_runs")
    stored = sorted(p for p in (tmp_path / "attractor_runs").glob("*.json")
                    if not p.name.endswith(".progress.json"))
    stored[0].unlink()
    assert main(["--report", "--level", "test", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "attractor.json").read_text())
    assert doc["headline"]["runs"] == 1 and doc["headline"]["not run"] == 1
    assert any("not run yet" in note for note in doc["notes"])
    assert any("partly run" in note for note in doc["notes"])  # its progress file is kept
    assert sum(c["detail"] == "not run" and not c["passed"] for c in doc["checks"]) == 2
    assert (tmp_path / "report.md").exists()


def test_cold_slabs_hold_every_particle_and_keep_the_stored_names_of_the_others() -> None:
    by_t = {s.T: s for s in setups("full") if s.side == "below"}
    assert by_t[0.7].thermostat == "local" and by_t[0.8].thermostat == "rescale"
    scene = parse_scene(by_t[0.7].scene_text(), source="T = 0.7")
    assert scene.stages[0].thermostat == "local" and scene.stages[0].tau == by_t[0.7].tau
    assert parse_scene(by_t[0.8].scene_text(), source="T = 0.8").stages[0].tau is None
    # the mean-temperature default adds nothing to a setup's physics, so the names of the
    # runs stored before the choice existed still find them
    assert "thermostat" not in by_t[0.8].physics()
    assert by_t[0.7].physics()["thermostat"] == "local"
    assert by_t[0.7].lineage != replace(by_t[0.7], thermostat="rescale").lineage


def test_stiffness_study_writes_its_table(tmp_path) -> None:
    from validation.attractor_stiffness import main

    assert main(["--steps", "200", "--ratios", "1.5", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "attractor_stiffness_T0.7.json").read_text())
    assert doc["stiffness_ratio"] == pytest.approx(1.79, abs=0.01)
    assert [(r["H/h"], r["side"], r["steps"]) for r in doc["rows"]] == [
        (1.5, "below", 200), (1.5, "above", 200)]
    # negative stiffness at H/h = 1.5: K(rho_l) < 0
    assert all(r["K(rho_l)/M_total"] < 0 for r in doc["rows"])
