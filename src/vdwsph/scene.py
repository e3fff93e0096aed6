"""Scenes: a run described in a TOML file, validated into frozen dataclasses.

A scene holds the box, the fluid, the initial particles, the numerics, a
protocol of stages and the output.  All values are in scaled units (length
2.81 nm, mass 1.247e-23 kg, temperature 562 K, time 1 ns) except in
``[fluid.si]``.  Every table and key is optional except ``[[stage]]`` (at
least one); missing keys take the defaults below, which reproduce the
paper's 3D scene.  Relative file names are relative to the working directory
of the run.  A minimal scene::

    [[stage]]
    steps = 3000
    thermostat = "rescale"
    temperature = 0.5

Every key is checked: an unknown key, a wrong type or an impossible value
raises :class:`SceneError`, whose message starts with the source file name and
the dotted key, e.g. ``quench.toml: numerics.dtt: unknown key; did you mean 'dt'?``
(stages are numbered from 1: ``stage.2.steps``).

The keys of each table follow (generated from their declarations: those of
``[fluid]`` and ``[numerics]`` in :mod:`vdwsph.terms`, with the physics terms
they belong to).

"""

from __future__ import annotations

import difflib
import importlib.resources
import json
import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Any

from vdwsph import choices, terms
from vdwsph.fluid import WATER_SI, Fluid, water, water_paper
from vdwsph.terms import Key

__all__ = [
    "SceneError",
    "Scene",
    "Domain",
    "Particles",
    "Numerics",
    "Stage",
    "Output",
    "load_scene",
    "parse_scene",
    "find_scene",
    "bundled_scenes",
    "toml_value",
]


class SceneError(ValueError):
    """An invalid scene; the message starts with the source and the dotted key."""


# ------------------------------------------------------------------ dataclasses


@dataclass(frozen=True)
class Domain:
    """The box: ``dimension`` (2 or 3), lengths ``box`` and per-axis ``boundary``."""

    dimension: int
    box: tuple[float, ...]
    boundary: tuple[str, ...]

    @property
    def periodic(self) -> tuple[bool, ...]:
        """Per-axis periodicity."""
        return tuple(b == "periodic" for b in self.boundary)


@dataclass(frozen=True)
class Particles:
    """The initial particles (see the module docstring for each key).

    ``count`` is the number of particles when the scene fixes it (lattice,
    random, slab; ``None`` for "file"); ``spacing`` is the lattice spacing when
    the scene gave it instead of a count.  ``axis`` is an index (0 = x).
    Keys that do not apply to ``init`` are ``None``.
    """

    init: str
    count: int | None
    spacing: float | None
    mass: float | None
    temperature: float | None
    seed: int
    jitter: float | None
    min_separation: float | None
    file: str | None
    frame: int | None
    liquid_density: float | None
    vapour_density: float | None
    slab_width: float | None
    axis: int | None
    glass: bool = False


@dataclass(frozen=True)
class Numerics:
    """Smoothing lengths, time stepping, neighbour search and backend."""

    h: float
    H: float
    dt: float
    adaptive_dt: bool
    cfl: float
    dt_max: float
    integrator: str
    neighbours: str
    skin: float
    backend: str
    threads: int
    hard_collision: float
    av_alpha: float
    av_beta: float
    kernel: str = "lucy"
    smoothing: str = "fixed"
    eta: float | None = None
    h_min: float | None = None
    h_max: float | None = None
    extra: Mapping[str, Any] = dataclass_field(default_factory=dict)
    """Values of keys of terms declared in :mod:`vdwsph.terms` without a field here."""

    @property
    def adaptive(self) -> bool:
        """Whether the smoothing lengths follow the density (grad-h SPH)."""
        return self.smoothing == "adaptive"

    @property
    def longest_support(self) -> float:
        """The largest kernel support in the run: H, or h_max H / h when adaptive."""
        if self.adaptive and self.h_max is not None:
            return self.h_max * self.H / self.h
        return self.H


@dataclass(frozen=True)
class Stage:
    """One stage of the protocol.

    ``temperature`` is a number (constant target), a pair (start, end) for a
    linear ramp over the stage, or ``None`` without thermostat.
    """

    name: str
    steps: int
    thermostat: str
    temperature: float | tuple[float, float] | None
    tau: float | None
    box_scale: float

    @property
    def temperature_start(self) -> float | None:
        """Target at the start of the stage."""
        t = self.temperature
        return t[0] if isinstance(t, tuple) else t

    @property
    def temperature_end(self) -> float | None:
        """Target at the end of the stage."""
        t = self.temperature
        return t[1] if isinstance(t, tuple) else t


FRAME_FIELDS = ("position", "velocity", "density", "internal_energy", "temperature")
"""The per-particle fields a frame may hold (all by default), in file order."""
_REQUIRED_FIELDS = ("position", "density", "temperature")
_SPARSE_FIELDS = ("velocity", "internal_energy")


@dataclass(frozen=True)
class Output:
    """Output files and the intervals (in steps) of frames, log entries and checkpoints."""

    file: str
    frame_every: int
    log_every: int
    checkpoint_every: int
    checkpoint_file: str
    fields: tuple[str, ...] = FRAME_FIELDS
    float32: tuple[str, ...] = ()
    field_every: dict[str, int] = dataclass_field(default_factory=dict)
    compression: str = "none"
    compression_level: int = 4
    chunk_particles: int = 0


@dataclass(frozen=True)
class Scene:
    """A validated scene.  ``text`` is the source text, ``source`` its file name."""

    domain: Domain
    fluid: Fluid
    particles: Particles
    numerics: Numerics
    stages: tuple[Stage, ...]
    output: Output
    text: str
    source: str
    overrides: tuple[str, ...] = ()

    @property
    def total_steps(self) -> int:
        """Steps of the whole protocol."""
        return sum(s.steps for s in self.stages)

    def to_toml(self) -> str:
        """The resolved scene as TOML: every key explicit, parsing back to an equal scene.

        A header comment names the source and the overrides applied.
        """
        return _to_toml(self)


