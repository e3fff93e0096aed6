"""What a frame holds: fields, float32, sparse fields, compression and chunks; readers of each."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from scenes_for_tests import TINY_SCENE

from vdwsph import backends
from vdwsph.analysis import analyse_run
from vdwsph.io import RunFile, load_checkpoint, write_xdmf
from vdwsph.output import attach_output
from vdwsph.runner import simulation_from_scene
from vdwsph.scene import SceneError, parse_scene

FAST = "fortran" if "fortran" in backends.available() else "numpy"

CHOICES = {
    "default": "",
    "float32": 'float32 = ["position", "velocity", "temperature"]',
    "all float32, gzip": 'float32 = true\ncompression = "gzip"\ncompression_level = 6',
    "lzf, chunks": 'compression = "lzf"\nchunk_particles = 50',
    "sparse": "field_every = { velocity = 6, internal_energy = 6 }",
    "smallest": ('fields = ["position", "density", "temperature"]\nfloat32 = true\n'
                 'compression = "gzip"'),
}


def scene_with(extra: str):
    text = TINY_SCENE.format(backend=FAST, integrator="kick_drift_kick")
    return parse_scene(text.replace('file = "tiny.h5"', 'file = "tiny.h5"\n' + extra), "t.toml")


def run_to(path: Path, extra: str):
    scene = scene_with(extra)
    sim = simulation_from_scene(scene)
    o = scene.output
    out = attach_output(sim, path, scene.to_toml(), o.frame_every, o.log_every,
                        o.checkpoint_every, path.with_suffix(".checkpoint.h5"), frames=o)
    sim.run_protocol()
    out.close()
    return scene, sim


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Path, object]]:
    folder = tmp_path_factory.mktemp("choices")
    return {name: (folder / f"{k}.h5", run_to(folder / f"{k}.h5", extra)[1])
            for k, (name, extra) in enumerate(CHOICES.items())}


@pytest.mark.parametrize("choice", list(CHOICES))
def test_every_choice_reads_back_what_was_computed(runs, choice: str) -> None:
    ref_path, _ = runs["default"]
    path, sim = runs[choice]
    scene = scene_with(CHOICES[choice])
    o = scene.output
    with RunFile(ref_path) as ref, RunFile(path) as run:
        assert run.n_frames == ref.n_frames == 5
        np.testing.assert_array_equal(run.steps, ref.steps)
        assert set(run.fields) == set(o.fields)
        for k in range(run.n_frames):
            a, b = ref.frame(k), run.frame(k)
            for name in o.fields:
                every = o.field_every.get(name, o.frame_every)
                if run.steps[k] % every:
                    assert name not in b  # a sparse field: not in this frame
                    continue
                assert b[name].dtype == np.float64  # read back as float64 always
                if name in o.float32:
                    np.testing.assert_array_equal(b[name], a[name].astype(np.float32))
                else:
                    np.testing.assert_array_equal(b[name], a[name])  # compression is lossless
        ds = run.h5["particles/fluid/density/value"]
        assert ds.dtype == (np.float32 if "density" in o.float32 else np.float64)
        assert ds.compression == (None if o.compression == "none" else o.compression)
        if o.chunk_particles:
            assert ds.chunks[1] == min(o.chunk_particles, sim.state.n)
    # The checkpoint stays exact float64 whatever the frames hold.
    state, _, _ = load_checkpoint(path.with_suffix(".checkpoint.h5"))
    assert state.x.dtype == np.float64
    np.testing.assert_array_equal(state.x, sim.state.x)


@pytest.mark.parametrize("choice", list(CHOICES))
def test_xdmf_and_analysis_follow_every_choice(runs, choice: str) -> None:
    path, _ = runs[choice]
    o = scene_with(CHOICES[choice]).output
    xdmf = write_xdmf(path)
    grids = ET.parse(xdmf).getroot().findall(".//Grid[@GridType='Uniform']")
    assert len(grids) == 5
    with h5py.File(path) as f:
        for k, grid in enumerate(grids):
            names = {a.get("Name") for a in grid.findall("Attribute")}
            step = k * o.frame_every
            expect = {n for n in o.fields if n != "position"
                      and step % o.field_every.get(n, o.frame_every) == 0}
            assert names == expect
            for item in grid.iter("DataItem"):
                if item.get("Format") == "HDF":
                    ds = f[item.text.split(":", 1)[1]]
                    assert item.get("Precision") == str(ds.dtype.itemsize)
            for attr in grid.findall("Attribute"):  # the hyperslab names the field's own entry
                start = int(attr.find(".//DataItem[@Format='XML']").text.split()[0])
                own = f[f"particles/fluid/{attr.get('Name')}/step"][()]
                assert own[start] == step
    result = analyse_run(path)
    ref = analyse_run(runs["default"][0])
    assert result.split.two_phase == ref.split.two_phase
    assert result.mean_temperature == pytest.approx(ref.mean_temperature, rel=1e-6)


def test_sparse_frames_hold_no_full_state_and_say_which_do(runs) -> None:
    path, _ = runs["sparse"]
    with RunFile(path) as run:
        assert run.frames_with("velocity", "internal_energy").tolist() == [0, 2, 4]
        assert run.state(2).step == 6
        with pytest.raises(ValueError, match=r"frame 1 lacks .*velocity.* frames that do"):
            run.state(1)


def test_output_keys_round_trip_and_bad_ones_name_the_key() -> None:
    scene = scene_with(CHOICES["sparse"] + '\nfloat32 = ["density"]\ncompression = "lzf"')
    again = parse_scene(scene.to_toml(), "again.toml")
    assert again.output == scene.output
    bad = {
        'fields = ["position", "velocity"]': r"output\.fields: must include 'density'",
        'float32 = ["pressure"]': r"output\.float32: unknown field",
        "field_every = { velocity = 4 }": r"field_every\.velocity: must be a multiple",
        "field_every = { density = 6 }": r"field_every\.density: only 'velocity'",
        'compression = "zstd"': r"output\.compression: unknown value",
        "compression_level = 12": r"output\.compression_level: must be 0-9",
    }
    for extra, message in bad.items():
        with pytest.raises(SceneError, match=message):
            scene_with(extra)
