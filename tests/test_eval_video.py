"""Rollout videos: mp4 written beside the filmstrips, decodable, faithful, deterministic, clear errors."""
import numpy as np
import pytest
from PIL import Image

from ectlab.eval.cells import make_episodes
from ectlab.eval.rollout import RolloutConfig, evaluate, save_filmstrips
from ectlab.eval.video import VideoError, read_mp4, upscale_factor, video_frames, write_mp4

MODEL = {"arch": "scripted", "method": "none", "scale": 1, "seed": 0}
CFG = dict(horizon=30, settle_steps=2, n_exec=4, n_envs=2)


def moving_frames(t=24, h=33, w=45):
    """A gradient background with a coloured square moving one pixel per frame (odd sides)."""
    out = np.zeros((t, h, w, 3), np.uint8)
    out[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, None, :]
    out[..., 1] = np.linspace(0, 255, h, dtype=np.uint8)[None, :, None]
    out[..., 2] = 90
    for i in range(t):
        out[i, 5:15, 2 + i:12 + i] = (230, 40, 20)
    return out


class ScriptedPolicy:
    """Deterministic: moves the gripper towards a point that depends on the instruction."""

    def act(self, obs, texts):
        ee = obs["ee_pos"].astype(np.float64)
        n = np.array([len(t) for t in texts], dtype=float)
        tgt = np.stack([0.1 * np.cos(n), 0.1 * np.sin(n), np.full(len(texts), 0.08)], axis=1)
        out = np.zeros((len(texts), 6, 7))
        out[:, :, :3] = np.clip((tgt - ee) / 0.02, -1, 1)[:, None, :]
        out[:, :, 6] = -1.0
        return out


@pytest.fixture(scope="module")
def episodes():
    return (make_episodes("goal", "goal_01", "id", 1, 0, image_size=32)
            + make_episodes("object", "object_00", "obj", 1, 0, image_size=32))


def test_upscale_and_even_padding():
    assert upscale_factor(64, 64) == 4 and upscale_factor(32, 32) == 8 and upscale_factor(96, 96) == 3
    assert upscale_factor(300, 400) == 1
    src = moving_frames()
    v = video_frames(src, min_size=256)
    k = upscale_factor(33, 45)                                    # 8: 33 * 8 = 264 >= 256
    assert v.shape == (24, 33 * k, 45 * k, 3) and v.shape[1] % 2 == 0 and v.shape[2] % 2 == 0
    assert np.array_equal(v[:, ::k, ::k], src)                    # nearest neighbour, image at the top left
    odd = video_frames(src, min_size=1)                           # no upscale: one black row and column added
    assert odd.shape == (24, 34, 46, 3) and np.array_equal(odd[:, :33, :45], src)
    assert not odd[:, 33].any() and not odd[:, :, 45].any()


def test_mp4_decodes_to_the_frames(tmp_path):
    import imageio.v3 as iio
    src = moving_frames()
    p = write_mp4(tmp_path / "v.mp4", src, fps=20)
    assert p == tmp_path / "v.mp4" and not list(tmp_path.glob("*.partial"))
    meta = iio.immeta(p, plugin="FFMPEG")
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["fps"] == 20
    dec = read_mp4(p)
    ref = video_frames(src).astype(int)
    assert dec.shape == ref.shape == (24, 264, 360, 3)
    err = np.abs(dec.astype(int) - ref).mean(axis=(1, 2, 3))
    assert err.max() < 3.0, err                                  # lossy, but close (crf 18)
    # each decoded frame is closest to its own source frame (order kept, no frame dropped or repeated)
    for i, d in enumerate(dec.astype(int)):
        assert np.abs(ref - d[None]).mean(axis=(1, 2, 3)).argmin() == i


def test_two_writes_are_byte_identical(tmp_path):
    src = moving_frames(t=10)
    a = write_mp4(tmp_path / "a.mp4", src, fps=20).read_bytes()
    b = write_mp4(tmp_path / "b.mp4", src, fps=20).read_bytes()
    assert a == b
    assert b"Lavf" not in a                                       # no muxer version string (bit-exact flags)
    c = write_mp4(tmp_path / "c.mp4", src[::-1], fps=20).read_bytes()
    assert c != a


def test_bad_path_or_frames_is_a_clear_error(tmp_path):
    src = moving_frames(t=3)
    missing = tmp_path / "nowhere" / "v.mp4"
    with pytest.raises(VideoError, match=f"{missing}.*does not exist"):
        write_mp4(missing, src, fps=20)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(VideoError, match="is not a folder"):
        write_mp4(blocker / "v.mp4", src, fps=20)
    with pytest.raises(VideoError, match="is a folder"):
        write_mp4(tmp_path, src, fps=20)
    with pytest.raises(ValueError, match="uint8"):
        write_mp4(tmp_path / "v.mp4", src.astype(np.float32), fps=20)
    with pytest.raises(ValueError, match=r"\(T, H, W, 3\)"):
        write_mp4(tmp_path / "v.mp4", src[..., 0], fps=20)
    with pytest.raises(ValueError, match="at least one frame"):
        write_mp4(tmp_path / "v.mp4", [], fps=20)
    with pytest.raises(ValueError, match="fps"):
        write_mp4(tmp_path / "v.mp4", src, fps=0)
    with pytest.raises(VideoError, match="video not found: .*absent.mp4"):
        read_mp4(tmp_path / "absent.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video" * 10)
    with pytest.raises(VideoError, match="bad.mp4"):
        read_mp4(bad)
    assert not (tmp_path / "v.mp4").exists()


def test_video_capture_changes_no_record(episodes):
    """Every control step is captured; the records and the filmstrip frames are unchanged."""
    cfg = RolloutConfig(**CFG)
    plain = evaluate(ScriptedPolicy(), episodes, cfg, model_info=MODEL, frames=4)
    vid = evaluate(ScriptedPolicy(), episodes, cfg, model_info=MODEL, frames=4, video=True)
    for a, b in zip(plain, vid):
        v = b.pop("_video")
        assert len(v) == b["steps"] + 1 and v[0].shape == (32, 32, 3) and v[0].dtype == np.uint8
        assert not np.array_equal(v[0], v[-1])                      # the arm moved
        strip_a, strip_b = a.pop("_frames"), b.pop("_frames")
        assert all(np.array_equal(x, y) for x, y in zip(strip_a, strip_b))
        assert all(any(np.array_equal(x, f) for f in v) for x in strip_b)   # strip frames are video frames
        assert a == b


def test_filmstrip_folder_gets_the_same_rollout_as_mp4(tmp_path, episodes):
    cfg = RolloutConfig(**CFG)
    recs = evaluate(ScriptedPolicy(), episodes, cfg, model_info=MODEL, video=True)
    paths = save_filmstrips(ScriptedPolicy(), episodes, tmp_path / "film", n_frames=4, cfg=cfg, video=True)
    assert [p.suffix for p in paths] == [".png", ".mp4", ".png", ".mp4"]
    for r, png, mp4 in zip(recs, paths[::2], paths[1::2]):
        assert mp4 == png.with_suffix(".mp4")
        dec = read_mp4(mp4)
        ref = video_frames(r["_video"]).astype(int)
        assert dec.shape == ref.shape == (r["steps"] + 1, 256, 256, 3)
        assert np.abs(dec.astype(int) - ref).mean() < 3.0
    # the PNGs are the same with or without the videos
    only = save_filmstrips(ScriptedPolicy(), episodes, tmp_path / "png", n_frames=4, cfg=cfg)
    assert [p.name for p in only] == [p.name for p in paths[::2]]
    for a, b in zip(only, paths[::2]):
        assert np.array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))
