"""Remote policies over openpi's websocket protocol: the msgpack + numpy codec, the key map,
``python -m ectlab.eval.serve`` in a subprocess serving the oracle and the replay policy (records
identical to the in-process ones), a tiny ectlab checkpoint through the wire, the metadata
checks, the API key and the message-size bound, and every fault (error string, close
mid-episode, timeout, wrong shape, non-finite) naming server, episode and step."""
import asyncio
import json
import os
import re
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import msgpack
import numpy as np
import pytest

from ectlab.eval import external as X
from ectlab.eval import wire
from ectlab.eval.cells import load_episodes, make_episodes, save_episodes
from ectlab.eval.remote import RemotePolicy, RemotePolicyError
from ectlab.eval.rollout import read_records
from ectlab.eval.serve import PolicyServer

REPO = Path(__file__).resolve().parents[1]
HORIZON = 130                  # the oracle solves both episodes within it (109 and 118 steps)


@pytest.fixture(scope="module")
def episode_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("remote")
    out = []
    for cell in ("id", "swap"):
        p = d / f"{cell}.hdf5"
        save_episodes(p, make_episodes("goal", "goal_01", cell, 1, 0, image_size=32))
        out.append(str(p))
    return out


def batch_obs(b=3, size=32, seed=0):
    rng = np.random.default_rng(seed)
    obs = {k: rng.integers(0, 256, (b, size, size, 3), dtype=np.uint8) for k in wire.CAMERAS}
    obs.update({k: rng.normal(size=(b, d)).astype(np.float32) for k, d in wire.PROPRIO.items()})
    return obs


class Constant:
    """Returns the same (B, 4, 7) chunk, optionally broken."""

    def __init__(self, value=0.1, shape=(4, 7), sleep=0.0, fail=None):
        self.value, self.shape, self.sleep, self.fail, self.calls = value, shape, sleep, fail, 0

    def act(self, obs, texts, keys=None):
        self.calls += 1
        if self.fail is not None and self.calls > self.fail:
            raise ValueError("the policy broke on purpose")
        time.sleep(self.sleep)
        return np.full((len(texts),) + self.shape, self.value, dtype=np.float32)


@pytest.fixture
def served():
    started = []

    def start(policy, **kw):
        lines = []
        srv = PolicyServer(policy, port=0, logger=lines.append, **kw).start()
        srv.lines = lines
        started.append(srv)
        return srv

    yield start
    for s in started:
        s.stop()


# ----------------------------------------------------------------------------- codec and key map
def test_codec_round_trips_arrays_in_openpis_layout():
    msg = {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "b": np.zeros((2, 2, 3), np.uint8),
           "s": np.float32(2.5), "t": "text", "n": [1, {"x": np.int64(-3)}]}
    back = wire.unpackb(wire.packb(msg))
    assert back["a"].dtype == np.float32 and (back["a"] == msg["a"]).all()
    assert back["b"].shape == (2, 2, 3) and back["s"] == 2.5 and type(back["s"]) is np.float32
    assert back["t"] == "text" and back["n"][1]["x"] == -3
    raw = msgpack.unpackb(wire.packb({"a": np.ones(2, "<f4")}), raw=False)["a"]
    assert set(raw) == {b"__ndarray__", b"data", b"dtype", b"shape"} and raw[b"dtype"] == "<f4"
    # an array packed by another implementation of the same layout (string keys too)
    other = msgpack.packb({"__ndarray__": True, "data": np.arange(3, dtype="<i2").tobytes(), "dtype": "<i2",
                           "shape": [3]})
    assert wire.unpackb(other).tolist() == [0, 1, 2]


def test_codec_refuses_objects_and_inconsistent_arrays():
    with pytest.raises(wire.WireError, match="dtype object"):
        wire.packb({"a": np.array([None])})
    bad = msgpack.packb({b"__ndarray__": True, b"data": b"\0" * 5, b"dtype": "<f4", b"shape": [2]})
    with pytest.raises(wire.WireError, match="cannot hold 5 bytes"):
        wire.unpackb(bad)
    evil = msgpack.packb({b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]})
    with pytest.raises(wire.WireError, match="refusing"):
        wire.unpackb(evil)


