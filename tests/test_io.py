"""ectlab.io: named errors, natural demo order, attribute decoding, re-exports."""

import json

import h5py
import numpy as np
import pytest

from ectlab import io


def _demo_file(path, names=("demo_0",), **attrs):
    with h5py.File(path, "w") as f:
        f.attrs.update({"suite": "spatial", "task": "spatial_00", **attrs})
        data = f.create_group("data")
        for n in names:
            g = data.create_group(n)
            g.attrs["layout"] = json.dumps({"plate": [0.1, 0.2, 0.0]})
            g.create_dataset("actions", data=np.zeros((2, 7), np.float32))
    return path


def test_demo_names_are_in_natural_order(tmp_path):
    p = _demo_file(tmp_path / "d.hdf5", names=("demo_10", "demo_2", "demo_1", "demo_0", "extra"))
    with io.open_demo_file(p) as f:
        assert io.demo_names(f) == ["demo_0", "demo_1", "demo_2", "demo_10", "extra"]
        assert [n for n, _ in io.iter_demos(f)] == io.demo_names(f)
        assert io.demo_layout(f["data/demo_2"]) == {"plate": [0.1, 0.2, 0.0]}
    assert sorted(["demo_10", "demo_9", "x"], key=io.demo_sort_key) == ["demo_9", "demo_10", "x"]


def test_missing_truncated_and_foreign_demo_files_name_the_path(tmp_path):
    with pytest.raises(io.DemoFileError, match=r"not found: .*nope\.hdf5"):
        io.open_demo_file(tmp_path / "nope.hdf5")
    good = _demo_file(tmp_path / "good.hdf5")
    cut = tmp_path / "cut.hdf5"
    cut.write_bytes(good.read_bytes()[:200])                     # truncated
    with pytest.raises(io.DemoFileError, match=r"corrupt or not HDF5: .*cut\.hdf5"):
        io.open_demo_file(cut)
    with h5py.File(tmp_path / "empty.hdf5", "w"):
        pass
    with pytest.raises(io.DemoFileError, match=r"lacks the 'data' group.*empty\.hdf5"):
        io.open_demo_file(tmp_path / "empty.hdf5")
    with pytest.raises(io.DemoFileError, match=r"not a counterpart file.*good\.hdf5"):
        io.open_counterpart_file(good)
    cp = _demo_file(tmp_path / "cp.hdf5", source_file="good.hdf5")
    with io.open_counterpart_file(cp) as f:
        assert io.as_str(f.attrs["source_file"]) == "good.hdf5"


def test_episode_files_name_the_path(tmp_path):
    with pytest.raises(io.EpisodeFileError, match=r"not found: .*e\.hdf5"):
        io.open_episode_file(tmp_path / "e.hdf5")
    (tmp_path / "junk.hdf5").write_bytes(b"not hdf5 at all")
    with pytest.raises(io.EpisodeFileError, match=r"corrupt or not HDF5: .*junk\.hdf5"):
        io.open_episode_file(tmp_path / "junk.hdf5")
    demo = _demo_file(tmp_path / "demo.hdf5")
    with pytest.raises(io.EpisodeFileError, match=r"not an ectlab episode file: .*demo\.hdf5"):
        io.open_episode_file(demo)


def test_attribute_decoding(tmp_path):
    assert io.as_str(b"pick the bowl") == "pick the bowl" and io.as_str("x") == "x" and io.as_str(3) == "3"
    assert io.json_attr(b'{"a": [1, 2]}') == {"a": [1, 2]} and io.json_attr(None) is None
    with h5py.File(tmp_path / "a.hdf5", "w") as f:
        f.attrs["fixed"] = np.bytes_(b"bytes attr")
        f.attrs["text"] = "text attr"
    with h5py.File(tmp_path / "a.hdf5", "r") as f:
        assert isinstance(f.attrs["fixed"], bytes)
        assert io.as_str(f.attrs["fixed"]) == "bytes attr" and io.as_str(f.attrs["text"]) == "text attr"
    scene = {"fixtures": [{"name": "cabinet", "pos": [0.1, 0.2, 0.0]}],
             "objects": [{"name": "bowl", "pos": [0.3, -0.1, 0.02], "yaw": 1.5}]}
    assert io.scene_layout(json.dumps(scene)) == {"cabinet": [0.1, 0.2, 0.0], "bowl": [0.3, -0.1, 1.5]}


def test_old_import_paths_are_the_io_layer():
    from ectlab.data import demos
    from ectlab.eval import cells, replay
    from ectlab.training import dataset
    assert demos.open_demo_file is io.open_demo_file and demos.DemoFileError is io.DemoFileError
    assert demos.demo_names is io.demo_names and demos.load_scene is io.load_scene
    assert cells.open_episode_file is io.open_episode_file and cells.EpisodeFileError is io.EpisodeFileError
    assert dataset.demo_sort_key is io.demo_sort_key and replay.scene_layout is io.scene_layout


def test_delivered_texts_are_the_stored_episodes_instructions(tmp_path):
    """The I/O layer's reading of the delivered texts (what the embedding stage embeds) is
    the Episode records' ``instruction``, for cells that deliver other wording too."""
    from ectlab.eval import pipeline
    from ectlab.eval.cells import load_episodes, make_episodes, save_episodes
    files = []
    for cell in ("id", "sem", "task"):
        files.append(save_episodes(tmp_path / f"{cell}.hdf5", make_episodes("goal", "goal_01", cell, 2, 0,
                                                                            image_size=32)))
    want = sorted({e.instruction for p in files for e in load_episodes(p)})
    assert io.delivered_texts(files) == want and len(want) >= 3
    assert io.delivered_texts([]) == []
    assert pipeline.delivered_texts is io.delivered_texts                  # the old import path still works
    with pytest.raises(io.EpisodeFileError, match="not found"):
        io.delivered_texts([tmp_path / "missing.hdf5"])
