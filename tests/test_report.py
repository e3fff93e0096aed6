"""Run report: the Markdown file, its table against the binodal, links to existing figures."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from test_analysis import SLAB_SCENE, make_run

from vdwsph import report, thermo
from vdwsph.fluid import water
from vdwsph.io import RunFile
from vdwsph.scene import parse_scene


@pytest.fixture(scope="module")
def slab_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("run") / "slab.h5")


def test_report_holds_scene_table_and_links_to_existing_images(slab_run: Path,
                                                               tmp_path: Path) -> None:
    out = report.write_report(slab_run, tmp_path / "report")
    assert out == tmp_path / "report" / "slab_report.md"
    text = out.read_text(encoding="utf-8")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == 4
    for link in links:
        assert not Path(link).is_absolute()
        assert imread(out.parent / link).size > 0
    with RunFile(slab_run) as run:
        scene_text = run.scene_text
        mean_t = float(np.dot(run.mass, run.frame(-1)["temperature"]) / run.mass.sum())
    assert f"```toml\n{scene_text.rstrip()}\n```" in text
    rows = {line.split("|")[1].strip(): line for line in text.splitlines()
            if line.startswith("| vapour") or line.startswith("| liquid")}
    rho_v, rho_l, _ = thermo.binodal(water(), mean_t)
    assert f"{rho_v:.4g}" in rows["vapour"] and f"{rho_l:.4g}" in rows["liquid"]
    assert "**slab**" in text
    assert "Total energy: relative change" in text and "by design" in text


def test_report_defaults_to_the_run_folder(slab_run: Path) -> None:
    out = report.write_report(slab_run)
    assert out.parent == slab_run.parent
    assert (slab_run.parent / "slab_positions.png").is_file()


def test_conservation_summary_measures_drift_per_stage() -> None:
    scene = parse_scene(SLAB_SCENE.replace('thermostat = "rescale"\ntemperature = 0.7',
                                           'thermostat = "none"'))
    log = {"step": np.array([0, 1, 2]), "time": np.array([0.0, 1e-4, 2e-4]),
           "mass": np.full(3, 10.0), "total_energy": np.array([-100.0, -100.5, -101.0]),
           "kinetic_energy": np.array([5.0, 5.0, 20.0]),
           "momentum": np.array([[0, 0, 0], [3e-3, 4e-3, 0], [0, 0, 1e-3]])}
    lines = "\n".join(report.conservation_summary(log, scene))
    assert "-1.000e-02" in lines  # (E_end - E_0) / |E_0|
    assert "| coexist | 0-2 | none | -1.000e-02 |" in lines
    # largest |P| = 5e-3 against sum(m) v_rms = 10 * sqrt(2 * 20 / 10)
    assert "5.000e-03" in lines and f"{5e-3 / (10 * 2.0):.2e}" in lines
