"""Cases ``sound``, ``shear``, ``heat`` and ``sod``: each term of the model alone.

Scaled units throughout (length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns).  Every run starts from a perfect periodic lattice, with
hard collisions off, the Cython backend and kick-drift-kick steps at a
fraction of the model's stability limit.

- ``sound``: a small standing velocity wave in a uniform, stable water state,
  transport off, so only the equation of state acts.  The frequency of each
  Fourier mode is compared with the van der Waals adiabatic sound speed at
  long wavelength, and at every k with the dispersion relation of the SPH
  equations linearised on the lattice (:mod:`validation.waves`); the
  continuum (Fourier-transform) dispersion relation is shown beside them.
- ``shear``: a transverse velocity wave, shear viscosity only; its decay
  rate against eta k^2 / rho.  The fluid has no cohesion and a negligible
  pressure: on a lattice the background pressure gives shear waves a
  spurious rigidity and makes the lattice unstable (``sound`` reports the
  growth rate), which in water would mask the viscous decay.
- ``heat``: a temperature sine wave at uniform density, conduction only, in a
  fluid whose pressure is negligible (a = b = M = 0, k_b = 1e-4 c_v); its
  decay rate against lambda k^2 / (rho c_v).
- ``sod``: the ideal-gas limit (a = b = M = 0, gamma = 1.4) on Sod's shock
  tube against the exact Riemann solution (:mod:`validation.riemann`).

Theory comes from code: the EOS through :mod:`vdwsph.thermo`, the SPH
dispersion relations from lattice sums and Fourier transforms of the kernels
(:mod:`validation.waves`), Sod's solution from an exact Riemann solver.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from validation.record import CaseResult, Context, save_figure, saved_figure
from validation.riemann import SOD_LEFT, SOD_RIGHT, RiemannSolution, solve_riemann
from validation.waves import (
    DecayFit,
    LatticeWaves,
    OscillationFit,
    adiabatic_sound_speed,
    continuum_sound_omega,
    fit_decay,
    fit_oscillation,
    mode_amplitude,
)
from vdwsph import Fluid, Model, Simulation, State, kernels, water
from vdwsph.initial import lattice_positions
from vdwsph.lattice import lattice_state

__all__ = ["sound", "shear", "heat", "sod"]

Array = NDArray[np.float64]

BACKEND = "cython"
SKIN = 0.3


# ------------------------------------------------------------------ shared machinery


def _threads(ctx: Context, particles: int) -> int:
    """Two threads for the suite's larger runs; one for the fast tests and small systems,
    where OpenMP's overhead outweighs the work on a shared two-core machine."""
    return 1 if ctx.level == "test" or particles < 4000 else 2


def make_model(fluid: Fluid, h: float, H: float, threads: int, skin: float = SKIN,
               **numerics: float) -> Model:
    """A Model on the Cython backend with cell lists."""
    return Model(fluid, h, H, backend=BACKEND, neighbour_method="cells", skin=skin,
                 threads=threads, **numerics)


def set_uniform_temperature(state: State, model: Model, temperature: float | Array) -> None:
    """u = c_v T - a rho_L with the state's own long density, so T is exactly as given."""
    rho_long = model.long_density(state)
    state.u[:] = model.internal_energy(np.broadcast_to(temperature, (state.n,)), rho_long)


def stable_dt(state: State, model: Model, fraction: float) -> tuple[float, dict[str, float]]:
    """``fraction`` of the smallest stability limit of the state, and the limits."""
    limits = model.stable_time_step(state, model.evaluate(state))
    return fraction * min(limits.values()), limits


def check_off_support(spacing: float, dim: int, *radii: float) -> None:
    """ValueError if a lattice site may lie on a kernel's support sphere.

    lap W has a kink at r = H: a site exactly there makes the scheme's
    response one-sided, and the linear theory would not apply.  A site at
    distance r needs (r / spacing)^2 to be an integer; spacings for which it
    is are refused (a conservative test).
    """
    for radius in radii:
        n2 = (radius / spacing) ** 2
        if abs(n2 - round(n2)) < 1e-9:
            raise ValueError(f"spacing {spacing} puts lattice sites on the support {radius}")


Projector = Callable[[Simulation], Sequence[float]]
"""Mode amplitudes of the current state of a run."""


def sine_modes(ks: Sequence[float], values: Callable[[State], Array]) -> Projector:
    """Amplitudes of the sin(k x) modes of a per-particle field ``values(state)``."""
    def project(sim: Simulation) -> list[float]:
        v = values(sim.state)
        return [mode_amplitude(sim.state.x, v, k) for k in ks]
    return project


@dataclass
class ModeRecorder:
    """A writer recording, every ``every`` steps, the mode amplitudes ``project(sim)``.

    ``times`` and ``amplitudes`` (one row per record, one column per mode)
    grow as the run goes.
    """

    project: Projector
    every: int = 1
    times: list[float] = field(default_factory=list)
    amplitudes: list[Sequence[float]] = field(default_factory=list)

    def __call__(self, sim: Simulation) -> None:
        self.times.append(sim.state.time)
        self.amplitudes.append(list(self.project(sim)))

    def series(self) -> tuple[Array, Array]:
        """(times (n,), amplitudes (n, modes))."""
        return np.asarray(self.times), np.asarray(self.amplitudes)


def run_modes(state: State, model: Model, dt: float, steps: int,
              project: Projector) -> tuple[Array, Array]:
    """Run ``steps`` kick-drift-kick steps recording ``project`` at every step."""
    sim = Simulation(state, model, dt=dt, integrator="kick_drift_kick", hard_collision=0.0)
    rec = ModeRecorder(project)
    rec(sim)
    sim.writers.append(rec)
    sim.run(steps)
    return rec.series()


# ------------------------------------------------------------------ sound


@dataclass(frozen=True)
class SoundSetup:
    """One sound run: a lattice of water at (density, temperature), the given modes along x.

    Mode n has wavenumber 2 pi n / L, L = counts[0] * spacing the box length.

    ``amplitude`` is each mode's velocity amplitude relative to the sound speed;
    ``periods`` the run length in periods of the lowest mode.
    """

    label: str
    dim: int
    density: float
    temperature: float
    spacing: float
    counts: tuple[int, ...]
    modes: tuple[int, ...]
    periods: float
    dt_fraction: float = 0.5
    amplitude: float = 1e-4
    h: float = 2.0
    H: float = 4.0

    @property
    def length(self) -> float:
        return self.counts[0] * self.spacing

    @property
    def ks(self) -> list[float]:
        return [2.0 * math.pi * n / self.length for n in self.modes]


