"""Reading run files with other tools.

MDAnalysis's H5MD reader knows a fixed list of unit strings ("nm", "ns",
"nm ps-1", ...).  A run file's lengths are in the scaled unit "2.81 nm" (and
velocities in "2.81 nm ns-1"), which it does not know;
:func:`register_mdanalysis_units` adds them, with their conversion factors, so
that ``MDAnalysis.coordinates.H5MD.H5MDReader(path)`` reads a run file and
converts positions to Angstrom and times to ps as for any H5MD file (times are
in "ns" already, a unit MDAnalysis knows).

ParaView and VTK read the XDMF sidecar (``vtkXdmfReader``); see docs/running.md
for the readers that work.
"""

from __future__ import annotations

from vdwsph import units
from vdwsph.io.h5md import h5md_unit

__all__ = ["register_mdanalysis_units", "MDANALYSIS_LENGTH", "MDANALYSIS_SPEED"]

MDANALYSIS_LENGTH = "vdwsph_length"
"""Name of the scaled length unit in MDAnalysis's unit tables."""
MDANALYSIS_SPEED = "vdwsph_speed"
"""Name of the scaled velocity unit in MDAnalysis's unit tables."""

_ANGSTROM, _PICOSECOND = 1e-10, 1e-12


def register_mdanalysis_units() -> None:
    """Teach MDAnalysis (>= 2.0) the scaled length and velocity units of run files.

    Idempotent.  Raises ImportError without MDAnalysis.
    """
    import MDAnalysis.units as mu
    from MDAnalysis.coordinates.H5MD import H5MDReader

    # MDAnalysis's factors are "this many of the unit in one Angstrom (per ps)".
    mu.lengthUnit_factor[MDANALYSIS_LENGTH] = _ANGSTROM / units.LENGTH
    mu.speedUnit_factor[MDANALYSIS_SPEED] = (_ANGSTROM / _PICOSECOND) / (units.LENGTH / units.TIME)
    mu.unit_types[MDANALYSIS_LENGTH] = "length"
    mu.unit_types[MDANALYSIS_SPEED] = "speed"
    table = H5MDReader._unit_translation  # the reader's map from H5MD strings to its names
    table["length"][h5md_unit((1, 0, 0, 0), units.LENGTH)] = MDANALYSIS_LENGTH
    table["velocity"][h5md_unit((1, 0, -1, 0), units.LENGTH / units.TIME)] = MDANALYSIS_SPEED
