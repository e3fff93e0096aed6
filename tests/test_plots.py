"""The theory figures: files written, sizes sensible, and the pair force they draw."""

import matplotlib.image
import numpy as np
import pytest

from vdwsph import kernels, plots, thermo
from vdwsph.fluid import water

WATER = water()


def _check_png(path, figure):
    assert path.stat().st_size > 10_000
    image = matplotlib.image.imread(path)
    width, height = figure.get_size_inches() * 150
    assert image.shape[:2] == (round(height), round(width))
    assert image.shape[0] >= 400 and image.shape[1] >= 800
    # something is drawn: many distinct colours, not a blank canvas
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 50


def test_phase_diagram_png(tmp_path):
    path = tmp_path / "phase.png"
    figure = plots.phase_diagram(WATER, 0.5, path)
    _check_png(path, figure)
    left, right = figure.axes[:2]
    assert "density" in left.get_xlabel() and "temperature" in left.get_ylabel()
    assert "specific volume" in right.get_xlabel() and "pressure" in right.get_ylabel()


def test_pair_force_png(tmp_path):
    path = tmp_path / "force.png"
    figure = plots.pair_force(WATER, path, temperatures=(0.5, 1.5), densities=(0.2, 1.4))
    _check_png(path, figure)


def test_pair_force_with_equal_lengths_follows_the_pressure_sign():
    # h = H: F = -2 m^2 p / rho^2 dW/dr, repulsive where p > 0, attractive where p < 0
    r = np.linspace(0.05, 1.95, 50)
    for rho, T in ((0.2, 0.5), (0.8, 0.5), (1.4, 1.5)):
        force = plots.pair_force_curve(WATER, r, rho, T, mass=0.4, h=2.0, H=2.0)
        p = thermo.pressure(WATER, rho, T)
        expected = -2 * 0.4**2 * p / rho**2 * kernels.lucy_dwdr(r, 2.0, 3)
        np.testing.assert_allclose(force, expected, rtol=1e-12)
        assert np.all(np.sign(force) == np.sign(p))


def test_pair_force_beyond_short_range_is_pure_cohesion():
    # for h < r < H only the cohesive term acts: F = 2 a m^2 dW/dr(r, H) for every rho, T
    r = np.linspace(2.01, 3.99, 30)
    expected = 2 * WATER.a * 0.4**2 * kernels.lucy_dwdr(r, 4.0, 3)
    for rho, T in ((0.2, 0.5), (1.4, 1.5)):
        force = plots.pair_force_curve(WATER, r, rho, T, mass=0.4, h=2.0, H=4.0)
        np.testing.assert_allclose(force, expected, rtol=1e-12)
        assert np.all(force < 0)
    with pytest.raises(ValueError, match="outside"):
        plots.pair_force_curve(WATER, r, 1.9, 0.5)


def test_command_line_writes_both_figures(tmp_path, capsys):
    assert plots.main(["--outdir", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    for name in ("phase_diagram.png", "pair_force.png"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000
        assert name in text
    t_c = thermo.critical_point(WATER)[0]
    rho_l = thermo.binodal(WATER, 0.5)[1]
    assert f"T_c = {t_c:.5g}" in text and f"rho_l = {rho_l:.5g}" in text


def test_command_line_one_figure_and_bad_choice(tmp_path, capsys):
    plots.main(["--outdir", str(tmp_path), "--which", "force"])
    assert (tmp_path / "pair_force.png").exists()
    assert not (tmp_path / "phase_diagram.png").exists()
    with pytest.raises(SystemExit):
        plots.main(["--outdir", str(tmp_path), "--which", "histogram"])
    assert "histogram" in capsys.readouterr().err