SOUND_FLUID = water(eta=0.0, eta_v=0.0, conductivity=0.0)
"""Water with every transport coefficient off: only the EOS (with M) acts."""

LATTICE_TOLERANCE = 0.005
"""omega within 0.5% of the lattice dispersion relation: with velocity amplitudes 1e-4 c
the run is linear to ~1e-4, and the time step's frequency error, which falls as dt^2, is
at most 0.3% for the omega dt <= 0.15 used here."""

EOS_TOLERANCE = 0.02
"""omega/k of the longest wave within 2% of the EOS sound speed, where the scheme's
predicted dispersion and lattice error (listed in the table) stay below 1%."""


@dataclass
class SoundRun:
    """What one sound run measured, and its theory."""

    setup: SoundSetup
    c_eos: float
    times: Array
    amplitudes: Array
    fits: list[OscillationFit]
    lattice: list[float]
    continuum: list[float]
    growth_rate: float
    dt: float
    steps: int


def run_sound(setup: SoundSetup, threads: int) -> SoundRun:
    """Excite the modes as standing velocity waves v_x = A c sin(k x) and record v_x's modes."""
    check_off_support(setup.spacing, setup.dim, setup.h, setup.H)
    fluid, T, rho = SOUND_FLUID, setup.temperature, setup.density
    c = adiabatic_sound_speed(fluid, rho, T)
    state = lattice_state(setup.counts, setup.spacing, rho * setup.spacing**setup.dim)
    model = make_model(fluid, setup.h, setup.H, threads)
    set_uniform_temperature(state, model, T)
    for k in setup.ks:
        state.v[:, 0] += setup.amplitude * c * np.sin(k * state.x[:, 0])
    dt, _ = stable_dt(state, model, setup.dt_fraction)
    steps = int(math.ceil(setup.periods * setup.length / c / dt))
    times, amps = run_modes(state, model, dt, steps,
                             sine_modes(setup.ks, lambda st: st.v[:, 0]))
    theory = LatticeWaves(fluid, rho, T, setup.spacing, setup.dim, setup.h, setup.H)
    return SoundRun(
        setup, c, times, amps,
        [fit_oscillation(times, amps[:, j]) for j in range(len(setup.ks))],
        [theory.sound_omega(k) for k in setup.ks],
        [continuum_sound_omega(fluid, rho, T, k, setup.h, setup.H, setup.dim)
         for k in setup.ks],
        theory.max_growth_rate(8 if setup.dim == 3 else 16)[0], dt, steps,
    )


def _sound_setups(level: str) -> list[SoundSetup]:
    """The runs of each level: the liquid at T = 0.5 (2D, and 3D at full), supercritical 2D.

    Only odd modes are excited together: no two of them add up to a third, so
    the near-resonant three-wave coupling of weakly dispersive sound cannot
    feed one measured mode from the others.  Spacings keep lattice sites off
    the support spheres (:func:`check_off_support`).
    """
    liquid_2d = SoundSetup("2D liquid", 2, 1.45, 0.5, 0.45, (178, 20), (1, 3, 5, 7), 2.0)
    if level == "test":
        return [SoundSetup("2D liquid", 2, 1.45, 0.5, 0.45, (89, 20), (1, 3), 2.0)]
    setups = [liquid_2d, SoundSetup("2D supercritical", 2, 0.5, 1.5, 0.45, (89, 20), (1, 3, 5),
                                    1.5, dt_fraction=0.3)]
    if level == "full":
        setups.append(SoundSetup("3D liquid", 3, 1.45, 0.5, 0.75, (40, 12, 12), (1, 3), 2.0))
    return setups


def sound(ctx: Context) -> CaseResult:
    """Sound speed of a small wave in uniform water against the EOS and the SPH dispersion."""
    result = CaseResult("sound", "Sound waves: the equation of state alone")
    runs = []
    for setup in _sound_setups(ctx.level):
        ctx.log(f"sound: {setup.label}, {np.prod(setup.counts)} particles")
        runs.append(run_sound(setup, _threads(ctx, int(np.prod(setup.counts)))))
    _sound_checks(result, runs)
    _sound_tables(result, runs)
    _spacing_table(result)
    result.figures.append(save_figure(ctx.out, "sound_modes", lambda ax: _draw_modes(ax, runs[0])))
    result.figures.append(save_figure(ctx.out, "sound_dispersion",
                                      lambda ax: _draw_dispersion(ax, runs)))
    result.parameters = {"fluid": "water, eta = eta_v = lambda = 0", "h": 2.0, "H": 4.0,
                         "backend": BACKEND, "integrator": "kick_drift_kick"}
    result.notes.append(
        "The lattice dispersion relation is the SPH scheme linearised on the perfect lattice "
        "(lattice sums of the kernels, validation/waves.py); the continuum one replaces the "
        "sums by integrals (the kernels' Fourier transforms).  Their difference is the "
        "scheme's discretisation error at this spacing, mostly the background pressure's "
        "term, which oscillates with the spacing as lattice sites cross the kernel's "
        "support and shrinks as the spacing falls at fixed h (theory-only table)."
    )
    result.notes.append(
        "A perfect square lattice is an unstable equilibrium of the scheme: short shear "
        "modes grow from round-off at the rate listed (per unit time; 0 where no unstable "
        "mode was found on the sampled grid of wavevectors).  Each run ends well before "
        "round-off can grow to the wave's amplitude; the fit residual shows it did."
    )
    return result


def _sound_checks(result: CaseResult, runs: list[SoundRun]) -> None:
    for run in runs:
        s, k0 = run.setup, run.setup.ks[0]
        fit0 = run.fits[0]
        result.check(f"{s.label}: c from mode {s.modes[0]} vs EOS", fit0.omega / k0, run.c_eos,
                     EOS_TOLERANCE, unit="length/time",
                     detail=f"adiabatic sound speed of the vdW EOS at rho = {s.density}, "
                            f"T = {s.temperature}, c_v = k_b (vdwsph.thermo.pressure "
                            "derivatives); wavelength "
                            f"{s.length / s.modes[0]:.4g} = {s.length / s.modes[0] / s.H:.3g} H")
        for n, k, fit, w_lat in zip(s.modes, s.ks, run.fits, run.lattice, strict=True):
            result.check(f"{s.label}: omega of mode {n} vs lattice dispersion", fit.omega,
                         w_lat, LATTICE_TOLERANCE, unit="1/time",
                         detail=f"SPH equations linearised on the lattice, k = {k:.4g}")
        worst = max(f.residual for f in run.fits)
        result.check(f"{s.label}: largest rms misfit of a pure cosine", worst, 0.0, 0.01,
                     relative=False,
                     detail="a linear, undamped standing wave; growth of the lattice "
                            "instability would show here")


