"""The physics terms and the numerics keys, each declared once.

A :class:`Term` is one piece of physics the engine may compute: its scene
keys (coefficients, with default, bounds, unit and the text that documents
them), the passes it needs, the per-particle preparation that feeds its pair
loop, the flag of :class:`vdwsph.model.Terms` its loops read, and the rule
that switches it on.  A :class:`Key` is one scene key.  The other keys of
``[fluid]`` and ``[numerics]`` (the smoothing lengths, the time step, the
backend, ...) are declared here as keys without a term.

Everything that lists keys or terms reads these declarations:

- :mod:`vdwsph.scene`: its key tables, its defaults and the key reference in
  its docstring (``help(vdwsph.scene)``);
- ``sph-run --dry-run``: the line of computed terms (:func:`computed`);
- :class:`vdwsph.model.Terms`: which flags are on (:func:`flags`).

Adding a term is one declaration in :data:`TERMS` (and its formula in each
backend); its keys then appear in the scene tables and the scene docs, and
the dry run lists it when a scene switches it on.  The lists of choices
(backends, neighbour methods, integrators) and the defaults every layer
shares come from :mod:`vdwsph.choices`.
"""

from __future__ import annotations

import math
import numbers
import textwrap
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vdwsph import choices
from vdwsph.kernels import KERNELS

__all__ = [
    "Key",
    "Term",
    "PASSES",
    "FLUID_KEYS",
    "NUMERICS_KEYS",
    "TERMS",
    "keys",
    "term_keys",
    "values",
    "active",
    "flags",
    "pair_coefficients",
    "pair_values",
    "PAIR_SLOTS",
    "computed",
    "passes",
    "render_keys",
    "render_terms",
]

PASSES: tuple[str, ...] = ("densities", "gradients", "rates", "close_pairs", "shifts")
"""The pair passes of a backend (:class:`vdwsph.backends.base.Backend`) a term may need."""

KINDS = ("number", "integer", "boolean", "string", "choice", "value")
"""Value kinds of a key; "value" is one the scene parser reads with its own code
(a list, a ramp, an inline table, ...)."""


@dataclass(frozen=True)
class Key:
    """One scene key: where it sits, what it takes, its default and its documentation.

    ``minimum`` is the lower bound (excluded when ``exclusive``), ``maximum``
    the upper bound (included); ``None``: unbounded.  ``default`` is the value
    of a key left out; ``None`` when it has none (required, optional, or
    computed from other keys: ``default_doc`` then says how, for the docs).
    ``range_text`` words the allowed range in the message of a value above
    ``maximum``.  ``unit`` is the scaled unit, ``si_unit`` the SI unit of a key that may
    also be given in ``[fluid.si]``.  ``doc`` is the text of the key reference.
    """

    table: str
    name: str
    kind: str
    doc: str
    default: Any = None
    minimum: float | None = None
    exclusive: bool = False
    maximum: float | None = None
    range_text: str | None = None
    choices: tuple[str, ...] = ()
    unit: str = ""
    si_unit: str = ""
    default_doc: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"key {self.dotted}: unknown kind {self.kind!r}")
        if self.kind == "choice" and self.default is not None \
                and self.default not in self.choices:
            raise ValueError(f"key {self.dotted}: default {self.default!r} is not a choice")

    @property
    def dotted(self) -> str:
        """``table.name``, as error messages and overrides spell it."""
        return f"{self.table}.{self.name}"

    def bound_error(self, value: float) -> str | None:
        """Why ``value`` is out of this key's bounds (the scene's message), or None."""
        low, high = self.minimum, self.maximum
        if low is not None and (value < low or (self.exclusive and value == low)):
            if self.kind == "integer":
                return f"must be at least {int(low)}, got {value}"
            if low == 0:
                return f"must be positive, got {value}" if self.exclusive else \
                    f"must not be negative, got {value}"
            return f"must exceed {low:g}, got {value}" if self.exclusive else \
                f"must be at least {low:g}, got {value}"
        if high is not None and value > high:
            return f"{self.range_text or f'must be at most {high:g}'}, got {value}"
        return None

    @property
    def default_text(self) -> str:
        """The default as the key reference writes it ("" for none)."""
        if self.default_doc is not None:
            return self.default_doc
        if self.default is None:
            return ""
        return _toml(self.default)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        if math.isinf(value):
            return "inf"
        if 0 < abs(value) < 1e-3:
            return f"{value:.0e}".replace("e-0", "e-")
        return f"{value:g}"
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value)


