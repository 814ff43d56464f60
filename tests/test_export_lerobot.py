"""LeRobot v3.0 export: metadata, schemas, frame-exact data, decoded video, counterpart
links, statistics, determinism and errors.  The main fixture renders real demos and
replayed counterparts (two tasks, 32 px); a synthetic one exercises file roll-over."""
import json
import os
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ectlab.data.counterparts import build_counterparts, merge_pair_indices
from ectlab.data.demos import DemoFileError, generate_demos
from ectlab.export import lerobot as lr
from ectlab.export.lerobot_layout import CAMERAS, ExportError
from ectlab.export.lerobot_stats import STAT_KEYS, histogram_quantile
from ectlab.export.lerobot_video import video_frame_timestamps
from ectlab.io.video import decode_rgb
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos
from ectlab.data.transforms import Transform

TASKS = [("object", "object_00"), ("spatial", "spatial_00")]
FPS = 20
# Decoded-video tolerance: mean absolute error per episode and camera, in grey levels
# (0..255).  At 32 px, 4:2:0 chroma subsampling alone costs about 4.5 (measured at
# crf 0); crf 18 about 5.3.
VIDEO_MAE_BOUND = 8.0
INFO_KEYS = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
             "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
             "features"}
LEROBOT_EPISODE_COLUMNS = ["episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                           "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                           "meta/episodes/file_index"]


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """Real demos and replayed mirror_y counterparts of two tasks, and their pair index
    (file paths written relative to the index's directory)."""
    root = tmp_path_factory.mktemp("ectlab")
    demos, cps, pairs = [], [], []
    for suite, task in TASKS:
        d = root / "demos" / suite / f"{task}.hdf5"
        generate_demos(out_path=str(d), suite=suite, task=task, n_demos=2, max_attempts=8, seed=3,
                       layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=FPS, physics_dt=0.002)
        c = root / "counterparts" / suite / f"{task}.hdf5"
        p = root / "counterparts" / suite / f"{task}_pairs.csv"
        build_counterparts(str(d), str(c), str(p), str(root / "counterparts" / suite / f"{task}_summary.json"),
                           [Transform("mirror_y", "y")], 32, FPS, 0.002)
        demos.append(d)
        cps.append(c)
        pairs.append(p)
    index = root / "counterparts" / "pair_index.csv"
    df = merge_pair_indices(pairs)
    for col in ("source_file", "counterpart_file"):
        df[col] = [os.path.relpath(x, index.parent) for x in df[col]]
    df.to_csv(index, index=False)
    return {"root": root, "demos": demos, "counterparts": cps, "pair_index": index}


@pytest.fixture(scope="module")
def exported(sources):
    out = sources["root"] / "export" / "lerobot"
    summary = lr.export_lerobot([str(p) for p in sources["demos"]], out,
                                counterpart_paths=[str(p) for p in sources["counterparts"]],
                                pair_index=str(sources["pair_index"]))
    return out, summary


def _load(out: Path):
    info = json.loads((out / "meta/info.json").read_text())
    eps = pd.concat([pd.read_parquet(p) for p in sorted((out / "meta/episodes").glob("*/*.parquet"))],
                    ignore_index=True)
    data = pd.concat([pd.read_parquet(p) for p in sorted((out / "data").glob("*/*.parquet"))], ignore_index=True)
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    return info, eps, data, tasks


def _source(ep_row, sources):
    """The HDF5 group an episode row came from (by its ectlab_file / ectlab_demo)."""
    kind = "demos" if ep_row["ectlab_source"] == "demo" else "counterparts"
    matches = [p for p in sources[kind] if f"{p.parent.name}/{p.name}" == ep_row["ectlab_file"]]
    assert len(matches) == 1
    return matches[0], ep_row["ectlab_demo"]


def _all_source_groups(sources):
    out = []
    for kind in ("demos", "counterparts"):
        for p in sources[kind]:
            with h5py.File(p, "r") as f:
                out += [(kind, p, n) for n in f["data"]]
    return out