def _sound_tables(result: CaseResult, runs: list[SoundRun]) -> None:
    t = result.table("Sound: measured omega/k against theory (length/time)",
                     ["run", "mode", "k", "k H", "measured", "lattice theory", "continuum theory",
                      "EOS c", "measured / lattice - 1", "fit misfit"])
    for run in runs:
        for n, k, fit, wl, wc in zip(run.setup.modes, run.setup.ks, run.fits, run.lattice,
                                     run.continuum, strict=True):
            t.add(run.setup.label, n, k, k * run.setup.H, fit.omega / k, wl / k, wc / k,
                  run.c_eos, fit.omega / wl - 1.0, fit.residual)
    r = result.table("Sound: runs", ["run", "dim", "rho", "T", "spacing", "particles", "dt",
                                     "steps", "run time", "lattice instability rate"])
    for run in runs:
        s = run.setup
        r.add(s.label, s.dim, s.density, s.temperature, s.spacing, int(np.prod(s.counts)),
              run.dt, run.steps, run.steps * run.dt, run.growth_rate)
    result.headline.update({
        f"{run.setup.label}: c (mode {run.setup.modes[0]}) / EOS c":
            run.fits[0].omega / run.setup.ks[0] / run.c_eos for run in runs
    })


SPACING_STUDY = {2: (0.55, 0.45, 0.35, 0.3, 0.22), 3: (0.9, 0.75, 0.65, 0.55)}
"""Lattice spacings of the theory-only table of the scheme's long-wave sound speed."""


def _spacing_table(result: CaseResult, wavelength: float = 80.0) -> None:
    """Theory only: the lattice's long-wave sound speed against the EOS, by spacing (h = 2).

    The last row of each dimension is the continuum limit (spacing -> 0).
    """
    t = result.table(
        f"Sound, theory only: omega/k at wavelength {wavelength:g} relative to the EOS",
        ["dim", "spacing", "h / spacing", "liquid (1.45, 0.5): c / c_EOS - 1",
         "supercritical (0.5, 1.5): c / c_EOS - 1"])
    k = 2.0 * math.pi / wavelength
    states = ((1.45, 0.5), (0.5, 1.5))
    c = [adiabatic_sound_speed(SOUND_FLUID, rho, T) for rho, T in states]
    for dim, spacings in SPACING_STUDY.items():
        for sp in spacings:
            w = [LatticeWaves(SOUND_FLUID, rho, T, sp, dim, 2.0, 4.0).sound_omega(k)
                 for rho, T in states]
            t.add(dim, sp, 2.0 / sp, *(wi / k / ci - 1.0 for wi, ci in zip(w, c, strict=True)))
        w = [continuum_sound_omega(SOUND_FLUID, rho, T, k, 2.0, 4.0, dim) for rho, T in states]
        t.add(dim, "continuum", "-", *(wi / k / ci - 1.0 for wi, ci in zip(w, c, strict=True)))


def _draw_modes(ax, run: SoundRun) -> None:
    """The lowest and the highest mode: every third sample, and the lattice theory's cosine."""
    for j in sorted({0, len(run.setup.modes) - 1}):
        fit, w = run.fits[j], run.lattice[j]
        line, = ax.plot(run.times[::3], run.amplitudes[::3, j], ".", ms=3,
                        label=f"mode {run.setup.modes[j]}")
        ax.plot(run.times, fit.amplitude * np.cos(w * run.times + fit.phase), "-",
                color=line.get_color(), lw=0.8)
    ax.set_xlabel("time")
    ax.set_ylabel("v_x mode amplitude (length/time)")
    ax.set_title(f"{run.setup.label}: points measured, lines the lattice theory's omega")
    ax.legend(fontsize=8)


def _draw_dispersion(ax, runs: list[SoundRun]) -> None:
    for run in runs:
        s = run.setup
        k = np.linspace(0.5 * s.ks[0], 1.2 * s.ks[-1], 40)
        theory = LatticeWaves(SOUND_FLUID, s.density, s.temperature, s.spacing, s.dim, s.h, s.H)
        line, = ax.plot(k * s.H, [theory.sound_omega(q) / q / run.c_eos for q in k], "-",
                        label=f"{s.label}: lattice theory")
        ax.plot(k * s.H, [continuum_sound_omega(SOUND_FLUID, s.density, s.temperature, q, s.h,
                                                s.H, s.dim) / q / run.c_eos for q in k],
                "--", color=line.get_color(), label=f"{s.label}: continuum theory")
        ax.plot(np.array(s.ks) * s.H, [f.omega / q / run.c_eos for f, q in zip(run.fits, s.ks,
                                                                           strict=True)],
                "o", color=line.get_color(), label=f"{s.label}: measured")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("k H")
    ax.set_ylabel("(omega / k) / c_EOS")
    ax.legend(fontsize=7)


# ------------------------------------------------------------------ shear and heat


def quiet_fluid(eta: float = 0.0, conductivity: float = 0.0) -> Fluid:
    """A fluid whose pressure is negligible: a = b = M = 0, k_b = 1e-4 c_v, c_v = water's k_b.

    Its sound speed, sqrt(gamma k_b T), is 1.8 at T = 1: waves, and the
    lattice's spurious shear rigidity and instability (both scale with the
    pressure), are far slower than the diffusion being measured.  Only the
    transport coefficient given is on.
    """
    c_v = water().k_b
    return Fluid(a=0.0, b=0.0, k_b=1e-4 * c_v, M=0.0, c_v=c_v, eta=eta, conductivity=conductivity)