# ------------------------------------------------------------------ schema
# The keys of [fluid] and [numerics] are declared in vdwsph.terms (with the
# physics terms they belong to); the other tables' keys here.  The tables of
# accepted keys, the defaults the parser applies and the key reference of the
# module docstring are all built from these declarations.

_INITS = ("lattice", "random", "slab", "file")
_BOUNDARIES = ("periodic", "wall")
_THERMOSTATS = ("rescale", "relax", "local", "none")

_DOMAIN_KEYS = (
    Key("domain", "dimension", "integer", "2 or 3.", default=3),
    Key("domain", "box", "value",
        "box lengths: one number (square or cube) or a list of `dimension` numbers, "
        "each > 0.", default=10.0),
    Key("domain", "boundary", "value",
        '"periodic" or "wall": one string for all axes, or a list with one per axis.',
        default="periodic", choices=_BOUNDARIES),
)
_DOMAIN_NOTE = """\
    Every periodic length must stay >= 2 (H + skin) throughout the protocol
    (box_scale included): the neighbour search needs it."""

_PARTICLE_KEYS = (
    Key("particles", "init", "choice",
        "how the particles are placed:\n"
        '"lattice": a simple cubic (square) lattice filling the box, with a seeded '
        "uniform jitter of +-jitter on each coordinate (a perfect lattice never "
        "phase-separates);\n"
        '"random": uniform positions at least min_separation apart;\n'
        '"slab": a liquid lattice at liquid_density in a slab of width slab_width normal '
        "to `axis`, centred in the box, and a vapour lattice at vapour_density "
        "elsewhere;\n"
        '"file": positions, velocities and energies from frame `frame` of an earlier '
        "run file.", default="lattice", choices=_INITS),
    Key("particles", "count", "integer",
        'number of particles ("lattice", "random").  For a lattice it must fill the box: '
        "n_x n_y (n_z) with n_i proportional to the box lengths (a perfect square or cube "
        "for a square or cubic box).  Give count or spacing, not both.", minimum=1),
    Key("particles", "spacing", "number",
        'lattice spacing ("lattice"); each axis holds round(L / spacing) sites, evenly '
        "spread.", minimum=0.0, exclusive=True, default_doc="1 (if no count)"),
    Key("particles", "mass", "number", 'particle mass, > 0 (not with "file").',
        default=0.4, minimum=0.0, exclusive=True),
    Key("particles", "temperature", "number",
        'initial temperature, > 0 (not with "file").  Sets the specific energy '
        "u = c_v T - a rho (see vdwsph.initial for rho).", minimum=0.0, exclusive=True,
        default_doc="the first stage's (starting) temperature"),
    Key("particles", "seed", "integer", "seed of the random generator (any integer >= 0).",
        default=1, minimum=0),
    Key("particles", "jitter", "number",
        'half-width of the uniform position jitter ("lattice", "slab"), >= 0 and below '
        "half the smallest lattice spacing; not with glass.", default=0.1, minimum=0.0),
    Key("particles", "min_separation", "number",
        'smallest distance between two random particles ("random"), >= 0.',
        minimum=0.0, default_doc="numerics.hard_collision"),
    Key("particles", "file", "string", 'run file to start from ("file"; required).'),
    Key("particles", "frame", "integer",
        'frame of that file, negative from the end ("file").', default=-1),
    Key("particles", "liquid_density", "number",
        'density of the liquid slab ("slab"), vapour_density < liquid_density < 1/b.',
        minimum=0.0, exclusive=True,
        default_doc="the binodal at the initial temperature"),
    Key("particles", "vapour_density", "number",
        'density of the vapour around the slab ("slab"), 0 < vapour_density < '
        "liquid_density.", minimum=0.0, exclusive=True,
        default_doc="the binodal at the initial temperature"),
    Key("particles", "slab_width", "number",
        'width of the liquid slab ("slab"), 0 < width < box length along the axis.',
        minimum=0.0, exclusive=True, default_doc="half the box along the axis"),
    Key("particles", "axis", "choice", 'slab normal ("slab"): "x", "y" or "z".',
        choices=("x", "y", "z"),
        default_doc="the longest axis (the last of equally long ones)"),
    Key("particles", "glass", "boolean",
        '("lattice", "slab") true: instead of the jittered lattice, seeded random '
        'positions relaxed to a uniform disordered "glass" by a damped density-equalising '
        "repulsion, each phase in its own region with the lattice's particle count "
        "(vdwsph.glass; docs/kernels.md).  Periodic boxes only.", default=False),
)
_PARTICLES_NOTE = """\
    Lattice spacings must exceed the hard-collision distance, the initial
    densities must keep rho b < 1, and the mass must let the liquid at the
    coldest stage temperature form with particles further apart than the
    hard-collision distance, (m / rho_liquid)^(1/d) > hard_collision."""

_STAGE_KEYS = (
    Key("stage", "name", "string", "unique label.", default_doc='"stage-<number>"'),
    Key("stage", "steps", "integer", "number of time steps, >= 0 (required).", minimum=0),
    Key("stage", "thermostat", "choice",
        '"rescale": every step the thermal part of u is scaled so that the mean '
        "temperature equals the target;\n"
        '"relax": the mean temperature relaxes towards the target with time constant '
        "tau;\n"
        '"local": every particle\'s temperature relaxes towards the target with time '
        "constant tau (tau <= dt: held at it), which keeps a thin vapour at the liquid's "
        "temperature;\n"
        '"none": no thermostat (then no temperature).', default="none",
        choices=_THERMOSTATS),
    Key("stage", "temperature", "value",
        "target: a number (constant) or [start, end] (linear ramp over the stage); > 0; "
        "required with a thermostat."),
    Key("stage", "tau", "number",
        'relaxation time, > 0 (required with "relax" and "local", only there).',
        minimum=0.0, exclusive=True),
    Key("stage", "box_scale", "number",
        "box length factor reached at the end of the stage, relative to the box at its "
        "start, applied as a linear ramp; > 0, 1 = no change (> 1 expands).", default=1.0,
        minimum=0.0, exclusive=True),
)

