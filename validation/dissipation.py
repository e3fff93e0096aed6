"""Validation case "dissipation": the time-step limits against the stiffest measured modes.

Conduction and viscosity are linear in u and v at fixed positions: du/dt =
L_c u + ..., dv/dt = L_v v + ...  Their fastest modes set how long an explicit
step may be.  The case measures the spectral radius of each operator (ARPACK,
scipy.sparse.linalg.eigs) on real states (``Model.evaluate`` with the positions held
and v = 0, the response to a small change of u or of v), and compares the model's
``conductive`` and ``viscous`` limits with the bound of the integrator:

- kick-drift-kick evaluates the new rates at the predicted u + dt r (and
  v + dt a): for a rate z u / dt the step maps (u, dt r) by
  [[1 + z/2, (1 + z)/2], [z, z]], whose eigenvalues stay in the unit disc for
  -1 < z < 0 only.  So the bound is dt < 1 / radius (Heun's is 2 / radius).
- on a perfect lattice of a fluid without pressure (conduction alone, as in
  the "heat" case) the radius is known in closed form: the largest decay
  rate lambda |A(k)|^2 / (rho^3 c_v) of the lattice sums over the box's
  wavevectors (:class:`validation.waves.LatticeWaves`).  The case checks the
  measured radius against it, and kick-drift-kick's bound itself: the wave
  of that k, stepped 20 times at 0.9 and at 1.2 of the bound, must shrink and
  grow at the largest |eigenvalue| of the map (0.868 and 1.272 per step).

On the real states (the paper's quench, the recommended kernel, the 2D quench and,
at the full level, a variable-h slab) the checks are: the conductive limit below the
kick-drift-kick bound in every state, the viscous limit below it in the near-uniform
starts (not the slab's); the table also gives the viscous ratio in the two-phase states
and each conduction radius against the continuum kappa max_k (k hat W(k))^2,
kappa = lambda / (rho c_v).
Scaled units (time 1 ns).
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.sparse.linalg import LinearOperator, eigs

from validation.record import CaseResult, Context
from validation.terms import (
    CONDUCTIVITY,
    DIFFUSION_DENSITY,
    DIFFUSION_TEMPERATURE,
    make_model,
    quiet_fluid,
    set_uniform_temperature,
)
from validation.waves import LatticeWaves
from vdwsph import kernels
from vdwsph.integrate import make_integrator
from vdwsph.lattice import lattice_state
from vdwsph.model import Model
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import load_scene
from vdwsph.state import State

__all__ = ["dissipation", "spectral_radius", "lattice_check", "kdk_amplification",
           "uniform_conduction_rate"]

ITERATIONS = 5000
"""ARPACK restarts at most."""
TOLERANCE = 1e-8
GROWTH_STEPS = 20
GROWTH_FACTORS = (0.9, 1.2)
RADIUS_TOL = 1e-3
GROWTH_TOL = 0.005
LATTICES = {"test": ((2, (16, 16), 2.0),), "quick": ((2, (16, 16), 2.0),),
            "full": ((2, (16, 16), 2.0), (3, (10, 10, 10), 2.0))}
"""(dimension, lattice counts, h) of the quiet lattices per level (spacing 1, density 1)."""


@dataclass(frozen=True)
class Setting:
    """A scene, the --set overrides and the steps at which its state is measured."""

    label: str
    scene: str
    overrides: tuple[str, ...]
    stops: tuple[int, ...]
    uniform_start: bool = True


SETTINGS = {
    "paper": Setting("3D quench (Lucy h 2, H 4), adaptive dt", "quench",
                     ("numerics.adaptive_dt=true",), (0, 400, 961)),
    "recommended": Setting("3D quench, Wendland C4 h 2.2, H 3, mass 0.25", "quench",
                           ("numerics.adaptive_dt=true", 'numerics.kernel="wendland_c4"',
                            "numerics.h=2.2", "numerics.H=3.0", "numerics.hard_collision=0.35",
                            "particles.mass=0.25"), (0, 961)),
    "2d": Setting("2D volume quench (Lucy h 2, H 4)", "volume_quench_2d", (), (0, 700, 3000)),
    "slab": Setting("3D slab at T = 0.7, variable h (eta 1.9)", "slab",
                    ('numerics.smoothing="adaptive"', "numerics.eta=1.9"), (0, 300),
                    uniform_start=False),
}
LEVEL_SETTINGS = {"test": ("paper",), "quick": ("paper",),
                  "full": ("paper", "recommended", "2d", "slab")}
LEVEL_STOPS = {"test": {"paper": (0,)}}


def spectral_radius(model: Model, state: State, which: str, seed: int = 1) -> float:
    """Largest |eigenvalue| (1/time) of d(du/dt)/du (``which`` "u") or d(dv/dt)/dv ("v")
    at ``state``'s positions with v = 0: ARPACK (scipy.sparse.linalg.eigs) on the response
    of ``model.evaluate`` to a small change of u or v (one evaluation per product)."""
    st = copy.deepcopy(state)
    st.v[:] = 0.0
    f0 = model.evaluate(st)
    base = (f0.dudt if which == "u" else f0.acc).copy()
    target = st.u if which == "u" else st.v
    keep = target.copy()
    scale = 1e-3 * float(np.abs(st.u).mean()) if which == "u" else 1e-3

    def product(d: np.ndarray) -> np.ndarray:
        target[...] = keep + scale * d.reshape(keep.shape)
        f = model.evaluate(st)
        target[...] = keep
        return (((f.dudt if which == "u" else f.acc) - base) / scale).ravel()

    size = keep.size
    operator = LinearOperator((size, size), matvec=product, dtype=np.float64)
    start = np.random.default_rng(seed).standard_normal(size)
    value = eigs(operator, k=1, which="LM", v0=start, tol=TOLERANCE, maxiter=ITERATIONS,
                 return_eigenvectors=False)
    return float(np.abs(value[0]))


def lattice_check(dim: int, counts: tuple[int, ...], h: float) -> dict[str, float]:
    """The quiet lattice of conduction alone: measured radius, the lattice theory's largest
    rate over the box's wavevectors, and the growth per kick-drift-kick step of that wave
    at each of :data:`GROWTH_FACTORS` / radius."""
    fluid = quiet_fluid(conductivity=CONDUCTIVITY)
    rho, spacing = DIFFUSION_DENSITY, 1.0
    theory = LatticeWaves(fluid, rho, DIFFUSION_TEMPERATURE, spacing, dim, h, h)
    axes = [2 * np.pi * np.arange(-(n // 2) + 1, n // 2 + 1) / (n * spacing) for n in counts]
    ks = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    rates = np.array([theory.heat_rate(k) if k @ k > 0 else 0.0 for k in ks])
    k_star = ks[int(rates.argmax())]

    def fresh() -> State:
        state = lattice_state(counts, spacing, rho * spacing**dim)
        set_uniform_temperature(state, model, DIFFUSION_TEMPERATURE)
        return state

    model = make_model(fluid, h, h, 1)
    radius = spectral_radius(model, fresh(), "u")
    out = {"radius": radius, "theory": float(rates.max()), "k h": float(np.sqrt(k_star @ k_star))
           * h}
    for factor in GROWTH_FACTORS:
        twins = [fresh(), fresh()]
        wave = np.cos(twins[1].x @ k_star)
        twins[1].u += 1e-6 * fluid.c_v * wave
        steppers = [make_integrator("kick_drift_kick", model, hard_collision=0.0)
                    for _ in twins]
        amps = []
        for _ in range(GROWTH_STEPS):
            for st, integrator in zip(twins, steppers, strict=True):
                integrator.step(st, factor / radius)
            amps.append(abs(float((twins[1].u - twins[0].u) @ wave)))
        d = np.log(np.asarray(amps))
        out[f"growth {factor:g}"] = float(np.exp(np.polyfit(np.arange(d.size)[5:], d[5:], 1)[0]))
    return out


def kdk_amplification(z: float) -> float:
    """Largest |eigenvalue| of kick-drift-kick's map for the rate z u / dt (z < 0)."""
    return float(np.abs(np.linalg.eigvals(np.array([[1 + z / 2, (1 + z) / 2], [z, z]]))).max())


