"""vdwsph: smooth particle hydrodynamics of the van der Waals square-gradient fluid."""

from vdwsph import backends

__version__ = "0.1.0"
__all__ = ["backends", "__version__"]