_OUTPUT_KEYS = (
    Key("output", "file", "string", "run file (HDF5).",
        default_doc='<scene name>.h5 ("run.h5")'),
    Key("output", "frame_every", "integer", "steps between frames, >= 0; 0 = none.",
        default=100, minimum=0),
    Key("output", "log_every", "integer", "steps between observable log entries, >= 0.",
        default=10, minimum=0),
    Key("output", "checkpoint_every", "integer", "steps between checkpoints, >= 0; 0 = none.",
        default=1000, minimum=0),
    Key("output", "checkpoint_file", "string", "checkpoint file.",
        default_doc="<file stem>.checkpoint.h5"),
    Key("output", "fields", "value",
        'per-particle fields of a frame: "position", "density" and "temperature" '
        '(always), "velocity", "internal_energy".', default_doc="all five"),
    Key("output", "float32", "value",
        "fields stored in single precision (list), or true for all.  The checkpoint "
        "stays exact float64.", default_doc="[]"),
    Key("output", "field_every", "value",
        'inline table: steps between frames holding "velocity" or "internal_energy", a '
        "multiple of frame_every; e.g. { velocity = 1000 }.",
        default_doc="in every frame"),
    Key("output", "compression", "choice",
        '"none", "gzip" (with compression_level) or "lzf", with the shuffle filter.',
        default="none", choices=("none", "gzip", "lzf")),
    Key("output", "compression_level", "integer", "gzip level 0-9.", default=4, minimum=0,
        maximum=9, range_text="must be 0-9"),
    Key("output", "chunk_particles", "integer",
        "particles per HDF5 chunk of a frame field, >= 0; 0 = the whole frame "
        "(docs/output.md: sizes and write times of each choice).",
        minimum=0, default_doc="65536 with compression, else 0"),
)


def _keys() -> dict[str, tuple[Key, ...]]:
    """Every table's declared keys: [fluid] and [numerics] from vdwsph.terms, the rest here."""
    return {
        "domain": _DOMAIN_KEYS,
        "fluid": terms.keys("fluid"),
        "fluid.si": terms.keys("fluid.si"),
        "particles": _PARTICLE_KEYS,
        "numerics": terms.keys("numerics"),
        "stage": _STAGE_KEYS,
        "output": _OUTPUT_KEYS,
    }


def _tables() -> dict[str, tuple[str, ...]]:
    """The key names each table accepts ([fluid] also holds the table [fluid.si])."""
    return {table: tuple(k.name for k in declared) + (("si",) if table == "fluid" else ())
            for table, declared in _keys().items()}


_TOP = ("domain", "fluid", "particles", "numerics", "stage", "output")

_INIT_KEYS = {
    "lattice": {"count", "spacing", "mass", "temperature", "seed", "jitter", "glass"},
    "random": {"count", "mass", "temperature", "seed", "min_separation"},
    "slab": {"mass", "temperature", "seed", "jitter", "liquid_density", "vapour_density",
             "slab_width", "axis", "glass"},
    "file": {"file", "frame"},
}
_AXES = "xyz"

# Random sequential packing of discs/spheres jams near 0.547 (2D) and 0.38 (3D);
# well below that, drawing positions with a minimum separation stays quick.
_MAX_PACKING = {2: 0.4, 3: 0.25}


# ------------------------------------------------------------------ checking helpers


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int):
        return f"integer {value}"
    if isinstance(value, float):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return f"array {value!r}"
    if isinstance(value, dict):
        return "table"
    return f"{type(value).__name__} {value!r}"


_DECLARED = object()  # "the declared default" of _Table.get


def _suggest(key: str, valid: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(valid)}"


class _Table:
    """Typed access to one raw TOML table, reporting errors with the dotted key.

    ``allowed`` is the table's declared keys (:class:`vdwsph.terms.Key`), or
    plain names (a table of names without declarations); ``extra`` names
    accepted besides (the sub-table ``si`` of ``[fluid]``).
    """

    def __init__(self, raw: Any, path: str, source: str,
                 allowed: Sequence[Key] | Sequence[str], extra: Sequence[str] = ()) -> None:
        self.source, self.path = source, path
        self.keys = {k.name: k for k in allowed if isinstance(k, Key)}
        names = [k.name if isinstance(k, Key) else k for k in allowed] + list(extra)
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise self.error("", f"expected a table, got {_describe(raw)}")
        for key in raw:
            if key not in names:
                raise self.error(key, "unknown key" + _suggest(key, names))
        self.raw = raw

    def error(self, key: str, message: str) -> SceneError:
        dotted = f"{self.path}.{key}" if key else self.path
        return SceneError(f"{self.source}: {dotted}: {message}")

    def has(self, key: str) -> bool:
        return key in self.raw

    def number(self, key: str, default: float | None = None) -> float | None:
        if key not in self.raw:
            return default
        value = self.raw[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        return float(value)

    def integer(self, key: str, default: int | None = None) -> int | None:
        if key not in self.raw:
            return default
        value = self.raw[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_describe(value)}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        if key not in self.raw:
            return default
        value = self.raw[key]
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_describe(value)}")
        return value

    def string(self, key: str, default: str | None = None) -> str | None:
        if key not in self.raw:
            return default
        value = self.raw[key]
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {_describe(value)}")
        return value

    def choice(self, key: str, options: Sequence[str], default: str) -> str:
        value = self.string(key, default)
        assert value is not None
        if value not in options:
            raise self.error(key, f"unknown value {value!r}; choose one of "
                             + ", ".join(repr(o) for o in options))
        return value

    def get(self, name: str, default: Any = _DECLARED) -> Any:
        """The value of declared key ``name``, checked against its kind and bounds.

        A key left out takes ``default``, or without it the declared default.
        """
        key = self.keys[name]
        if default is _DECLARED:
            default = key.default
        read = {"number": self.number, "integer": self.integer, "boolean": self.boolean,
                "string": self.string}
        if key.kind == "choice":
            value = self.choice(name, key.choices, default)
        else:
            value = read[key.kind](name, default)
        if value is not None and key.kind in ("number", "integer"):
            problem = key.bound_error(value)
            if problem:
                raise self.error(name, problem)
        return value

    def renamed(self, name: str, kind: str) -> str:
        """A choice of :mod:`vdwsph.choices` whose old spellings still work (with a warning)."""
        value = self.string(name, self.keys[name].default)
        try:
            return choices.resolve(kind, value, where=f"{self.source}: {self.path}.{name}")
        except ValueError:
            raise self.error(name, f"unknown value {value!r}; choose one of "
                             + ", ".join(repr(o) for o in self.keys[name].choices)) from None

    def count(self, key: str, minimum: int, default: int | None = None) -> int | None:
        value = self.integer(key, default)
        if value is not None and value < minimum:
            raise self.error(key, f"must be at least {minimum}, got {value}")
        return value