def test_info_has_v3_keys_and_consistent_totals(exported, sources):
    out, summary = exported
    info, eps, data, tasks = _load(out)
    assert set(info) == INFO_KEYS
    assert info["codebase_version"] == "v3.0" and info["fps"] == FPS
    groups = _all_source_groups(sources)
    lengths = {}
    instructions = set()
    for _, p, n in groups:
        with h5py.File(p, "r") as f:
            lengths[(p, n)] = f["data"][n]["actions"].shape[0]
            instructions.add(f["data"][n].attrs["instruction"])
    assert info["total_episodes"] == len(groups) == len(eps) == summary["episodes"]
    assert info["total_frames"] == sum(lengths.values()) == len(data) == eps["length"].sum()
    assert info["total_tasks"] == len(tasks) == len(instructions) == 2
    assert set(tasks.index) == instructions and sorted(tasks["task_index"]) == [0, 1]
    assert info["splits"] == {"train": f"0:{len(groups)}"}
    assert eps["episode_index"].tolist() == list(range(len(eps)))
    assert (eps["dataset_to_index"] - eps["dataset_from_index"]).tolist() == eps["length"].tolist()
    assert eps["dataset_from_index"].iloc[0] == 0 and (eps["dataset_from_index"].iloc[1:].to_numpy()
                                                        == eps["dataset_to_index"].iloc[:-1].to_numpy()).all()
    feats = info["features"]
    assert list(feats) == ["observation.images.agentview", "observation.images.wrist", "observation.state",
                           "action", "timestamp", "frame_index", "episode_index", "index", "task_index"]
    for key in ("observation.images.agentview", "observation.images.wrist"):
        ft = feats[key]
        assert ft["dtype"] == "video" and ft["shape"] == [32, 32, 3] and ft["names"] == ["height", "width", "channels"]
        assert ft["info"]["video.codec"] == "h264" and ft["info"]["video.pix_fmt"] == "yuv420p"
        assert ft["info"]["video.fps"] == FPS
    assert feats["observation.state"]["shape"] == [14] and len(feats["observation.state"]["names"]) == 14
    assert feats["action"]["shape"] == [7] and len(feats["action"]["names"]) == 7
    # the templates point at files that exist, for every episode
    for _, e in eps.iterrows():
        assert (out / info["data_path"].format(chunk_index=e["data/chunk_index"],
                                               file_index=e["data/file_index"])).is_file()
        for key in ("observation.images.agentview", "observation.images.wrist"):
            assert (out / info["video_path"].format(video_key=key, chunk_index=e[f"videos/{key}/chunk_index"],
                                                    file_index=e[f"videos/{key}/file_index"])).is_file()
    assert not (out.parent / "lerobot.partial").exists()


def test_parquet_files_have_the_declared_schema(exported):
    out, _ = exported
    info = json.loads((out / "meta/info.json").read_text())
    frame_feats = {k: v for k, v in info["features"].items() if v["dtype"] != "video"}
    files = sorted((out / "data").glob("*/*.parquet"))
    assert files
    for p in files:
        schema = pq.read_schema(p)
        assert schema.names == list(frame_feats)
        for name, ft in frame_feats.items():
            t = schema.field(name).type
            dtype = getattr(pa, ft["dtype"])()
            if ft["shape"] == [1]:
                assert t == dtype
            else:
                assert pa.types.is_fixed_size_list(t) and t.list_size == ft["shape"][0] and t.value_type == dtype
        meta = pq.ParquetFile(p).metadata     # one row group per episode
        eps = pq.read_table(p, columns=["episode_index"])["episode_index"].to_numpy()
        assert meta.num_row_groups == len(np.unique(eps))
    ep_files = sorted((out / "meta/episodes").glob("*/*.parquet"))
    for p in ep_files:
        schema = pq.read_schema(p)
        for col in LEROBOT_EPISODE_COLUMNS:
            assert col in schema.names
        assert schema.field("tasks").type == pa.list_(pa.string())
        for key in ("observation.images.agentview", "observation.images.wrist"):
            for name, t in (("chunk_index", pa.int64()), ("file_index", pa.int64()),
                            ("from_timestamp", pa.float64()), ("to_timestamp", pa.float64())):
                assert schema.field(f"videos/{key}/{name}").type == t
        for feat in info["features"]:
            for s in STAT_KEYS:
                assert f"stats/{feat}/{s}" in schema.names
    tasks = pq.read_schema(out / "meta/tasks.parquet")
    assert tasks.names == ["task_index", "task"] and tasks.field("task_index").type == pa.int64()