def nonzero(*dotted: str) -> Callable[[Mapping[str, Any]], bool]:
    """A switch: the term is on when any of these keys is non-zero."""
    return lambda v: any(v[k] != 0 for k in dotted)


def positive(*dotted: str) -> Callable[[Mapping[str, Any]], bool]:
    """A switch: the term is on when any of these keys is positive."""
    return lambda v: any(v[k] > 0 for k in dotted)


def always(values: Mapping[str, Any]) -> bool:
    """The switch of a term that is always computed."""
    return True


@dataclass(frozen=True)
class Term:
    """One physics term.

    ``name`` is its identifier, ``label`` the words of the dry run, ``doc``
    one sentence on what it does.  ``keys``: its own scene keys.  ``passes``:
    the backend passes it needs (:data:`PASSES`).  ``preparation``: what is
    computed per particle before its pair loop (the formula, and where).
    ``flag``: the field of :class:`vdwsph.model.Terms` its loops read
    (``None`` for a term whose switch is read elsewhere).  ``switch``: on or
    off from the scene's values (dotted key -> value, :func:`values`).
    ``pair``: the names of its ``[numerics]`` keys that the rate pass's pair
    loops read from the coefficient block (:func:`pair_coefficients`); such a
    term is on in the loops when one of them is non-zero.
    """

    name: str
    label: str
    doc: str
    keys: tuple[Key, ...]
    passes: tuple[str, ...]
    preparation: str
    flag: str | None
    switch: Callable[[Mapping[str, Any]], bool]
    pair: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        unknown = [p for p in self.passes if p not in PASSES]
        if unknown:
            raise ValueError(f"term {self.name}: unknown passes {unknown}")
        own = {k.name for k in self.keys if k.table == "numerics"}
        stray = [name for name in self.pair if name not in own]
        if stray:
            raise ValueError(f"term {self.name}: pair coefficients {stray} are not its "
                             "numerics keys")
        if self.pair and "rates" not in self.passes:
            raise ValueError(f"term {self.name}: pair coefficients need the rates pass")


# ------------------------------------------------------------------ the declarations

_SCALED = "scaled units"

_PRESET = Key(
    "fluid", "preset", "choice",
    '"water" (the SI parameters of water converted to scaled units), "water-paper" (the '
    'paper\'s rounded scaled set) or "custom" (no preset: a, b, k_b, M, eta, eta_v and '
    "conductivity must all be given).",
    default="water", choices=("water", "water-paper", "custom"))


def _coefficient(name: str, doc: str, unit: str, si_unit: str, strict: bool = False,
                 default_doc: str | None = None) -> Key:
    """A fluid coefficient: a number >= 0 (> 0 when ``strict``), default: the preset's."""
    return Key("fluid", name, "number", doc, minimum=0.0, exclusive=strict, unit=unit,
               si_unit=si_unit, default_doc=default_doc or "the preset's")


