"""XDMF (version 3) sidecar of a run file, so that ParaView opens the run.

The sidecar is a temporal collection with one Polyvertex grid per complete
frame; each grid's geometry and attributes are hyperslabs of the run file's
``value`` datasets (no data is copied) and its ``Time`` is the frame's real
time in scaled units (1 ns).  Scalar fields become scalar attributes; in 3D,
vector fields (velocity) become vector attributes; in 2D, where XDMF vectors
need three components, each component is a scalar attribute ``velocity_x``,
``velocity_y``.  Rewrite the sidecar after more frames were written.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from vdwsph.io.h5md import RunFile

__all__ = ["write_xdmf"]

_AXES = "xyz"


def _slab(
    parent: ET.Element, file_ref: str, dataset: h5py.Dataset, frame: int, component: int | None
) -> None:
    """A hyperslab DataItem: frame ``frame`` (and one ``component``) of ``dataset``."""
    full = dataset.shape  # (frames, N) or (frames, N, d)
    n = full[1]
    start = [frame, 0] + ([0] if len(full) == 3 else [])
    count = [1, n] + ([full[2]] if len(full) == 3 else [])
    if component is not None:
        start[2], count[2] = component, 1
    result = f"{n}" if len(full) == 2 or component is not None else f"{n} {full[2]}"
    slab = ET.SubElement(
        parent, "DataItem", ItemType="HyperSlab", Dimensions=result, Type="HyperSlab"
    )
    selection = ET.SubElement(
        slab, "DataItem", Dimensions=f"3 {len(full)}", Format="XML", NumberType="Int"
    )
    selection.text = " ".join(
        " ".join(str(v) for v in row) for row in (start, [1] * len(full), count)
    )
    data = ET.SubElement(
        slab, "DataItem", Dimensions=" ".join(str(s) for s in full), Format="HDF",
        NumberType="Float", Precision=str(dataset.dtype.itemsize),
    )
    data.text = f"{file_ref}:{dataset.name}"


def write_xdmf(
    h5_path: str | os.PathLike[str], xdmf_path: str | os.PathLike[str] | None = None
) -> Path:
    """Write the XDMF sidecar of run file ``h5_path``; returns its path.

    ``xdmf_path`` defaults to ``h5_path`` with the suffix ``.xdmf``.  The run file
    is referenced by its path relative to the sidecar's directory.
    """
    h5_path = Path(h5_path)
    out = h5_path.with_suffix(".xdmf") if xdmf_path is None else Path(xdmf_path)
    file_ref = os.path.relpath(h5_path.resolve(), out.resolve().parent)
    with RunFile(h5_path) as run:
        n_frames, times, dim = run.n_frames, run.times, len(run.periodic)
        fluid = run.h5["particles/fluid"]
        root = ET.Element("Xdmf", Version="3.0")
        domain = ET.SubElement(root, "Domain")
        series = ET.SubElement(
            domain, "Grid", Name="fluid", GridType="Collection", CollectionType="Temporal"
        )
        position = fluid["position/value"]
        n = position.shape[1]
        # The entry of each field in each frame (fields written every few frames only
        # have their own, shorter series; a frame without them has no such attribute).
        steps = run.steps
        entry = {}
        for name in run.fields:
            own = fluid[name]["step"][: fluid[name]["value"].shape[0]]
            where = np.searchsorted(own, steps)
            hit = (where < len(own)) & (own[np.minimum(where, len(own) - 1)] == steps)
            entry[name] = np.where(hit, where, -1)
        for k in range(n_frames):
            grid = ET.SubElement(series, "Grid", Name=f"frame_{k}", GridType="Uniform")
            ET.SubElement(grid, "Time", Value=repr(float(times[k])))
            ET.SubElement(
                grid, "Topology", TopologyType="Polyvertex", NumberOfElements=str(n),
                NodesPerElement="1",
            )
            geometry = ET.SubElement(grid, "Geometry", GeometryType="XYZ" if dim == 3 else "XY")
            _slab(geometry, file_ref, position, int(entry["position"][k]), None)
            for name in run.fields:
                if name == "position":
                    continue
                j = int(entry[name][k])
                if j < 0:
                    continue
                value = fluid[name]["value"]
                if value.ndim == 2:
                    attr = ET.SubElement(
                        grid, "Attribute", Name=name, AttributeType="Scalar", Center="Node"
                    )
                    _slab(attr, file_ref, value, j, None)
                elif value.ndim == 3 and value.shape[2] == 3:
                    attr = ET.SubElement(
                        grid, "Attribute", Name=name, AttributeType="Vector", Center="Node"
                    )
                    _slab(attr, file_ref, value, j, None)
                elif value.ndim == 3:
                    for c in range(value.shape[2]):
                        attr = ET.SubElement(
                            grid, "Attribute", Name=f"{name}_{_AXES[c]}", AttributeType="Scalar",
                            Center="Node",
                        )
                        _slab(attr, file_ref, value, j, c)
    tree = ET.ElementTree(root)
    ET.indent(tree)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as fh:
        fh.write(b'<?xml version="1.0" ?>\n')
        tree.write(fh, encoding="utf-8", xml_declaration=False)
        fh.write(b"\n")
    return out
