"""vdwsph: smooth particle hydrodynamics of the van der Waals square-gradient fluid.

The main entry points:

- :func:`water` / :class:`Fluid`: material parameters in scaled units;
- :mod:`vdwsph.thermo`: equation of state, critical point, spinodal, binodal,
  square-gradient interface theory;
- :func:`load_scene` and :func:`simulation_from_scene`: a run from a TOML scene;
- :class:`Simulation`, :class:`Model`, :class:`State`: the scripting API;
- :mod:`vdwsph.backends`: the compute backends (``available()`` lists them).
"""

# The OpenMP wait policy must be in the environment before libgomp starts,
# that is before the first compiled module is imported (vdwsph.threads).
from vdwsph import threads as _threads  # isort: skip

_threads._configure_at_import()

from vdwsph import backends, thermo, units  # noqa: E402
from vdwsph.fluid import WATER_SI, Fluid, water, water_paper  # noqa: E402
from vdwsph.model import Model, StabilityError  # noqa: E402
from vdwsph.runner import resume, simulation_from_scene  # noqa: E402
from vdwsph.scene import Scene, SceneError, load_scene  # noqa: E402
from vdwsph.simulation import Simulation  # noqa: E402
from vdwsph.state import State  # noqa: E402

__version__ = "0.1.0"
__all__ = [
    "WATER_SI",
    "Fluid",
    "Model",
    "Scene",
    "SceneError",
    "Simulation",
    "StabilityError",
    "State",
    "__version__",
    "backends",
    "load_scene",
    "resume",
    "simulation_from_scene",
    "thermo",
    "units",
    "water",
    "water_paper",
]
