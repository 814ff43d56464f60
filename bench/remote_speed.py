"""Remote-policy overhead on loopback: the wire (:mod:`ectlab.eval.remote` <-> :mod:`ectlab.eval.serve`)
against the same policy called in-process, and a bounded load test.

Measured, all on 127.0.0.1 with the server in a thread of this process (``--subprocess``
puts it in its own process, as a real deployment would):

  per step      one env, one request per policy call: mean ms per call in-process and over
                the wire (serial), and the difference (the wire's overhead per policy step);
  lockstep      ``--n-envs`` envs needing a chunk at once: ms per lockstep step for
                ``serial`` (one request at a time), ``pipelined`` (all sent, then read),
                ``batched`` (one request for the batch, ectlab's extension);
  load          ``--clients`` concurrent clients x ``--requests`` single requests each:
                latency p50 / p95 / max and requests per second.

Policies (``--policy``): ``zero`` (a constant chunk: measures the wire alone) or ``flow``
(a randomly initialised tiny flow-matching model through FlowPolicyAdapter, the
debug_config network, ``--torch-threads`` intra-op threads).

Usage:  python bench/remote_speed.py [--policy zero|flow] [--image-size 64] [--n-envs 8]
        [--steps 200] [--clients 8] [--requests 200] [--subprocess] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ectlab.eval.remote import RemotePolicy  # noqa: E402
from ectlab.eval.wire import CAMERAS, PROPRIO  # noqa: E402


class ZeroPolicy:
    """A constant (B, 16, 7) chunk: what is left is the wire."""

    def act(self, obs, texts, keys=None):
        return np.zeros((len(texts), 16, 7), np.float32)


def flow_policy(image_size: int, seed: int = 0):
    import torch

    from ectlab.eval.policy_adapter import FlowPolicyAdapter
    from ectlab.policy import make_policy
    from ectlab.training import debug_config
    from dataclasses import replace
    torch.manual_seed(seed)
    net = make_policy(replace(debug_config().policy, image_size=image_size)).eval()
    texts = [f"task {i}" for i in range(64)]
    table = {t: v for t, v in zip(texts, np.random.default_rng(seed).normal(size=(64, 384)).astype(np.float32))}
    return FlowPolicyAdapter(net, embeddings=table, seed=seed)


def obs_batch(b: int, size: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    o = {k: rng.integers(0, 256, (b, size, size, 3), dtype=np.uint8) for k in CAMERAS}
    o.update({k: rng.normal(size=(b, d)).astype(np.float32) for k, d in PROPRIO.items()})
    return o


def timed(fn, n: int) -> list[float]:
    out = []
    for i in range(n):
        t = time.perf_counter()
        fn(i)
        out.append(time.perf_counter() - t)
    return out


def ms(xs) -> float:
    return round(1000 * statistics.mean(xs), 3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", choices=("zero", "flow"), default="zero")
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=200, help="policy calls per measurement")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--subprocess", action="store_true", help="serve from a separate process (zero policy only)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.policy == "flow":
        import torch
        torch.set_num_threads(a.torch_threads)
        policy = flow_policy(a.image_size)
    else:
        policy = ZeroPolicy()

    proc = srv = None
    if a.subprocess:
        if a.policy != "zero":
            ap.error("--subprocess serves the zero policy only")
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        proc = subprocess.Popen([sys.executable, "-m", "ectlab.eval.serve", "--policy", "bench.remote_speed:ZeroPolicy",
                                 "--port", "0"], cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
        for line in proc.stderr:
            m = re.search(r"on (ws://\S+?);", line)
            if m:
                url = m.group(1)
                break
        threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()
    else:
        from ectlab.eval.serve import PolicyServer
        srv = PolicyServer(policy, port=0, logger=lambda s: None).start()
        url = srv.url
    res: dict = {"policy": a.policy, "image_size": a.image_size, "n_envs": a.n_envs, "steps": a.steps,
                 "server": "subprocess" if a.subprocess else "thread", "torch_threads": a.torch_threads}
    try:
        # per step: one env
        one = obs_batch(1, a.image_size)
        keys1 = lambda i: [("bench/ep/0", i)]  # noqa: E731
        texts1 = ["task 0"]
        local = timed(lambda i: policy.act(one, texts1, keys=keys1(i)), a.steps)
        rp = RemotePolicy(url, requests="serial")
        rp.act(one, texts1, keys=keys1(0))                           # connect, warm up
        wire = timed(lambda i: rp.act(one, texts1, keys=keys1(i)), a.steps)
        rp.close()
        res["per_step_ms"] = {"in_process": ms(local), "wire": ms(wire), "overhead": round(ms(wire) - ms(local), 3),
                              "wire_p95": round(1000 * float(np.percentile(wire, 95)), 3)}
        # lockstep: n_envs rows a step
        b = a.n_envs
        obs = obs_batch(b, a.image_size)
        texts = [f"task {j}" for j in range(b)]
        keysb = lambda i: [(f"bench/ep/{j}", i) for j in range(b)]  # noqa: E731
        lock = {"in_process": ms(timed(lambda i: policy.act(obs, texts, keys=keysb(i)), a.steps))}
        for mode in ("serial", "pipelined", "batched"):
            rp = RemotePolicy(url, requests=mode)
            rp.act(obs, texts, keys=keysb(0))
            lock[mode] = ms(timed(lambda i: rp.act(obs, texts, keys=keysb(i)), a.steps))
            rp.close()
        res["lockstep_ms_per_step"] = lock
        # load: clients x requests, concurrent
        lat: list[float] = []
        lk = threading.Lock()

        def client(c):
            p = RemotePolicy(url, requests="serial")
            p.act(one, texts1, keys=[(f"bench/c{c}", 0)])
            mine = timed(lambda i: p.act(one, texts1, keys=[(f"bench/c{c}", i)]), a.requests)
            p.close()
            with lk:
                lat.extend(mine)

        t0 = time.perf_counter()
        threads = [threading.Thread(target=client, args=(c,)) for c in range(a.clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.perf_counter() - t0
        res["load"] = {"clients": a.clients, "requests": a.requests, "total": len(lat),
                       "p50_ms": round(1000 * float(np.percentile(lat, 50)), 3),
                       "p95_ms": round(1000 * float(np.percentile(lat, 95)), 3),
                       "max_ms": round(1000 * max(lat), 3), "requests_per_s": round(len(lat) / wall, 1)}
    finally:
        if srv is not None:
            srv.stop()
        if proc is not None:
            proc.terminate()
            proc.wait(10)
    print(json.dumps(res, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
