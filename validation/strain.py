"""Validation case "strain": does the SPH liquid flow, or hold a static shear stress?

A periodic box of liquid at the binodal density is equilibrated (rescale
thermostat at T) and then branched: one copy is given a volume-preserving
stretch x -> (1 + eps) x, y -> y / (1 + eps) (eps = 0.02, positions and box,
velocities unchanged), the other is not.  Both continue at T.  The
stress difference

    dN(t) = [P_xx - P_yy]_stretched - [P_xx - P_yy]_reference,

with P the box's virial pressure tensor (vdwsph.stress.pressure_tensor:
kinetic, pair virial and the hard collisions' momentum flux over each
sampling window), removes whatever anisotropy the configuration carried
before the stretch.  An elastic solid of shear modulus G keeps
dN = -4 G eps; a liquid's stress relaxes.  A Maxwell liquid of the model's
shear viscosity eta and instantaneous modulus G_0 (the first sample) relaxes
as dN(0) exp(-t G_0 / eta): the viscous time scale eta / G_0, against which
the measured dN(t) is drawn.  The apparent modulus G = -dN / (4 eps) is
reported at the first sample (G_0) and over the second half of the run
(G_late, with the standard error of block means).

The target of issue 20: with the recommended settings, G_late of the 3D liquid
at T = 0.7 at least ten times below the 4400-4700 of the lattice start with
Lucy's kernel (h = 1.5, H = 3, m = 0.4, collisions at 0.6), i.e. below 470;
the check takes the best 3D T = 0.7 candidate among those with the longest
equilibration (the Lucy solid forms over that time).
The cause is measured one candidate at a time (kernel, neighbour count h/H,
hard collisions, lattice or glass start, M): each is one row of the table.

Scaled units: pressure 4438 Pa (3D), time 1 ns, viscosity 4.44e-6 Pa s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from validation.record import CaseResult, Context, Table, saved_figure
from validation.slabs import collision_window
from vdwsph import stress, thermo
from vdwsph.blocks import block_average
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import parse_scene
from vdwsph.state import State

STRAIN = 0.02


@dataclass(frozen=True)
class StrainSetup:
    """One strain experiment (scaled units)."""

    label: str
    dim: int = 3
    T: float = 0.7
    kernel: str = "lucy"
    h: float = 1.5
    H: float = 3.0
    mass: float = 0.4
    hard: float = 0.6
    glass: bool = False
    M: float | None = None  # None: the water preset's
    side: int = 12  # particles per axis
    equilibrate: int = 400
    steps: int = 800
    every: int = 20
    strain: float = STRAIN
    threads: int = 2
    skin: float = 0.3
    dt: float = 1e-4
    shifting: tuple[float, int] | None = None  # (strength, every): vdwsph.shifting

    def scene_text(self) -> str:
        rho_l = float(thermo.binodal(_water(), self.T)[1])
        n = self.side**self.dim
        box = (n * self.mass / rho_l) ** (1 / self.dim)
        start = "glass = true" if self.glass else "jitter = 0.1"
        m_line = "" if self.M is None else f"M = {self.M}"
        return f"""
