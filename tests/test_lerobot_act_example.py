"""The LeRobot worked example's adapter (``examples/lerobot_act/serve_act.py``), opt-in: with
``ECTLAB_LEROBOT_PYTHON`` naming a Python that has ``lerobot`` (0.4.4) installed, a tiny
untrained ACT is written (``tiny_act.py``) and served from that environment, and ectlab's
remote client checks the metadata, the chunk shapes (batched and one env a request, equal),
and drives a few rollout steps on a stored episode (docs/lerobot_worked_example.md)."""
import os
import re
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ectlab.eval import external as X
from ectlab.eval import wire
from ectlab.eval.cells import make_episodes, save_episodes
from ectlab.eval.remote import RemotePolicy
from ectlab.eval.rollout import read_records

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "lerobot_act"
LEROBOT_PYTHON = os.environ.get("ECTLAB_LEROBOT_PYTHON")
pytestmark = pytest.mark.skipif(not LEROBOT_PYTHON, reason="set ECTLAB_LEROBOT_PYTHON to a Python with lerobot "
                                                            "installed")


def _env():
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}     # the adapter finds ectlab itself
    return {**env, "HF_HUB_OFFLINE": "1"}


@pytest.fixture(scope="module")
def act_server(tmp_path_factory):
    ckpt = tmp_path_factory.mktemp("act") / "pretrained_model"
    res = subprocess.run([LEROBOT_PYTHON, str(EXAMPLE / "tiny_act.py"), str(ckpt), "--image-size", "32",
                          "--chunk", "4"], capture_output=True, text=True, timeout=600, env=_env())
    assert res.returncode == 0, res.stderr[-3000:]
    proc = subprocess.Popen([LEROBOT_PYTHON, str(EXAMPLE / "serve_act.py"), str(ckpt), "--port", "0"], env=_env(),
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines, url = [], None
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and url is None:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"serving .* on (ws://127\.0\.0\.1:\d+)", line)
        url = m.group(1) if m else None
    if url is None:
        proc.kill()
        raise AssertionError("serve_act.py did not start:\n" + "".join(lines))
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    yield url, lines
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
    reader.join(10)


def _obs(b, size=32, seed=0):
    rng = np.random.default_rng(seed)
    obs = {k: rng.integers(0, 256, (b, size, size, 3), dtype=np.uint8) for k in wire.CAMERAS}
    obs.update({k: rng.normal(size=(b, d)).astype(np.float32) for k, d in wire.PROPRIO.items()})
    return obs


def test_served_act_metadata_and_chunks(act_server):
    url, _ = act_server
    pol = RemotePolicy(url)
    meta = pol.connect()
    assert meta["action_dim"] == 7 and meta["image_size"] == 32 and meta["action_horizon"] == 4
    assert meta["lerobot_policy"] == "act" and meta["ectlab"]["keys"] == list(wire.DEFAULT_KEYS)
    obs, texts = _obs(3), ["put the bowl on the plate", "open the drawer of the cabinet", "x"]
    keys = [("goal/goal_01/id/0", 0), ("goal/goal_01/id/1", 0), ("goal/goal_01/id/2", 0)]
    assert pol.mode() == "batched"
    batched = pol.act(obs, texts, keys)
    assert batched.shape == (3, 4, 7) and np.isfinite(batched).all()
    one = RemotePolicy(url, requests="serial")
    singles = one.act(obs, texts, keys)
    np.testing.assert_allclose(singles, batched, atol=1e-5)           # one env a request: the same chunks
    assert np.abs(batched[0] - batched[1]).max() > 0                   # the observation reaches the model
    pol.close()
    one.close()


def test_ectlab_rolls_out_the_served_act(act_server, tmp_path):
    url, lines = act_server
    eps = tmp_path / "id.hdf5"
    save_episodes(eps, make_episodes("goal", "goal_01", "id", 2, 0, image_size=32))
    spec, kw = X.external_spec({"name": "act", "remote": url})
    out = tmp_path / "act.parquet"
    res = X.evaluate_external(policy=spec, kwargs=kw, name="act", episode_files=[str(eps)], out_path=str(out),
                              n_envs=2, n_exec=4, horizon=6)
    assert res["episodes"] == 2
    rec = read_records(out)
    assert rec.method.tolist() == ["act", "act"] and set(rec.cell) == {"id"}
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not any("requests (" in ln and "rows)" in ln for ln in lines[-3:]):
        time.sleep(0.05)
    conn = [ln for ln in lines if re.search(r"connection \d+ from .*: \d+ requests \(\d+ rows\)", ln)]
    assert conn, "".join(lines)
