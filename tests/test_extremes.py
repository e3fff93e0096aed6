"""Stability at the extremes: every run is stable and conserves, or the guard stops it cleanly.

Each extreme case states the outcome measured for it: "stable" (finite fields at every
evaluation, exact mass, momentum to round-off, the energy without a thermostat or the mean
temperature with one) or "guard" (a StabilityError naming the particle or the limit and the
cause, the state finite at the last good step).  Small systems, a few hundred steps each;
the larger matrix is the validation case ``extremes`` (python -m validation --only extremes).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from validation.extremes import (
    MOMENTUM_TOL,
    TEMPERATURE_TOL,
    UNIFORM_AMPLITUDE,
    Extreme,
    Outcome,
    dense_case,
    extremes,
    fundamental_modes,
    growth_rate,
    mass_case,
    mode_amplitude,
    mode_growth_rate,
    restoring_coefficient,
    run_extreme,
    scene_text,
    temperature_case,
    theory_rate,
    time_step_case,
)
from validation.record import Context
from vdwsph import thermo, water
from vdwsph.io import RunFile
from vdwsph.model import StabilityError
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import SceneError, parse_scene

ENERGY_TOL = 0.1
"""|E - E0| / sum m c_v T of the stable runs without thermostat; measured 1e-4 (the paper's
scene at its limit) to 0.03 (rho b = 0.99 at the CFL limit, 150 steps)."""
RATE_TOL = 0.3
"""The linear theory of the mode growth is the continuum limit of the pair sums."""

# A particle (index and position) and the cause, as the guard words them.
PARTICLE = r"step \d+: particle \d+ at x = \[[^\]]+\]"
T_ZERO = PARTICLE + r" has temperature -?[\d.e+-]+ <= 0"
RHO_B = PARTICLE + r" reached rho b = [\d.]+ >= 1"

# ------------------------------------------------------------------ the cases

CASES = [
    # Temperatures: the paper's scene (1000 particles, h = 2, H = 4), 50 steps at 1.5, quench.
    pytest.param(temperature_case(0.3, 600), "stable", None, id="deep-quench-T0.3"),
    pytest.param(temperature_case(1.1, 300), "stable", None, id="near-critical-T1.1"),
    pytest.param(temperature_case(1.3, 300), "stable", None, id="supercritical-T1.3"),
    # Densities next to 1/b: a perfect lattice (h = 1, H = 2) with Mach 0.1 velocities at the
    # CFL limit runs, hot without thermostat and cold with one.
    *[pytest.param(dense_case(rb, 1.5, 150), "stable", None, id=f"dense-{rb}-hot")
      for rb in (0.9, 0.97, 0.99)],
    *[pytest.param(dense_case(rb, 0.5, 150, thermostat=True), "stable", None,
                   id=f"dense-{rb}-cold") for rb in (0.9, 0.97, 0.99)],
    # Faster flows next to 1/b: Mach 0.3 at 0.99 drives a particle's T to 0 (at t ~ 1e-4
    # whatever the step), Mach 1 at 0.97 pushes a pair past rho b = 1 in the first step.
    pytest.param(dense_case(0.99, 1.5, 150, mach=0.3, expect="guard"), "guard", T_ZERO,
                 id="dense-0.99-mach0.3"),
    pytest.param(dense_case(0.97, 1.5, 50, mach=1.0, expect="guard"), "guard", RHO_B,
                 id="dense-0.97-mach1"),
    # Light particles (h = 1, H = 2, hard collisions at 0.3) and heavy ones (h = 2, H = 4).
    pytest.param(mass_case(0.1, 250), "stable", None, id="light-0.1"),
    pytest.param(mass_case(2.0, 300), "stable", None, id="heavy-2"),
    pytest.param(mass_case(5.0, 300), "stable", None, id="heavy-5"),
    # Time steps at and beyond the smallest limit, stepping the integrator directly.
    pytest.param(time_step_case(1.0, 1.5, 100, "stable"), "stable", None, id="dt-1x"),
    pytest.param(time_step_case(2.0, 1.5, 100, "stable"), "stable", None, id="dt-2x"),
    pytest.param(time_step_case(2.0, 0.5, 200, "guard"), "guard", T_ZERO, id="dt-2x-quench"),
    pytest.param(time_step_case(10.0, 1.5, 50, "guard"), "guard", T_ZERO, id="dt-10x"),
    pytest.param(time_step_case(100.0, 1.5, 50, "guard"), "guard", T_ZERO, id="dt-100x"),
]


def assert_stable(out: Outcome) -> None:
    assert out.status == "stable", out.message
    assert out.steps == parse_scene(out.spec.scene).total_steps
    assert out.nonfinite == 0 and out.state_finite
    assert out.mass_error == 0.0
    assert out.momentum_error < MOMENTUM_TOL
    assert out.kinetic_ratio < 1.0, "runaway kinetic energy"
    if out.thermostat:
        assert out.mean_T == pytest.approx(out.target_T, rel=TEMPERATURE_TOL)
    else:
        assert out.energy_error < ENERGY_TOL


def assert_guard(out: Outcome, pattern: str) -> None:
    assert out.status == "guard", "the run was expected to be stopped by the guard"
    assert re.search(pattern, out.message), out.message
    assert f"step {out.steps}:" in out.message, "the state must be the last good step"
    assert out.particles, "the error names the particle"
    assert out.nonfinite == 0 and out.state_finite


def assert_physics(out: Outcome) -> None:
    kind = out.spec.physics
    if kind == "separates":
        assert growth_rate(out) == pytest.approx(theory_rate(out), rel=RATE_TOL)
        assert out.mode_amps[-1] > 10 * out.mode_amps[0]
    elif kind == "uniform":
        assert theory_rate(out) < 0
        assert out.mode_amps[-1] < UNIFORM_AMPLITUDE
        assert not out.two_phase
        assert out.spread < 0.05
    elif kind == "heavy":
        assert out.min_density >= out.self_density * (1 - 1e-12)


@pytest.mark.parametrize(("spec", "expected", "pattern"), CASES)
def test_extreme_run_is_stable_or_stopped_by_the_guard(
    spec: Extreme, expected: str, pattern: str | None
) -> None:
    assert spec.expect == expected
    out = run_extreme(spec)
    if expected == "stable":
        assert_stable(out)
        assert_physics(out)
    else:
        assert_guard(out, pattern)


def test_temperature_cases_follow_the_spinodal() -> None:
    fluid = water()
    low, high = thermo.spinodal(fluid, 0.3)
    assert low < 0.4 < high and temperature_case(0.3, 1).physics == "separates"
    low, high = thermo.spinodal(fluid, 1.1)
    assert not low < 0.4 < high and temperature_case(1.1, 1).physics == "uniform"
    assert temperature_case(1.3, 1).physics == "uniform"


# ------------------------------------------------------------------ refusals and the CLI


@pytest.mark.parametrize("factor", [2.0, 10.0, 100.0])
def test_simulation_refuses_a_step_beyond_the_limit(factor: float) -> None:
    sim = simulation_from_scene(parse_scene(scene_text(10.0, 1000, 0.4, (("run", 5, 1.5),))))
    limits = sim.model.stable_time_step(sim.state, sim.fields())
    cause, limit = min(limits.items(), key=lambda kv: kv[1])
    sim.dt = factor * limit
    x0 = sim.state.x.copy()
    with pytest.raises(StabilityError, match=f"exceeds the {cause} stability limit"):
        sim.run(5)
    assert sim.state.step == 0
    np.testing.assert_array_equal(sim.state.x, x0)


def test_impossible_light_mass_is_refused_by_the_scene() -> None:
    # Mass 0.1 at the binodal liquid density of T = 0.5 (1.454) sits 0.41 apart: inside
    # hard collisions at 0.6.  With collisions at 0.3 (mass_case) the scene is accepted.
    text = scene_text(6.0, 512, 0.1, (("hot", 1, 1.5), ("quench", 1, 0.5)), h=1.0, H=2.0)
    with pytest.raises(SceneError, match=r"particles\.mass: .* within the hard-collision "
                       r"distance 0\.6; use a larger mass or a smaller numerics\.hard_collision"):
        parse_scene(text, "light.toml")
    parse_scene(mass_case(0.1, 1).scene)


def test_guard_stopping_sph_run_midway_exits_3_and_keeps_the_last_good_frame(
    tmp_path: Path,
) -> None:
    # dt = 3.6e-4 is within the start's limit (3.7e-4, conductive), but the deep quench to
    # T = 0.3 drives a particle's temperature below 0 at step 69 if nothing stops it first;
    # the time-step guard does, once the CFL limit falls to dt / 1.5 (after one warning).
    text = scene_text(6.0, 216, 0.4, (("hot", 20, 1.5), ("quench", 400, 0.3)), h=1.0, H=2.0,
                      dt=3.6e-4)
    text = text.replace("frame_every = 0", 'file = "deep.h5"\nframe_every = 10')
    text = text.replace("checkpoint_every = 0", "checkpoint_every = 100")
    (tmp_path / "deep.toml").write_text(text)
    result = subprocess.run([sys.executable, "-m", "vdwsph.cli", "deep.toml", "-q"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 3, result.stderr
    assert "Traceback" not in result.stderr
    match = re.search(r"stopped by the stability guard: step (\d+): (particle \d+ at x = \[|"
                      r"time step [\d.e+-]+ is [\d.]+ x the \w+ stability limit)",
                      result.stderr)
    assert result.stderr.count("warning: step") <= 1
    assert match, result.stderr
    step = int(match.group(1))
    assert 20 < step < 420
    with RunFile(tmp_path / "deep.h5") as run:
        assert run.steps[-1] == step
        frame = run.frame(-1)
        for name in ("position", "velocity", "density", "internal_energy", "temperature"):
            assert np.isfinite(frame[name]).all(), name
        assert np.isfinite(run.log()["total_energy"]).all()


# ------------------------------------------------------------------ the theory helpers


@pytest.mark.parametrize(("rho", "T"), [(0.4, 0.3), (0.4, 1.1), (0.571, 1.1), (0.4, 1.3),
                                        (1.5, 0.5)])
def test_restoring_coefficient_at_long_wavelength_is_the_isothermal_dp_drho(
    rho: float, T: float
) -> None:
    fluid = water()
    eps = 1e-6 * rho
    dp_drho = (thermo.pressure(fluid, rho + eps, T) - thermo.pressure(fluid, rho - eps, T)) / (
        2 * eps)
    K = restoring_coefficient(fluid, rho, T, 1e-3, 2.0, 4.0)
    assert K == pytest.approx(dp_drho, rel=1e-4)
    if T < thermo.critical_point(fluid)[0]:
        low, high = thermo.spinodal(fluid, T)
        assert (K < 0) == (low < rho < high)


def test_growth_rate_without_viscosity_is_k_root_minus_K() -> None:
    fluid = water().replace(eta=0.0, eta_v=0.0)
    k = 2 * math.pi / 10
    K = restoring_coefficient(fluid, 0.4, 0.3, k, 2.0, 4.0)
    assert K < 0
    assert mode_growth_rate(fluid, 0.4, 0.3, k, 2.0, 4.0) == pytest.approx(k * math.sqrt(-K))
    assert mode_growth_rate(fluid, 0.4, 1.3, k, 2.0, 4.0) == 0.0  # undamped oscillation
    viscous = mode_growth_rate(water(), 0.4, 1.3, k, 2.0, 4.0)
    assert viscous < 0  # with viscosity the stable mode decays


def test_mode_amplitude_of_a_sinusoidal_mass_distribution() -> None:
    box = np.array([10.0, 8.0, 6.0])
    g = [np.arange(n) * box[a] / n for a, n in enumerate((20, 16, 12))]
    x = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
    amplitude = 0.2
    m = 1.0 + amplitude * np.cos(2 * np.pi * x[:, 1] / box[1])
    assert mode_amplitude(x, m, fundamental_modes(box)) == pytest.approx(amplitude / 2)
    assert mode_amplitude(x, np.ones(len(x)), fundamental_modes(box)) < 1e-12


# ------------------------------------------------------------------ the validation case


def test_validation_case_at_test_level(tmp_path: Path) -> None:
    result = extremes(Context("test", tmp_path, 1, verbose=False))
    assert result.checks, "the case made no comparison"
    assert result.passed, result.failures()
    for name in result.figures:
        assert (tmp_path / name).stat().st_size > 10_000
