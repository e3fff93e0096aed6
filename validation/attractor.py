"""Validation case "attractor": coexistence reached from both sides with a variable h.

A planar liquid slab in its vapour (periodic box, thermostat at T: the mean temperature,
or every particle's below T = 0.75, :data:`LOCAL_THERMOSTAT_BELOW`)
is started away from the Maxwell binodal on both sides: from *below* (the
liquid 5% thin, the vapour at half the binodal density) and from *above*
(the liquid 5% dense, the vapour at twice the binodal, or 1.5 times where
twice lies beyond 95% of the vapour spinodal).  The smoothing length
follows the density (``numerics.smoothing = "adaptive"``, docs/variable_h.md),
so the vapour is resolved: its h_i grows until it has its (4 pi / 3) eta^3
neighbours.  Each run is followed in time and reports where it ends.

Measured every ``every`` steps (scaled units, densities in mass / length^d):

- the far-field vapour as **mass per volume**: the mass farther from the
  slab's centre than its edge (98th percentile of the dense particles'
  distance) plus the 10-90 width w of the square-gradient interface plus
  the vapour's own long smoothing length H_v, divided by that volume; beside
  it the median SPH summation density of the same particles;
- the liquid as the mass per volume of the core, which ends the liquid's
  long smoothing length H_l inside the edge;
- both regions with cosine edges of +-0.5 (``CORE_TAPER``), which average a
  layering at the particle spacing away, and the folded density profile.

The end of a run is the mean over the last 30% of its samples with the
standard error of 5 block means.  Checks (issue 19): the far-field vapour
within 10% of the binodal and the liquid within 1%, from both starts.

The box is the same for both starts at one T: its transverse width is the
smallest the minimum image allows for the thinnest vapour's H_v (at half
the binodal), so no vapour particle is clamped at h_max.  The cost of a
step is measured against fixed h at the same N (the liquid's h and H).

Runs are long (3D: thousands of particles, thousands of steps), so each is
stored in ``<out>/attractor_runs/<key>.json`` as it ends and reused when the
case is run again with the same setup; ``python -m validation.attractor
--T 0.9 --side below`` runs single members (two shells run two at once).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from validation.record import CaseResult, Context, Table, saved_figure
from validation.slabs import _region_density, slab_centre
from vdwsph import thermo
from vdwsph.blocks import block_average
from vdwsph.fluid import water
from vdwsph.io.checkpoint import read_checkpoint, save_checkpoint
from vdwsph.model import StabilityError
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import parse_scene

SIDES = ("below", "above")
FULL_TEMPERATURES = (0.6, 0.7, 0.8, 0.9, 1.0)
"""The full case's temperatures (issue 19's targets).  T = 0.6 and 0.7 need boxes 19 and 15
wide (12,900 and 7,800 particles); T = 0.5 is in the requirements table only."""
VAPOUR_TOLERANCE = 0.10
LIQUID_TOLERANCE = 0.01
TAIL = 0.3

_SCENE = """
[domain]
dimension = {dim}
box = {box}
boundary = "periodic"

[fluid]
preset = "water"

[particles]
init = "slab"
axis = "{axis}"
slab_width = {slab}
mass = {mass}
liquid_density = {liquid}
vapour_density = {vapour}
{start}
seed = {seed}
temperature = {T}

[numerics]
h = {h}
H = {H}
kernel = "{kernel}"
dt = {dt}
adaptive_dt = {adaptive_dt}
cfl = {cfl}
integrator = "kick_drift_kick"
backend = "{backend}"
threads = {threads}
hard_collision = {hard}
{smoothing}

[[stage]]
steps = {steps}
thermostat = "{thermostat}"
temperature = {T}
{tau}