DIFFUSION_TEMPERATURE = 1.0
DIFFUSION_DENSITY = 1.0
LATTICE_RATE_TOLERANCE = 0.01
"""Decay rates within 1% of the lattice theory: kick-drift-kick's rate error (rate dt)^2/6
stays below 1e-3 and the fit window holds a decay of at least e^-1."""
CONTINUUM_RATE_TOLERANCE = 0.03
"""The longest wave's rate within 3% of D k^2: the kernel's smoothing lowers it by
1 - W^(k)^2 (<= 1.7% here, listed in the table) plus the lattice sums' error."""


@dataclass(frozen=True)
class DiffusionSetup:
    """A decaying wave on a lattice: ``pattern`` "wave" (modes 1.. along x) or "taylor-green".

    ``decays`` is the run length in e-foldings of the lowest mode's continuum
    rate D k^2; ``amplitude`` the wave's amplitude (velocity or temperature).
    """

    label: str
    dim: int
    spacing: float
    counts: tuple[int, ...]
    modes: tuple[int, ...] = (1,)
    pattern: str = "wave"
    decays: float = 1.5
    amplitude: float = 0.01
    dt_fraction: float = 0.5
    h: float = 2.0

    @property
    def length(self) -> float:
        return self.counts[0] * self.spacing

    @property
    def wavevectors(self) -> list[Array]:
        """The wavevector of each mode (k along x; (k, k) for Taylor-Green)."""
        out = []
        for n in self.modes:
            kv = np.zeros(self.dim)
            kv[0] = 2.0 * math.pi * n / self.length
            if self.pattern == "taylor-green":
                kv[1] = kv[0]
            out.append(kv)
        return out


@dataclass
class DiffusionRun:
    """What one decaying-wave run measured, and its theory (rates in 1/time)."""

    setup: DiffusionSetup
    times: Array
    amplitudes: Array
    fits: list[DecayFit]
    lattice: list[float]
    continuum: list[float]
    plain: list[float]
    dt: float
    steps: int
    extra: dict[str, float] = field(default_factory=dict)


def _taylor_green(state: State, k: float, amplitude: float) -> None:
    """v = A (sin kx cos ky, -cos kx sin ky): divergence-free, decays as exp(-2 nu k^2 t)."""
    x, y = state.x[:, 0], state.x[:, 1]
    state.v[:, 0] = amplitude * np.sin(k * x) * np.cos(k * y)
    state.v[:, 1] = -amplitude * np.cos(k * x) * np.sin(k * y)


def _taylor_green_modes(k: float) -> Projector:
    """The Taylor-Green amplitude (2/N) sum (v_x sin kx cos ky - v_y cos kx sin ky)."""
    def project(sim: Simulation) -> list[float]:
        st = sim.state
        x, y = st.x[:, 0], st.x[:, 1]
        w = st.v[:, 0] * np.sin(k * x) * np.cos(k * y) - st.v[:, 1] * np.cos(k * x) * np.sin(k * y)
        return [2.0 / st.n * float(w.sum())]
    return project


def _diffusion_run(setup: DiffusionSetup, fluid: Fluid, diffusivity: float,
                   excite: Callable[[State], None], project: Projector,
                   lattice_rate: Callable[[LatticeWaves, Array], float],
                   threads: int) -> DiffusionRun:
    """Build the lattice, ``excite`` it, run ``decays`` e-foldings, fit each mode's decay."""
    rho, T = DIFFUSION_DENSITY, DIFFUSION_TEMPERATURE
    state = lattice_state(setup.counts, setup.spacing, rho * setup.spacing**setup.dim)
    model = make_model(fluid, setup.h, setup.h, threads)
    set_uniform_temperature(state, model, T)
    excite(state)
    dt, _ = stable_dt(state, model, setup.dt_fraction)
    kvs = setup.wavevectors
    slowest = diffusivity * float(kvs[0] @ kvs[0])
    steps = int(math.ceil(setup.decays / slowest / dt))
    times, amps = run_modes(state, model, dt, steps, project)
    theory = LatticeWaves(fluid, rho, T, setup.spacing, setup.dim, setup.h, setup.h)
    k2 = [float(kv @ kv) for kv in kvs]
    return DiffusionRun(
        setup, times, amps, [fit_decay(times, amps[:, j]) for j in range(len(kvs))],
        [lattice_rate(theory, kv) for kv in kvs],
        [diffusivity * q * kernels.fourier_transform(math.sqrt(q), setup.h, setup.dim) ** 2
         for q in k2],
        [diffusivity * q for q in k2], dt, steps,
    )


def _diffusion_checks(result: CaseResult, runs: list[DiffusionRun], law: str,
                      source: str) -> None:
    for run in runs:
        s = run.setup
        for n, fit, lat in zip(s.modes, run.fits, run.lattice, strict=True):
            result.check(f"{s.label}: decay rate of mode {n} vs lattice theory", fit.rate, lat,
                         LATTICE_RATE_TOLERANCE, unit="1/time",
                         detail=f"SPH equations linearised on the lattice ({source})")
        result.check(f"{s.label}: decay rate of mode {s.modes[0]} vs {law}", run.fits[0].rate,
                     run.plain[0], CONTINUUM_RATE_TOLERANCE, unit="1/time",
                     detail=f"{law} of the continuum equations, |k| = "
                            f"{math.sqrt(float(s.wavevectors[0] @ s.wavevectors[0])):.4g}")


def _diffusion_table(result: CaseResult, runs: list[DiffusionRun], title: str) -> None:
    t = result.table(title, ["run", "mode", "|k|", "|k| h", "measured", "lattice theory",
                             "continuum SPH (D k^2 W^2)", "D k^2", "measured / lattice - 1",
                             "fit misfit", "particles", "dt", "steps"])
    for run in runs:
        s = run.setup
        for n, kv, fit, lat, con, plain in zip(s.modes, s.wavevectors, run.fits, run.lattice,
                                              run.continuum, run.plain, strict=True):
            k = float(np.sqrt(kv @ kv))
            t.add(s.label, n, k, k * s.h, fit.rate, lat, con, plain, fit.rate / lat - 1.0,
                  fit.residual, int(np.prod(s.counts)), run.dt, run.steps)