def test_frames_equal_the_source_hdf5_exactly(exported, sources):
    out, _ = exported
    info, eps, data, tasks = _load(out)
    task_text = {int(i): t for t, i in zip(tasks.index, tasks["task_index"])}
    seen = set()
    for _, e in eps.iterrows():
        path, demo = _source(e, sources)
        seen.add((str(path), demo))
        rows = data.iloc[e["dataset_from_index"]:e["dataset_to_index"]]
        with h5py.File(path, "r") as f:
            g = f["data"][demo]
            state = np.concatenate([g["obs"][k][()] for k in ("ee_pos", "ee_quat", "gripper_qpos", "joint_pos")], 1)
            actions = g["actions"][()]
            instruction = g.attrs["instruction"]
        T = len(actions)
        assert e["length"] == T and len(rows) == T
        np.testing.assert_array_equal(np.stack(rows["observation.state"].to_numpy()), state)
        np.testing.assert_array_equal(np.stack(rows["action"].to_numpy()), actions)
        np.testing.assert_array_equal(rows["frame_index"].to_numpy(), np.arange(T))
        np.testing.assert_array_equal(rows["episode_index"].to_numpy(), np.full(T, e["episode_index"]))
        np.testing.assert_array_equal(rows["index"].to_numpy(), np.arange(e["dataset_from_index"],
                                                                          e["dataset_to_index"]))
        np.testing.assert_array_equal(rows["timestamp"].to_numpy(), (np.arange(T) / FPS).astype(np.float32))
        assert {task_text[i] for i in rows["task_index"]} == {instruction} and list(e["tasks"]) == [instruction]
    assert len(seen) == len(eps)                 # every episode maps to its own source group


def test_decoded_video_matches_source_frames(exported, sources):
    out, _ = exported
    info, eps, _, _ = _load(out)
    for key, obs_key in CAMERAS.items():
        by_file = eps.groupby([f"videos/{key}/chunk_index", f"videos/{key}/file_index"], sort=True)
        for (c, fi), rows in by_file:
            p = out / info["video_path"].format(video_key=key, chunk_index=c, file_index=fi)
            frames = decode_rgb(p)
            assert len(frames) == rows["length"].sum()                       # exact frame count
            np.testing.assert_allclose(video_frame_timestamps(p), np.arange(len(frames)) / FPS, atol=1e-9)
            prev_last = None
            for _, e in rows.sort_values(f"videos/{key}/from_timestamp").iterrows():
                lo = round(e[f"videos/{key}/from_timestamp"] * FPS)
                hi = round(e[f"videos/{key}/to_timestamp"] * FPS)
                assert hi - lo == e["length"]
                path, demo = _source(e, sources)
                with h5py.File(path, "r") as f:
                    src = f["data"][demo]["obs"][obs_key][()]
                dec = frames[lo:hi].astype(np.int16)
                mae = np.abs(dec - src).mean()
                assert mae < VIDEO_MAE_BOUND, (key, e["episode_index"], mae)
                # frame-aligned: shifting the source by one frame either way fits worse
                inner = np.abs(dec[1:-1] - src[1:-1]).mean()
                for shift in (-1, 1):
                    assert inner < np.abs(dec[1:-1] - src[1 + shift:len(src) - 1 + shift]).mean()
                # the boundary is where the metadata says: the episode's first decoded frame
                # matches its own first frame far better than the previous episode's last
                if prev_last is not None:
                    assert np.abs(dec[0] - src[0]).mean() < 0.5 * np.abs(dec[0] - prev_last).mean()
                prev_last = src[-1].astype(np.int16)


