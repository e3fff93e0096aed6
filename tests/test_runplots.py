"""sph-plot: every figure of a small real run, pixel sizes, shared colour scale, clear errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.image import imread
from test_analysis import SLAB_SCENE, make_run

from vdwsph import runplots
from vdwsph.io import RunFile

SLAB_2D = (SLAB_SCENE.replace("dimension = 3\nbox = [5.0, 5.0, 15.0]",
                              "dimension = 2\nbox = [6.0, 18.0]")
           .replace('axis = "z"', 'axis = "y"').replace("slab_width = 5.0", "slab_width = 6.0"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    folder = tmp_path_factory.mktemp("runs")
    return {3: make_run(folder / "slab3d.h5"), 2: make_run(folder / "slab2d.h5", SLAB_2D)}


def expected_pixels(fig) -> tuple[int, int]:
    width, height = fig.get_size_inches() * runplots.DPI
    return round(height), round(width)


@pytest.mark.parametrize("dim", [3, 2])
def test_sph_plot_writes_every_figure_at_its_size(runs: dict[int, Path], tmp_path: Path,
                                                  dim: int, capsys) -> None:
    assert runplots.main([str(runs[dim]), "--outdir", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    stem = runs[dim].stem
    assert printed == [str(tmp_path / f"{stem}_{name}.png") for name in runplots.FIGURES]
    with RunFile(runs[dim]) as run:
        figures = {"positions": runplots.positions_figure(run),
                   "distributions": runplots.density_distributions(run),
                   "render": runplots.density_render(run),
                   "series": runplots.time_series(run)}
    for name, fig in figures.items():
        image = imread(tmp_path / f"{stem}_{name}.png")
        assert image.shape[:2] == expected_pixels(fig), name
        assert image[..., :3].std() > 0.05, f"{name} is blank"


def test_positions_share_one_colour_scale_across_frames(runs: dict[int, Path]) -> None:
    with RunFile(runs[3]) as run:
        fig = runplots.positions_figure(run, frames=(0, 1, -1))
        densities = np.concatenate([run.frame(k)["density"] for k in range(run.n_frames)])
    scatters = [c for ax in fig.axes for c in ax.collections if isinstance(c, PathCollection)]
    assert len(scatters) == 3 * 3  # three frames, three projections
    limits = {(c.norm.vmin, c.norm.vmax) for c in scatters}
    assert limits == {(densities.min(), densities.max())}


def test_frames_and_figure_choice(runs: dict[int, Path], tmp_path: Path, capsys) -> None:
    code = runplots.main([str(runs[3]), "--outdir", str(tmp_path), "--frames", "0,-1",
                          "--which", "positions,render"])
    assert code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["slab3d_positions.png",
                                                          "slab3d_render.png"]
    with RunFile(runs[3]) as run:
        two_rows = runplots.positions_figure(run, frames=(0, -1))
    assert imread(tmp_path / "slab3d_positions.png").shape[:2] == expected_pixels(two_rows)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vdwsph.runplots", *args], capture_output=True,
                          text=True, timeout=120)


def test_missing_and_foreign_files_exit_2_without_traceback(tmp_path: Path, capsys) -> None:
    result = run_cli(str(tmp_path / "missing.h5"))
    assert result.returncode == 2
    assert result.stderr.startswith("sph-plot:") and "no such file" in result.stderr
    assert "Traceback" not in result.stderr
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    foreign = tmp_path / "other.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    for path, message in ((text, "not an HDF5 file"), (foreign, "not a vdwsph run file")):
        assert runplots.main([str(path), "--outdir", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("sph-plot:") and message in err
    assert not list(tmp_path.glob("*.png"))


@pytest.mark.parametrize(("args", "message"), [
    (("--frames", "0,9"), "out of range"),
    (("--frames", "a"), "--frames"),
    (("--which", "movie"), "--which"),
])
def test_bad_options_exit_2(runs: dict[int, Path], tmp_path: Path, args: tuple[str, ...],
                            message: str, capsys) -> None:
    try:
        code = runplots.main([str(runs[3]), "--outdir", str(tmp_path), *args])
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("*.png"))