def _draw_decays(ax, runs: list[DiffusionRun], ylabel: str) -> None:
    for run in runs:
        for j, (n, fit, lat) in enumerate(zip(run.setup.modes, run.fits, run.lattice,
                                              strict=True)):
            y = run.amplitudes[:, j] / fit.amplitude
            keep = y > 1e-3
            line, = ax.semilogy(run.times[keep], y[keep], ".", ms=2,
                                label=f"{run.setup.label}, mode {n}")
            ax.semilogy(run.times[keep], np.exp(-lat * run.times[keep]), "-", lw=0.8,
                        color=line.get_color())
    ax.set_xlabel("time")
    ax.set_ylabel(ylabel)
    ax.set_title("points measured, lines exp(-rate t) of the lattice theory")
    ax.legend(fontsize=7)


SHEAR_ETA = 100.0
"""Shear viscosity (scaled), the water preset's value."""


def _shear_setups(level: str) -> list[DiffusionSetup]:
    """Shear waves along x (2D; 3D at full) and a 2D Taylor-Green vortex."""
    setups = [DiffusionSetup("2D shear wave", 2, 0.5, (80, 10), (1, 2, 3)),
              DiffusionSetup("2D Taylor-Green", 2, 0.5, (80, 80), pattern="taylor-green")]
    if level == "full":
        setups.append(DiffusionSetup("3D shear wave", 3, 0.6, (67, 8, 8), (1, 2)))
    return setups


def run_shear(setup: DiffusionSetup, threads: int) -> DiffusionRun:
    """A transverse velocity wave (or Taylor-Green vortex) decaying under eta alone."""
    fluid = quiet_fluid(eta=SHEAR_ETA)
    nu = SHEAR_ETA / DIFFUSION_DENSITY
    kvs = setup.wavevectors
    if setup.pattern == "taylor-green":
        k = float(kvs[0][0])

        def excite(state: State) -> None:
            _taylor_green(state, k, setup.amplitude)
        project = _taylor_green_modes(k)
    else:
        ks = [float(kv[0]) for kv in kvs]

        def excite(state: State) -> None:
            for q in ks:
                state.v[:, 1] += setup.amplitude * np.sin(q * state.x[:, 0])
        project = sine_modes(ks, lambda st: st.v[:, 1])
    run = _diffusion_run(setup, fluid, nu, excite, project,
                         lambda th, kv: th.shear_rate(kv), threads)
    theory = LatticeWaves(fluid, DIFFUSION_DENSITY, DIFFUSION_TEMPERATURE, setup.spacing,
                          setup.dim, setup.h, setup.h)
    if setup.pattern == "wave":
        # the lattice's elastic response: xi'' + rate xi' + w_T^2 xi = 0 shifts the decay
        # rate by about w_T^2 / rate^2 (relative)
        run.extra["rigidity shift"] = theory.transverse_omega2(float(kvs[0][0])) / run.lattice[0]**2
    return run


def shear(ctx: Context) -> CaseResult:
    """Decay of shear waves and of a Taylor-Green vortex against eta k^2 / rho."""
    result = CaseResult("shear", "Shear waves: viscosity alone")
    runs = []
    for setup in _shear_setups(ctx.level):
        ctx.log(f"shear: {setup.label}, {np.prod(setup.counts)} particles")
        runs.append(run_shear(setup, _threads(ctx, int(np.prod(setup.counts)))))
    _diffusion_checks(result, runs, "nu k^2", "eta |A|^2 / rho^3")
    _diffusion_table(result, runs, "Shear: decay rates (1/time)")
    result.figures.append(save_figure(ctx.out, "shear_decay",
                                      lambda ax: _draw_decays(ax, runs, "velocity mode / A")))
    result.parameters = {"eta": SHEAR_ETA, "rho": DIFFUSION_DENSITY,
                         "fluid": "a = b = M = 0, k_b = 1e-4 c_v (negligible pressure)",
                         "h": 2.0, "backend": BACKEND, "integrator": "kick_drift_kick"}
    result.headline.update({f"{r.setup.label}: rate / nu k^2": r.fits[0].rate / r.plain[0]
                            for r in runs})
    shifts = [r.extra["rigidity shift"] for r in runs if "rigidity shift" in r.extra]
    result.notes.append(
        "Shear waves v_y = A sin(k x) and the vortex v = A (sin kx cos ky, -cos kx sin ky), "
        f"A = {runs[0].setup.amplitude}, in a fluid without cohesion whose pressure is "
        "negligible.  On a lattice the background pressure p gives shear waves an elastic "
        "force, omega_T^2 xi (lattice sums, proportional to p).  In water at spacing 0.45, "
        "wavelengths 40 and 80, |omega_T^2| is 1 to 60 times the squared viscous rate, and "
        "negative: it would make the wave grow rather than decay.  Here it shifts the rate "
        f"by at most {max(shifts):.1e} (relative)."
    )
    return result


CONDUCTIVITY = 9.2e6
"""Thermal conductivity (scaled), the water preset's value."""


def _heat_setups(level: str) -> list[DiffusionSetup]:
    """Temperature waves along x (2D; 3D at full)."""
    setups = [DiffusionSetup("2D temperature wave", 2, 0.5, (80, 10), (1, 2, 3))]
    if level == "full":
        setups.append(DiffusionSetup("3D temperature wave", 3, 0.6, (67, 8, 8), (1, 2)))
    return setups


def run_heat(setup: DiffusionSetup, threads: int) -> DiffusionRun:
    """T = T0 + dT sum sin(k x) at uniform density, conduction alone."""
    fluid = quiet_fluid(conductivity=CONDUCTIVITY)
    chi = CONDUCTIVITY / (DIFFUSION_DENSITY * fluid.c_v)
    ks = [float(kv[0]) for kv in setup.wavevectors]

    def excite(state: State) -> None:
        dT = sum(setup.amplitude * np.sin(q * state.x[:, 0]) for q in ks)
        state.u += fluid.c_v * dT

    return _diffusion_run(setup, fluid, chi, excite,
                          sine_modes(ks, lambda st: st.u / fluid.c_v),
                          lambda th, kv: th.heat_rate(kv), threads)