# ------------------------------------------------------------------ tables


def _domain(t: _Table) -> Domain:
    dim = t.get("dimension")
    if dim not in (2, 3):
        raise t.error("dimension", f"must be 2 or 3, got {dim}")
    raw_box = t.raw.get("box", t.keys["box"].default)
    if isinstance(raw_box, list):
        if len(raw_box) != dim:
            raise t.error("box", f"needs {dim} lengths for dimension {dim}, got {len(raw_box)}")
        box = []
        for k, value in enumerate(raw_box):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise t.error("box", f"entry {k + 1}: expected a number, got {_describe(value)}")
            box.append(float(value))
    else:
        if isinstance(raw_box, bool) or not isinstance(raw_box, int | float):
            raise t.error("box", f"expected a number or a list of {dim} numbers, "
                          f"got {_describe(raw_box)}")
        box = [float(raw_box)] * dim
    for k, length in enumerate(box):
        if not (math.isfinite(length) and length > 0):
            raise t.error("box", f"length along {_AXES[k]} must be positive, got {length}")
    raw_bnd = t.raw.get("boundary", t.keys["boundary"].default)
    if isinstance(raw_bnd, list):
        if len(raw_bnd) != dim:
            raise t.error("boundary", f"needs {dim} entries for dimension {dim}, "
                          f"got {len(raw_bnd)}")
        boundary = raw_bnd
    elif isinstance(raw_bnd, str):
        boundary = [raw_bnd] * dim
    else:
        raise t.error("boundary", f"expected a string or a list of strings, "
                      f"got {_describe(raw_bnd)}")
    for b in boundary:
        if b not in _BOUNDARIES:
            raise t.error("boundary", f"unknown boundary {b!r}; choose 'periodic' or 'wall'")
    return Domain(dim, tuple(box), tuple(boundary))


def _si_to_scaled(si: dict[str, float]) -> dict[str, float]:
    # Each key converts independently; water's SI values only fill the required ones.
    converted = Fluid.from_si(**{**WATER_SI, **si})
    return {key: getattr(converted, key) for key in si}


def _fluid(t: _Table) -> Fluid:
    preset = t.get("preset")
    si_keys = _keys()["fluid.si"]
    si_table = _Table(t.raw.get("si"), f"{t.path}.si", t.source, si_keys)
    coefficients = terms.term_keys("fluid")
    fluid_fields = {f.name for f in fields(Fluid)}
    values: dict[str, float] = {}
    for table in (t, si_table):
        for key in coefficients:
            if not table.has(key.name):
                continue
            if key.name not in fluid_fields:
                raise table.error(key.name, "is declared in vdwsph.terms but vdwsph.fluid.Fluid "
                                  "has no field for it")
            value = table.get(key.name)
            if table is si_table and key.name in values:
                raise table.error(key.name, f"also given as fluid.{key.name}; give each "
                                  "parameter once")
            values[key.name] = value
    si = {k: v for k, v in values.items() if si_table.has(k)}
    values.update(_si_to_scaled(si) if si else {})
    if preset == "custom":
        needed = [k.name for k in coefficients if k.name != "c_v"]
        missing = [k for k in needed if k not in values]
        if missing:
            raise t.error("preset", "'custom' needs every parameter except c_v; missing "
                          + ", ".join(missing))
        base = Fluid(**{k: values[k] for k in needed})
    else:
        base = water() if preset == "water" else water_paper()
    # c_v follows k_b unless given (Fluid.replace resets it from None).
    changes: dict[str, float | None] = {k: v for k, v in values.items() if k != "c_v"}
    changes["c_v"] = values.get("c_v")
    try:
        return base.replace(**changes)
    except ValueError as exc:
        raise t.error("", str(exc)) from None


_ADAPTIVE_KEYS = ("eta", "h_min", "h_max")


def _numerics(t: _Table) -> Numerics:
    h, H = t.get("h"), t.get("H")
    if H < h:
        raise t.error("H", f"the long smoothing length must be at least h = {h}, got H = {H}")
    dt = t.get("dt")
    cfl = t.get("cfl")
    dt_max = math.inf if t.raw.get("dt_max") == math.inf else t.get("dt_max")
    if dt_max < dt:
        raise t.error("dt_max", f"must be at least dt = {dt} (the first step), got {dt_max}")
    hard = t.get("hard_collision")
    if hard >= h:
        raise t.error("hard_collision", f"must be below h = {h}, got {hard}")
    smoothing = t.get("smoothing")
    eta = h_min = h_max = None
    if smoothing == "adaptive":
        eta = t.get("eta")
        h_min = t.get("h_min", h)
        h_max = t.get("h_max")
        if hard >= h_min:
            raise t.error("h_min", f"must exceed the hard-collision distance {hard}, got {h_min}")
        if h_max is not None and h_max < h_min:
            raise t.error("h_max", f"must be at least h_min = {h_min}, got {h_max}")
    else:
        for key in _ADAPTIVE_KEYS:
            if t.has(key):
                raise t.error(key, 'only used with smoothing = "adaptive"')
    given = dict(h=h, H=H, dt=dt, cfl=cfl, dt_max=dt_max, hard_collision=hard,
                 smoothing=smoothing, eta=eta, h_min=h_min, h_max=h_max,
                 integrator=t.renamed("integrator", "integrator"),
                 neighbours=t.renamed("neighbours", "neighbour_method"))
    own = {f.name for f in fields(Numerics)} - {"extra"}
    extra = {}
    for key in _keys()["numerics"]:
        if key.name in given:
            continue
        if key.name in own:
            given[key.name] = t.get(key.name)
        else:  # a key of a term that has no field of its own
            extra[key.name] = t.get(key.name)
    return Numerics(**given, extra=extra)