[output]
frame_every = 0
log_every = 0
checkpoint_every = 0
"""


@dataclass(frozen=True)
class SlabStart:
    """One slab run started off the binodal (scaled units).

    ``side`` is "below" (liquid x0.95, vapour x0.5) or "above" (liquid x1.05,
    vapour x2, or x1.5 near the spinodal).  ``eta`` and ``ratio`` = H/h set
    the neighbour counts of the two scales; ``slab`` and ``vapour_length``
    the thicknesses along the normal.
    """

    T: float
    side: str
    dim: int = 3
    eta: float = 1.8
    ratio: float = 1.5
    kernel: str = "lucy"
    mass: float = 0.4
    slab: float = 10.0
    vapour_length: float = 16.0
    steps: int = 4000
    every: int = 100
    seed: int = 1
    glass: bool = True
    backend: str = "cython"
    threads: int = 1
    hard: float = 0.5
    h_min: float = 1.5
    resolved_from: float = 0.7
    dt: float = 2e-4
    adaptive_dt: bool = True
    cfl: float = 0.8
    skin: float = 0.3
    stage_margin: int = 100
    """The thermostat's stage lasts ``stage_margin * steps`` steps of dt, so that it acts on
    every step: adaptive steps are longer than dt, and past the protocol's end a run has
    no thermostat.  The run is cut by its count of steps."""
    thermostat: str = "rescale"
    """"rescale" (the mean temperature) or "local" (every particle, time constant ``tau``):
    see :data:`LOCAL_THERMOSTAT_BELOW`."""
    tau: float = 0.01

    _DEFAULT_THERMOSTAT = ("rescale", 0.01)

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, not {self.side!r}")

    @property
    def binodal(self) -> tuple[float, float]:
        """(vapour, liquid) Maxwell densities at T."""
        v, liquid, _ = thermo.binodal(water(), self.T)
        return float(v), float(liquid)

    @property
    def factors(self) -> tuple[float, float]:
        """(vapour, liquid) start densities over the binodal's."""
        if self.side == "below":
            return 0.5, 0.95
        rho_v = self.binodal[0]
        spinodal_v = float(thermo.spinodal(water(), self.T)[0])
        return (2.0 if 2.0 * rho_v < 0.95 * spinodal_v else 1.5), 1.05

    def vapour_h(self, factor: float) -> float:
        """The short smoothing length of a uniform vapour at ``factor`` times the binodal."""
        h = self.eta * (self.mass / (factor * self.binodal[0])) ** (1 / self.dim)
        return max(self.h_min, h)

    @property
    def width(self) -> float:
        """Transverse box length: 2 (H_v + skin) for the vapour at ``resolved_from`` times
        the binodal (a thinner vapour is clamped at h_max until it has condensed that far)."""
        H_v = self.ratio * self.vapour_h(self.resolved_from)
        return float(max(10, math.ceil(2 * (H_v + self.skin))))

    @property
    def length(self) -> float:
        """Box length along the normal: the slab, twice (w + H_v) of the binodal vapour on each
        side, and 8 of far field."""
        w = float(thermo.interface_width(water(), self.T))
        margin = 2 * (w + self.ratio * self.vapour_h(1.0)) + 8.0
        return float(self.slab + max(self.vapour_length, math.ceil(margin)))

    def physics(self) -> dict:
        """The setup without the backend and the threads, which change results only at
        round-off (tests/test_backend_contract.py, tests/test_adaptive_backends.py)."""
        physics = {k: v for k, v in asdict(self).items() if k not in ("backend", "threads")}
        if (self.thermostat, self.tau) == self._DEFAULT_THERMOSTAT:  # the names of runs
            del physics["thermostat"], physics["tau"]                  # stored before them
        return physics

    @property
    def key(self) -> str:
        """A short hash of the setup's physics: the name of its stored run."""
        return self._name(self.physics())

    @property
    def lineage(self) -> str:
        """A short hash of the physics but the number of steps: runs of one lineage are
        one trajectory followed for longer, so a longer run continues a shorter one from
        its checkpoint (``<lineage>.checkpoint.h5``)."""
        return self._name({k: v for k, v in self.physics().items() if k != "steps"})

    def _name(self, physics: dict) -> str:
        text = json.dumps(physics, sort_keys=True)
        return f"T{self.T:g}_{self.side}_{hashlib.sha256(text.encode()).hexdigest()[:10]}"

    def scene_text(self, adaptive: bool = True, steps: int | None = None) -> str:
        rho_v, rho_l = self.binodal
        fv, fl = self.factors
        h_liquid = max(self.h_min, self.eta * (self.mass / rho_l) ** (1 / self.dim))
        box = [self.width] * (self.dim - 1) + [self.length]
        smoothing = (f'smoothing = "adaptive"\neta = {self.eta}\nh_min = {self.h_min}'
                     if adaptive else "")
        start = "glass = true" if self.glass else "jitter = 0.05"
        return _SCENE.format(
            dim=self.dim, box=box, axis="xyz"[self.dim - 1], slab=self.slab, mass=self.mass,
            liquid=fl * rho_l, vapour=fv * rho_v, start=start, seed=self.seed, T=self.T,
            h=round(h_liquid, 4), H=round(self.ratio * h_liquid, 4), kernel=self.kernel,
            dt=self.dt, adaptive_dt=str(self.adaptive_dt).lower(), cfl=self.cfl,
            backend=self.backend, threads=self.threads,
            hard=self.hard, smoothing=smoothing,
            steps=self.stage_margin * (steps or self.steps), thermostat=self.thermostat,
            tau=f"tau = {self.tau}" if self.thermostat == "local" else "")


