"""Stability at the extremes: deep quenches, the critical region, dense fluid, light and heavy
particles, time steps at and beyond the limit.

Every run ends in one of two ways, and which one is expected is stated with the case:

- ``stable``: it runs every step with every field of every evaluation finite, the mass
  exact, the total momentum conserved to round-off relative to sum m|v|, and the total
  energy (without a thermostat) or the mean temperature (with one) as it should be;
- ``guard``: the stability guard stops it with a :class:`vdwsph.StabilityError` naming the
  particle (index and position) or the limit, and the state is left finite at the last
  good step.

Anything else (a non-finite field that the guard let through, or a run that finishes with
a runaway kinetic energy) is a failure of the guard.

Theory used by the checks (scaled units: length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns):

- the spinodal of :func:`vdwsph.thermo.spinodal` says whether a uniform state at (rho, T) is
  unstable in the continuum;
- :func:`mode_growth_rate` is the linear growth rate of one density mode of the SPH
  discretisation itself (continuum limit of the pair sums, isothermal): it says whether the
  longest mode of a periodic box can grow, which near T_c it cannot in the paper's box
  although the state is inside the spinodal;
- a lone particle has the SPH density m W(0, h), the smallest density a particle can have.

The "stable envelope" is the largest stable time step against temperature and mass, found
by :func:`benchmarks.time_step.largest_step` (bisection over short runs), beside
``Model.stable_time_step``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from benchmarks.systems import lattice_state, make_model, paper_fluid, run_steps, total_energy
from benchmarks.time_step import largest_step
from validation.record import CaseResult, Context, save_figure
from vdwsph import kernels, lattice, thermo
from vdwsph.analysis import phase_split
from vdwsph.fluid import Fluid, water
from vdwsph.model import Fields, StabilityError
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import parse_scene
from vdwsph.simulation import Simulation

__all__ = [
    "restoring_coefficient",
    "mode_growth_rate",
    "fundamental_modes",
    "mode_amplitude",
    "scene_text",
    "Extreme",
    "Outcome",
    "run_extreme",
    "temperature_case",
    "dense_case",
    "mass_case",
    "time_step_case",
    "growth_rate",
    "theory_rate",
    "judge",
    "matrix",
    "SIZES",
    "extremes",
]

Array = NDArray[np.float64]
NAME = "extremes"
TITLE = "Stability at the extremes and the stable envelope"
BACKEND = "cython"
MOMENTUM_TOL = 1e-10
"""|sum m v - P0| / sum m|v|: the pair forces and hard collisions conserve momentum exactly."""
TEMPERATURE_TOL = 2e-3
"""Relative error of the mean temperature under the rescale thermostat: it sets the mean at
the predicted end of each step, and the rest of the step heats or cools it by less."""
UNIFORM_AMPLITUDE = 0.01
"""A fluid that stays uniform keeps each fundamental density mode below 1 % of the mean."""
ENERGY_TOL = 0.1
"""Largest |E - E0| / sum m c_v T of a stable run without thermostat: no runaway.  At the
limit the error is 1e-4 (paper's scene) to 0.06 (rho b = 0.99); the order study measures
how it falls with dt."""
ORDER_TOL = 1.0
"""Relative tolerance of err(dt/4) against the second-order err(dt/2)/4: accepts p > 1."""
RATE_TOL = 0.3
"""Relative tolerance of a measured mode growth rate against :func:`mode_growth_rate`, an
approximation (continuum limit of the pair sums on about 30 neighbours within h)."""


# ------------------------------------------------------------------ theory


def restoring_coefficient(
    fluid: Fluid, rho: float, T: float, k: float, h: float, H: float, dim: int = 3
) -> float:
    """Restoring coefficient K(k) (velocity^2) of a density mode of the SPH model; < 0: unstable.

    Linearising the symmetric SPH momentum equation about a uniform state
    (isothermal, continuum limit of the pair sums, W_h and W_H the kernel
    transforms of :func:`vdwsph.kernels.fourier_transform`) gives omega^2 = k^2 K with

        K = c_T^2 W_h^2 + (M rho k^2 - 2 a rho) W_H^2
            + (2 / rho) [p_rep (W_h - W_h^2) + p_coh (W_H - W_H^2)],

    c_T^2 = k_b T / (1 - rho b)^2 the isothermal derivative of the repulsive
    pressure p_rep, p_coh = -a rho^2.  The last bracket is the SPH response to
    a uniform pressure (restoring when positive, the tensile instability when
    negative).  As k -> 0 it tends to dp/drho at constant T, negative exactly
    inside the spinodal; at finite k the kernels weaken the cohesion.
    """
    wh, wl = kernels.fourier_transform(k, h, dim), kernels.fourier_transform(k, H, dim)
    free = 1.0 - rho * fluid.b
    c2 = fluid.k_b * T / free**2
    p_rep = rho * fluid.k_b * T / free
    p_coh = -fluid.a * rho * rho
    return (c2 * wh * wh + (fluid.M * rho * k * k - 2.0 * fluid.a * rho) * wl * wl
            + 2.0 / rho * (p_rep * (wh - wh * wh) + p_coh * (wl - wl * wl)))


def mode_growth_rate(
    fluid: Fluid, rho: float, T: float, k: float, h: float, H: float, dim: int = 3
) -> float:
    """Growth rate s (1/time) of a density mode of wavenumber ``k``; negative: its decay rate.

    The largest real part of the roots of s^2 + gamma s + k^2 K = 0, with K from
    :func:`restoring_coefficient` and the viscous damping
    gamma = k^2 (2 eta (1 - 1/d) + eta_v) W_h^2 / rho.
    """
    K = restoring_coefficient(fluid, rho, T, k, h, H, dim)
    wh = kernels.fourier_transform(k, h, dim)
    gamma = k * k * (2.0 * fluid.eta * (1.0 - 1.0 / dim) + fluid.eta_v) * wh * wh / rho
    disc = gamma * gamma - 4.0 * k * k * K
    return 0.5 * (-gamma + math.sqrt(disc)) if disc >= 0 else -0.5 * gamma


def fundamental_modes(box: Array) -> Array:
    """Wave vectors 2 pi e_a / L_a of the longest periodic modes, one per axis, shape (d, d)."""
    return np.diag(2.0 * np.pi / np.asarray(box, dtype=np.float64))


def mode_amplitude(x: Array, m: Array, vectors: Array) -> float:
    """Largest |sum_j m_j exp(-i k.x_j)| / sum m over the wave vectors (the density contrast)."""
    phases = x @ vectors.T
    amp = np.abs(m @ np.exp(-1j * phases)) / m.sum()
    return float(amp.max())


# ------------------------------------------------------------------ scenes


def scene_text(
    box: float, count: int, mass: float, stages: tuple[tuple[str, int, float | None], ...],
    *, h: float = 2.0, H: float = 4.0, jitter: float = 0.1, hard_collision: float = 0.6,
    dt: float = 1e-4, temperature: float | None = None, threads: int = 1,
) -> str:
    """A 3D periodic lattice scene (TOML) of the water preset; stages are (name, steps, T).

    T = None is a stage without thermostat.  Scaled units; kick-drift-kick, Cython backend.
    """
    lines = [
        "[domain]", "dimension = 3", f"box = {box!r}", 'boundary = "periodic"',
        "[fluid]", 'preset = "water"',
        "[particles]", 'init = "lattice"', f"count = {count}", f"mass = {mass!r}",
        f"jitter = {jitter!r}", "seed = 1",
    ]
    if temperature is not None:
        lines.append(f"temperature = {temperature!r}")
    lines += [
        "[numerics]", f"h = {h!r}", f"H = {H!r}", f"dt = {dt!r}", 'integrator = "kick_drift_kick"',
        'neighbours = "all_pairs"', f'backend = "{BACKEND}"', f"threads = {threads}",
        f"hard_collision = {hard_collision!r}",
    ]
    for name, steps, target in stages:
        lines += ["[[stage]]", f'name = "{name}"', f"steps = {steps}"]
        lines += (['thermostat = "none"'] if target is None
                  else ['thermostat = "rescale"', f"temperature = {target!r}"])
    lines += ["[output]", "frame_every = 0", "log_every = 0", "checkpoint_every = 0"]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Extreme:
    """One extreme run and the outcome expected of it.

    Attributes:
        name: label of the case.
        group: "temperature", "density", "mass" or "time step".
        scene: scene TOML (see :func:`scene_text`).
        expect: "stable" or "guard" (decided from measurement; the reason is in ``why``).
        why: what was measured and why this outcome is right.
        physics: extra check: "separates" (the fundamental mode grows at the rate of
            :func:`mode_growth_rate`), "uniform" (it stays below 1 %, one phase),
            "heavy" (no density below the lone-particle density m W(0, h)) or "".
        mach: random initial velocities, rms per component, in units of the ideal-gas
            sound speed sqrt(gamma k_b T0) (0: at rest).
        dt_factor: time step as a multiple of the smallest limit of Model.stable_time_step
            at the start (None: the scene's dt).
        bypass: step the integrator directly (benchmarks.systems.run_steps), skipping the
            Simulation's time-step check.
        record_every: steps between records of the density modes.
    """

    name: str
    group: str
    scene: str
    expect: str
    why: str
    physics: str = ""
    mach: float = 0.0
    dt_factor: float | None = None
    bypass: bool = False
    record_every: int = 25


@dataclass
class Outcome:
    """What a run of an :class:`Extreme` did (scaled units).

    ``status`` is "stable" or "guard" (then ``message`` and ``particles`` are the
    StabilityError's and ``steps`` the last good step); ``limit`` the smallest
    stability limit at the start (cause, time); ``momentum_error`` the largest
    |sum m v - P0| / sum m|v|; ``energy_error`` and ``kinetic_ratio`` the largest
    |E - E0| and kinetic energy over the thermal energy sum m c_v T0; ``nonfinite``
    the evaluations with a non-finite field; ``mode_*`` the fundamental density
    mode amplitude (see :func:`mode_amplitude`) against step and time.
    """

    spec: Extreme
    status: str = "stable"
    message: str = ""
    particles: tuple[int, ...] = ()
    steps: int = 0
    dt: float = 0.0
    limit: tuple[str, float] = ("", 0.0)
    wall: float = 0.0
    n: int = 0
    mass_error: float = 0.0
    momentum_error: float = 0.0
    energy_error: float = 0.0
    kinetic_ratio: float = 0.0
    nonfinite: int = 0
    evaluations: int = 0
    state_finite: bool = True
    target_T: float | None = None
    mean_T: float = math.nan
    thermostat: bool = False
    spread: float = math.nan
    two_phase: bool = False
    min_density: float = math.nan
    self_density: float = math.nan
    rho_mean: float = math.nan
    T_final: float = math.nan
    quench_step: int = 0
    mode_steps: list[int] = field(default_factory=list)
    mode_amps: list[float] = field(default_factory=list)
    mode_time: list[float] = field(default_factory=list)


def _fields_finite(fields: Fields) -> bool:
    arrays = [getattr(fields, name) for name in (
        "rho", "rho_long", "temperature", "p_rep", "p_coh", "sound_speed", "acc", "dudt",
        "grad_rho_long", "lap_rho_long", "grad_v", "grad_T", "p_short", "p_long")]
    return all(np.isfinite(a).all() for a in arrays if a is not None)


def _state_finite(sim: Simulation) -> bool:
    st = sim.state
    return bool(np.isfinite(st.x).all() and np.isfinite(st.v).all() and np.isfinite(st.u).all())


class Monitor:
    """Watches a run: every evaluation's fields, and after every step the conserved quantities.

    Installed as a writer (``every = 1``) and around ``sim.integrator.evaluate``.
    """

    every = 1

    def __init__(self, sim: Simulation, outcome: Outcome, thermal_scale: float,
                 record_every: int):
        st = sim.state
        self.out, self.record_every = outcome, record_every
        self.m0, self.p0, self.e0 = float(st.m.sum()), st.m @ st.v, total_energy(st)
        self.thermal = thermal_scale
        self.p_scale = float(np.abs(st.m[:, None] * st.v).sum())
        self.vectors = fundamental_modes(st.box)
        inner = sim.integrator.evaluate

        def evaluate(state, hook=None):
            fields = inner(state, hook)
            outcome.evaluations += 1
            outcome.nonfinite += not _fields_finite(fields)
            return fields

        sim.integrator.evaluate = evaluate
        self.record(sim)

    def record(self, sim: Simulation) -> None:
        """Store the fundamental density-mode amplitude at this step."""
        st = sim.state
        self.out.mode_steps.append(st.step)
        self.out.mode_time.append(st.time)
        self.out.mode_amps.append(mode_amplitude(st.x, st.m, self.vectors))

    def __call__(self, sim: Simulation) -> None:
        st, o = sim.state, self.out
        o.steps = st.step
        o.state_finite &= _state_finite(sim)
        self.p_scale = max(self.p_scale, float(np.abs(st.m[:, None] * st.v).sum()))
        drift = np.abs(st.m @ st.v - self.p0).max()
        o.momentum_error = max(o.momentum_error, float(drift) / max(self.p_scale, 1e-300))
        o.mass_error = max(o.mass_error, abs(float(st.m.sum()) - self.m0))
        o.energy_error = max(o.energy_error, abs(total_energy(st) - self.e0) / self.thermal)
        kinetic = 0.5 * float(st.m @ np.einsum("ij,ij->i", st.v, st.v))
        o.kinetic_ratio = max(o.kinetic_ratio, kinetic / self.thermal)
        if st.step % self.record_every == 0:
            self.record(sim)


def _targets(sim: Simulation) -> tuple[float | None, bool, int]:
    """Final target T, whether any stage has a thermostat, first step of the last stage."""
    last = sim.stages[-1]
    thermostat = any(s.thermostat is not None for s in sim.stages)
    target = None if last.thermostat is None else float(last.thermostat.temperature(last.end))
    return target, thermostat, last.start


def _set_velocities(sim: Simulation, mach: float, T0: float, seed: int = 3) -> None:
    f = sim.model.fluid
    scale = mach * math.sqrt((1.0 + f.k_b / f.c_v) * f.k_b * T0)
    v = np.random.default_rng(seed).normal(0.0, scale, sim.state.v.shape)
    sim.state.v[:] = v - v.mean(axis=0)


def _advance(sim: Simulation, steps: int, bypass: bool, monitor: Monitor) -> None:
    if not bypass:
        sim.run(steps)
        return
    for _ in range(steps):
        stage = sim.stage_at(sim.state.step)
        run_steps(sim.integrator, sim.state, sim.dt, 1, stage.thermostat if stage else None)
        monitor(sim)


def _finish(sim: Simulation, out: Outcome) -> None:
    """Final fields: mean temperature, density spread, phase split."""
    fields = sim.fields()
    st = sim.state
    out.mean_T = float(st.m @ fields.temperature / st.m.sum())
    out.spread = float(fields.rho.std() / fields.rho.mean())
    out.two_phase = phase_split(fields.rho, st.m, seed=0).two_phase
    out.min_density = float(fields.rho.min())


def run_extreme(spec: Extreme) -> Outcome:
    """Run one extreme case and report how it ended; never raises StabilityError."""
    scene = parse_scene(spec.scene, f"{spec.name}.toml")
    sim = simulation_from_scene(scene)
    st, f = sim.state, sim.model.fluid
    T0 = float(scene.particles.temperature)
    if spec.mach:
        _set_velocities(sim, spec.mach, T0)
    out = Outcome(spec, n=st.n)
    out.target_T, out.thermostat, out.quench_step = _targets(sim)
    out.rho_mean = float(st.m.sum() / np.prod(st.box))
    out.T_final = out.target_T if out.target_T is not None else T0
    out.self_density = float(st.m.max() * kernels.lucy(0.0, sim.model.h, st.dim))
    monitor = Monitor(sim, out, f.c_v * T0 * float(st.m.sum()), spec.record_every)
    limits = sim.model.stable_time_step(st, sim.fields())
    out.limit = min(limits.items(), key=lambda kv: kv[1])
    if spec.dt_factor is not None:
        sim.dt = spec.dt_factor * out.limit[1]
    out.dt = sim.dt
    if not spec.bypass:
        sim.writers.append(monitor)
    t0 = time.perf_counter()
    try:
        _advance(sim, sim.total_steps, spec.bypass, monitor)
        _finish(sim, out)
    except StabilityError as err:
        out.status, out.message, out.particles = "guard", str(err), err.particles
    out.wall = time.perf_counter() - t0
    out.steps = sim.state.step
    out.state_finite &= _state_finite(sim)
    return out


# ------------------------------------------------------------------ the matrix


def _lattice_box(mass: float, rho: float, n_side: int) -> float:
    return n_side * lattice.spacing(mass, rho, 3)


def temperature_case(T: float, steps: int, rho: float = 0.4, hot: int = 50) -> Extreme:
    """The paper's scene quenched from 1.5 to ``T``: ``hot`` steps at 1.5, ``steps`` at ``T``.

    1000 particles on a jittered lattice in a periodic box of 10 (h = 2, H = 4), the mass
    ``rho`` (one particle per unit volume).  Expected: stable (measured for T = 0.3-1.3);
    the physics check follows theory: "separates" when the box's longest density mode grows
    (:func:`mode_growth_rate` > 0), "uniform" when it does not.
    """
    fluid, k = water(), 2.0 * math.pi / 10.0
    text = scene_text(10.0, 1000, rho, (("hot", hot, 1.5), ("quench", steps, T)))
    rate = mode_growth_rate(fluid, rho, T, k, 2.0, 4.0)
    t_c = thermo.critical_point(fluid)[0]
    if T >= t_c:
        where = f"T > T_c = {t_c:.3f}: one phase"
    else:
        low, high = thermo.spinodal(fluid, T)
        inside = "inside" if low < rho < high else "outside"
        where = f"rho = {rho:.3g} is {inside} the spinodal ({low:.3g}-{high:.3g})"
    why = f"{where}; the longest mode of the box {'grows' if rate > 0 else 'decays'} " \
          f"(rate {rate:.3g}/ns)"
    physics = "separates" if rate > 0 else "uniform"
    return Extreme(f"T = {T:g}, rho = {rho:.3g}", "temperature", text, "stable", why, physics)


def dense_case(
    rho_b: float, T: float, steps: int, mach: float = 0.1, thermostat: bool = False,
    expect: str = "stable", why: str = "", dt_factor: float = 1.0, n_side: int = 8,
) -> Extreme:
    """A perfect lattice at rho b (h = 1, H = 2, mass 0.4) with random velocities, at T,
    with the time step at ``dt_factor`` times the start's smallest limit (the CFL one)."""
    mass = 0.4
    box = _lattice_box(mass, rho_b / water().b, n_side)
    text = scene_text(box, n_side**3, mass, (("run", steps, T if thermostat else None),),
                      h=1.0, H=2.0, jitter=0.0, temperature=T)
    kind = "thermostat" if thermostat else "no thermostat"
    return Extreme(f"rho b = {rho_b:g}, T = {T:g}, Mach {mach:g}, {kind}", "density", text,
                   expect, why, mach=mach, dt_factor=dt_factor)


def mass_case(
    mass: float, steps: int, expect: str = "stable", why: str = "", hot: int = 50,
    rho: float = 0.4,
) -> Extreme:
    """A quench from 1.5 to 0.5 with light or heavy particles at mean density ``rho``.

    Light (mass < 0.4): h = 1, H = 2, box 6, hard collisions at 0.3 (the scene refuses
    0.6: the liquid would sit within it); heavy: h = 2, H = 4, box about 10.
    """
    stages = (("hot", hot, 1.5), ("quench", steps, 0.5))
    if mass < 0.4:
        n_side = round(6.0 / (mass / rho) ** (1.0 / 3.0))
        text = scene_text(6.0, n_side**3, mass, stages, h=1.0, H=2.0, hard_collision=0.3)
        physics = ""
    else:
        n_side = max(round(10.0 / (mass / rho) ** (1.0 / 3.0)), 4)
        text = scene_text(_lattice_box(mass, rho, n_side), n_side**3, mass, stages)
        physics = "heavy"
    return Extreme(f"mass {mass:g}, quench to 0.5", "mass", text, expect, why, physics)


def time_step_case(
    factor: float, T: float, steps: int, expect: str, why: str = "", hot: int = 0,
) -> Extreme:
    """The paper's scene with dt = ``factor`` x the start's smallest limit, bypassing the
    Simulation's check; at T = 1.5 without thermostat, else quenched from 1.5 to T."""
    stages: tuple[tuple[str, int, float | None], ...] = (("run", steps, None),)
    if T != 1.5:
        stages = ((("hot", hot, 1.5),) if hot else ()) + (("quench", steps, T),)
    text = scene_text(10.0, 1000, 0.4, stages, temperature=1.5)
    label = "no thermostat" if T == 1.5 else f"quench to {T:g}"
    return Extreme(f"dt = {factor:g} x limit, {label}", "time step", text, expect, why,
                   dt_factor=factor, bypass=True)


# ------------------------------------------------------------------ checks


def growth_rate(out: Outcome, ceiling: float = 0.05) -> float:
    """Fitted exponential growth rate (1/time) of the fundamental mode in its linear regime.

    The fit spans the records from ``start`` (a third into the quench, after the lattice
    transient) to the first amplitude above ``ceiling`` (beyond it the growth saturates).
    """
    steps, t, amp = (np.asarray(a) for a in (out.mode_steps, out.mode_time, out.mode_amps))
    quench = steps >= out.quench_step
    start = out.quench_step + (steps[quench].max() - out.quench_step) // 3
    sel = steps >= start
    above = np.flatnonzero(sel & (amp > ceiling))
    if len(above):
        sel &= steps <= steps[above[0]]
    if sel.sum() < 3:
        return math.nan
    return float(np.polyfit(t[sel], np.log(amp[sel]), 1)[0])


def theory_rate(out: Outcome) -> float:
    """:func:`mode_growth_rate` of the box's longest mode at the run's mean density and final T."""
    sc = parse_scene(out.spec.scene)
    k = 2.0 * math.pi / sc.domain.box[0]
    return mode_growth_rate(sc.fluid, out.rho_mean, out.T_final, k, sc.numerics.h,
                            sc.numerics.H)


def _guard_names_cause(message: str) -> bool:
    particle = "particle" in message and "x = [" in message
    limit = "stability limit" in message
    cause = any(w in message for w in ("rho b", "temperature", "escaped", "non-finite",
                                        "exceeds"))
    return (particle or limit) and cause


def judge(result: CaseResult, out: Outcome) -> None:
    """Add the checks of one outcome to ``result``."""
    s, name = out.spec, out.spec.name
    result.check(f"{name}: outcome is '{s.expect}'", float(out.status == s.expect), 1.0, 0.0,
                 relative=False, detail=f"1 = {s.expect}, 0 = not; {s.why}")
    result.check(f"{name}: non-finite evaluations", out.nonfinite, 0.0, 0.0, relative=False,
                 detail="every field of every evaluation finite (rho, T, pressures, rates)")
    result.check(f"{name}: state finite", float(out.state_finite), 1.0, 0.0, relative=False,
                 detail="x, v, u finite at every step and at the last good step")
    if out.status == "guard":
        result.check(f"{name}: guard names the particle or limit and the cause",
                     float(_guard_names_cause(out.message)), 1.0, 0.0, relative=False,
                     detail=out.message[:160])
        return
    _stable_checks(result, out)
    _physics_checks(result, out)


def _stable_checks(result: CaseResult, out: Outcome) -> None:
    name = out.spec.name
    result.check(f"{name}: mass change", out.mass_error, 0.0, 0.0, relative=False,
                 detail="masses are never changed")
    result.check(f"{name}: |momentum change| / sum m|v|", out.momentum_error, 0.0,
                 MOMENTUM_TOL, relative=False,
                 detail="antisymmetric pair forces and elastic collisions: round-off only")
    result.check(f"{name}: kinetic / thermal energy, largest", out.kinetic_ratio, 0.0, 1.0,
                 relative=False, detail="no runaway: velocities are not thermostatted, so a "
                 "numerical instability shows as kinetic energy above sum m c_v T")
    if not out.thermostat:
        result.check(f"{name}: |E - E0| / sum m c_v T, largest", out.energy_error, 0.0,
                     ENERGY_TOL, relative=False,
                     detail="no thermostat: the pair sums conserve E; only the integrator "
                     "changes it")
    if out.thermostat and out.target_T is not None:
        result.check(f"{name}: mean temperature", out.mean_T, out.target_T, TEMPERATURE_TOL,
                     detail="the rescale thermostat's target")


def _physics_checks(result: CaseResult, out: Outcome) -> None:
    name, kind = out.spec.name, out.spec.physics
    if kind == "separates":
        rate = theory_rate(out)
        result.check(f"{name}: growth rate of the fundamental density mode", growth_rate(out),
                     rate, RATE_TOL, unit="1/ns",
                     detail="mode_growth_rate: linearised SPH model at the box's longest "
                     "wavelength; the state is inside the spinodal")
    elif kind == "uniform":
        result.check(f"{name}: fundamental density mode at the end", out.mode_amps[-1], 0.0,
                     UNIFORM_AMPLITUDE, relative=False,
                     detail=f"theory: the longest mode does not grow (rate "
                     f"{theory_rate(out):.3g}/ns < 0); stays at the noise level")
        result.check(f"{name}: two phases found", float(out.two_phase), 0.0, 0.0,
                     relative=False, detail="vdwsph.analysis.phase_split of the densities")
    elif kind == "heavy":
        result.check(f"{name}: smallest density / lone-particle density m W(0, h)",
                     out.min_density / out.self_density, 1.0, 1.0, relative=False,
                     detail="an SPH density is at least the self term m W(0, h) = "
                     f"{out.self_density:.3g} here, so no vapour below it (the binodal "
                     "vapour at T = 0.5 is 0.005) can be resolved")


def energy_order(result: CaseResult, label: str, errors: list[float]) -> float:
    """Check the energy errors at dt, dt/2, dt/4 (same simulated time) against second order.

    A second-order scheme quarters the error when dt halves: err(dt/4) = err(dt/2) / 4.
    The check accepts err(dt/4) up to twice that, i.e. any observed order
    p = log2(err(dt/2) / err(dt/4)) above 1; a first-order error fails.  Returns p.
    """
    p = math.log2(errors[1] / errors[2]) if errors[2] > 0 else math.nan
    result.check(f"{label}: energy error at dt/4", errors[2], errors[1] / 4.0, ORDER_TOL,
                 detail="second order: a quarter of the error at dt/2; accepted up to twice "
                 f"that (order p > 1); observed p = {p:.2f} (1.8-1.9 on the paper's scene, "
                 "falling to 2 from below; about 3 on the dense lattice)")
    return p


# ------------------------------------------------------------------ the case

SIZES = {
    "test": {"temperatures": ((1.3, 0.4),), "quench": 300, "rho_b": (0.99,),
             "dense": 150, "dense_guards": False, "light": (), "heavy": (5.0,), "mass": 300,
             "time_steps": ((1.0, 1.5, "stable"), (10.0, 1.5, "guard")), "dt_steps": 100,
             "order_steps": 50,
             "envelope": {"masses": [0.4], "temperatures": [1.5], "t_run": 2e-3,
                          "bisections": 1, "min_steps": 5}},
    "quick": {"temperatures": ((0.3, 0.4), (1.1, 0.4), (1.3, 0.4)), "quench": 650,
              "rho_b": (0.9, 0.99), "dense": 200, "dense_guards": True, "light": (0.1,),
              "heavy": (2.0, 5.0), "mass": 500,
              "time_steps": ((1.0, 1.5, "stable"), (2.0, 1.5, "stable"), (2.0, 0.5, "guard"),
                             (10.0, 1.5, "guard"), (100.0, 1.5, "guard")), "dt_steps": 200,
              "order_steps": 100,
              "envelope": {"masses": [0.4, 2.0], "temperatures": [0.5, 1.5], "t_run": 5e-3,
                           "bisections": 2, "min_steps": 10}},
    "full": {"temperatures": ((0.3, 0.4), (1.1, 0.4), (1.1, 1.0 / (3.0 * water().b)),
                              (1.3, 0.4)), "quench": 800,
             "rho_b": (0.9, 0.97, 0.99), "dense": 200, "dense_guards": True,
             "light": (0.1, 0.05), "heavy": (2.0, 5.0), "mass": 800,
             "time_steps": ((1.0, 1.5, "stable"), (2.0, 1.5, "stable"), (2.0, 0.5, "guard"),
                            (10.0, 1.5, "guard"), (100.0, 1.5, "guard")), "dt_steps": 300,
             "order_steps": 100,
             "envelope": {"masses": [0.2, 0.4, 0.8, 2.0, 5.0],
                          "temperatures": [0.3, 0.5, 1.1, 1.5], "t_run": 1e-2,
                          "bisections": 3, "min_steps": 20}},
}
"""Sizes per level; "time_steps" are (dt / limit, T, expected outcome)."""

TIME_STEP_WHY = {
    "stable": "measured stable: the limits of Model.stable_time_step are conservative",
    "guard": "measured: a particle's T falls below 0 (2x after a quench: after ~130 steps; "
             "10x: within 2 steps; 100x: in the first)",
}


def matrix(cfg: dict) -> list[Extreme]:
    """The extreme runs of one level, with the outcomes measured for them."""
    specs = [temperature_case(T, cfg["quench"], rho) for T, rho in cfg["temperatures"]]
    for rho_b in cfg["rho_b"]:
        specs += [
            dense_case(rho_b, 1.5, cfg["dense"], why="small velocities (Mach 0.1) at the "
                       "CFL limit: measured stable at rho b = 0.9-0.99"),
            dense_case(rho_b, 0.5, cfg["dense"], thermostat=True,
                       why="compressed liquid at T = 0.5, above the binodal liquid (1.454)"),
        ]
    if cfg["dense_guards"]:
        specs += [
            dense_case(0.99, 1.5, cfg["dense"], mach=0.3, expect="guard",
                       why="Mach 0.3 next to 1/b: a particle's T falls to 0 at t ~ 1e-4 "
                       "whatever the step"),
            dense_case(0.99, 1.5, 10 * cfg["dense"], mach=0.3, expect="guard",
                       dt_factor=0.1, why="the same at a tenth of the limit: not a "
                       "time-step effect"),
            dense_case(0.97, 1.5, cfg["dense"], mach=1.0, expect="guard",
                       why="Mach 1 next to 1/b: a pair is pushed past rho b = 1 at once"),
        ]
    specs += [mass_case(m, cfg["mass"], why="light particles, hard collisions at 0.3")
              for m in cfg["light"]]
    specs += [mass_case(m, cfg["mass"], why="heavy particles: few neighbours, no vapour")
              for m in cfg["heavy"]]
    for factor, T, expect in cfg["time_steps"]:
        steps = max(cfg["dt_steps"], 200) if T != 1.5 else cfg["dt_steps"]
        specs.append(time_step_case(factor, T, steps, expect, why=TIME_STEP_WHY[expect]))
    return specs


def refusals(result: CaseResult, factors: tuple[float, ...] = (2.0, 10.0, 100.0)) -> None:
    """Simulation.run refuses a dt above the limit before any step, naming the limit."""
    for factor in factors:
        sim = simulation_from_scene(parse_scene(scene_text(10.0, 1000, 0.4, (("run", 5, 1.5),))))
        limits = sim.model.stable_time_step(sim.state, sim.fields())
        cause, limit = min(limits.items(), key=lambda kv: kv[1])
        sim.dt = factor * limit
        message = ""
        try:
            sim.run(5)
        except StabilityError as err:
            message = str(err)
        named = f"exceeds the {cause} stability limit" in message and sim.state.step == 0
        result.check(f"Simulation refuses dt = {factor:g} x limit", float(named), 1.0, 0.0,
                     relative=False, detail=message[:160] or "not refused")


def light_mass_refused(result: CaseResult) -> None:
    """The scene refuses mass 0.1 with hard collisions at 0.6 (the liquid would sit within)."""
    text = scene_text(6.0, 512, 0.1, (("hot", 1, 1.5), ("quench", 1, 0.5)), h=1.0, H=2.0)
    message = ""
    try:
        parse_scene(text, "light.toml")
    except ValueError as err:
        message = str(err)
    ok = "particles.mass" in message and "hard-collision distance" in message
    result.check("scene refuses mass 0.1 with hard_collision 0.6", float(ok), 1.0, 0.0,
                 relative=False, detail=message[:200] or "accepted")


def order_study(result: CaseResult, steps: int) -> list[list]:
    """Energy error without thermostat at dt = limit, limit/2, limit/4 over the same time."""
    rows = []
    cases: dict[str, Callable[[float, int], Extreme]] = {
        "paper scene, T = 1.5": lambda f, n: time_step_case(f, 1.5, n, "stable"),
        "rho b = 0.9, T = 1.5": lambda f, n: dense_case(0.9, 1.5, n, dt_factor=f),
    }
    for label, make in cases.items():
        outs = [run_extreme(make(f, round(steps / f))) for f in (1.0, 0.5, 0.25)]
        errors = [o.energy_error if o.status == "stable" else math.nan for o in outs]
        p = energy_order(result, label, errors)
        rows.append([label, outs[0].dt, steps, *errors, p])
    return rows


def envelope(ctx: Context, cfg: dict) -> list[dict]:
    """Largest stable dt against T and mass (benchmarks.time_step.largest_step)."""
    records = []
    for mass in cfg["masses"]:
        n_side = max(round(10.0 * (0.4 / mass) ** (1.0 / 3.0)), 4)
        for T in cfg["temperatures"]:
            model = make_model(paper_fluid(), BACKEND, method="all_pairs", threads=1)
            state = lattice_state(n_side, 0.4, mass=mass)
            rho_long = model.long_density(state)
            state.u[:] = model.internal_energy(np.full(state.n, T), rho_long)
            limits = model.stable_time_step(state, model.evaluate(state))
            cause, estimate = min(limits.items(), key=lambda kv: kv[1])
            dt_max, trials = largest_step(model, state, T, estimate, cfg)
            records.append({"mass": mass, "N": state.n, "T": T, "dt": dt_max,
                            "estimate": estimate, "cause": cause, "trials": trials})
            ctx.log(f"{NAME}: envelope m {mass}, T {T}: {dt_max:.3g} (estimate {estimate:.3g})")
    return records


def extremes(ctx: Context) -> CaseResult:
    """The matrix of extreme runs, their checks, the refusals and the stable envelope."""
    cfg = ctx.pick(SIZES)
    result = CaseResult(NAME, TITLE, parameters={"backend": BACKEND, "threads": 1,
                                                 "integrator": "kick_drift_kick", **{
                                                     k: v for k, v in cfg.items()
                                                     if k != "envelope"}})
    outcomes = []
    for spec in matrix(cfg):
        out = run_extreme(spec)
        ctx.log(f"{NAME}: {spec.name}: {out.status} after {out.steps} steps "
                f"({out.wall:.1f} s) {out.message[:100]}")
        judge(result, out)
        outcomes.append(out)
    refusals(result)
    light_mass_refused(result)
    order_rows = order_study(result, cfg["order_steps"])
    records = envelope(ctx, cfg["envelope"])
    _tables(result, outcomes, order_rows, records)
    _headline(result, outcomes, records)
    result.figures.append(save_figure(ctx.out, f"{NAME}_modes", lambda ax: _draw_modes(
        ax, [o for o in outcomes if o.spec.group == "temperature"])))
    result.figures.append(save_figure(ctx.out, f"{NAME}_envelope",
                                      lambda ax: _draw_envelope(ax, records)))
    return result


def _tables(result: CaseResult, outcomes: list[Outcome], order_rows: list[list],
            records: list[dict]) -> None:
    t = result.table("Extreme runs", [
        "case", "group", "N", "dt", "dt / limit", "limit", "expected", "outcome", "steps",
        "|dP| / sum m|v|", "|dE| / thermal", "mean T", "max mode", "wall s", "guard message"])
    for o in outcomes:
        t.add(o.spec.name, o.spec.group, o.n, o.dt, o.dt / o.limit[1], o.limit[0],
              o.spec.expect, o.status, o.steps, o.momentum_error,
              o.energy_error if not o.thermostat else None,
              o.mean_T if o.status == "stable" else None,
              max(o.mode_amps) if o.mode_amps else None, o.wall, o.message[:120])
    t = result.table("Growth of the longest density mode against the linearised SPH model", [
        "case", "h", "neighbours within h", "measured rate (1/ns)", "theory (1/ns)",
        "measured / theory", "checked"])
    for o in outcomes:
        rate = theory_rate(o) if o.status == "stable" else math.nan
        if rate > 0:
            h = parse_scene(o.spec.scene).numerics.h
            within = 4.0 / 3.0 * math.pi * h**3 * o.rho_mean / (o.self_density / float(
                kernels.lucy(0.0, h, 3)))
            measured = growth_rate(o)
            t.add(o.spec.name, h, within, measured, rate, measured / rate,
                  o.spec.physics == "separates")
    t = result.table("Energy error without thermostat (largest |E - E0| / sum m c_v T)", [
        "system", "dt at the limit", "steps at the limit", "error at dt", "at dt/2", "at dt/4",
        "order p (dt/2 -> dt/4)"])
    for row in order_rows:
        t.add(*row)
    t = result.table("Stable envelope: largest stable dt (short runs, Heun, thermostat)", [
        "mass", "N", "T", "largest stable dt", "Model.stable_time_step", "limiting cause",
        "ratio", "trial runs"])
    for r in records:
        t.add(r["mass"], r["N"], r["T"], r["dt"], r["estimate"], r["cause"],
              r["dt"] / r["estimate"], r["trials"])


def _headline(result: CaseResult, outcomes: list[Outcome], records: list[dict]) -> None:
    stable = sum(o.status == "stable" for o in outcomes)
    result.headline["runs stable / stopped by the guard"] = (
        f"{stable} / {len(outcomes) - stable}")
    result.headline["non-finite evaluations let through"] = sum(o.nonfinite for o in outcomes)
    if records:
        ratios = [r["dt"] / r["estimate"] for r in records]
        result.headline["largest stable dt / Model.stable_time_step"] = [min(ratios),
                                                                          max(ratios)]
    result.notes.append(
        "Stable runs are judged over the steps shown only; the envelope's short runs "
        "(benchmarks.time_step) can pass slowly growing instabilities.")
    result.notes.append(
        "The growth rate of the longest density mode is checked against the linearised SPH "
        "model at the paper's resolution (h = 2, about 34 particles within h).  With h = 1 "
        "and fewer particles within h (the light cases) the measured growth falls short of "
        "it (table above): the continuum limit of the pair sums needs more neighbours.")
    result.notes.append(
        "Near 1/b the guard stops fast flows (Mach 0.3 at rho b = 0.99) with T <= 0 whatever "
        "the time step: the symmetric SPH energy equation shares the pdV work of a pair "
        "equally, and next to 1/b a particle's neighbours can take more than its thermal "
        "energy.")


def _draw_modes(ax, outcomes: list[Outcome]) -> None:
    for k, o in enumerate(outcomes):
        ax.semilogy(o.mode_steps, o.mode_amps, color=f"C{k}", label=o.spec.name)
        rate = theory_rate(o)
        if rate > 0 and o.mode_amps:
            t = np.asarray(o.mode_time)
            i = len(t) // 2
            ax.semilogy(o.mode_steps, o.mode_amps[i] * np.exp(rate * (t - t[i])), "--",
                        color=f"C{k}", lw=0.8, label=f"theory rate {rate:.3g}/ns")
    ax.axhline(UNIFORM_AMPLITUDE, color="grey", lw=0.8, label="uniform threshold")
    ax.set_ylim(1e-4, 1.0)
    ax.set_xlabel("step")
    ax.set_ylabel("fundamental density mode |n(k)| / mean")
    ax.legend(fontsize=7)


def _draw_envelope(ax, records: list[dict]) -> None:
    for k, mass in enumerate(sorted({r["mass"] for r in records})):
        sel = sorted((r["T"], r["dt"], r["estimate"]) for r in records if r["mass"] == mass)
        t, dt, est = zip(*sel, strict=True)
        ax.plot(t, dt, "o-", color=f"C{k}", label=f"largest stable, m = {mass:g}")
        ax.plot(t, est, "s--", color=f"C{k}", lw=0.8, label=f"stable_time_step, m = {mass:g}")
    ax.set_yscale("log")
    ax.set_xlabel("temperature T")
    ax.set_ylabel("time step (ns)")
    ax.legend(fontsize=7)