TERMS: tuple[Term, ...] = (
    Term(
        "repulsion", "repulsion (h)",
        "The van der Waals repulsive pressure rho k_b T / (1 - rho b) on the short scale h.",
        keys=(
            _coefficient("b", "excluded volume b; densities stay below 1/b.",
                         "1.779e-3 m^3 kg^-1", "m^3 kg^-1"),
            _coefficient("k_b", "gas constant per mass k_b, > 0.",
                         "0.01405 J kg^-1 K^-1", "J kg^-1 K^-1", strict=True),
            _coefficient("c_v", "specific heat c_v, > 0 (T = (u + a rho_L) / c_v).",
                         "0.01405 J kg^-1 K^-1", "J kg^-1 K^-1", strict=True,
                         default_doc="equal to k_b"),
        ),
        passes=("densities", "rates"),
        preparation="EOS (eos.update): T = (u + a rho_L) / c_v, p_rep = rho k_b T / "
        "(1 - rho b), the signal speed",
        flag=None, switch=always,
    ),
    Term(
        "cohesion", "cohesion (H)",
        "The van der Waals cohesive pressure -a rho_L^2 on the long scale H.",
        keys=(_coefficient("a", "cohesion a; 0: no attraction (an ideal or hard-sphere gas).",
                           "0.01405 J m^3 kg^-2", "J m^3 kg^-2"),),
        passes=("densities", "rates"),
        preparation="the long density rho_L (kernel H); p_L = -a rho_L^2 "
        "(eos.pressure_parts)",
        flag="long_range", switch=nonzero("fluid.a", "fluid.M"),
    ),
    Term(
        "square_gradient", "square gradient M",
        "The square-gradient (Korteweg) stress of the interface, coefficient M.",
        keys=(_coefficient("M", "square-gradient coefficient M; 0 switches it off.",
                           "1.109e-19 J m^5 kg^-2", "J m^5 kg^-2"),),
        passes=("densities", "rates"),
        preparation="grad rho_L and lap rho_L in the density pass; p_L -= M (rho_L lap "
        "rho_L + |grad rho_L|^2 / 2) and the root w = sqrt(M) grad rho_L of the tensor "
        "part tau_L = w w^T (eos.pressure_parts)",
        flag="square_gradient", switch=nonzero("fluid.M"),
    ),
    Term(
        "shear_viscosity", "shear viscosity",
        "Newtonian shear stress -2 eta (grad v)^os from the velocity gradient.",
        keys=(_coefficient("eta", "shear viscosity eta.", "4.438e-6 Pa s", "Pa s"),),
        passes=("gradients", "rates"),
        preparation="the velocity gradient (kernel h); tau_s = -2 eta (grad v)^os "
        "(eos.pressure_parts)",
        flag="shear_viscosity", switch=nonzero("fluid.eta"),
    ),
    Term(
        "bulk_viscosity", "bulk viscosity",
        "Bulk viscous pressure -eta_v div v from the velocity gradient.",
        keys=(_coefficient("eta_v", "bulk viscosity eta_v.", "4.438e-6 Pa s", "Pa s"),),
        passes=("gradients", "rates"),
        preparation="the velocity gradient (kernel h); p_s = p_rep - eta_v div v "
        "(eos.pressure_parts)",
        flag="bulk_viscosity", switch=nonzero("fluid.eta_v"),
    ),
    Term(
        "conduction", "heat conduction",
        "Fourier heat conduction with the flux -lambda grad T.",
        keys=(_coefficient("conductivity", "thermal conductivity lambda.",
                           "6.235e-8 W m^-1 K^-1", "W m^-1 K^-1"),),
        passes=("gradients", "rates"),
        preparation="the temperature gradient (kernel h); heat flux J_q = -lambda grad T "
        "(Model._local)",
        flag="conduction", switch=nonzero("fluid.conductivity"),
    ),
    Term(
        "artificial_viscosity", "artificial viscosity",
        "Monaghan's artificial viscosity on approaching pairs.",
        keys=(
            Key("numerics", "av_alpha", "number",
                "Monaghan artificial viscosity coefficient alpha (linear in the signal "
                "speed), >= 0.", default=0.0, minimum=0.0),
            Key("numerics", "av_beta", "number",
                "Monaghan artificial viscosity coefficient beta (quadratic), >= 0.",
                default=0.0, minimum=0.0),
        ),
        passes=("rates",),
        preparation="the signal speed of the EOS",
        flag="artificial_viscosity", switch=positive("numerics.av_alpha", "numerics.av_beta"),
        pair=("av_alpha", "av_beta"),
    ),
    Term(
        "hard_collisions", "hard collisions",
        "Elastic bounces of particle pairs that come closer than a distance.",
        keys=(Key("numerics", "hard_collision", "number",
                  "elastic collision distance, 0 <= d < h; 0 disables.",
                  default=choices.DEFAULTS["hard_collision"], minimum=0.0),),
        passes=("close_pairs",),
        preparation="none (after each step, the integrator bounces the close pairs)",
        flag=None, switch=positive("numerics.hard_collision"),
    ),
    Term(
        "variable_smoothing", "variable smoothing length (grad-h)",
        "Per-particle smoothing lengths that follow the density, with grad-h terms.",
        keys=(
            Key("numerics", "smoothing", "choice",
                '"fixed" (h and H the same for every particle) or "adaptive" (variable '
                "smoothing length, grad-h SPH, docs/variable_h.md: h_i = eta (m_i / "
                "rho_i)^(1/d), H_i = h_i-like with eta H / h).",
                default="fixed", choices=("fixed", "adaptive")),
            Key("numerics", "eta", "number",
                '("adaptive") h_i = eta (m_i/rho_i)^(1/d), > 0; about (4 pi / 3) eta^3 '
                "neighbours in 3D, pi eta^2 in 2D.", default=2.0, minimum=0.0, exclusive=True),
            Key("numerics", "h_min", "number",
                '("adaptive") lower clamp of h_i, hard_collision < h_min <= h_max; H_i '
                "is clamped to it times H / h.  The default keeps the dense phase at the "
                "scene's fixed h and H (where eta (m/rho)^(1/d) < h), so that h grows only "
                "where the fluid is thinner.", minimum=0.0, exclusive=True,
                default_doc="h"),
            Key("numerics", "h_max", "number",
                '("adaptive") upper clamp of h_i, >= h_min; H_i is clamped to it times '
                "H / h.", minimum=0.0, exclusive=True,
                default_doc="the largest the box allows, (L/2 - skin) h / H with L the "
                "shortest periodic length of the run (8 h without one)"),
        ),
        passes=("densities",),
        preparation="h_i and H_i from the density by fixed-point iteration, the grad-h "
        "factors Omega_i (vdwsph.adaptive_model)",
        flag=None, switch=lambda v: v["numerics.smoothing"] == "adaptive",
    ),
    Term(
        "particle_shifting", "particle shifting",
        "Moves each particle a small step down the gradient of the particle concentration "
        "(Lind et al. 2012), off in interfaces and in the vapour; positions only.",
        keys=(
            Key("numerics", "shifting", "number",
                "particle-shifting strength A of one application (vdwsph.shifting, "
                "docs/kernels.md), >= 0; 0 disables.  Recommended for a flowing 3D liquid: "
                "0.2 every 4 steps with wendland_c4 at h = 2.2.", default=0.0, minimum=0.0),
            Key("numerics", "shifting_every", "integer",
                "steps between two shifting applications, >= 1.", default=4, minimum=1),
        ),
        passes=("shifts",),
        preparation="the backend's shifts pass over the pairs within h every "
        "shifting_every steps, before the step (vdwsph.shifting.shifting_updater)",
        flag=None, switch=positive("numerics.shifting"),
    ),
)
"""Every physics term the engine computes, in the order the dry run lists them."""