@dataclass
class SlabRun:
    """The time series of one :class:`SlabStart` and its cost."""

    setup: SlabStart
    n: int
    time: list[float] = field(default_factory=list)
    vapour_mass: list[float] = field(default_factory=list)
    vapour_sph: list[float] = field(default_factory=list)
    liquid_mass: list[float] = field(default_factory=list)
    vapour_particles: list[int] = field(default_factory=list)
    profiles: list[list[float]] = field(default_factory=list)
    seconds_per_step: float = float("nan")
    fixed_seconds_per_step: float = float("nan")
    h_range: tuple[float, float] = (float("nan"), float("nan"))
    stopped: str | None = None  # the stability guard's message, if it stopped the run

    @property
    def steps_done(self) -> int:
        """Steps run so far (a sample at the start, then one every ``setup.every``)."""
        return (len(self.time) - 1) * self.setup.every

    def end(self, series: str) -> tuple[float, float]:
        """(mean, standard error) of the last 30% of ``series`` over its binodal value."""
        values = np.asarray(getattr(self, series), dtype=np.float64)
        k = max(2, int(round(TAIL * len(values))))
        rho_v, rho_l = self.setup.binodal
        ref = rho_l if series == "liquid_mass" else rho_v
        b = block_average(values[-k:] / ref, 5)
        return b.mean, b.error

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, doc: dict) -> SlabRun:
        doc = dict(doc)
        doc["setup"] = SlabStart(**doc["setup"])
        doc["h_range"] = tuple(doc["h_range"])
        return cls(**doc)


CORE_TAPER = 0.5
"""Half-width (length) of the cosine edges of the liquid core and of the far vapour: a
ramp wider than a liquid layer spacing (0.65-0.74) averages layering away
(:func:`validation.slabs.region_weights`)."""
PROFILE_BIN = 0.1


@dataclass(frozen=True)
class Sample:
    """One measurement of a slab (scaled units; densities in mass / length^d)."""

    vapour_mass: float  # far field: mass per volume beyond edge + w + H_v
    vapour_sph: float   # median SPH density of the far-field particles
    liquid_mass: float  # core: mass per volume within edge - H_l of the centre
    vapour_particles: int
    profile: list[float]  # mass per volume against the distance from the centre, in bins