def test_counterparts_link_to_their_originals(exported, sources):
    out, _ = exported
    _, eps, _, _ = _load(out)
    pairs = pd.read_csv(sources["pair_index"])
    base = sources["pair_index"].parent
    key = lambda p: f"{Path(p).parent.name}/{Path(p).name}"  # noqa: E731
    cols = [pairs[c] for c in ("source_file", "source_demo", "counterpart_file", "counterpart_demo", "transform")]
    want = {(key(base / cf), cd): (key(base / sf), sd, tr) for sf, sd, cf, cd, tr in zip(*cols)}
    orig = eps[eps.ectlab_source == "demo"]
    cps = eps[eps.ectlab_source == "counterpart"]
    assert len(cps) == len(want) > 0 and len(orig) == 4
    assert orig.episode_index.max() < cps.episode_index.min()        # originals first
    assert (orig.ectlab_counterpart_of == -1).all() and orig.ectlab_transform.isna().all()
    assert orig.ectlab_source_file.isna().all() and orig.ectlab_source_demo.isna().all()
    for _, c in cps.iterrows():
        sf, sd, tr = want[(c.ectlab_file, c.ectlab_demo)]
        o = eps.iloc[c.ectlab_counterpart_of]
        assert o.ectlab_source == "demo" and (o.ectlab_file, o.ectlab_demo) == (sf, sd)
        assert (c.ectlab_source_file, c.ectlab_source_demo, c.ectlab_transform) == (sf, sd, tr)
        assert c.ectlab_counterpart_episodes.tolist() == []
        assert c.episode_index in o.ectlab_counterpart_episodes.tolist()
        assert (c.ectlab_suite, c.ectlab_task) == (o.ectlab_suite, o.ectlab_task)
        with h5py.File(_source(c, sources)[0], "r") as f:                 # the file's own link attributes
            g = f["data"][c.ectlab_demo]
            assert (g.attrs["source_demo"], g.attrs["transform"]) == (sd, tr)


def test_statistics_are_exact_over_all_frames(exported, sources):
    out, _ = exported
    stats = json.loads((out / "meta/stats.json").read_text())
    info, eps, data, _ = _load(out)
    assert list(stats) == list(info["features"])
    state = np.stack(data["observation.state"].to_numpy()).astype(np.float64)
    s = stats["observation.state"]
    assert set(s) == set(STAT_KEYS) and s["count"] == [len(data)]
    np.testing.assert_array_equal(s["min"], state.min(0))
    np.testing.assert_array_equal(s["max"], state.max(0))
    np.testing.assert_allclose(s["mean"], state.mean(0), rtol=1e-12)
    np.testing.assert_allclose(s["std"], state.std(0), rtol=1e-9)
    np.testing.assert_allclose(s["q50"], np.median(state, 0), rtol=1e-12)
    pix = []
    for _, e in eps.iterrows():
        path, demo = _source(e, sources)
        with h5py.File(path, "r") as f:
            pix.append(f["data"][demo]["obs"]["agentview_rgb"][()].reshape(-1, 3))
    pix = np.concatenate(pix).astype(np.float64)
    a = stats["observation.images.agentview"]
    assert np.array(a["mean"]).shape == (3, 1, 1) and a["count"] == [len(data)]
    np.testing.assert_allclose(np.array(a["mean"]).reshape(3), pix.mean(0) / 255, rtol=1e-12)
    np.testing.assert_allclose(np.array(a["std"]).reshape(3), pix.std(0) / 255, rtol=1e-9)
    np.testing.assert_allclose(np.array(a["q90"]).reshape(3), np.quantile(pix, 0.9, axis=0) / 255, rtol=1e-12)
    # per-episode statistics of the first episode
    first = pd.read_parquet(sorted((out / "meta/episodes").glob("*/*.parquet"))[0])
    T = int(first["length"][0])
    np.testing.assert_allclose(np.stack(first["stats/action/mean"][0]), np.stack(data["action"][:T]).mean(0),
                               rtol=1e-6)
    wrist_std = pq.read_table(sorted((out / "meta/episodes").glob("*/*.parquet"))[0],
                              columns=["stats/observation.images.wrist/std"]).to_pylist()[0]
    assert np.array(wrist_std["stats/observation.images.wrist/std"]).shape == (3, 1, 1)


def test_reexport_is_byte_identical(exported, sources, tmp_path):
    out, _ = exported
    again = tmp_path / "again"
    # inputs in another order and as absolute paths: same dataset
    lr.export_lerobot([str(p.resolve()) for p in reversed(sources["demos"])], again,
                      counterpart_paths=[str(p.resolve()) for p in reversed(sources["counterparts"])],
                      pair_index=str(sources["pair_index"]))
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert {p.suffix for p in files} == {".json", ".parquet", ".mp4", ".md"}
    for rel in files:        # mp4 too: the same ffmpeg / x264 build encodes deterministically
        assert (out / rel).read_bytes() == (again / rel).read_bytes(), rel
    for rel in files:
        if rel.suffix in (".json", ".md"):
            text = (out / rel).read_text()
            assert str(sources["root"]) not in text and "/tmp" not in text


