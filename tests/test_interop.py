"""Run files read by other tools: MDAnalysis's H5MD reader and VTK's XDMF reader.

Each test skips only if its library cannot be imported (they are in the
``test`` extra).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import units


@pytest.fixture(scope="module")
def run_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("interop")
    scene = tmp / "tiny.toml"
    scene.write_text(TINY_SCENE.format(backend="numpy", integrator="heun"))
    result = subprocess.run([sys.executable, "-m", "vdwsph.cli", str(scene), "-o", "run.h5",
                             "-q"], cwd=tmp, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return tmp / "run.h5"


def test_unit_attributes_follow_the_h5md_units_module(run_file):
    with h5py.File(run_file, "r") as f:
        module = f["h5md/modules/units"]
        assert list(module.attrs["version"]) == [1, 0]
        assert module.attrs["system"] == b"SI"  # fixed-length ASCII
        assert f["h5md/author"].attrs["name"].dtype.kind == "S"
        assert list(f["particles/fluid/box"].attrs["boundary"]) == [b"periodic"] * 3
        fluid = f["particles/fluid"]
        assert fluid["position/value"].attrs["unit"] == "2.81 nm"
        assert fluid["position/time"].attrs["unit"] == "ns"
        assert fluid["velocity/value"].attrs["unit"] == "2.81 nm ns-1"
        assert fluid["temperature/value"].attrs["unit"] == "562 K"
        # every unit string is the SI factor times SI symbols: parse it back and compare
        prefixes = {"nm": 1e-9, "ns": 1e-9, "kg": 1.0, "m": 1.0, "s": 1.0, "K": 1.0}
        for name in ("density", "internal_energy", "velocity", "position"):
            attrs = fluid[f"{name}/value"].attrs
            value = 1.0
            for part in attrs["unit"].split():
                try:
                    value *= float(part)
                    continue
                except ValueError:
                    pass
                symbol = part.rstrip("-0123456789")
                power = int(part[len(symbol):] or 1)
                value *= prefixes[symbol] ** power
            assert value == pytest.approx(attrs["si_factor"], rel=1e-10), name


def test_mdanalysis_reads_positions_box_and_times(run_file):
    h5md = pytest.importorskip("MDAnalysis.coordinates.H5MD")
    from vdwsph.io.interop import register_mdanalysis_units

    register_mdanalysis_units()
    with h5py.File(run_file, "r") as f:
        x = f["particles/fluid/position/value"][()]
        t = f["particles/fluid/position/time"][()]
        box = f["particles/fluid/box/edges/value"][()]
    raw = h5md.H5MDReader(str(run_file), convert_units=False)
    assert raw.n_frames == len(t) and raw.n_atoms == x.shape[1]
    for k, ts in enumerate(raw):
        np.testing.assert_array_equal(ts.positions, x[k].astype(np.float32))
        np.testing.assert_array_equal(ts.dimensions[:3], box[k].astype(np.float32))
        assert ts.time == pytest.approx(t[k], rel=1e-6)
    raw.close()
    # with MDAnalysis's own units: Angstrom and ps
    conv = h5md.H5MDReader(str(run_file))
    ts = conv[len(t) - 1]
    angstrom = units.LENGTH / 1e-10
    np.testing.assert_allclose(ts.positions, x[-1] * angstrom, rtol=1e-6)
    np.testing.assert_allclose(ts.dimensions[:3], box[-1] * angstrom, rtol=1e-6)
    assert ts.time == pytest.approx(t[-1] * units.TIME / 1e-12, rel=1e-9)
    conv.close()


def test_vtk_xdmf_reader_reads_the_sidecar(run_file):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXdmfReader()
    reader.SetFileName(str(run_file.with_suffix(".xdmf")))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    with h5py.File(run_file, "r") as f:
        np.testing.assert_array_equal(times, f["particles/fluid/box/edges/time"][()])
        for k in (0, len(times) - 1):
            reader.UpdateTimeStep(times[k])
            grid = reader.GetOutputDataObject(0)
            assert grid.GetNumberOfPoints() == f["particles/fluid/mass"].shape[0]
            np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()),
                                          f["particles/fluid/position/value"][k])
            np.testing.assert_array_equal(vtk_to_numpy(grid.GetPointData().GetArray("density")),
                                          f["particles/fluid/density/value"][k])