def measure(sim, setup: SlabStart) -> Sample:
    """The far-field vapour, the liquid core and the folded profile of the current state.

    The slab's centre is the circular mean of its dense particles along the
    normal, its edge the 98th percentile of their distances from it.  The
    core ends H_l (the liquid's median long support) inside the edge, the far
    field begins w + H_v outside it, each with a cosine ramp of +-0.5.
    """
    st, f = sim.state, sim.fields()
    fluid = sim.model.fluid
    rho_v, rho_l = setup.binodal
    axis = setup.dim - 1
    z, Lz = st.x[:, axis], float(st.box[axis])
    dense = f.rho > 0.5 * (rho_v + rho_l)
    centre = slab_centre(z, st.m, f.rho, Lz)
    d = np.abs((z - centre + 0.5 * Lz) % Lz - 0.5 * Lz)
    edge = float(np.percentile(d[dense], 98))
    w = float(thermo.interface_width(fluid, setup.T))
    H = f.H if f.H is not None else np.full(st.n, float(sim.model.H))  # fixed h: one H
    outside = d > edge + 1.0
    vapour_H = float(np.median(H[outside])) if np.any(outside) else 0.0
    liquid_H = float(np.median(H[d < 0.5 * edge]))
    margin = edge + w + vapour_H
    area = float(np.prod(np.delete(st.box, axis)))
    core_edge = max(edge - liquid_H - CORE_TAPER, 2 * CORE_TAPER)
    liquid = _region_density(d, st.m, area, core_edge, CORE_TAPER, True, 0.5 * Lz)
    vapour = (_region_density(d, st.m, area, margin + CORE_TAPER, CORE_TAPER, False, 0.5 * Lz)
              if margin + 2 * CORE_TAPER < 0.5 * Lz else float("nan"))
    far = d > margin
    sph = float(np.median(f.rho[far])) if far.any() else float("nan")
    bins = np.arange(0.0, 0.5 * Lz + PROFILE_BIN, PROFILE_BIN)
    mass, _ = np.histogram(d, bins=bins, weights=st.m)
    profile = mass / (2 * area * PROFILE_BIN)
    return Sample(vapour, sph, liquid, int(far.sum()), [round(float(p), 6) for p in profile])


CHECKPOINT_EVERY = 1000
"""Steps between two saves of a running slab's state and samples (a killed run loses at
most these)."""


def _progress_paths(setup: SlabStart, folder: Path) -> tuple[Path, Path]:
    """The running slab's samples (JSON) and state (checkpoint) of ``setup``'s lineage."""
    return (folder / f"{setup.lineage}.progress.json",
            folder / f"{setup.lineage}.checkpoint.h5")


def _save_progress(sim, run: SlabRun, folder: Path) -> None:
    progress, checkpoint = _progress_paths(run.setup, folder)
    folder.mkdir(parents=True, exist_ok=True)
    save_checkpoint(checkpoint, sim.state, sim.state_dict(), run.setup.scene_text(),
                    run_id=run.setup.lineage, keep_previous=False)
    tmp = progress.with_suffix(".tmp")
    tmp.write_text(json.dumps(run.to_json()) + "\n")
    tmp.replace(progress)


def _continued(setup: SlabStart, folder: Path | None, log):
    """(simulation, run so far) from the lineage's checkpoint when it holds no more steps
    than ``setup`` asks for and its run was not stopped; else None."""
    if folder is None:
        return None
    progress, checkpoint = _progress_paths(setup, folder)
    if not (progress.is_file() and checkpoint.is_file()):
        return None
    run = SlabRun.from_json(json.loads(progress.read_text()))
    ckpt = read_checkpoint(checkpoint)
    if run.stopped or run.steps_done > setup.steps or ckpt.state.step != run.steps_done:
        return None
    run.setup = setup
    sim = simulation_from_scene(parse_scene(setup.scene_text(), source=setup.key),
                                state=ckpt.state)
    sim.load_state(ckpt.extra)
    log(f"  T={setup.T:g} {setup.side}: continuing from step {run.steps_done}")
    return sim, run


