"""vdwsph: smooth particle hydrodynamics of the van der Waals square-gradient fluid.

The main entry points:

- :func:`water` / :class:`Fluid`: material parameters in scaled units;
- :mod:`vdwsph.thermo`: equation of state, critical point, spinodal, binodal,
  square-gradient interface theory;
- :func:`load_scene` and :func:`simulation_from_scene`: a run from a TOML scene;
- :class:`Simulation`, :class:`Model`, :class:`State`: the scripting API;
- :mod:`vdwsph.backends`: the compute backends (``available()`` lists them).
"""

from vdwsph import backends, thermo, units
from vdwsph.fluid import WATER_SI, Fluid, water, water_paper
from vdwsph.model import Model, StabilityError
from vdwsph.runner import resume, simulation_from_scene
from vdwsph.scene import Scene, SceneError, load_scene
from vdwsph.simulation import Simulation
from vdwsph.state import State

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