def pair_coefficients(terms: Sequence[Term] | None = None) -> tuple[Key, ...]:
    """The keys of the coefficient block, in its order: the ``pair`` keys of the terms.

    The rate pass takes their values as one float64 array in this order
    (:func:`vdwsph.backends._checks.coefficient_block`); the compiled pair formulas read their slot
    of it (``fortran/pair_physics.f90``, ``src/vdwsph/_pair_physics.pxd``: the
    first slot is 1 in Fortran, 0 in Cython).
    """
    out = []
    for t in TERMS if terms is None else terms:
        by_name = {k.name: k for k in t.keys if k.table == "numerics"}
        out += [by_name[name] for name in t.pair]
    return tuple(out)


PAIR_SLOTS: dict[str, int] = {k.name: s for s, k in enumerate(pair_coefficients())}
"""Slot of each pair coefficient in the block (from 0), by its ``[numerics]`` key name."""


def pair_values(numerics: Any | Mapping[str, Any] | None = None,
                terms: Sequence[Term] | None = None) -> dict[str, float]:
    """The values of :func:`pair_coefficients` by key name, read from ``numerics`` (as
    :func:`values`): what a model takes as ``coefficients``.

    A key left out takes its declared default; each value is checked against
    the key's bounds (``ValueError`` naming the key).
    """
    source = {} if numerics is None else numerics
    out = {}
    for key in pair_coefficients(terms):
        value = _lookup(source, key)
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(value):
            raise ValueError(f"{key.dotted} must be a finite number, got {value!r}")
        why = key.bound_error(value)
        if why is not None:
            raise ValueError(f"{key.dotted} {why}")
        out[key.name] = float(value)
    return out

_SMOOTHING_H_DOC = "short smoothing length (kernel support), > 0."