def _default_h_max(domain: Domain, numerics: Numerics, stages: tuple[Stage, ...]) -> Numerics:
    """Numerics with h_max resolved: the largest support the shortest periodic length allows."""
    if not numerics.adaptive or numerics.h_max is not None:
        return numerics
    shortest, scale = math.inf, 1.0
    for k in range(len(stages) + 1):
        if k > 0:
            scale *= stages[k - 1].box_scale
        for length, periodic in zip(domain.box, domain.periodic, strict=True):
            if periodic:
                shortest = min(shortest, length * scale)
    if math.isinf(shortest):
        h_max = 8.0 * numerics.h
    else:
        h_max = (0.5 * shortest - numerics.skin) * numerics.h / numerics.H * (1 - 1e-12)
    assert numerics.h_min is not None
    return replace(numerics, h_max=max(h_max, numerics.h_min))


def _stage(t: _Table, number: int) -> Stage:
    name = t.get("name", f"stage-{number}")
    if not t.has("steps"):
        raise t.error("steps", "required: the number of time steps of the stage")
    steps = t.get("steps")
    thermostat = t.get("thermostat")
    temperature: float | tuple[float, float] | None = None
    if thermostat == "none":
        if t.has("temperature"):
            raise t.error("temperature", "has no effect without a thermostat; set "
                          "thermostat = 'rescale', 'relax' or 'local'")
    else:
        if not t.has("temperature"):
            raise t.error("temperature", f"required with thermostat {thermostat!r}")
        raw = t.raw["temperature"]
        if isinstance(raw, list):
            if len(raw) != 2:
                raise t.error("temperature", f"a ramp is [start, end], got {len(raw)} entries")
            pair = []
            for value in raw:
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise t.error("temperature", f"expected numbers, got {_describe(value)}")
                pair.append(float(value))
            temperature = (pair[0], pair[1])
            values = pair
        else:
            temperature = t.number("temperature")
            values = [temperature]
        for value in values:
            if not (math.isfinite(value) and value > 0):
                raise t.error("temperature", f"must be positive, got {value}")
    tau = None
    if thermostat in ("relax", "local"):
        if not t.has("tau"):
            raise t.error("tau", f"required with thermostat {thermostat!r}: the relaxation "
                                 "time")
        tau = t.get("tau")
    elif t.has("tau"):
        raise t.error("tau", "only used with thermostats 'relax' and 'local'")
    box_scale = t.get("box_scale")
    return Stage(name, steps, thermostat, temperature, tau, box_scale)


def _stages(raw: Any, source: str) -> tuple[Stage, ...]:
    if raw is None:
        raise SceneError(f"{source}: stage: at least one [[stage]] table is required")
    if not isinstance(raw, list):
        raise SceneError(f"{source}: stage: expected an array of tables ([[stage]]), "
                         f"got {_describe(raw)}")
    if not raw:
        raise SceneError(f"{source}: stage: at least one [[stage]] table is required")
    stages = []
    for k, item in enumerate(raw, start=1):
        stages.append(_stage(_Table(item, f"stage.{k}", source, _keys()["stage"]), k))
    seen: dict[str, int] = {}
    for k, stage in enumerate(stages, start=1):
        if stage.name in seen:
            raise SceneError(f"{source}: stage.{k}.name: {stage.name!r} is already the name "
                             f"of stage {seen[stage.name]}")
        seen[stage.name] = k
    return tuple(stages)


def _output(t: _Table) -> Output:
    stem = Path(t.source).stem if t.source != "<string>" else "run"
    file = t.get("file", f"{stem}.h5")
    if not file:
        raise t.error("file", "must not be empty")
    checkpoint = t.get("checkpoint_file", f"{Path(file).with_suffix('')}.checkpoint.h5")
    if not checkpoint or Path(checkpoint) == Path(file):
        raise t.error("checkpoint_file", "must be a file other than output.file")
    every = {k: t.get(k) for k in ("frame_every", "log_every", "checkpoint_every")}
    fields = _names(t, "fields", FRAME_FIELDS, FRAME_FIELDS)
    missing = [f for f in _REQUIRED_FIELDS if f not in fields]
    if missing:
        raise t.error("fields", f"must include {', '.join(map(repr, missing))} (the analysis, "
                      "plots and report read them)")
    raw32 = t.raw.get("float32", [])
    float32 = fields if raw32 is True else _names(t, "float32", (), fields)
    field_every: dict[str, int] = {}
    raw_every = t.raw.get("field_every", {})
    if not isinstance(raw_every, dict):
        raise t.error("field_every", f"expected an inline table such as {{ velocity = 1000 }}, "
                      f"got {_describe(raw_every)}")
    sub = _Table(raw_every, f"{t.path}.field_every", t.source, FRAME_FIELDS)
    for name in raw_every:
        if name not in _SPARSE_FIELDS:
            raise sub.error(name, "only " + " and ".join(map(repr, _SPARSE_FIELDS)) + " may be "
                            "written less often than every frame")
        value = sub.count(name, 1)
        assert value is not None
        frame_every = every["frame_every"] or 0
        if frame_every == 0 or value % frame_every:
            raise sub.error(name, f"must be a multiple of frame_every = {frame_every}, got {value}")
        if name not in fields:
            raise sub.error(name, f"{name!r} is not among output.fields")
        if value != frame_every:
            field_every[name] = value
    compression = t.get("compression")
    level = t.get("compression_level")
    chunk = t.get("chunk_particles", 65536 if compression != "none" else 0)
    return Output(file, every["frame_every"], every["log_every"], every["checkpoint_every"],
                  checkpoint, fields, float32, field_every, compression, level, chunk)