def test_file_rollover_keeps_metadata_consistent(tmp_path):
    """Tiny size limits and two files per chunk: every episode its own data and video file."""
    src = write_synthetic_demos(tmp_path / "demos/synth/task_00.hdf5", n_demos=3, lengths=[9, 14, 11])
    cp = tmp_path / "counterparts/synth/task_00.hdf5"
    cp.parent.mkdir(parents=True)
    pairs = write_mirrored_counterparts(src, cp, length_delta=2)
    pairs.to_csv(tmp_path / "pairs.csv", index=False)
    out = tmp_path / "out"
    lr.export_lerobot([src], out, counterpart_paths=[cp], pair_index=tmp_path / "pairs.csv", chunks_size=2,
                      data_files_size_in_mb=1e-6, video_files_size_in_mb=1e-6)
    info, eps, data, _ = _load(out)
    assert len(eps) == 6 and eps["length"].tolist() == [9, 14, 11, 11, 16, 13]
    expected = [(i // 2, i % 2) for i in range(6)]
    assert list(zip(eps["data/chunk_index"], eps["data/file_index"])) == expected
    assert (out / "data/chunk-002/file-001.parquet").is_file()
    with h5py.File(src, "r") as f, h5py.File(cp, "r") as g:
        sources = [f["data"][f"demo_{i}"] for i in range(3)] + [g["data"][f"demo_{i}"] for i in range(3)]
        for (_, e), s in zip(eps.iterrows(), sources):
            rows = pq.read_table(out / info["data_path"].format(chunk_index=e["data/chunk_index"],
                                                                file_index=e["data/file_index"])).to_pandas()
            np.testing.assert_array_equal(np.stack(rows["action"].to_numpy()), s["actions"][()])
            np.testing.assert_array_equal(rows["index"].to_numpy(),
                                          np.arange(e["dataset_from_index"], e["dataset_to_index"]))
            key = "observation.images.agentview"
            assert (e[f"videos/{key}/chunk_index"], e[f"videos/{key}/file_index"]) == expected[e["episode_index"]]
            assert e[f"videos/{key}/from_timestamp"] == 0.0
            assert e[f"videos/{key}/to_timestamp"] == pytest.approx(e["length"] / info["fps"])
            p = out / info["video_path"].format(video_key=key, chunk_index=e[f"videos/{key}/chunk_index"],
                                                file_index=e[f"videos/{key}/file_index"])
            assert len(decode_rgb(p)) == e["length"]
    # synthetic counterparts carry no link attributes: the pair index alone links them
    cps = eps[eps.ectlab_source == "counterpart"]
    assert cps.ectlab_counterpart_of.tolist() == [0, 1, 2] and set(cps.ectlab_transform) == {"mirror_x"}
    # rerun over it (meta/info.json gone, as Snakemake leaves it): replaced, no stale files
    (out / "meta/info.json").unlink()
    lr.export_lerobot([src], out, counterpart_paths=[cp], pair_index=tmp_path / "pairs.csv")
    assert sorted(p.relative_to(out).as_posix() for p in (out / "data").rglob("*.parquet")) == \
        ["data/chunk-000/file-000.parquet"]
    assert len(decode_rgb(out / "videos/observation.images.wrist/chunk-000/file-000.mp4")) == 74


def test_histogram_quantile_equals_numpy():
    rng = np.random.default_rng(0)
    for n in (1, 2, 7, 1000):
        x = rng.integers(0, 256, n)
        counts = np.bincount(x, minlength=256)
        for q in (0.0, 0.01, 0.1, 0.5, 0.9, 0.99, 1.0):
            assert histogram_quantile(counts, q) == pytest.approx(np.quantile(x, q), abs=1e-9)


def test_missing_or_corrupt_input_names_the_path(sources, tmp_path, capsys):
    missing = tmp_path / "nope" / "task.hdf5"
    with pytest.raises(DemoFileError, match=str(missing)):
        lr.export_lerobot([missing], tmp_path / "out")
    corrupt = tmp_path / "demos" / "corrupt.hdf5"
    corrupt.parent.mkdir()
    corrupt.write_bytes(b"not an hdf5 file")
    with pytest.raises(DemoFileError, match=str(corrupt)):
        lr.export_lerobot([sources["demos"][0], corrupt], tmp_path / "out")
    no_index = tmp_path / "pair_index.csv"
    with pytest.raises(ExportError, match=str(no_index)):
        lr.export_lerobot(sources["demos"], tmp_path / "out", counterpart_paths=sources["counterparts"],
                          pair_index=no_index)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()
    # the command line: exit status 1, the path on stderr
    rc = lr.main(["--demos", str(missing), "--out", str(tmp_path / "out")])
    assert rc == 1 and str(missing) in capsys.readouterr().err


def test_bad_links_and_options_are_refused(sources, tmp_path):
    demos, cps, index = sources["demos"], sources["counterparts"], sources["pair_index"]
    # a counterpart whose original is not exported
    with pytest.raises(ExportError, match="not among the exported demos"):
        lr.export_lerobot(demos[:1], tmp_path / "out", counterpart_paths=cps, pair_index=index)
    rows = pd.read_csv(index)
    for col in ("source_file", "counterpart_file"):          # copies elsewhere: absolute paths
        rows[col] = [str(index.parent / x) for x in rows[col]]
    # a counterpart the pair index does not list
    short = tmp_path / "short.csv"
    rows.iloc[1:].to_csv(short, index=False)
    with pytest.raises(ExportError, match="has no row in the pair index"):
        lr.export_lerobot(demos, tmp_path / "out", counterpart_paths=cps, pair_index=short)
    # a pair index that contradicts the counterpart's own attributes
    wrong = rows.assign(transform="mirror_x")
    wrong.to_csv(tmp_path / "wrong.csv", index=False)
    with pytest.raises(ExportError, match="disagree with the pair index"):
        lr.export_lerobot(demos, tmp_path / "out", counterpart_paths=cps, pair_index=tmp_path / "wrong.csv")
    with pytest.raises(ExportError, match="pair index"):
        lr.export_lerobot(demos, tmp_path / "out", counterpart_paths=cps)
    with pytest.raises(ExportError, match="disagrees with the recorded control rate"):
        lr.export_lerobot(demos, tmp_path / "out", fps=30)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    with pytest.raises(ExportError, match="refusing to replace .*keep.txt"):
        lr.export_lerobot(demos, busy)
    assert (busy / "keep.txt").read_text() == "mine"


LEROBOT_PYTHON = os.environ.get("ECTLAB_LEROBOT_PYTHON")


@pytest.mark.skipif(not LEROBOT_PYTHON, reason="set ECTLAB_LEROBOT_PYTHON to a Python with lerobot installed")
def test_lerobot_itself_loads_the_export_frame_for_frame(exported, sources, tmp_path):
    """LeRobot's own LeRobotDataset (run in its own environment) reads every episode of the
    export: state and action equal the source HDF5 exactly, decoded frames within the
    codec tolerance, the task is the instruction, a DataLoader batches it and an action
    chunk comes back through delta_timestamps."""
    import subprocess
    out, _ = exported
    dump = tmp_path / "lerobot.npz"
    script = Path(lr.__file__).with_name("lerobot_load.py")
    # -P: do not put the script's folder on sys.path (its lerobot.py would shadow the package)
    res = subprocess.run([LEROBOT_PYTHON, "-P", str(script), str(out), str(dump)], capture_output=True, text=True,
                         timeout=900, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert res.returncode == 0, res.stderr[-3000:]
    z = np.load(dump)
    meta = json.loads(str(z["meta"]))
    info, eps, data, tasks = _load(out)
    assert meta["version"] == "v3.0" and meta["num_episodes"] == len(eps) and meta["num_frames"] == len(data)
    assert meta["batch"]["action"] == [4, 7] and z["chunk0"].shape == (16, 7)
    for _, row in eps.iterrows():
        ep = int(row["episode_index"])
        path, demo = _source(row, sources)
        with h5py.File(path, "r") as f:
            g = f["data"][demo]
            obs = g["obs"]
            state = np.concatenate([obs[k][()] for k in ("ee_pos", "ee_quat", "gripper_qpos", "joint_pos")], axis=1)
            np.testing.assert_array_equal(z[f"ep{ep}_action"], g["actions"][()].astype(np.float32))
            np.testing.assert_array_equal(z[f"ep{ep}_state"], state.astype(np.float32))
            for cam, key in (("observation.images.agentview", "agentview_rgb"),
                             ("observation.images.wrist", "eye_in_hand_rgb")):
                dec, src = z[f"ep{ep}_{cam}"].astype(float), obs[key][()].astype(float)
                assert dec.shape == src.shape
                assert np.abs(dec - src).mean() < VIDEO_MAE_BOUND, (ep, cam)
        assert meta["tasks"][str(ep)] == row["tasks"][0]
