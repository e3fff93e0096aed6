"""A scene describing a simulation built with the Python API, for its run file.

A run scripted without a scene file still has a domain, a fluid and a model;
:func:`model_scene` writes them as a scene (TOML) that :func:`vdwsph.scene.parse_scene`
accepts, so that ``sph-plot`` and the report read such a run file as they read
one written by ``sph-run``.  Its particles are ``init = "file"``, frame 0 of
the run file itself (the state the run started from); its protocol is the
simulation's stages, or one stage ``scripted`` without thermostat when the
script drives the controls itself (its ``steps`` are then those of the run at
the time the file was opened, usually 0).
"""

from __future__ import annotations

from pathlib import Path

from vdwsph import choices, terms
from vdwsph.backends.base import Backend
from vdwsph.scene import toml_value
from vdwsph.simulation import Simulation

__all__ = ["model_scene", "backend_name", "backend_threads", "current_name"]


def backend_name(backend: Backend) -> str:
    """The name of a backend instance (``"fortran"``)."""
    return backend.name


def backend_threads(backend: Backend) -> int:
    """The thread count of a backend instance."""
    return int(backend.threads)


def current_name(kind: str, name: str) -> str:
    """The current spelling of choice ``name`` (an old one renamed, without a warning)."""
    return choices.RENAMED.get(kind, {}).get(name, name)


def model_scene(sim: Simulation, run_file: str | Path = "run.h5") -> str:
    """The scene text of ``sim``: its box, fluid, model and stages (see the module)."""
    st, m, f = sim.state, sim.model, sim.model.fluid
    lines = [
        "# The model of a run scripted with the Python API (vdwsph.output.attach_output):",
        "# its particles are frame 0 of this run file; the script drove the controls.",
        "",
        "[domain]",
        f"dimension = {st.dim}",
        f"box = {toml_value([float(b) for b in st.box])}",
        f"boundary = {toml_value(['periodic' if p else 'wall' for p in st.periodic])}",
        "",
        "[fluid]",
        'preset = "custom"',
    ]
    for key in terms.term_keys("fluid"):
        lines.append(f"{key.name} = {float(getattr(f, key.name))!r}")
    integrator = sim.integrator
    method = getattr(m.neighbours, "method", choices.DEFAULTS["neighbour_method"])
    lines += [
        "",
        "[particles]",
        'init = "file"',
        f"file = {toml_value(Path(run_file).name)}",
        "frame = 0",
        "",
        "[numerics]",
        f"h = {m.h!r}",
        f"H = {m.H!r}",
        f"dt = {sim.dt!r}",
        f"adaptive_dt = {toml_value(bool(sim.adaptive_dt))}",
        f"cfl = {sim.cfl!r}",
        f'integrator = "{current_name("integrator", integrator.name)}"',
        f'neighbours = "{current_name("neighbour_method", method)}"',
        f"skin = {m.neighbours.skin!r}",
        f'backend = "{backend_name(m.backend)}"',
        f"threads = {backend_threads(m.backend)}",
        f"hard_collision = {float(getattr(integrator, 'hard_collision', 0.0))!r}",
        *(f"{name} = {value!r}" for name, value in m.pair_coefficients.items()),
        f'kernel = "{m.kernel}"',
    ]
    if hasattr(m, "h_min"):  # an AdaptiveModel: variable smoothing length
        lines += ['smoothing = "adaptive"', f"eta = {m.eta!r}", f"h_min = {m.h_min!r}",
                  f"h_max = {m.h_max!r}"]
    stages = [(s.name, s.end - s.start) for s in sim.stages] or [("scripted", st.step)]
    for name, steps in stages:
        lines += ["", "[[stage]]", f"name = {toml_value(name)}", f"steps = {steps}",
                  'thermostat = "none"']
    lines += ["", "[output]", f"file = {toml_value(Path(run_file).name)}", ""]
    return "\n".join(lines)