def run_slab(setup: SlabStart, log=print, folder: Path | None = None) -> SlabRun:
    """Run one slab, sampling every ``setup.every`` steps.  With ``folder``, its state and
    samples are saved there every :data:`CHECKPOINT_EVERY` steps and at the end, and a run
    of the same lineage saved there is continued instead of starting again."""
    continued = _continued(setup, folder, log)
    if continued is None:
        sim = simulation_from_scene(parse_scene(setup.scene_text(), source=setup.key))
        run = SlabRun(setup, sim.state.n)
    else:
        sim, run = continued
    rho_v, rho_l = setup.binodal

    def sample() -> None:
        m = measure(sim, setup)
        run.time.append(float(sim.state.time))
        run.vapour_mass.append(m.vapour_mass)
        run.vapour_sph.append(m.vapour_sph)
        run.liquid_mass.append(m.liquid_mass)
        run.vapour_particles.append(m.vapour_particles)
        run.profiles.append(m.profile)
        h = sim.fields().h
        if h is not None:
            run.h_range = (float(np.min(h)), float(np.max(h)))
        log(f"  T={setup.T:g} {setup.side} step {sim.state.step}: vapour "
            f"{m.vapour_mass / rho_v:.3f} (SPH {m.vapour_sph / rho_v:.3f}) x binodal, "
            f"liquid {m.liquid_mass / rho_l:.4f} x binodal, dt {sim.dt:.2e}")

    if continued is None:
        sample()
    seconds_before = run.seconds_per_step * run.steps_done if continued else 0.0
    t0 = time.perf_counter()

    def wall_per_step() -> float:  # over all of the run's steps, the saved ones included
        return (seconds_before + time.perf_counter() - t0) / max(sim.state.step, 1)

    try:
        while run.steps_done < setup.steps:
            sim.run(setup.every)
            sample()
            if folder is not None and (run.steps_done % CHECKPOINT_EVERY == 0
                                       or run.steps_done >= setup.steps):
                run.seconds_per_step = wall_per_step()
                _save_progress(sim, run, folder)
    except StabilityError as exc:  # recorded: the run's samples so far and why it stopped
        run.stopped = str(exc)
        log(f"  T={setup.T:g} {setup.side}: stopped: {exc}")
    run.seconds_per_step = wall_per_step()
    fixed = simulation_from_scene(parse_scene(setup.scene_text(adaptive=False, steps=60),
                                              source=f"{setup.key} fixed h"))
    fixed.run(10)
    t1 = time.perf_counter()
    fixed.run(50)
    run.fixed_seconds_per_step = (time.perf_counter() - t1) / 50
    return run


def stored_run(setup: SlabStart, folder: Path, log=print) -> SlabRun:
    """The run of ``setup`` from ``folder`` if one of its lineage is stored (any backend
    and threads, at least as many steps: :func:`find_stored`), else run it (continuing a
    shorter one from its checkpoint) and store it as ``<key>.json``."""
    path = folder / f"{setup.key}.json"
    found = find_stored(setup, folder)
    if found is not None:
        log(f"  T={setup.T:g} {setup.side}: stored run")
        return found
    run = run_slab(setup, log, folder)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(run.to_json(), indent=1) + "\n")
    tmp.replace(path)
    return run


def setups(level: str) -> list[SlabStart]:
    """The slab runs of a level: ``test`` a small 2D pair, ``quick`` 3D at T = 0.9, ``full``
    3D at T = 0.6-1.0."""
    if level == "test":
        base = SlabStart(1.0, "below", dim=2, eta=1.9, mass=0.25, slab=8.0, steps=600,
                         every=50, h_min=1.2, hard=0.35)
        return [replace(base, side=s) for s in SIDES]
    temperatures = (0.9,) if level == "quick" else FULL_TEMPERATURES
    steps = 6000 if level == "full" else 1500
    return [SlabStart(T, s, steps=steps,
                      thermostat="local" if T < LOCAL_THERMOSTAT_BELOW else "rescale")
            for T in temperatures for s in SIDES]