NUMERICS_KEYS: tuple[Key, ...] = (
    Key("numerics", "h", "number", _SMOOTHING_H_DOC, default=2.0, minimum=0.0,
        exclusive=True),
    Key("numerics", "H", "number", "long smoothing length (cohesion), >= h.", default=4.0,
        minimum=0.0, exclusive=True),
    Key("numerics", "dt", "number", "time step, > 0 (the first step when adaptive).",
        default=1e-4, minimum=0.0, exclusive=True),
    Key("numerics", "adaptive_dt", "boolean",
        "choose each step from the stability limits of the last evaluation; the stages "
        "then last steps x dt in time (dt is the reference step) and frames, log and "
        "checkpoints come every that many reference steps of time (docs/time_step.md).",
        default=False),
    Key("numerics", "cfl", "number",
        "fraction (0, 1] of the smallest stability limit used as the adaptive step (the "
        "limits already contain the usual Courant factors).", default=1.0, minimum=0.0,
        exclusive=True, maximum=1.0,
        range_text="must be in (0, 1] (a fraction of the stability limit)"),
    Key("numerics", "dt_max", "number", "largest adaptive step, >= dt; inf = no bound.",
        default=math.inf, minimum=0.0, exclusive=True),
    Key("numerics", "integrator", "choice",
        '"heun" (improved Euler, predictor-corrector, two evaluations per step) or '
        '"kick_drift_kick" (velocity Verlet, one evaluation per step); the old name '
        '"verlet" of kick_drift_kick still works, with a deprecation warning.',
        default=choices.DEFAULTS["integrator"], choices=choices.INTEGRATORS),
    Key("numerics", "neighbours", "choice",
        '"all_pairs" (every pair tested, O(N^2)) or "cells" (cell-linked list, O(N)); '
        'both build the same Verlet list.  The old name "verlet" of all_pairs still '
        "works, with a deprecation warning.",
        default=choices.DEFAULTS["neighbour_method"], choices=choices.NEIGHBOUR_METHODS),
    Key("numerics", "skin", "number", "Verlet-list skin added to H, >= 0.", default=0.3,
        minimum=0.0),
    Key("numerics", "backend", "choice",
        "the backend of every pass: " + ", ".join(f'"{b}"' for b in choices.BACKENDS)
        + '; "numpy" is pure NumPy, the readable reference, the others compiled.',
        default=choices.DEFAULTS["backend"], choices=choices.BACKENDS),
    Key("numerics", "threads", "integer",
        "threads of the compiled passes, >= 1 (a default: OMP_NUM_THREADS and sph-run "
        "--threads win; lowered to the usable cores).",
        default=choices.DEFAULTS["threads"], minimum=1),
    Key("numerics", "kernel", "choice",
        "smoothing kernel of both scales (support h resp. H): \"lucy\" (the paper's "
        "quartic), \"wendland_c2\", \"wendland_c4\" or \"wendland_c6\" (no pairing "
        "instability; see docs/kernels.md).", default="lucy", choices=KERNELS),
)
"""The keys of ``[numerics]`` that belong to no term, in the order of the docs."""

FLUID_KEYS: tuple[Key, ...] = (_PRESET,)
"""The keys of ``[fluid]`` that belong to no term (the coefficients belong to terms)."""


# ------------------------------------------------------------------ reading them


def term_keys(table: str, terms: Sequence[Term] | None = None) -> tuple[Key, ...]:
    """The keys of ``table`` that belong to terms, in the order of the terms."""
    return tuple(k for t in (TERMS if terms is None else terms) for k in t.keys
                 if k.table == table)


def keys(table: str, terms: Sequence[Term] | None = None) -> tuple[Key, ...]:
    """Every declared key of ``table`` ("fluid", "fluid.si" or "numerics").

    ``[fluid.si]`` holds the fluid coefficients that have an SI unit.
    """
    if table == "fluid.si":
        return tuple(k for k in term_keys("fluid", terms) if k.si_unit)
    own = {"fluid": FLUID_KEYS, "numerics": NUMERICS_KEYS}[table]
    return own + term_keys(table, terms)


def values(fluid: Any, numerics: Any | Mapping[str, Any] | None = None,
           terms: Sequence[Term] | None = None) -> dict[str, Any]:
    """The values of the terms' keys by dotted name, read from a fluid and numerics.

    ``fluid`` is a :class:`vdwsph.fluid.Fluid`; ``numerics`` a
    :class:`vdwsph.scene.Numerics` or a mapping of numerics key names (a
    :class:`vdwsph.model.Model` has only some of them: a key missing from
    it takes its declared default).
    """
    out: dict[str, Any] = {}
    numerics = {} if numerics is None else numerics
    for term in TERMS if terms is None else terms:
        for key in term.keys:
            source = fluid if key.table == "fluid" else numerics
            out[key.dotted] = _lookup(source, key)
    return out


def _lookup(source: Any, key: Key) -> Any:
    if isinstance(source, Mapping):
        return source.get(key.name, key.default)
    if hasattr(source, key.name):
        return getattr(source, key.name)
    extra = getattr(source, "extra", {})  # scene.Numerics: keys of terms without a field
    return extra.get(key.name, key.default) if isinstance(extra, Mapping) else key.default