def test_key_map_defaults_to_openpis_libero_names_and_inverts():
    km = wire.KeyMap()
    obs = batch_obs(2)
    msgs = km.encode(obs, ["a", "b"])
    assert sorted(msgs[0]) == ["observation/image", "observation/state", "observation/wrist_image", "prompt"]
    assert msgs[1]["prompt"] == "b" and msgs[1]["observation/state"].shape == (14,)
    assert (msgs[1]["observation/image"] == obs["agentview_rgb"][1]).all()
    back, texts, b, batched = km.decode(wire.unpackb(wire.packb(msgs[1])))
    assert (b, batched, texts) == (1, False, ["b"])
    for k in wire.PROPRIO:
        assert (back[k] == obs[k][1:2]).all()
    one = km.encode(obs, ["a", "b"], batched=True)
    back, texts, b, batched = km.decode(wire.unpackb(wire.packb(one)))
    assert (b, batched, texts) == (2, True, ["a", "b"]) and (back["eye_in_hand_rgb"] == obs["eye_in_hand_rgb"]).all()


def test_key_map_custom_and_errors():
    km = wire.KeyMap({"image": "agentview_rgb", "state": ["ee_pos", "gripper_qpos"], "pos": "ee_pos",
                      "task": "instruction"})
    m = km.encode(batch_obs(1), ["go"])[0]
    assert sorted(m) == ["image", "pos", "state", "task"] and m["state"].shape == (4,) and m["pos"].shape == (3,)
    with pytest.raises(wire.WireError, match="is none of"):
        wire.KeyMap({"image": "rgb"})
    with pytest.raises(wire.WireError, match="more than once"):
        wire.KeyMap({"a": "instruction", "b": "instruction"})
    with pytest.raises(wire.WireError, match="lacks the key"):
        wire.KeyMap().decode({"observation/image": np.zeros((8, 8, 3), np.uint8)})
    msg = wire.KeyMap().encode(batch_obs(1), ["x"])[0]
    msg["observation/state"] = np.zeros(8, np.float32)        # openpi LIBERO's 8-d state
    with pytest.raises(wire.WireError, match="8-d vector, the key map's"):
        wire.KeyMap().decode(msg)


def test_config_entries_are_a_factory_or_a_remote():
    from ectlab.config import ConfigError, validate_config
    entry = {"name": "pi0", "remote": "ws://127.0.0.1:8000", "timeout": 5, "api_key_env": "PI0_KEY",
             "keys": {"image": "agentview_rgb", "state": ["ee_pos", "gripper_qpos"], "prompt": "instruction"}}
    cfg = validate_config({"external_policies": [entry, {"name": "oracle", "factory": "ectlab.eval.external:oracle_policy"}]})
    spec, kw = X.external_spec(cfg["external_policies"][0])
    assert spec == "ectlab.eval.remote:remote_policy"
    assert kw == {"url": "ws://127.0.0.1:8000", "keys": entry["keys"], "timeout": 5, "api_key_env": "PI0_KEY"}
    pol = X.make_policy(spec, kw)                         # built without connecting
    assert isinstance(pol, RemotePolicy) and pol.keymap.keys["state"] == ("ee_pos", "gripper_qpos")
    assert X.external_spec(cfg["external_policies"][1]) == ("ectlab.eval.external:oracle_policy", {})
    for bad in ({"name": "x", "remote": "ws://a:1", "factory": "a.b:c"}, {"name": "x", "remote": "http://a:1"},
                {"name": "x", "remote": "ws://a:1", "keys": {"img": "rgb"}}, {"name": "x", "factory": "a.b:c",
                                                                              "timeout": 3}, {"name": "x"}):
        with pytest.raises(ConfigError, match=r"external_policies\[0\]"):
            validate_config({"external_policies": [bad]})