LOCAL_THERMOSTAT_BELOW = 0.75
"""Slabs below this T hold every particle's temperature (thermostat "local", tau 0.01 ns,
50-70 steps), not the mean.  With the mean held, at T = 0.7 from below the far vapour was
at T = 0.664 (the liquid at 0.701) after 5000 steps and its density fell from 0.49 to 0.465
of the binodal instead of rising: the particles that evaporate cool by expanding, and
conduction through the few vapour particles does not heat them back.  At T = 0.8-1.0 the
vapour's temperature was within 3e-4 of the liquid's at the end of every run."""


def attractor(ctx: Context) -> CaseResult:
    """Slabs from both sides of the binodal with a variable h; see the module docstring."""
    folder = ctx.out / "attractor_runs"
    runs = [stored_run(s, folder, ctx.log) for s in setups(ctx.level)]
    return case_result(ctx, runs, [])


def find_stored(setup: SlabStart, folder: Path) -> SlabRun | None:
    """The longest stored run in ``folder`` of ``setup``'s lineage (its physics but the
    number of steps) that ran at least ``setup.steps``, if there is one: a run continued
    for longer (``--steps``) stands for the shorter ones of its lineage."""
    best = None
    for stored in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        if stored.name.endswith(".progress.json"):  # a running (or continued) slab's
            continue
        run = SlabRun.from_json(json.loads(stored.read_text()))
        if run.setup.lineage == setup.lineage and run.setup.steps >= setup.steps \
                and (best is None or run.setup.steps > best.setup.steps):
            best = run
    return best


def case_result(ctx: Context, runs: list[SlabRun], missing: list[SlabStart]) -> CaseResult:
    """The case's checks, tables and figure from ``runs``; ``missing`` runs of the level
    are listed (and checked as failed) without being run."""
    result = CaseResult("attractor", "Coexistence as an attractor: slabs from both sides "
                        "of the binodal, variable h")
    first = runs[0].setup if runs else missing[0]
    result.parameters = {"dim": first.dim, "eta": first.eta, "H/h": first.ratio,
                         "kernel": first.kernel, "mass": first.mass, "slab": first.slab,
                         "vapour_length": first.vapour_length, "tail": TAIL}
    table = Table("Where each slab ends (densities over the binodal's; end = mean of the last "
                  "30% of the samples +- standard error)",
                  ["T", "start", "N", "box", "steps", "time (ns)", "vapour start",
                   "vapour end", "SPH vapour end", "far vapour particles", "liquid start",
                   "liquid end", "h range", "backend", "s/step", "fixed-h s/step"])
    for r in runs:
        s = r.setup
        rho_v, rho_l = s.binodal
        fv, fl = s.factors
        vm, vm_err = r.end("vapour_mass")
        vs, vs_err = r.end("vapour_sph")
        lm, lm_err = r.end("liquid_mass")
        if r.stopped:  # no end state: the checks fail, the note says why
            vm = vs = lm = float("nan")
            result.notes.append(f"T = {s.T:g} from {s.side} stopped after "
                                f"{r.steps_done} steps: {r.stopped}")
        box = "x".join(f"{b:g}" for b in [s.width] * (s.dim - 1) + [s.length])
        table.add(s.T, f"{s.side} (vapour x{fv:g}, liquid x{fl:g})", r.n, box,
                  r.steps_done, r.time[-1],
                  r.vapour_mass[0] / rho_v, f"{vm:.3f} +- {vm_err:.3f}",
                  f"{vs:.3f} +- {vs_err:.3f}", int(np.mean(r.vapour_particles[-5:])),
                  r.liquid_mass[0] / rho_l, f"{lm:.4f} +- {lm_err:.4f}",
                  f"{r.h_range[0]:.3g}-{r.h_range[1]:.3g}",
                  f"{s.backend}, {s.threads} thread(s)", r.seconds_per_step,
                  r.fixed_seconds_per_step)
        detail = f"{s.dim}D, started {s.side}; vdwsph.thermo.binodal"
        result.check(f"T = {s.T:g}, from {s.side}: far-field vapour (mass per volume)",
                     vm * rho_v, rho_v, VAPOUR_TOLERANCE, detail=detail)
        result.check(f"T = {s.T:g}, from {s.side}: liquid core (mass per volume)",
                     lm * rho_l, rho_l, LIQUID_TOLERANCE, detail=detail)
    for s in missing:
        result.notes.append(f"T = {s.T:g} from {s.side}: not run yet ({s.steps} steps, "
                            f"{particle_count(s)[0]} particles)")
        for what in ("far-field vapour (mass per volume)", "liquid core (mass per volume)"):
            result.check(f"T = {s.T:g}, from {s.side}: {what}", float("nan"),
                         s.binodal[0 if what.startswith("far") else 1], VAPOUR_TOLERANCE
                         if what.startswith("far") else LIQUID_TOLERANCE, detail="not run")
    result.tables.append(table)
    result.headline = {"runs": len(runs), "not run": len(missing)}
    if runs:
        result.tables.append(_requirements(runs))
        result.figures.append(_plot(ctx, runs))
        ratios = [r.seconds_per_step / r.fixed_seconds_per_step for r in runs
                  if np.isfinite(r.seconds_per_step)]  # not recorded for some continued runs
        if ratios:
            result.headline["variable-h step / fixed-h step"] = (f"{min(ratios):.1f}-"
                                                                 f"{max(ratios):.1f}")
    result.notes.append(
        "The vapour is the far field beyond the slab edge + w + H_v; with a variable h its SPH "
        "density follows its mass density (the two columns), where with a fixed h a lone "
        "particle's own kernel m W(0, h) holds the SPH density up (validation case "
        "`vapour`).  Stored runs are reused: delete attractor_runs/ to run them again.")
    return result