def heat(ctx: Context) -> CaseResult:
    """Relaxation of a temperature sine wave against lambda k^2 / (rho c_v)."""
    result = CaseResult("heat", "Temperature waves: conduction alone")
    runs = []
    for setup in _heat_setups(ctx.level):
        ctx.log(f"heat: {setup.label}, {np.prod(setup.counts)} particles")
        runs.append(run_heat(setup, _threads(ctx, int(np.prod(setup.counts)))))
    _diffusion_checks(result, runs, "lambda k^2 / (rho c_v)",
                      "lambda |A|^2 / (rho^3 c_v)")
    _diffusion_table(result, runs, "Heat: decay rates (1/time)")
    result.figures.append(save_figure(ctx.out, "heat_decay",
                                      lambda ax: _draw_decays(ax, runs, "temperature mode / dT")))
    fluid = quiet_fluid(conductivity=CONDUCTIVITY)
    result.parameters = {"conductivity": CONDUCTIVITY, "c_v": fluid.c_v, "k_b": fluid.k_b,
                         "rho": DIFFUSION_DENSITY, "T0": DIFFUSION_TEMPERATURE,
                         "dT": runs[0].setup.amplitude, "h": 2.0, "backend": BACKEND,
                         "integrator": "kick_drift_kick"}
    result.headline.update({f"{r.setup.label}: rate / (lambda k^2 / rho c_v)":
                            r.fits[0].rate / r.plain[0] for r in runs})
    result.notes.append(
        "The pressure rho k_b T is made negligible (k_b = 1e-4 c_v) so that the wave does "
        "not drive sound: isochoric (lambda/(rho c_v)) and isobaric (lambda/(rho c_p)) "
        "diffusivities then differ by k_b/c_v = 1e-4, and the sound speed sqrt(gamma k_b T) "
        "= 1.8 gives acoustic rates far below the decay rates."
    )
    return result


# ------------------------------------------------------------------ sod


GAMMA = 1.4
SOD_FLUID = Fluid(a=0.0, b=0.0, k_b=1.0, M=0.0, c_v=1.0 / (GAMMA - 1.0))
"""The ideal gas p = rho k_b T = (gamma - 1) rho u with gamma = 1.4 (k_b = 1)."""
SOD_TIME = 0.2
"""Sod's time: in the box of length 2 no wave has met its mirror image's by then."""
SOD_LENGTH = 2.0
AV_ALPHA, AV_BETA = 1.0, 2.0
"""Monaghan's artificial viscosity, his usual coefficients."""
SOD_KAPPA = 2.5
"""h in units of the low-density side's particle spacing."""

# Transverse counts 17 (dense) and 6 (dilute) and columns in the ratio 48 : 17 give
# equal masses, the exact density ratio 8, and spacings within 0.4% of square on
# both sides (sqrt(8) = 2.828; 17/6 = 2.833, 48/17 = 2.824).
_ROWS_DENSE, _ROWS_DILUTE, _COLS_UNIT = 17, 6, 48


@dataclass(frozen=True)
class SodSetup:
    """Sod's tube in a periodic 2D box of length 2: the dense state in [0, 1), dilute in [1, 2).

    ``refine`` j gives 48 j columns of dense particles per unit length.
    Interfaces at x = 1 (Sod's problem) and x = 0 = 2 (its mirror image).
    """

    refine: int
    dt_fraction: float = 0.25

    @property
    def dense_spacing(self) -> float:
        return 1.0 / (_COLS_UNIT * self.refine)

    @property
    def h(self) -> float:
        return SOD_KAPPA * self.dense_spacing * _ROWS_DENSE / _ROWS_DILUTE

    @property
    def width(self) -> float:
        return _ROWS_DENSE * self.dense_spacing

    @property
    def skin(self) -> float:
        return 0.1 * self.h

    @property
    def particles(self) -> int:
        return (_COLS_UNIT * _ROWS_DENSE + _ROWS_DENSE * _ROWS_DILUTE) * self.refine


def sod_state(setup: SodSetup) -> State:
    """Equal-mass lattices of Sod's two states, u = c_v T = p / ((gamma - 1) rho)."""
    s, w, half = setup.dense_spacing, setup.width, SOD_LENGTH / 2
    cols_dense = _COLS_UNIT * setup.refine
    cols_dilute = _ROWS_DENSE * setup.refine  # 48 j * 17 / (8 * 6): density ratio exactly 8
    dense = lattice_positions([half, w], [cols_dense, _ROWS_DENSE])
    dilute = lattice_positions([half, w], [cols_dilute, _ROWS_DILUTE])
    dilute[:, 0] += half
    x = np.concatenate([dense, dilute])
    mass = SOD_LEFT.rho * s * s
    u = np.concatenate([np.full(len(dense), SOD_LEFT.p / SOD_LEFT.rho),
                        np.full(len(dilute), SOD_RIGHT.p / SOD_RIGHT.rho)]) / (GAMMA - 1.0)
    n = len(x)
    return State(x, np.zeros_like(x), u, np.full(n, mass), np.array([SOD_LENGTH, w]),
                 np.ones(2, dtype=bool))


def sod_exact(x: Array, t: float) -> tuple[Array, Array, Array]:
    """Exact (rho, v_x, p) at x in the periodic box: Sod's problem about x = 1 on
    [1/2, 3/2), its mirror image about x = 0 elsewhere (valid while the waves stay apart)."""
    sol = solve_riemann(SOD_LEFT, SOD_RIGHT, GAMMA)
    quarter = SOD_LENGTH / 4
    main = (x >= quarter) & (x < 3 * quarter)
    rho, v, p = np.empty_like(x), np.empty_like(x), np.empty_like(x)
    rho[main], v[main], p[main] = sol.sample((x[main] - SOD_LENGTH / 2) / t)
    xm = np.where(x[~main] >= 3 * quarter, x[~main] - SOD_LENGTH, x[~main])
    r, u, q = sol.sample(-xm / t)
    rho[~main], v[~main], p[~main] = r, -u, q
    return rho, v, p


def projected_kernel(h: float, n: int = 201) -> tuple[Array, Array]:
    """Lucy's 2D kernel integrated across y: (x, W1(x)) on [-h, h], W1 normalised to sum 1."""
    xs = np.linspace(-h, h, n)
    y = np.linspace(-h, h, 2001)
    w1 = np.array([np.trapezoid(kernels.lucy(np.hypot(x0, y), h, 2), y) for x0 in xs])
    return xs, w1 / w1.sum()


def kernel_floor_l1(h: float, t: float) -> float:
    """L1 distance (box average) between the exact density and the exact density smoothed
    by the kernel across x: the error of a profile no sharper than the kernel."""
    xs, w1 = projected_kernel(h)
    dx = xs[1] - xs[0]
    grid = np.arange(0.0, SOD_LENGTH, dx)
    rho = sod_exact(grid, t)[0]
    pad = len(xs) // 2
    padded = np.concatenate([rho[-pad:], rho, rho[:pad]])
    smooth = np.convolve(padded, w1, mode="valid")
    return float(np.mean(np.abs(smooth - rho)))


