"""The vdwsph validation suite: each term against a known solution, coexistence, interfaces.

Run it from the repository root::

    python -m validation                  # every case at full size (slow)
    python -m validation --quick          # reduced sizes, minutes
    python -m validation --only sound,sod # some cases only
    python -m validation --out DIR        # results elsewhere (default validation/results)

Each case is a function ``case(ctx) -> CaseResult`` in a module here.  A case
compares what vdwsph simulates with closed-form theory and states each
comparison as a :class:`validation.record.Check` (measured value, theory,
tolerance).  The suite writes ``<name>.json`` per case, ``report.md`` with
every check, table and figure, and PNG plots.  The ``test`` level is the
reduced form the fast test suite runs (tests/test_validation_*.py).
"""

from __future__ import annotations

CASES: dict[str, str] = {
    "sound": "validation.terms:sound",
    "shear": "validation.terms:shear",
    "heat": "validation.terms:heat",
    "sod": "validation.terms:sod",
    "coexistence": "validation.coexistence:coexistence",
    "vapour": "validation.coexistence:vapour_resolution",
    "interface": "validation.interfaces:interface",
    "drops": "validation.drops:drops",
    "extremes": "validation.extremes:extremes",
    "dissipation": "validation.dissipation:dissipation",
    "strain": "validation.strain:strain",
    "attractor": "validation.attractor:attractor",
    "flow": "validation.liquid:flow",
    "layering": "validation.liquid:layering",
    "layering_wide": "validation.liquid:layering_wide",
    "stiffness": "validation.stiffness:stiffness",
}
"""Case name (as given to ``--only``) -> ``module:function``, in the order the suite runs them."""


def runner(name: str):
    """The ``run(ctx) -> CaseResult`` function of case ``name``."""
    import importlib

    module, function = CASES[name].split(":")
    return getattr(importlib.import_module(module), function)