def _names(t: _Table, key: str, default: tuple[str, ...], allowed: Sequence[str]
           ) -> tuple[str, ...]:
    """A list of field names from ``allowed``, without repeats, in the order of ``allowed``."""
    raw = t.raw.get(key, list(default))
    if not isinstance(raw, list) or not all(isinstance(v, str) for v in raw):
        raise t.error(key, f"expected a list of field names, got {_describe(raw)}")
    unknown = [v for v in raw if v not in allowed]
    if unknown:
        raise t.error(key, f"unknown field(s) {', '.join(map(repr, unknown))}; choose from "
                      + ", ".join(map(repr, allowed)))
    return tuple(name for name in allowed if name in raw)


def _binodal(fluid: Fluid, temperature: float) -> tuple[float, float]:
    from vdwsph import thermo

    rho_v, rho_l, _ = thermo.binodal(fluid, temperature)
    return float(rho_v), float(rho_l)


def _particles(
    t: _Table, domain: Domain, fluid: Fluid, numerics: Numerics, stages: tuple[Stage, ...]
) -> Particles:
    from vdwsph import initial

    init = t.get("init")
    for key in t.raw:
        if key != "init" and key not in _INIT_KEYS[init]:
            users = [i for i in _INITS if key in _INIT_KEYS[i]]
            raise t.error(key, f"not used with init = {init!r} (only with "
                          + " or ".join(repr(u) for u in users) + ")")
    seed = t.get("seed")
    if init == "file":
        file = t.get("file")
        if not file:
            raise t.error("file", "required with init = 'file': the run file to start from")
        frame = t.get("frame")
        return Particles(init, None, None, None, None, seed, None, None, file, frame,
                         None, None, None, None)

    mass = t.get("mass")
    first = stages[0].temperature_start
    if not t.has("temperature") and first is None:
        raise t.error("temperature", "required: the first stage has no thermostat "
                      "temperature to start from")
    temperature = t.get("temperature", first)
    volume = math.prod(domain.box)
    b = fluid.b
    count = spacing = jitter = min_sep = rho_l = rho_v = width = axis = None

    if init == "lattice":
        if t.has("count") and t.has("spacing"):
            raise t.error("spacing", "give count or spacing, not both")
        count = t.get("count")
        spacing = t.get("spacing", None if count is not None else 1.0)
        try:
            shape = initial.lattice_shape(domain.box, count=count, spacing=spacing)
        except ValueError as exc:
            raise t.error("count" if count is not None else "spacing", str(exc)) from None
        if count is not None:
            spacing = None
        count = math.prod(shape)
        spacings = [length / n for length, n in zip(domain.box, shape, strict=True)]
        key = "count" if spacing is None else "spacing"
        _check_spacing(t, key, min(spacings), numerics)
        jitter = _jitter(t, min(spacings))
        _check_density(t, "mass", mass * count / volume, b, "the mean density m N / V")
    elif init == "random":
        if not t.has("count"):
            raise t.error("count", "required with init = 'random'")
        count = t.get("count")
        min_sep = t.get("min_separation", numerics.hard_collision)
        d = domain.dimension
        ball = math.pi * (min_sep / 2) ** 2 if d == 2 else 4 / 3 * math.pi * (min_sep / 2) ** 3
        packing = count * ball / volume
        if packing > _MAX_PACKING[d]:
            raise t.error("min_separation", f"{count} particles at least {min_sep} apart fill "
                          f"{packing:.2f} of the box, more than random placement can reach "
                          f"({_MAX_PACKING[d]}); lower count or min_separation")
        _check_density(t, "mass", mass * count / volume, b, "the mean density m N / V")
    else:  # slab
        axis_name = t.choice("axis", _AXES[: domain.dimension],
                             _AXES[_longest_axis(domain.box)])
        axis = _AXES.index(axis_name)
        length = domain.box[axis]
        width = t.get("slab_width", length / 2)
        if width >= length:
            raise t.error("slab_width", f"must be below the box length {length} along "
                          f"{axis_name}, got {width}")
        rho_l = t.get("liquid_density")
        rho_v = t.get("vapour_density")
        if rho_l is None or rho_v is None:
            try:
                binodal = _binodal(fluid, temperature)
            except ValueError as exc:
                raise t.error("temperature", f"needs the coexisting densities at T = "
                              f"{temperature}: {exc}; give liquid_density and "
                              "vapour_density") from None
            rho_v = binodal[0] if rho_v is None else rho_v
            rho_l = binodal[1] if rho_l is None else rho_l
        if rho_v >= rho_l:
            raise t.error("vapour_density", f"must be below the liquid density {rho_l}, "
                          f"got {rho_v}")
        _check_density(t, "liquid_density", rho_l, b, "the liquid density")
        try:
            layout = initial.slab_layout(domain.box, axis, width, mass, rho_l, rho_v)
        except ValueError as exc:
            raise t.error("slab_width", str(exc)) from None
        count = layout.count
        _check_spacing(t, "liquid_density", layout.min_spacing, numerics)
        jitter = _jitter(t, layout.min_spacing)

    glass = False
    if init in ("lattice", "slab"):
        glass = t.get("glass")
        if glass:
            if t.has("jitter"):
                raise t.error("jitter", "has no effect with glass = true (a glass starts from "
                              "random positions); remove it")
            if not all(b == "periodic" for b in domain.boundary):
                raise t.error("glass", "a glass start needs a periodic box on every axis "
                              "(domain.boundary = 'periodic')")
            jitter = None
    _check_liquid_separation(t, mass, domain.dimension, fluid, numerics, stages, temperature)
    return Particles(init, count, spacing, mass, temperature, seed, jitter, min_sep, None, None,
                     rho_l, rho_v, width, axis, glass)


def _longest_axis(box: Sequence[float]) -> int:
    longest = max(box)
    return max(k for k, length in enumerate(box) if length == longest)


def _jitter(t: _Table, spacing: float) -> float:
    jitter = t.get("jitter")
    if jitter >= spacing / 2:
        raise t.error("jitter", f"must be below half the lattice spacing ({spacing / 2:.4g}) so "
                      f"that jittered neighbours cannot meet, got {jitter}")
    return jitter