def uniform_conduction_rate(model: Model, rho: float, dim: int) -> float:
    """kappa max_k (k hat W(k))^2, kappa = lambda / (rho c_v): the conduction operator's
    radius in a uniform fluid of density ``rho`` (1/time)."""
    k = np.linspace(0.01, 40.0, 8000) / model.h
    peak = float(np.max((k * kernels.fourier_transform(k, model.h, dim, model.kernel_id)) ** 2))
    return model.fluid.conductivity / (rho * model.fluid.c_v) * peak


def dissipation(ctx: Context) -> CaseResult:
    """The conductive and viscous limits against the measured stiffest modes."""
    result = CaseResult("dissipation", "Time-step limits against the stiffest measured modes "
                                       "of conduction and viscosity")
    table = result.table("Spectral radii and limits (scaled time); bound = 1 / radius "
                         "(kick-drift-kick)",
                         ["setting", "step", "rho min", "rho max", "conduction radius",
                          "conduction bound", "conductive limit", "limit / bound",
                          "viscous radius", "viscous bound", "viscous limit", "limit / bound",
                          "cfl limit", "conduction radius / continuum"])
    lat = result.table("Quiet lattices (conduction alone): radius against the lattice theory, "
                       "growth per step of its wave",
                       ["lattice", "h", "radius", "lattice theory", "k h of the fastest wave",
                        *(f"growth at {f:g} / radius" for f in GROWTH_FACTORS),
                        *(f"theory at {f:g}" for f in GROWTH_FACTORS)])
    for dim, counts, h in LATTICES[ctx.level]:
        name = f"{dim}D {'x'.join(map(str, counts))} lattice"
        out = lattice_check(dim, counts, h)
        lat.add(name, h, out["radius"], out["theory"], out["k h"],
                *(out[f"growth {f:g}"] for f in GROWTH_FACTORS),
                *(kdk_amplification(-f) for f in GROWTH_FACTORS))
        ctx.log(f"dissipation: {name}: radius {out['radius']:.6g} (theory {out['theory']:.6g})")
        result.check(f"{name}: conduction radius against the lattice theory", out["radius"],
                     out["theory"], RADIUS_TOL, unit="1/time",
                     detail="max over the box's wavevectors of lambda |A(k)|^2 / (rho^3 c_v)")
        for f in GROWTH_FACTORS:
            result.check(f"{name}: growth per kick-drift-kick step of that wave at dt = {f:g} "
                         "/ radius", out[f"growth {f:g}"], kdk_amplification(-f), GROWTH_TOL,
                         detail="largest |eigenvalue| of the scheme's map")
    for key in LEVEL_SETTINGS[ctx.level]:
        setting = SETTINGS[key]
        stops = LEVEL_STOPS.get(ctx.level, {}).get(key, setting.stops)
        sim = simulation_from_scene(load_scene(setting.scene, overrides=setting.overrides),
                                    threads=1)
        model, dim = sim.model, sim.state.x.shape[1]
        for stop in stops:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sim.run(stop - sim.state.step)
            fields = model.evaluate(sim.state)
            limits = dict(model.limits)
            rc = spectral_radius(model, sim.state, "u")
            rv = spectral_radius(model, sim.state, "v")
            table.add(setting.label, stop, fields.rho.min(), fields.rho.max(), rc, 1 / rc,
                      limits["conductive"], limits["conductive"] * rc, rv, 1 / rv,
                      limits["viscous"], limits["viscous"] * rv, limits["cfl"],
                      rc / uniform_conduction_rate(model, float(fields.rho.mean()), dim))
            ctx.log(f"dissipation: {setting.label} step {stop}: conduction bound {1 / rc:.3g} "
                    f"(limit {limits['conductive']:.3g}), viscous bound {1 / rv:.3g} "
                    f"(limit {limits['viscous']:.3g})")
            result.check(f"{setting.label}, step {stop}: conductive limit x conduction radius",
                         limits["conductive"] * rc, 0.0, 1.0, relative=False,
                         detail="kick-drift-kick is stable for dt x radius < 1")
            if stop == 0 and setting.uniform_start:
                result.check(f"{setting.label}, step 0: viscous limit x viscous radius",
                             limits["viscous"] * rv, 0.0, 1.0, relative=False,
                             detail="kick-drift-kick is stable for dt x radius < 1")
    result.notes.append(
        "Each radius is ARPACK's largest eigenvalue of Model.evaluate's response to a small "
        "change of u (conduction) or v (viscosity) at the state's positions with v = 0; the "
        "pressure does not depend on v and the work term vanishes at v = 0, so the response is the "
        "dissipative operator alone. The limits are those of the same evaluation "
        "(Model.limits).")
    result.parameters = {"iterations": ITERATIONS, "tolerance": TOLERANCE,
                         "growth_steps": GROWTH_STEPS, "growth_factors": GROWTH_FACTORS,
                         "lattices": LATTICES[ctx.level],
                         "settings": {k: SETTINGS[k].__dict__ for k in LEVEL_SETTINGS[ctx.level]}}
    return result