@dataclass
class SodRun:
    """A Sod run's particle data at the end, and what was measured from it."""

    setup: SodSetup
    x: Array
    rho: Array
    v: Array
    p: Array
    volume: Array
    dt: float
    steps: int
    solution: RiemannSolution

    @property
    def exact(self) -> tuple[Array, Array, Array]:
        return sod_exact(self.x, SOD_TIME)

    def l1(self, which: int = 0) -> float:
        """Volume-weighted box average of |q - q_exact| (0 density, 1 velocity, 2 pressure)."""
        q = (self.rho, self.v, self.p)[which]
        return float(np.sum(self.volume * np.abs(q - self.exact[which])) / self.volume.sum())

    def profile(self, lo: float, hi: float, width: float) -> tuple[Array, Array]:
        """Mean particle density in bins of ``width`` on [lo, hi): (centres, means)."""
        edges = np.arange(lo, hi + 0.5 * width, width)
        idx = np.digitize(self.x, edges) - 1
        ok = (idx >= 0) & (idx < len(edges) - 1)
        sums = np.bincount(idx[ok], self.rho[ok], len(edges) - 1)
        counts = np.bincount(idx[ok], minlength=len(edges) - 1)
        return 0.5 * (edges[1:] + edges[:-1]), sums / np.maximum(counts, 1)

    def shock_position(self, mirrored: bool = False) -> float:
        """Distance the shock travelled: where the binned density crosses the mean of the
        post-shock and the undisturbed densities, between the exact contact and x = 3/2."""
        sol, t, half = self.solution, SOD_TIME, SOD_LENGTH / 2
        mid = 0.5 * (sol.rho_star_right + SOD_RIGHT.rho)
        lo, hi = half + sol.u_star * t, 1.5 * half
        if mirrored:
            lo, hi = 1.5 * half, SOD_LENGTH - sol.u_star * t
        centres, means = self.profile(lo, hi, 0.25 * self.setup.h)
        above = means > mid
        if mirrored:
            k = int(np.argmax(above))  # first bin above, from the left
            x0, x1, r0, r1 = centres[k - 1], centres[k], means[k - 1], means[k]
            return float(SOD_LENGTH - (x0 + (mid - r0) * (x1 - x0) / (r1 - r0)))
        k = len(above) - 1 - int(np.argmax(above[::-1]))  # last bin above
        x0, x1, r0, r1 = centres[k], centres[k + 1], means[k], means[k + 1]
        return float(x0 + (mid - r0) * (x1 - x0) / (r1 - r0) - half)

    def plateau(self) -> tuple[float, float]:
        """Median pressure and velocity of the star region of Sod's problem, at least h
        from the rarefaction's tail, the contact and the shock."""
        sp, t, h, half = self.solution.speeds, SOD_TIME, self.setup.h, SOD_LENGTH / 2
        xi = self.x - half
        star = (xi > sp["left tail"] * t + h) & (xi < sp["right shock"] * t - h)
        star &= np.abs(xi - sp["contact"] * t) > h
        return float(np.median(self.p[star])), float(np.median(self.v[star]))


def run_sod(setup: SodSetup, threads: int) -> SodRun:
    """Sod's tube to t = 0.2 with Monaghan's artificial viscosity."""
    state = sod_state(setup)
    model = make_model(SOD_FLUID, setup.h, setup.h, threads, skin=setup.skin,
                       av_alpha=AV_ALPHA, av_beta=AV_BETA)
    dt, _ = stable_dt(state, model, setup.dt_fraction)
    steps = int(math.ceil(SOD_TIME / dt))
    dt = SOD_TIME / steps
    sim = Simulation(state, model, dt=dt, integrator="kick_drift_kick", hard_collision=0.0)
    sim.run(steps)
    f = sim.fields()
    return SodRun(setup, state.x[:, 0].copy(), f.rho.copy(), state.v[:, 0].copy(),
                  f.p_rep.copy(), state.m / f.rho, dt, steps,
                  solve_riemann(SOD_LEFT, SOD_RIGHT, GAMMA))


SOD_PLATEAU_TOLERANCE = 0.03
"""p* and u* within 3%: SPH's known deficit in the star region at coarse resolution."""
SOD_SHOCK_TOLERANCE = 0.02
"""Shock's distance travelled within 2% (0.2 h at the test's resolution)."""
SOD_SMEAR_WIDTH = 8.0
"""L1 tolerance: the error of the exact solution with its contact and shock each smeared
over 8 h (linear ramps).  The measured shock is about 3 h wide; the rest leaves room for
the contact's blip and the rarefaction, whose start-up error this one number lumps in."""


def smeared_l1(width: float) -> float:
    """Box-average L1 density error of the exact solution with its contact and shock (in both
    Riemann problems of the box) replaced by linear ramps of ``width``: jump * width / 4 each."""
    sol = solve_riemann(SOD_LEFT, SOD_RIGHT, GAMMA)
    jumps = (sol.rho_star_left - sol.rho_star_right) + (sol.rho_star_right - SOD_RIGHT.rho)
    return 2.0 * jumps * width / 4.0 / SOD_LENGTH


def _sod_setups(level: str) -> list[SodSetup]:
    return [SodSetup(j) for j in {"test": (4,), "quick": (4, 8), "full": (2, 4, 8, 16)}[level]]