def _check_spacing(t: _Table, key: str, spacing: float, numerics: Numerics) -> None:
    if spacing <= numerics.hard_collision:
        raise t.error(key, f"gives a lattice spacing {spacing:.4g} within the hard-collision "
                      f"distance {numerics.hard_collision} (numerics.hard_collision)")


def _check_density(t: _Table, key: str, rho: float, b: float, what: str) -> None:
    if rho * b >= 1:
        raise t.error(key, f"{what} {rho:.4g} gives rho b = {rho * b:.4g} >= 1, where the "
                      "repulsive pressure diverges")


def _check_liquid_separation(
    t: _Table, mass: float, dim: int, fluid: Fluid, numerics: Numerics,
    stages: tuple[Stage, ...], t_initial: float,
) -> None:
    """The liquid at the coldest target must form with particles outside collision range."""
    if numerics.hard_collision == 0 or fluid.a == 0 or fluid.b == 0:
        return
    if (mass * fluid.b) ** (1 / dim) > numerics.hard_collision:
        return  # even at the density limit 1/b the particles are far enough apart
    from vdwsph import thermo

    t_c = thermo.critical_point(fluid)[0]
    targets = [t_initial] + [x for s in stages for x in (s.temperature_start, s.temperature_end)
                             if x is not None]
    coldest = min(targets)
    if coldest >= t_c:
        return
    try:
        rho_l = _binodal(fluid, coldest)[1]
    except ValueError as exc:
        raise t.error("temperature", f"no coexisting densities at T = {coldest}: {exc}") from None
    separation = (mass / rho_l) ** (1 / dim)
    if separation <= numerics.hard_collision:
        raise t.error("mass", f"at the liquid density {rho_l:.4g} of the coldest target "
                      f"T = {coldest:.4g}, particles of mass {mass} sit {separation:.3g} apart, "
                      f"within the hard-collision distance {numerics.hard_collision}; use a "
                      "larger mass or a smaller numerics.hard_collision")


def _check_box(domain: Domain, numerics: Numerics, stages: tuple[Stage, ...],
               source: str) -> None:
    """Periodic lengths >= 2 (H + skin) at the start and at the end of every stage.

    The box follows a linear ramp within a stage, so its extremes are at stage ends.
    """
    need = 2 * (numerics.longest_support + numerics.skin)
    scale, where = 1.0, "domain.box"
    support = "h_max H / h" if numerics.adaptive else "H"
    for k in range(len(stages) + 1):
        if k > 0:
            scale *= stages[k - 1].box_scale
            where = f"stage.{k}.box_scale"
        for axis, (length, periodic) in enumerate(zip(domain.box, domain.periodic, strict=True)):
            if periodic and length * scale < need:
                raise SceneError(
                    f"{source}: {where}: periodic axis {_AXES[axis]} has length "
                    f"{length * scale:.4g} < 2 ({support} + skin) = {need:.4g}; the "
                    "minimum-image neighbour search needs at least that"
                )


def _check_compression(particles: Particles, domain: Domain, fluid: Fluid,
                       stages: tuple[Stage, ...], source: str) -> None:
    """Mean density times b stays below 1 when stages shrink the box."""
    if particles.count is None or particles.mass is None:
        return
    rho = particles.mass * particles.count / math.prod(domain.box)
    scale = 1.0
    for k, stage in enumerate(stages, start=1):
        scale *= stage.box_scale
        rho_k = rho / scale**domain.dimension
        if rho_k * fluid.b >= 1:
            raise SceneError(
                f"{source}: stage.{k}.box_scale: compresses the fluid to the mean density "
                f"{rho_k:.4g}, rho b = {rho_k * fluid.b:.4g} >= 1, where the repulsive "
                "pressure diverges"
            )