def active(values: Mapping[str, Any], terms: Sequence[Term] | None = None) -> dict[str, bool]:
    """Whether each term is on, by term name, for the values of :func:`values`."""
    return {t.name: bool(t.switch(values)) for t in (TERMS if terms is None else terms)}


def flags(fluid: Any, numerics: Any | Mapping[str, Any] | None = None,
          terms: Sequence[Term] | None = None) -> dict[str, bool]:
    """The flags of :class:`vdwsph.model.Terms`: ``Terms(**flags(fluid, numerics))``.

    ``numerics`` as in :func:`values` (``{"av_alpha": ..., "av_beta": ...}``
    for a model).  Only the terms with a flag are evaluated.
    """
    flagged = [t for t in (TERMS if terms is None else terms) if t.flag is not None]
    v = values(fluid, numerics, flagged)
    return {t.flag: bool(t.switch(v)) for t in flagged if t.flag is not None}


def computed(values: Mapping[str, Any], terms: Sequence[Term] | None = None) -> list[str]:
    """The labels of the terms a scene computes, in the order of :data:`TERMS`."""
    chosen = TERMS if terms is None else terms
    on = active(values, chosen)
    return [t.label for t in chosen if on[t.name]]


def passes(values: Mapping[str, Any], terms: Sequence[Term] | None = None) -> list[str]:
    """The backend passes the terms that are on need, in the order of :data:`PASSES`."""
    chosen = TERMS if terms is None else terms
    on = active(values, chosen)
    needed = {p for t in chosen if on[t.name] for p in t.passes}
    return [p for p in PASSES if p in needed]


# ------------------------------------------------------------------ documentation

_NAME_WIDTH = 16
_WIDTH = 80


def render_keys(items: Iterable[Key], indent: int = 4, si: bool = False) -> str:
    """The key reference of ``items``: name, text and default, as in the scene docstring.

    With ``si``, the text names the SI unit instead of the default (for ``[fluid.si]``).
    """
    lines: list[str] = []
    body = indent + _NAME_WIDTH
    for key in items:
        text = key.doc
        if si:
            text = f"{key.doc.rstrip('.')}, in {key.si_unit}."
        elif key.unit and key.unit != _SCALED:
            text += f"  Unit {key.unit}."
        wrapped: list[str] = []
        for paragraph in text.split("\n"):
            lead = len(paragraph) - len(paragraph.lstrip())
            wrapped += textwrap.wrap(paragraph.strip(), _WIDTH - body,
                                     initial_indent=" " * lead,
                                     subsequent_indent=" " * (lead + 4 if lead else 0))
        if len(key.name) < _NAME_WIDTH:
            lines.append(" " * indent + key.name.ljust(_NAME_WIDTH) + wrapped[0])
        else:
            lines.append(" " * indent + key.name)
            lines.append(" " * body + wrapped[0])
        lines += [" " * body + w for w in wrapped[1:]]
        default = "" if si else key.default_text
        if default:
            words = ("default: " if key.default_doc else "default ") + default
            if len(lines[-1]) + 2 + len(words) <= _WIDTH:
                lines[-1] += " " * (_WIDTH - len(lines[-1]) - len(words)) + words
            elif len(words) <= _WIDTH - body:
                lines.append(" " * (_WIDTH - len(words)) + words)
            else:
                lines += [" " * body + w for w in textwrap.wrap(words, _WIDTH - body)]
    return "\n".join(lines)


def render_terms(terms: Sequence[Term] | None = None, indent: int = 4) -> str:
    """The list of terms: what each does, its keys, passes, preparation and flag."""
    lines = []
    for t in TERMS if terms is None else terms:
        names = ", ".join(k.dotted for k in t.keys) or "none"
        flag = f"Terms.{t.flag}" if t.flag else "none"
        lines += textwrap.wrap(f"{t.label}: {t.doc}", _WIDTH - indent,
                               initial_indent=" " * indent, subsequent_indent=" " * (indent + 4))
        for text in (f"keys {names}; passes {', '.join(t.passes)}; flag {flag}",
                     f"per particle: {t.preparation}"):
            lines += textwrap.wrap(text, _WIDTH, initial_indent=" " * (indent + 4),
                                   subsequent_indent=" " * (indent + 8))
    return "\n".join(lines)