def sod(ctx: Context) -> CaseResult:
    """Ideal gas (a = b = M = 0, gamma = 1.4) on Sod's shock tube against the exact solution."""
    result = CaseResult("sod", "Sod's shock tube: the ideal-gas limit")
    runs = []
    for setup in _sod_setups(ctx.level):
        ctx.log(f"sod: refinement {setup.refine}, h = {setup.h:.4g}")
        runs.append(run_sod(setup, _threads(ctx, setup.particles)))
    _sod_checks(result, runs)
    _sod_tables(result, runs)
    result.figures.append(_draw_sod_profiles(ctx.out, runs))
    if len(runs) > 1:
        result.figures.append(save_figure(ctx.out, "sod_convergence",
                                          lambda ax: _draw_sod_convergence(ax, runs)))
    result.parameters = {
        "gamma": GAMMA, "k_b": SOD_FLUID.k_b, "c_v": SOD_FLUID.c_v, "t": SOD_TIME,
        "box": f"{SOD_LENGTH} x 17 dense spacings, periodic", "av_alpha": AV_ALPHA,
        "av_beta": AV_BETA, "h / dilute spacing": SOD_KAPPA, "backend": BACKEND,
        "integrator": "kick_drift_kick",
    }
    result.notes.append(
        "Sod's states (rho, p) = (1, 1) | (0.125, 0.1) in a periodic box of length 2: the "
        "dense gas fills [0, 1), so the box holds Sod's problem at x = 1 and its mirror image "
        "at x = 0; no wave meets its image's before t = 0.2.  Equal-mass particles on square "
        "lattices (17 and 6 rows across, spacings in the ratio sqrt(8) to 0.4%).  No "
        "artificial conductivity: the pressure blip at the contact is the scheme's."
    )
    result.notes.append(
        "The equivalent smearing width is the width of linear ramps at the contact and the "
        "shock that would give the measured L1 error.  Shock and contact errors fall as h; "
        "the rarefaction carries a small start-up wiggle (from the initial jump) whose error "
        "falls more slowly and dominates at the finest resolution."
    )
    return result


def _sod_checks(result: CaseResult, runs: list[SodRun]) -> None:
    for run in runs:
        h = run.setup.h
        result.check(f"L1 density error, h = {h:.4g}", run.l1(0), 0.0,
                     smeared_l1(SOD_SMEAR_WIDTH * h), relative=False,
                     detail="box average of |rho - rho_exact| (volume weighted); tolerance: the "
                            f"exact solution with contact and shock smeared over "
                            f"{SOD_SMEAR_WIDTH:g} h (exact Riemann solver, validation/riemann.py)")
    best = runs[-1]
    sol = best.solution
    travel = sol.speeds["right shock"] * SOD_TIME
    result.check("shock distance travelled", best.shock_position(), travel,
                 SOD_SHOCK_TOLERANCE, unit="length",
                 detail="exact shock speed times t; measured where the binned density crosses "
                        "the mean of the post-shock and undisturbed densities")
    p_star, u_star = best.plateau()
    result.check("plateau pressure p*", p_star, sol.p_star, SOD_PLATEAU_TOLERANCE,
                 detail="exact p* (root of Toro's pressure function by brentq); median "
                        "over the star region, h away from its ends and the contact")
    result.check("plateau velocity u*", u_star, sol.u_star, SOD_PLATEAU_TOLERANCE,
                 unit="length/time", detail="exact u*; median over the same particles")
    if len(runs) > 1:
        order = _l1_order(runs)
        result.check("convergence order of the L1 density error", order, 1.0, 0.25,
                     relative=False,
                     detail="discontinuities smeared over a width proportional to h give "
                            "L1 ~ h^1; least-squares slope of log L1 against log h")


def _l1_order(runs: list[SodRun]) -> float:
    h = np.log([r.setup.h for r in runs])
    err = np.log([r.l1(0) for r in runs])
    return float(np.polyfit(h, err, 1)[0])


def _sod_tables(result: CaseResult, runs: list[SodRun]) -> None:
    sol = runs[0].solution
    travel = sol.speeds["right shock"] * SOD_TIME
    t = result.table("Sod: errors by resolution", [
        "refinement", "h", "particles", "steps", "L1 rho", "L1 tolerance",
        "equivalent smearing width / h", "L1 of the kernel-smoothed exact rho", "L1 v", "L1 p",
        "shock travel / exact - 1",
        "mirror: shock travel / exact - 1", "p* / exact - 1", "u* / exact - 1"])
    for r in runs:
        p_star, u_star = r.plateau()
        width = r.l1(0) / smeared_l1(1.0)
        t.add(r.setup.refine, r.setup.h, len(r.x), r.steps, r.l1(0),
              smeared_l1(SOD_SMEAR_WIDTH * r.setup.h), width / r.setup.h,
              kernel_floor_l1(r.setup.h, SOD_TIME), r.l1(1), r.l1(2),
              r.shock_position() / travel - 1.0, r.shock_position(True) / travel - 1.0,
              p_star / sol.p_star - 1.0, u_star / sol.u_star - 1.0)
    e = result.table("Sod: exact solution (validation/riemann.py)", ["quantity", "value"])
    for name, value in (("p*", sol.p_star), ("u*", sol.u_star), ("rho* left", sol.rho_star_left),
                        ("rho* right", sol.rho_star_right)):
        e.add(name, value)
    for name, value in sol.speeds.items():
        e.add(f"speed: {name}", value)
    result.headline.update({"L1 density error (finest)": runs[-1].l1(0),
                            "p* / exact": runs[-1].plateau()[0] / sol.p_star})
    if len(runs) > 1:
        result.headline["L1 convergence order"] = _l1_order(runs)


def _draw_sod_profiles(out, runs: list[SodRun]) -> str:
    grid = np.linspace(0.0, SOD_LENGTH, 4001)
    exact = sod_exact(grid, SOD_TIME)
    with saved_figure(out / "sod_profiles.png", 3, 1, figsize=(7.0, 8.5),
                      sharex=True) as (_, axes):
        for r in runs[-2:]:
            for ax, q in zip(axes, (r.rho, r.v, r.p), strict=True):
                ax.plot(r.x, q, ".", ms=1.5, label=f"SPH, h = {r.setup.h:.3g}")
        for ax, q, name in zip(axes, exact, ("density", "velocity", "pressure"), strict=True):
            ax.plot(grid, q, "k-", lw=0.8, label="exact")
            ax.set_ylabel(name)
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("x (Sod's interface at x = 1, its mirror at 0 = 2)")
    return "sod_profiles.png"


def _draw_sod_convergence(ax, runs: list[SodRun]) -> None:
    h = np.array([r.setup.h for r in runs])
    ax.loglog(h, [r.l1(0) for r in runs], "o-", label="L1 density error")
    ax.loglog(h, [smeared_l1(SOD_SMEAR_WIDTH * q) for q in h], "--",
              label=f"tolerance (discontinuities over {SOD_SMEAR_WIDTH:g} h)")
    ax.set_xlabel("h")
    ax.set_ylabel("L1 error (box average)")
    ax.legend(fontsize=8)