# ------------------------------------------------------------------ overrides


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def _apply_override(raw: dict[str, Any], override: str, source: str) -> None:
    if "=" not in override:
        raise SceneError(f"{source}: override {override!r}: expected key=value, "
                         "e.g. numerics.dt=2e-4")
    path_text, value_text = override.split("=", 1)
    parts = [p.strip() for p in path_text.strip().split(".")]
    if not all(parts):
        raise SceneError(f"{source}: override {override!r}: empty key")
    head = parts[0]
    if head not in _TOP:
        raise SceneError(f"{source}: {head}: unknown table in override {override!r}"
                         + _suggest(head, _TOP))
    if head == "stage":
        stages = raw.get("stage")
        n = len(stages) if isinstance(stages, list) else 0
        if len(parts) != 3 or not parts[1].isdigit():
            raise SceneError(f"{source}: {path_text.strip()}: a stage override needs the stage "
                             "number (from 1) and a key, e.g. stage.2.steps=100")
        index = int(parts[1])
        if not 1 <= index <= n:
            raise SceneError(f"{source}: stage.{index}: no such stage in override "
                             f"{override!r} (the scene has {n})")
        table, key, allowed = stages[index - 1], parts[2], _tables()["stage"]
        if not isinstance(table, dict):
            raise SceneError(f"{source}: stage.{index}: is not a table, cannot apply "
                             f"{override!r}")
        dotted = f"stage.{index}.{key}"
    else:
        table_path = ".".join(parts[:-1])
        if table_path not in _tables() or table_path == "stage":
            raise SceneError(f"{source}: {path_text.strip()}: no such key in override "
                             f"{override!r}; keys are table.key, e.g. numerics.dt")
        table = raw
        for part in parts[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise SceneError(f"{source}: {part}: is not a table, cannot apply {override!r}")
        key, allowed, dotted = parts[-1], _tables()[table_path], path_text.strip()
    if key not in allowed or key == "si":
        raise SceneError(f"{source}: {dotted}: unknown key in override {override!r}"
                         + _suggest(key, [k for k in allowed if k != "si"]))
    table[key] = _parse_value(value_text)


# ------------------------------------------------------------------ entry points


def parse_scene(text: str, source: str = "<string>", overrides: Iterable[str] = ()) -> Scene:
    """Validate scene ``text`` (TOML) after applying ``overrides`` ("table.key=value")."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{source}: invalid TOML: {exc}") from None
    overrides = tuple(overrides)
    for override in overrides:
        _apply_override(raw, override, source)
    for key in raw:
        if key not in _TOP:
            raise SceneError(f"{source}: {key}: unknown table" + _suggest(key, _TOP))

    declared = _keys()

    def table(name: str) -> _Table:
        return _Table(raw.get(name), name, source, declared[name],
                      extra=("si",) if name == "fluid" else ())

    domain = _domain(table("domain"))
    fluid = _fluid(table("fluid"))
    numerics = _numerics(table("numerics"))
    stages = _stages(raw.get("stage"), source)
    numerics = _default_h_max(domain, numerics, stages)
    _check_box(domain, numerics, stages, source)
    if numerics.extra.get("shifting", 0.0) > 0 and not all(domain.periodic):
        raise SceneError(f"{source}: numerics.shifting: particle shifting needs a periodic "
                         f"box on every axis, got boundary {list(domain.boundary)}")
    particles = _particles(table("particles"), domain, fluid, numerics, stages)
    _check_compression(particles, domain, fluid, stages, source)
    output = _output(table("output"))
    return Scene(domain, fluid, particles, numerics, stages, output, text, source, overrides)


def bundled_scenes() -> list[str]:
    """Names of the scenes shipped in ``vdwsph/scenes``."""
    folder = importlib.resources.files("vdwsph.scenes")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def find_scene(name_or_path: str | os.PathLike[str]) -> Path:
    """The file of a scene: an existing path, or the name of a bundled scene ("quench")."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    name = path.name[:-5] if path.name.endswith(".toml") else path.name
    if path.parent == Path("."):
        resource = importlib.resources.files("vdwsph.scenes") / f"{name}.toml"
        if resource.is_file():
            return Path(str(resource))
    bundled = bundled_scenes()
    hint = _suggest(name, bundled).replace("valid keys", "bundled scenes")
    raise SceneError(f"{name_or_path}: no such scene file and no bundled scene of that "
                     f"name{hint}")


def load_scene(path_or_name: str | os.PathLike[str], overrides: Iterable[str] = ()) -> Scene:
    """Read and validate a scene file or bundled scene; see :func:`parse_scene`."""
    path = find_scene(path_or_name)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: cannot read the scene: {exc}") from None
    return parse_scene(text, source=str(path), overrides=overrides)


# ------------------------------------------------------------------ writing TOML


def toml_value(value: Any) -> str:
    """A scene value as TOML text (also the form of an override, ``sph-run --set``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} as TOML")


def _lines(pairs: Iterable[tuple[str, Any]]) -> list[str]:
    return [f"{k} = {toml_value(v)}" for k, v in pairs if v is not None]


def _to_toml(scene: Scene) -> str:
    out = [f"# vdwsph scene resolved from {scene.source}"]
    if scene.overrides:
        out.append("# overrides: " + " ".join(scene.overrides))
    d = scene.domain
    out += ["", "[domain]"]
    out += _lines([("dimension", d.dimension), ("box", list(d.box)),
                   ("boundary", list(d.boundary))])
    out += ["", "[fluid]", 'preset = "custom"']
    out += _lines((f.name, getattr(scene.fluid, f.name)) for f in fields(scene.fluid))
    p = scene.particles
    out += ["", "[particles]"]
    keys = ["init"] + [k for k in _tables()["particles"] if k in _INIT_KEYS[p.init]]
    values = {f.name: getattr(p, f.name) for f in fields(p)}
    if p.init == "lattice" and p.spacing is not None:
        values["count"] = None
    if p.init == "slab":
        values["count"] = None
        values["axis"] = _AXES[p.axis] if p.axis is not None else None
    out += _lines((k, values[k]) for k in keys)
    out += ["", "[numerics]"]
    out += _lines((f.name, getattr(scene.numerics, f.name)) for f in fields(scene.numerics)
                  if f.name != "extra")
    out += _lines(scene.numerics.extra.items())
    for stage in scene.stages:
        out += ["", "[[stage]]"]
        out += _lines((f.name, getattr(stage, f.name)) for f in fields(stage))
    out += ["", "[output]"]
    out += _lines((f.name, getattr(scene.output, f.name)) for f in fields(scene.output))
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ the key reference

_SECTIONS = (
    ("domain", "``[domain]``", "", _DOMAIN_NOTE),
    ("fluid", "``[fluid]``", "", ""),
    ("fluid.si", "``[fluid.si]``",
     "    The fluid's coefficients in SI units instead of scaled ones.  A key may\n"
     "    appear in [fluid] or in [fluid.si], not in both.", ""),
    ("particles", "``[particles]``", "", _PARTICLES_NOTE),
    ("numerics", "``[numerics]``", "", ""),
    ("stage", "``[[stage]]``", "    (one table per stage, run in order; at least one)", ""),
    ("output", "``[output]``", "", ""),
)

_OVERRIDES_DOC = """\
Overrides (``load_scene(path, overrides=["numerics.dt=2e-4", "stage.2.steps=100"])``)
set one key each before validation; the value is read as a TOML value, and a
bare word that is not valid TOML is taken as a string (``numerics.backend=numpy``).
"""


def key_reference() -> str:
    """The reference of every table and key, as in this module's docstring.

    Built from the key declarations (:mod:`vdwsph.terms` for ``[fluid]`` and
    ``[numerics]``), so a key declared there is documented here.
    """
    declared = _keys()
    parts = []
    for table, title, intro, note in _SECTIONS:
        block = [title, ""]
        if intro:
            block += [intro, ""]
        block.append(terms.render_keys(declared[table], si=table == "fluid.si"))
        if note:
            block += ["", note]
        parts.append("\n".join(block))
    parts.append("Physics terms (vdwsph.terms): a term is computed when its switch is on.\n\n"
                 + terms.render_terms())
    return "\n\n".join(parts) + "\n"


__doc__ = f"{__doc__}\n{key_reference()}\n{_OVERRIDES_DOC}"