def particle_count(setup: SlabStart, factor: float = 1.0) -> tuple[int, int]:
    """(all particles, far-field vapour particles) of ``setup``'s box at the binodal, the
    vapour at ``factor`` times it."""
    rho_v, rho_l = setup.binodal
    area = setup.width ** (setup.dim - 1)
    w = float(thermo.interface_width(water(), setup.T))
    far = max(setup.length - setup.slab - 2 * (w + setup.ratio * setup.vapour_h(factor)), 0.0)
    n = area * (setup.slab * rho_l + (setup.length - setup.slab) * factor * rho_v) / setup.mass
    return int(round(n)), int(round(area * far * factor * rho_v / setup.mass))


def _requirements(runs: list[SlabRun]) -> Table:
    """What resolving the vapour takes at each T of the full case and at T = 0.5, at the
    runs' settings and with lighter particles; the step time scaled from the runs' cost
    per particle (their largest, on their backend and threads)."""
    per_particle = max((r.seconds_per_step / r.n for r in runs
                        if np.isfinite(r.seconds_per_step)), default=float("nan"))
    base = runs[0].setup
    table = Table("What a resolved vapour needs (box from the settings above; step time "
                  "scaled from the measured cost per particle and step, "
                  f"{per_particle * 1e6:.0f} us)",
                  ["T", "mass", "binodal vapour", "h_v", "H_v", "box", "N",
                   "far-field vapour particles", "estimated s/step"])
    for T in (0.5, 0.6, 0.7, 0.8, 0.9, 1.0):
        for mass in ((base.mass, base.mass / 4) if T == 0.5 else (base.mass,)):
            s = replace(base, T=T, mass=mass,
                        h_min=base.h_min * (mass / base.mass) ** (1 / base.dim))
            n, far = particle_count(s)
            box = "x".join(f"{b:g}" for b in [s.width] * (s.dim - 1) + [s.length])
            table.add(T, mass, s.binodal[0], s.vapour_h(1.0), s.ratio * s.vapour_h(1.0), box,
                      n, far, n * per_particle)
    return table