[domain]
dimension = {self.dim}
box = {box!r}
[fluid]
preset = "water"
{m_line}
[particles]
init = "lattice"
count = {n}
mass = {self.mass}
{start}
seed = 1
[numerics]
h = {self.h}
H = {self.H}
skin = {self.skin}
kernel = "{self.kernel}"
dt = {self.dt!r}
integrator = "kick_drift_kick"
hard_collision = {self.hard}
threads = {self.threads}
[[stage]]
steps = {self.equilibrate + self.steps + 10}
thermostat = "rescale"
temperature = {self.T}
[output]
frame_every = 0
log_every = 0
checkpoint_every = 0
"""


def _water():
    from vdwsph.fluid import water

    return water()


@dataclass
class StrainRun:
    """The measured series of one experiment."""

    setup: StrainSetup
    t: np.ndarray  # time since the stretch (ns), per sample
    dN: np.ndarray  # stretched minus reference P_xx - P_yy
    N_ref: np.ndarray  # the reference's own P_xx - P_yy
    eta: float
    neighbours: float  # mean neighbours within h of the equilibrated liquid
    collisions: int  # bounces in the stretched run
    extra: dict = field(default_factory=dict)

    @property
    def G(self) -> np.ndarray:
        return -self.dN / (4 * self.setup.strain)

    @property
    def G0(self) -> float:
        return float(self.G[0])

    def late(self) -> tuple[float, float]:
        """Mean G over the second half and the standard error of 5 block means."""
        g = self.G[len(self.G) // 2:]
        if len(g) < 5:
            return float(g.mean()), float("nan")
        return block_average(g, 5)

    def relaxation_time(self) -> float:
        """First time the 3-sample running mean of |dN| falls below |dN(0)|/e (ns; inf if never)."""
        if len(self.dN) < 3:
            return float("inf")
        smooth = np.convolve(self.dN, np.ones(3) / 3, mode="valid")  # centred on t[1:-1]
        below = np.flatnonzero(np.abs(smooth) < abs(self.dN[0]) / math.e)
        return float(self.t[1 + below[0]]) if len(below) else float("inf")


def _stretch(state: State, eps: float) -> None:
    """x -> (1 + eps) x, y -> y / (1 + eps): positions and box (volume preserved)."""
    f = np.ones(state.dim)
    f[0], f[1] = 1 + eps, 1 / (1 + eps)
    state.x *= f
    state.box *= f


def _anisotropy(sim, steps: int) -> float:
    """Run ``steps`` recording bounces, then P_xx - P_yy of the end state with their flux."""
    log, impulses = collision_window(sim, steps)
    state = sim.state
    pairs = stress.pair_forces(state, sim.fields(), sim.model)
    p = stress.pressure_tensor(state, pairs, impulses)
    sim.extra_collisions = getattr(sim, "extra_collisions", 0) + len(log)
    return float(p[0, 0] - p[1, 1])


def _with_shifting(sim, setup: StrainSetup):
    """``sim`` with the particle-shifting updater of ``setup.shifting`` added (if any)."""
    if setup.shifting is not None:
        from vdwsph.shifting import shifting_updater

        strength, every = setup.shifting
        sim.operations.add(shifting_updater(sim, strength, every))
    return sim


def run_strain(setup: StrainSetup, log=print) -> StrainRun:
    """Equilibrate, branch, stretch one branch, and sample both (module docstring)."""
    scene = parse_scene(setup.scene_text(), source=f"strain:{setup.label}")
    sim = _with_shifting(simulation_from_scene(scene), setup)
    sim.run(setup.equilibrate)
    state = sim.state
    fields = sim.fields()
    tree = cKDTree(np.mod(state.x, state.box), boxsize=state.box)
    neighbours = 2 * len(tree.query_pairs(setup.h, output_type="ndarray")) / state.n
    branches = []
    for eps in (setup.strain, 0.0):
        copy = State(state.x.copy(), state.v.copy(), state.u.copy(), state.m.copy(),
                     state.box.copy(), state.periodic.copy(), state.step, state.time)
        if eps:
            _stretch(copy, eps)
        branches.append(_with_shifting(simulation_from_scene(scene, state=copy), setup))
    samples = setup.steps // setup.every
    stretched, reference = [], []
    for k in range(samples):
        stretched.append(_anisotropy(branches[0], setup.every))
        reference.append(_anisotropy(branches[1], setup.every))
        if log and (k + 1) % max(1, samples // 5) == 0:
            log(f"  {setup.label}: {k + 1}/{samples} samples, G = "
                f"{-(stretched[-1] - reference[-1]) / (4 * setup.strain):.4g}")
    s, r = np.array(stretched), np.array(reference)
    t = (np.arange(samples) + 1) * setup.every * sim.dt
    del fields
    return StrainRun(setup, t, s - r, r, scene.fluid.eta, neighbours,
                     getattr(branches[0], "extra_collisions", 0))


# ------------------------------------------------------------------ the case


def candidates(level: str) -> list[StrainSetup]:
    """The experiments of a level: the baseline, then one change at a time."""
    if level == "test":
        base = StrainSetup("2D test", dim=2, side=14, mass=0.832, h=2.0, H=4.0, T=0.7,
                           equilibrate=40, steps=80, every=20, threads=1)
        return [base]
    quick = level == "quick"
    b3 = StrainSetup("3D lucy lattice (issue)", side=10 if quick else 12,
                     equilibrate=300 if quick else 400, steps=600 if quick else 800)
    long = 1500 if quick else 2000
    lucy_long = replace(b3, label="3D lucy lattice, long equilibration", equilibrate=long)
    lucy_glass = replace(b3, label="3D lucy glass", glass=True)
    c4 = replace(b3, label="3D wendland_c4 h = 1.9 glass", kernel="wendland_c4", h=1.9,
                 glass=True)
    c4_long = replace(c4, label="3D wendland_c4 h = 1.9 glass, long equilibration",
                      equilibrate=long)
    d2 = StrainSetup("2D lucy lattice, long equilibration", dim=2, side=30, mass=0.832,
                     h=2.0, H=4.0, equilibrate=long, steps=b3.steps)
    d2_glass = replace(d2, label="2D lucy glass, long equilibration", glass=True)
    d2_c4 = replace(d2_glass, label="2D wendland_c4 h = 2.6 glass, long equilibration",
                    kernel="wendland_c4", h=2.6)
    rows = [
        b3,
        lucy_long,
        replace(lucy_long, label="3D lucy lattice, long equilibration, no collisions",
                hard=0.0),
        lucy_glass,
        replace(lucy_glass, label="3D lucy glass, no collisions", hard=0.0),
        replace(lucy_glass, label="3D wendland_c4 h = 1.5 glass", kernel="wendland_c4"),
        c4,
        c4_long,
        replace(c4_long, label="3D wendland_c4 h = 1.9, H = 3.8 glass, long equilibration",
                H=3.8, side=13),
        replace(c4_long, label="3D wendland_c4 h = 2.2 glass, long equilibration", h=2.2),
        replace(c4, label="3D wendland_c4 h = 1.9 glass, T = 0.5", T=0.5),
        d2,
        d2_glass,
        replace(d2_glass, label="2D lucy glass, long equilibration, no collisions", hard=0.0),
        d2_c4,
        replace(d2_glass, label="2D lucy glass, long equilibration, T = 0.5", T=0.5),
        replace(d2_c4, label="2D wendland_c4 h = 2.6 glass, long equilibration, T = 0.5",
                T=0.5),
    ]
    return rows


def _figure(out: Path, runs: list[StrainRun]) -> str:
    """G(t) = -dN / (4 eps) per run, 3D and 2D apart; dotted: the Maxwell liquid of eta."""
    import matplotlib

    name = "strain_relaxation.png"
    dims = sorted({r.setup.dim for r in runs}, reverse=True)
    colours = matplotlib.colormaps["tab20"].colors
    with saved_figure(out / name, 1, len(dims), figsize=(7.0 * len(dims), 6.0),
                      squeeze=False) as (_, axes):
        for ax, dim in zip(axes[0], dims, strict=True):
            mine = [r for r in runs if r.setup.dim == dim]
            for k, run in enumerate(mine):
                c = colours[k % len(colours)]
                ls = "-" if run.setup.kernel == "lucy" else "--"
                ax.plot(run.t, run.G, color=c, lw=1.1, ls=ls, label=run.setup.label)
                ax.plot(run.t, run.G0 * np.exp(-run.t * run.G0 / run.eta), color=c, lw=0.7,
                        ls=":")
            ax.axhline(0, color="0.6", lw=0.6)
            ax.set_xlabel("time since the 2% stretch (ns)")
            ax.set_ylabel(f"apparent shear modulus G = -dN / (4 eps) ({dim}D scaled pressure)")
            ax.set_title(f"{dim}D (solid: Lucy, dashed: Wendland; dotted: Maxwell liquid "
                         "G_0 exp(-t G_0 / eta))", fontsize=9)
            ax.legend(fontsize=6.5)
    return name


def strain(ctx: Context) -> CaseResult:
    """The case: every candidate of the level, one run each, then the table and figure."""
    runs = []
    for setup in candidates(ctx.level):
        ctx.log(f"strain: {setup.label}")
        runs.append(run_strain(setup, log=ctx.log))
    return summarise(ctx, runs)


def summarise(ctx: Context, runs: list[StrainRun]) -> CaseResult:
    """Table, check and figure of measured runs (the first is the issue's baseline)."""
    result = CaseResult("strain", "Strain test: shear stress of the liquid after a 2% stretch")
    table = Table("Apparent shear modulus G = -dN / (4 eps), one change at a time",
                  ["case", "dim", "T", "kernel", "h", "H", "start", "collisions", "M",
                   "equilibration steps", "neighbours within h", "G_0", "G_late",
                   "G_late error", "relaxation time (ns)", "eta / G_0 (ns)", "bounces"])
    for run in runs:
        s = run.setup
        g_late, err = run.late()
        table.add(s.label, s.dim, s.T, s.kernel, s.h, s.H, "glass" if s.glass else "lattice",
                  s.hard, "water" if s.M is None else s.M, s.equilibrate, run.neighbours,
                  run.G0, g_late, err, run.relaxation_time(),
                  run.eta / run.G0 if run.G0 > 0 else float("nan"), run.collisions)
    result.tables.append(table)
    result.parameters = {"strain": STRAIN, "level": ctx.level}
    longest = max(r.setup.equilibrate for r in runs)
    three = [r for r in runs if r.setup.dim == 3 and r.setup.T == 0.7
             and r.setup.equilibrate == longest]
    if ctx.level != "test" and three:
        result.headline = {"G_late of the issue's settings": runs[0].late()[0]}
        best = min(three, key=lambda r: abs(r.late()[0]) + 2 * r.late()[1])
        result.check(f"3D T = 0.7 liquid: |G_late| below 470 ({best.setup.label}, the "
                     "candidate with the smallest |G_late| + 2 errors)", abs(best.late()[0]),
                     0.0, 470.0, relative=False, unit="scaled pressure",
                     detail="issue 20 target: ten times below the 4400-4700 of the lattice "
                            "start at h = 1.5, H = 3 with Lucy's kernel")
    result.figures.append(_figure(ctx.out, runs))
    return result