# ----------------------------------------------------------------------------- loopback, records identical
def _serve_subprocess(args, env_extra=None):
    env = {**os.environ, "PYTHONPATH": str(REPO), **(env_extra or {})}
    proc = subprocess.Popen([sys.executable, "-m", "ectlab.eval.serve", "--port", "0", *args], cwd=REPO, env=env,
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"serving .* on (ws://127\.0\.0\.1:\d+)", line)
        if m:
            proc.reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
            proc.reader.start()
            return proc, m.group(1), lines
    proc.kill()
    raise AssertionError("server did not start:\n" + "".join(lines))


def _stop(proc):
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
    proc.reader.join(10)


def test_served_oracle_and_replay_give_the_in_process_records(episode_files, tmp_path):
    from ectlab.data.demos import generate_demos
    eps = [e for p in episode_files for e in load_episodes(p)]
    demo = tmp_path / "goal_01.hdf5"
    generate_demos(out_path=str(demo), suite="goal", task="goal_01", n_demos=2, max_attempts=6, seed=0,
                   layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    rng = np.random.default_rng(0)
    texts = sorted({e.instruction for e in eps} | {"put the bowl on the plate"})
    np.savez(tmp_path / "emb.npz", texts=np.array(texts, dtype=np.str_),
             embeddings=rng.normal(size=(len(texts), 384)).astype(np.float32))
    # (policy, factory, kwargs, request mode): one lockstep batch a request, and one env a request
    runs = [("oracle", "ectlab.eval.external:oracle_policy", {}, "batched"),
            ("replay", "ectlab.eval.external:replay_policy",
             {"demo_files": [str(demo)], "embeddings": str(tmp_path / "emb.npz")}, "pipelined")]
    for name, factory, kwargs, requests in runs:
        local, out = tmp_path / f"{name}_local.parquet", tmp_path / f"{name}_{requests}.parquet"
        X.evaluate_external(policy=factory, kwargs=kwargs, name=name, episode_files=episode_files,
                            out_path=str(local), n_envs=2, horizon=HORIZON)
        proc, url, lines = _serve_subprocess(["--policy", factory, "--kwargs", json.dumps(kwargs),
                                              "--episodes", *episode_files])
        try:
            spec, kw = X.external_spec({"name": name, "remote": url, "requests": requests})
            res = X.evaluate_external(policy=spec, kwargs=kw, name=name, episode_files=episode_files,
                                      out_path=str(out), n_envs=2, horizon=HORIZON)
        finally:
            _stop(proc)
        assert res["episodes"] == 2
        a, b = read_records(local), read_records(out)
        assert a.columns.tolist() == b.columns.tolist()
        for ra, rb in zip(a.to_dict("records"), b.to_dict("records")):      # record for record, every field
            assert json.dumps(ra, default=str, sort_keys=True) == json.dumps(rb, default=str, sort_keys=True)
        if name == "oracle":
            assert a.success.all()
        conn = [ln for ln in lines if "connection " in ln]
        assert len(conn) == 1 and re.search(r"\d+ requests \(\d+ rows\).*closed$", conn[0].strip()), lines


def test_the_command_line_reaches_a_server(episode_files, served, tmp_path, capsys):
    from ectlab.eval.serve import load_served_policy
    srv = served(load_served_policy(policy="ectlab.eval.external:oracle_policy", episodes=episode_files[:1]))
    out = tmp_path / "cli.parquet"
    assert X.main(["--remote", srv.url, "--kwargs", '{"timeout": 30}', "--episodes", episode_files[0],
                   "--out", str(out), "--name", "oracle_ws", "--n-envs", "1"]) == 0
    rec = read_records(out)
    assert rec.success.all() and set(rec.method) == {"oracle_ws"} and "'success_rate': 1.0" in capsys.readouterr().out


# ----------------------------------------------------------------------------- an ectlab checkpoint
@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    import torch

    from ectlab.policy import make_policy
    from ectlab.training import debug_config
    d = tmp_path_factory.mktemp("ckpt")
    cfg = debug_config().policy
    torch.manual_seed(0)
    net = make_policy(cfg)
    torch.save({"policy_config": cfg.to_dict(), "model": net.state_dict(), "ema": None}, d / "policy.pt")
    texts = ["a", "b", "c", "put the bowl on the plate"]
    np.savez(d / "emb.npz", texts=np.array(texts, dtype=np.str_),
             embeddings=np.random.default_rng(1).normal(size=(len(texts), 384)).astype(np.float32))
    return str(d / "policy.pt"), str(d / "emb.npz")


def test_a_served_checkpoint_matches_the_in_process_adapter(tiny_checkpoint, served):
    from ectlab.eval.serve import load_served_policy
    ckpt, emb = tiny_checkpoint
    local = load_served_policy(checkpoint=ckpt, embeddings=[emb], seed=3)
    srv = served(load_served_policy(checkpoint=ckpt, embeddings=[emb], seed=3))
    assert srv.metadata["image_size"] == 32 and srv.metadata["action_horizon"] == 4
    obs, texts, keys = batch_obs(3), ["a", "b", "c"], [("ep/a", 0), ("ep/b", 2), ("ep/c", 5)]
    want = local.act(obs, texts, keys=keys)
    got = RemotePolicy(srv.url, requests="batched").act(obs, texts, keys=keys)
    assert got.shape == (3, 4, 7) and np.array_equal(got, want)
    rows = RemotePolicy(srv.url, requests="serial").act(obs, texts, keys=keys)
    np.testing.assert_allclose(rows, want, atol=1e-5)          # row by row: summation order only
    with pytest.raises(RemotePolicyError, match=r"expects 32 px images .* render 64 px"):
        RemotePolicy(srv.url).act(batch_obs(1, size=64), ["a"], keys=[("goal/x/id/0", 0)])


# ----------------------------------------------------------------------------- metadata, API key, size
def test_metadata_checks_name_the_server(served):
    srv = served(Constant(), metadata={"action_dim": 6})
    with pytest.raises(RemotePolicyError, match=rf"{srv.url}: the server's actions are 6-d"):
        RemotePolicy(srv.url).connect()
    srv = served(Constant(), metadata={"image_size": 224})
    eps = make_episodes("goal", "goal_01", "id", 1, 0, image_size=32)
    with pytest.raises(RemotePolicyError, match="expects 224 px images"):
        RemotePolicy(srv.url).reset(eps)
    srv = served(Constant(), keys={"img": "agentview_rgb", "prompt": "instruction"})
    with pytest.raises(RemotePolicyError, match=r"reads the key\(s\) \['img'\]"):
        RemotePolicy(srv.url).connect()
    with pytest.raises(RemotePolicyError, match="cannot connect"):
        RemotePolicy("ws://127.0.0.1:9", connect_timeout=0.3).connect()


def test_api_key_healthz_and_message_size(served, monkeypatch):
    srv = served(Constant(), api_key="s3cret", max_size=4096)
    with urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/healthz", timeout=5) as r:
        assert r.status == 200
    with pytest.raises(RemotePolicyError, match="HTTP 401 .*API key"):
        RemotePolicy(srv.url).connect()
    monkeypatch.setenv("ECTLAB_TEST_KEY", "wrong")
    with pytest.raises(RemotePolicyError, match="HTTP 401"):
        RemotePolicy(srv.url, api_key_env="ECTLAB_TEST_KEY").connect()
    monkeypatch.setenv("ECTLAB_TEST_KEY", "s3cret")
    pol = RemotePolicy(srv.url, api_key_env="ECTLAB_TEST_KEY")
    assert pol.act(batch_obs(1, size=8), ["a"]).shape == (1, 4, 7)        # 8 px: under 4096 bytes
    with pytest.raises(RemotePolicyError, match=r"closed the connection mid-episode \(code 1009"):
        pol.act(batch_obs(1, size=32), ["a"], keys=[("goal/x/id/0", 1)])
    time.sleep(0.2)
    assert sum("rejected" in ln for ln in srv.lines) == 2
    assert any("closed abnormally by the server (1009" in ln for ln in srv.lines), srv.lines


# ----------------------------------------------------------------------------- faults
GARBAGE = b"\xc1\xc1 not msgpack \x00\xff"     # 0xc1 is never used by msgpack


class FaultServer:
    """A raw protocol server: metadata, then ``ok`` good replies, then the fault."""

    def __init__(self, fault, ok=2):
        self.fault, self.ok = fault, ok
        self.loop = asyncio.new_event_loop()
        ready = threading.Event()
        threading.Thread(target=self.loop.run_until_complete, args=(self._main(ready),), daemon=True).start()
        assert ready.wait(10)

    async def _main(self, ready):
        from websockets.asyncio.server import serve
        self.stop = asyncio.get_running_loop().create_future()
        async with serve(self._handler, "127.0.0.1", 0, compression=None) as s:
            self.url = f"ws://127.0.0.1:{s.sockets[0].getsockname()[1]}"
            ready.set()
            await self.stop

    async def _handler(self, ws):
        await ws.send(GARBAGE if self.fault == "garbage_metadata" else wire.packb({}))
        n = 0
        async for data in ws:
            wire.unpackb(data)
            n += 1
            good = {"actions": np.zeros((4, 7), np.float32)}
            if n <= self.ok:
                await ws.send(wire.packb(good))
            elif self.fault == "error":
                await ws.send("Traceback (most recent call last):\nKeyError: 'observation/image'")
                await ws.close(code=1011, reason="Internal server error")
            elif self.fault == "close":
                await ws.close()
            elif self.fault == "hang":
                await asyncio.sleep(30)
            elif self.fault == "shape":
                await ws.send(wire.packb({"actions": np.zeros((4, 6), np.float32)}))
            elif self.fault == "nan":
                bad = np.zeros((4, 7), np.float32)
                bad[2, 3] = np.nan
                await ws.send(wire.packb({"actions": bad}))
            elif self.fault == "nokey":
                await ws.send(wire.packb({"action": np.zeros((4, 7))}))
            elif self.fault == "garbage":
                await ws.send(GARBAGE)
            elif self.fault == "notamap":
                await ws.send(wire.packb([1, 2, 3]))
            elif self.fault == "ragged":                 # one row's chunk a step shorter than the other's
                await ws.send(wire.packb({"actions": np.zeros((4 - n % 2, 7), np.float32)}))

    def close(self):
        self.loop.call_soon_threadsafe(lambda: self.stop.done() or self.stop.set_result(None))


@pytest.mark.parametrize("fault, match", [
    ("error", r"answered with an error:\nTraceback .*KeyError: 'observation/image'"),
    ("close", r"closed the connection mid-episode \(code 1000"),
    ("hang", r"no reply within 0.5 s \(timeout\)"),
    ("shape", r"a chunk of shape \(4, 6\), expected \(H, 7\)"),
    ("nan", r"non-finite values"),
    ("nokey", r"the reply has no 'actions' \(got \['action'\]\)"),
    ("garbage", r"unreadable reply: WireError: not a msgpack message \(17 bytes, starting b'\\xc1\\xc1 not m'\): FormatError"),
    ("notamap", r"the reply has no 'actions' \(got list\)"),
])
def test_each_fault_stops_the_job_naming_server_episode_and_step(fault, match, episode_files, tmp_path):
    srv = FaultServer(fault, ok=2)
    out = tmp_path / "r.parquet"
    try:
        with pytest.raises(RemotePolicyError) as ei:
            X.evaluate_external(policy="ectlab.eval.remote:remote_policy",
                                kwargs={"url": srv.url, "timeout": 0.5}, name="faulty",
                                episode_files=episode_files[:1], out_path=str(out), n_envs=1, horizon=HORIZON)
    finally:
        srv.close()
    msg = str(ei.value)
    assert msg.startswith(f"remote policy {srv.url}: episode goal/goal_01/id/0, step 2: "), msg
    assert re.search(match, msg, re.S), msg
    assert not out.exists()                     # no partial records


def test_garbage_metadata_is_refused_at_connect():
    srv = FaultServer("garbage_metadata")
    try:
        with pytest.raises(RemotePolicyError, match=rf"{srv.url}: unreadable metadata: WireError: not a msgpack message"):
            RemotePolicy(srv.url).connect()
    finally:
        srv.close()


def test_unequal_chunk_lengths_in_pipelined_mode_are_refused():
    srv = FaultServer("ragged", ok=0)
    keys = [("goal/goal_01/id/0", 3), ("goal/goal_01/id/1", 3)]
    pol = RemotePolicy(srv.url, requests="pipelined", timeout=5)
    try:
        with pytest.raises(RemotePolicyError, match=rf"^remote policy {srv.url}: episode goal/goal_01/id/0, step 3: "
                                                    r"chunks of different lengths \[3, 4\] in one lockstep batch$"):
            pol.act(batch_obs(2), ["a", "b"], keys=keys)
        assert pol._ws is None                       # the failed connection is closed, not reused
    finally:
        srv.close()


@pytest.mark.parametrize("requests, n_files, where", [
    ("batched", 1, "episode goal/goal_01/id/0, step 2"),         # killed in its third request (steps 0, 1 served)
    ("pipelined", 2, "episode goal/goal_01/id/0, step 1"),       # two envs: killed in the third row's request
])
def test_a_server_killed_mid_episode_stops_the_job_at_once(requests, n_files, where, episode_files, tmp_path):
    """The server process SIGKILLed inside a request (no close frame, no traceback): the job
    stops with an error naming server, episode and step as soon as the socket drops (well
    within the 60 s reply timeout), and leaves no records."""
    import signal
    env = {"PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    proc, url, lines = _serve_subprocess(["--policy", "faulty_policies:killer_policy", "--kwargs", '{"after": 2}'], env)
    out = tmp_path / "r.parquet"
    try:
        t0 = time.monotonic()
        with pytest.raises(RemotePolicyError) as ei:
            X.evaluate_external(policy="ectlab.eval.remote:remote_policy",
                                kwargs={"url": url, "timeout": 60, "requests": requests}, name="killed",
                                episode_files=episode_files[:n_files], out_path=str(out), n_envs=n_files,
                                horizon=HORIZON)
        elapsed = time.monotonic() - t0
        assert proc.wait(10) == -signal.SIGKILL
    finally:
        _stop(proc)
    msg = str(ei.value)
    assert msg.startswith(f"remote policy {url}: {where}: "), msg
    assert re.search(r"the connection was lost mid-episode \(no close frame: the server process died or the network "
                     r"failed\)", msg), msg
    assert elapsed < 30, elapsed
    assert not out.exists()


def _bad_requests():
    """(what, frame, what the server's traceback says): each a request the server must refuse."""
    good = wire.KeyMap().encode(batch_obs(2), ["a", "b"], batched=True)
    two_rows_for_three = {**good, wire.BATCH_KEY: 3}
    one_key_for_two = {**good, wire.EPISODE_KEY: ["goal/goal_01/id/0"], wire.CHUNK_KEY: [0]}
    prompt_string = {**good, "prompt": "ab"}                 # a batch of 2 with one string, not a list of 2
    batch_not_a_count = {**good, wire.BATCH_KEY: "two"}
    return [
        ("text frame", "hello", r"WireError: a text frame is not a request \(send msgpack bytes\)"),
        ("bad msgpack", GARBAGE, r"WireError: not a msgpack message \(17 bytes"),
        ("truncated msgpack", wire.packb(good)[:-7], r"WireError: not a msgpack message"),
        ("not a map", wire.packb([1, 2]), r"WireError: an observation must be a map, got list"),
        ("batch of 3, rows of 2", wire.packb(two_rows_for_three), r"WireError: 'observation/image': leading dimension 2 for a batch of 3"),
        ("episode keys for 1 of 2", wire.packb(one_key_for_two),
         r"WireError: 'ectlab/episode' / 'ectlab/chunk' do not match the batch of 2"),
        ("one prompt string for 2", wire.packb(prompt_string),
         r"WireError: 'prompt': a batched request needs a list of 2 instructions, got str"),
        ("batch not a count", wire.packb(batch_not_a_count),
         r"WireError: 'ectlab/batch' must be a positive whole number, got 'two'"),
    ]


def test_bad_requests_get_a_traceback_and_the_server_keeps_serving(served):
    """Each bad request is answered with its traceback (a text frame) and a 1011 close of that
    connection only: a connection opened before them and a new one are served afterwards."""
    from websockets.exceptions import ConnectionClosed
    policy = Constant()
    srv = served(policy)
    keys = [("goal/goal_01/id/0", 0), ("goal/goal_01/id/1", 0)]
    bystander = RemotePolicy(srv.url, requests="batched", timeout=10)
    assert bystander.act(batch_obs(2), ["a", "b"], keys=keys).shape == (2, 4, 7)
    bad = _bad_requests()
    for what, frame, says in bad:
        pol = RemotePolicy(srv.url, timeout=10)
        pol.connect()
        pol._ws.send(frame)
        reply = pol._ws.recv(timeout=10)
        assert isinstance(reply, str) and reply.startswith("Traceback") and re.search(says, reply), (what, reply)
        with pytest.raises(ConnectionClosed) as ei:
            pol._ws.recv(timeout=10)
        assert ei.value.rcvd is not None and ei.value.rcvd.code == 1011, what
        pol.close()
    assert policy.calls == 1                                  # no bad request reached the policy
    assert bystander.act(batch_obs(2), ["a", "b"], keys=[(k, 1) for k, _ in keys]).shape == (2, 4, 7)
    assert RemotePolicy(srv.url).act(batch_obs(1), ["a"], keys=keys[:1]).shape == (1, 4, 7)
    bystander.close()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and sum("connection " in ln for ln in srv.lines) < len(bad) + 2:
        time.sleep(0.05)
    errors = [ln for ln in srv.lines if ", error: WireError: " in ln]
    assert len(errors) == len(bad), srv.lines


def test_a_failing_served_policy_sends_its_traceback(served):
    srv = served(Constant(fail=1))
    pol = RemotePolicy(srv.url, requests="batched")
    keys = [("goal/goal_01/id/0", 0), ("goal/goal_01/id/1", 0)]
    assert pol.act(batch_obs(2), ["a", "b"], keys=keys).shape == (2, 4, 7)
    with pytest.raises(RemotePolicyError, match=r"(?s)episode goal/goal_01/id/0, step 1 \(batch of 2\): the server "
                                                r"answered with an error:\nTraceback.*the policy broke on purpose"):
        pol.act(batch_obs(2), ["a", "b"], keys=[(k, 1) for k, _ in keys])
    time.sleep(0.2)
    assert any("error: ValueError: the policy broke on purpose" in ln for ln in srv.lines), srv.lines


def test_a_non_finite_state_or_action_is_refused_not_served(served):
    # a NaN state used to come back as a (H, 7) chunk of NaN, with no error
    msg = wire.KeyMap().encode(batch_obs(1), ["x"])[0]
    msg["observation/state"] = np.full_like(msg["observation/state"], np.nan)
    with pytest.raises(wire.WireError, match=r"'observation/state': non-finite values \(NaN or inf\) in the state"):
        wire.KeyMap().decode(msg)
    srv = served(Constant())
    obs = batch_obs(2)
    obs["ee_pos"][1, 0] = np.inf
    keys = [("goal/goal_01/id/0", 0), ("goal/goal_01/id/1", 0)]
    with pytest.raises(RemotePolicyError, match=r"(?s)answered with an error.*non-finite values \(NaN or inf\) "
                                                r"in the state of batch rows \[1\]"):
        RemotePolicy(srv.url, requests="batched").act(obs, ["a", "b"], keys=keys)
    assert RemotePolicy(srv.url).act(batch_obs(2), ["a", "b"], keys=keys).shape == (2, 4, 7)   # still serving
    bad = served(Constant(value=np.nan))
    with pytest.raises(RemotePolicyError, match=r"(?s)policy.act returned non-finite actions"):
        RemotePolicy(bad.url).act(batch_obs(1), ["a"], keys=keys[:1])


# ----------------------------------------------------------------------------- openpi's own client
OPENPI_PYTHON = os.environ.get("ECTLAB_OPENPI_PYTHON")


@pytest.mark.skipif(not OPENPI_PYTHON, reason="set ECTLAB_OPENPI_PYTHON to a Python with openpi-client installed")
def test_openpis_own_client_gets_the_chunks_ectlab_computes(tiny_checkpoint, tmp_path):
    """openpi-client's WebsocketClientPolicy (its own venv, numpy < 2), unmodified, against
    ``python -m ectlab.eval.serve`` on a tiny checkpoint with an API key: the metadata arrives,
    and every ``infer`` returns the chunk the in-process adapter computes for that
    observation (one row, no episode key: what openpi's LIBERO client sends)."""
    from ectlab.eval.serve import load_served_policy
    ckpt, emb = tiny_checkpoint
    obs = batch_obs(4, seed=5)
    prompts = ["a", "b", "put the bowl on the plate", "c"]
    state = np.concatenate([obs[k] for k in ("ee_pos", "ee_quat", "gripper_qpos", "joint_pos")], axis=1)
    np.savez(tmp_path / "obs.npz", image=obs["agentview_rgb"], wrist_image=obs["eye_in_hand_rgb"], state=state,
             prompt=np.array(prompts, dtype=np.str_))
    proc, url, lines = _serve_subprocess(["--checkpoint", ckpt, "--embeddings", emb, "--seed", "3",
                                          "--api-key-env", "ECTLAB_TEST_KEY"], {"ECTLAB_TEST_KEY": "s3cret"})
    try:
        port = url.rsplit(":", 1)[1]
        script = REPO / "ectlab" / "eval" / "openpi_client_check.py"
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        res = subprocess.run([OPENPI_PYTHON, "-P", str(script), "--port", port, "--obs", str(tmp_path / "obs.npz"),
                              "--api-key-env", "ECTLAB_TEST_KEY"], capture_output=True, text=True, timeout=300,
                             env={**env, "ECTLAB_TEST_KEY": "s3cret"})
        deadline = time.monotonic() + 10                     # the client exits without a close frame
        while time.monotonic() < deadline and not any("connection " in ln for ln in lines):
            time.sleep(0.05)
    finally:
        _stop(proc)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout)
    assert out["versions"]["openpi-client"] == "0.1.2" and out["versions"]["numpy"].startswith("1.")
    meta = out["metadata"]
    assert meta["action_dim"] == 7 and meta["image_size"] == 32 and meta["action_horizon"] == 4
    assert meta["ectlab"]["keys"] == list(wire.DEFAULT_KEYS)
    local = load_served_policy(checkpoint=ckpt, embeddings=[emb], seed=3)
    got = np.array(out["actions"], dtype=np.float32)
    assert got.shape == (4, 4, 7) and out["dtype"] == ["<f4"]
    for i in range(4):
        row = {k: v[i:i + 1] for k, v in obs.items()}
        want = local.act(row, [prompts[i]])[0]               # a request of one row, no episode key
        np.testing.assert_array_equal(got[i], want)              # float32 both ways: bit for bit
    assert not np.allclose(got[0], got[1])                   # the observations matter
    conn = [ln for ln in lines if "connection " in ln]
    assert len(conn) == 1 and "4 requests (4 rows)" in conn[0], lines