def _plot(ctx: Context, runs: list[SlabRun]) -> str:
    name = "attractor_time.png"
    temperatures = sorted({r.setup.T for r in runs})
    with saved_figure(ctx.out / name, 1, 2, figsize=(12.0, 4.8)) as (_, (ax_v, ax_l)):
        colours = {T: f"C{k}" for k, T in enumerate(temperatures)}
        for r in runs:
            rho_v, rho_l = r.setup.binodal
            style = "-" if r.setup.side == "below" else "--"
            label = f"T = {r.setup.T:g}, {r.setup.side}"
            ax_v.plot(r.time, np.asarray(r.vapour_mass) / rho_v, style,
                      color=colours[r.setup.T], label=label)
            ax_l.plot(r.time, np.asarray(r.liquid_mass) / rho_l, style,
                      color=colours[r.setup.T], label=label)
        for ax, tol, what in ((ax_v, VAPOUR_TOLERANCE, "far-field vapour"),
                              (ax_l, LIQUID_TOLERANCE, "liquid core")):
            ax.axhline(1.0, color="k", lw=0.8)
            ax.axhspan(1 - tol, 1 + tol, color="0.85", zorder=0)
            ax.set_xlabel("time (ns)")
            ax.set_ylabel(f"{what}: mass per volume / binodal")
        ax_v.legend(fontsize=7, ncol=2)
    return name


def main(argv: list[str] | None = None) -> int:
    """Run (or reuse) single slab runs into ``<out>/attractor_runs``."""
    p = argparse.ArgumentParser(prog="python -m validation.attractor")
    p.add_argument("--T", type=float, nargs="+", default=[0.9])
    p.add_argument("--side", nargs="+", default=list(SIDES), choices=SIDES)
    p.add_argument("--level", default="full", choices=("test", "quick", "full"))
    p.add_argument("--backend", default=None, help="run on this backend instead")
    p.add_argument("--threads", type=int, default=None, help="and on this many threads")
    p.add_argument("--steps", type=int, default=None,
                   help="run this many steps instead of the level's (a longer run continues "
                   "a shorter one of the same setup from its checkpoint)")
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    p.add_argument("--report", action="store_true",
                   help="write the case (attractor.json, report.md) from the stored runs only, "
                   "listing the level's runs not stored yet")
    args = p.parse_args(argv)
    if args.report:
        return _report_stored(args.level, Path(args.out))
    chosen = [s for s in setups(args.level) if s.T in args.T and s.side in args.side]
    if args.backend is not None:
        chosen = [replace(s, backend=args.backend) for s in chosen]
    if args.threads is not None:
        chosen = [replace(s, threads=args.threads) for s in chosen]
    if args.steps is not None:
        chosen = [replace(s, steps=args.steps) for s in chosen]
    if not chosen:
        p.error("no run of that level matches --T and --side")
    for s in chosen:
        stored_run(s, Path(args.out) / "attractor_runs")
    return 0


def _report_stored(level: str, out: Path) -> int:
    from benchmarks.machine import machine_info
    from validation import CASES
    from validation.record import read_cases, write_case_json, write_report

    folder = out / "attractor_runs"
    found = [(s, find_stored(s, folder)) for s in setups(level)]
    runs = [r for _, r in found if r is not None]
    missing = [s for s, r in found if r is None]
    ctx = Context(level, out, 1, verbose=False)
    result = case_result(ctx, runs, missing)
    for s in missing:
        progress, _ = _progress_paths(s, folder)
        if progress.is_file():
            done = SlabRun.from_json(json.loads(progress.read_text())).steps_done
            result.notes.append(
                f"T = {s.T:g} from {s.side}: partly run, {done} of {s.steps} steps saved in "
                f"attractor_runs/{progress.name}; `python -m validation.attractor --T "
                f"{s.T:g} --side {s.side}` continues it")
    result.name, result.level = "attractor", level
    machine = machine_info() | {"suite_level": level, "runs_machine": "as stored"}
    write_case_json(result, machine, out)
    write_report(read_cases(out, list(CASES)), out)
    print(f"attractor: {len(runs)} stored runs, {len(missing)} not run; "
          f"{sum(c.passed for c in result.checks)}/{len(result.checks)} checks passed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
