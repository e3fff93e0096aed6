"""Run files (HDF5 in the spirit of H5MD), their XDMF sidecar, and checkpoints.

- :mod:`vdwsph.io.h5md`: :class:`RunWriter` appends frames and logged
  observables to a run file that stays readable if the run is killed;
  :class:`RunFile` reads it back.
- :mod:`vdwsph.io.xdmf`: :func:`write_xdmf` writes the XDMF sidecar that lets
  ParaView open a run file with its real time values.
- :mod:`vdwsph.io.checkpoint`: :func:`save_checkpoint` and
  :func:`load_checkpoint` store and restore a state bit for bit.
"""

from vdwsph.io.checkpoint import load_checkpoint, save_checkpoint
from vdwsph.io.h5md import DEFAULT_FIELDS, DEFAULT_OBSERVABLES, RunFile, RunWriter
from vdwsph.io.xdmf import write_xdmf

__all__ = [
    "DEFAULT_FIELDS",
    "DEFAULT_OBSERVABLES",
    "RunFile",
    "RunWriter",
    "load_checkpoint",
    "save_checkpoint",
    "write_xdmf",
]
