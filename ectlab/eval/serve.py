"""Serve an ectlab model or any external-policy factory over openpi's websocket protocol
(:mod:`ectlab.eval.wire`), so another process -- ectlab's :class:`ectlab.eval.remote.RemotePolicy`,
openpi's ``WebsocketClientPolicy``, a real robot's controller -- can drive it::

    python -m ectlab.eval.serve --checkpoint results/models/prefix/standard/s100/seed0/policy.pt \\
        --embeddings results/embeddings/goal.npz --port 8000
    python -m ectlab.eval.serve --policy ectlab.eval.external:oracle_policy --episodes results/episodes/goal/*.hdf5

On connect the server sends its metadata: ``action_dim`` (7), ``image_size`` and
``action_horizon`` when the policy knows them (a checkpoint does), and ``ectlab``: the
protocol version, the server keys it reads, and the extensions it accepts (batched
requests, episode keys).  Each request is one observation (the key map's keys, default
openpi's LIBERO names) and gets ``{"actions": (H, 7), "server_timing": {...}}`` (the
policy's float dtype, unchanged); a
failing request gets the traceback as a text frame and the connection is closed (code
1011), as in openpi.  Requests from all connections run one at a time on the policy.

Bound to 127.0.0.1 unless ``--host`` says otherwise; ``--api-key-env NAME`` requires the
header ``Authorization: Api-Key <$NAME>`` (openpi's client sends it); messages over
``--max-size`` bytes close the connection (code 1009); ``GET /healthz`` answers 200.  The
log has one line when listening and one per connection (its peer, requests, mean
inference time and how it ended).
"""
from __future__ import annotations

import argparse
import asyncio
import hmac
import http
import inspect
import json
import logging
import os
import threading
import time
import traceback
from typing import Callable, Mapping

import numpy as np

from .wire import CHUNK_KEY, EPISODE_KEY, PROTOCOL, KeyMap, WireError, packb, unpackb

log = logging.getLogger("ectlab.eval.serve")
DEFAULT_MAX_SIZE = 16 * 2**20


def _accepts_keys(policy) -> bool:
    try:
        return "keys" in inspect.signature(policy.act).parameters
    except (TypeError, ValueError):
        return False


def policy_metadata(policy) -> dict:
    """What a policy tells about itself: a checkpoint's image size and horizon, or a
    ``metadata`` dict attribute of an external policy."""
    out: dict = {}
    cfg = getattr(getattr(policy, "policy", None), "cfg", None)
    if cfg is not None and hasattr(cfg, "image_size"):
        out["image_size"] = int(cfg.image_size)
        out["action_horizon"] = int(cfg.horizon)
    extra = getattr(policy, "metadata", None)
    if isinstance(extra, Mapping):
        out.update(extra)
    return out


class PolicyServer:
    """One policy behind a websocket (module docstring).  :meth:`serve_forever` blocks;
    :meth:`start` / :meth:`stop` run it in a background thread (tests, benchmarks)."""

    def __init__(self, policy, *, keys: Mapping | None = None, metadata: Mapping | None = None,
                 host: str = "127.0.0.1", port: int = 8000, api_key: str | None = None,
                 max_size: int = DEFAULT_MAX_SIZE, name: str = "policy", logger: Callable[[str], None] | None = None):
        if not callable(getattr(policy, "act", None)):
            raise TypeError(f"{type(policy).__name__} has no act()")
        self.policy = policy
        self.keymap = KeyMap(keys)
        self.host, self.port = host, int(port)
        self.api_key = api_key or None
        self.max_size = int(max_size)
        self.name = name
        self._log = logger or log.info
        self._with_keys = _accepts_keys(policy)
        self.metadata = {"action_dim": 7, **policy_metadata(policy), **dict(metadata or {}),
                         "ectlab": {"protocol": PROTOCOL, "policy": name, "batch": True, "episode_keys": True,
                                    "keys": list(self.keymap.keys), "key_map": self.keymap.to_json()}}
        self._lock: asyncio.Lock | None = None
        self._stop: asyncio.Future | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._conn = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # ------------------------------------------------------------------ inference
    def _act(self, obs: dict, texts: list[str], keys) -> np.ndarray:
        if self._with_keys:
            out = self.policy.act(obs, texts, keys=keys)
        else:
            out = self.policy.act(obs, texts)
        a = np.asarray(out)
        if a.dtype.kind != "f":                  # float32 / float64 travel as they are (bit-exact)
            a = a.astype(np.float32)
        if a.ndim != 3 or a.shape[0] != len(texts):
            raise ValueError(f"policy.act returned shape {a.shape} for a batch of {len(texts)}; expected (B, H, A)")
        if not np.isfinite(a).all():             # evaluation refuses such actions too: never send them
            raise ValueError("policy.act returned non-finite actions (NaN or inf) for a finite observation")
        return a

    @staticmethod
    def _keys(msg: Mapping, b: int, batched: bool):
        if EPISODE_KEY not in msg:
            return None
        eps, chunks = msg[EPISODE_KEY], msg.get(CHUNK_KEY, 0)
        eps, chunks = (list(eps), list(chunks)) if batched else ([eps], [chunks])
        if len(eps) != b or len(chunks) != b:
            raise WireError(f"{EPISODE_KEY!r} / {CHUNK_KEY!r} do not match the batch of {b}")
        return [(str(e), int(c)) for e, c in zip(eps, chunks)]

    async def _handler(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed
        self._conn += 1
        cid = self._conn
        peer = "%s:%s" % tuple(ws.remote_address[:2]) if ws.remote_address else "?"
        t_open, n_req, n_rows, infer_s, end = time.monotonic(), 0, 0, 0.0, "closed"
        try:
            await ws.send(packb(self.metadata))
            async for data in ws:
                if isinstance(data, str):
                    raise WireError("a text frame is not a request (send msgpack bytes)")
                msg = unpackb(data)
                if isinstance(msg, Mapping) and "__ctrl__" in msg:      # openpi's episode_start / _end
                    await ws.send(packb({"__ack__": str(msg["__ctrl__"])}))
                    continue
                obs, texts, b, batched = self.keymap.decode(msg)
                keys = self._keys(msg, b, batched)
                async with self._lock:
                    t0 = time.perf_counter()
                    chunks = await asyncio.to_thread(self._act, obs, texts, keys)
                    dt = time.perf_counter() - t0
                n_req, n_rows, infer_s = n_req + 1, n_rows + b, infer_s + dt
                await ws.send(packb({"actions": chunks if batched else chunks[0],
                                     "server_timing": {"infer_ms": dt * 1000.0}}))
            rc = ws.close_code
            end = f"closed ({rc})" if rc not in (None, 1000) else "closed"
        except ConnectionClosed as e:
            frame, who = (e.rcvd, "by the client") if e.rcvd is not None else (e.sent, "by the server")
            end = (f"closed abnormally {who} ({frame.code}{', ' + frame.reason if frame.reason else ''})"
                   if frame is not None else "closed abnormally (no close frame)")
        except Exception as e:
            end = f"error: {type(e).__name__}: {e}"
            try:
                await ws.send(traceback.format_exc())
                await ws.close(code=1011, reason="Internal server error. Traceback included in previous frame.")
            except ConnectionClosed:
                pass
        finally:
            ms = f", {infer_s / n_req * 1000:.1f} ms/request" if n_req else ""
            self._log(f"connection {cid} from {peer}: {n_req} requests ({n_rows} rows){ms}, "
                      f"{time.monotonic() - t_open:.1f} s, {end}")

    def _process_request(self, connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self.api_key is not None:
            got = request.headers.get("Authorization", "")
            if not hmac.compare_digest(got.encode(), f"Api-Key {self.api_key}".encode()):
                peer = "%s:%s" % tuple(connection.remote_address[:2]) if connection.remote_address else "?"
                self._log(f"connection from {peer}: rejected (missing or wrong API key)")
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, "missing or wrong API key\n")
        return None

    # ------------------------------------------------------------------ running
    async def _main(self, ready: threading.Event | None = None) -> None:
        from websockets.asyncio.server import serve
        logging.getLogger("websockets").setLevel(logging.WARNING)
        self._lock = asyncio.Lock()
        self._stop = asyncio.get_running_loop().create_future()
        async with serve(self._handler, self.host, self.port, compression=None, max_size=self.max_size,
                         process_request=self._process_request) as server:
            self.port = int(server.sockets[0].getsockname()[1])
            open_note = "" if self.api_key or self.host in ("127.0.0.1", "localhost", "::1") else \
                " (WARNING: reachable from other machines without an API key)"
            self._log(f"serving {self.name} on {self.url}{open_note}; metadata "
                      f"{json.dumps({k: v for k, v in self.metadata.items() if k != 'ectlab'})}")
            if ready is not None:
                ready.set()
            await self._stop

    def serve_forever(self) -> None:
        try:
            asyncio.run(self._main())
        except KeyboardInterrupt:
            pass

    def start(self, timeout: float = 30.0) -> "PolicyServer":
        """Serve from a background thread; returns once listening (``self.port`` is set)."""
        ready = threading.Event()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_until_complete, args=(self._main(ready),),
                                        name="ectlab-serve", daemon=True)
        self._thread.start()
        if not ready.wait(timeout):
            raise RuntimeError(f"server {self.name} did not start within {timeout:g} s")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(lambda: self._stop.done() or self._stop.set_result(None))
            self._thread.join(10)
            self._loop.close()
            self._loop = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


# ----------------------------------------------------------------------------- command line
def load_served_policy(*, checkpoint: str | None = None, policy: str | None = None, kwargs: dict | None = None,
                       embeddings=(), episodes=(), seed: int = 0, num_steps: int | None = None):
    """The policy to serve: a checkpoint through :class:`ectlab.eval.FlowPolicyAdapter`
    (instructions from the ``embeddings`` tables, else the sentence encoder), or a factory
    (:func:`ectlab.eval.external.make_policy`); ``reset`` with the ``episodes`` files' episodes."""
    if (checkpoint is None) == (policy is None):
        raise ValueError("give exactly one of checkpoint and policy")
    if checkpoint is not None:
        from .policy_adapter import FlowPolicyAdapter, load_policy_checked
        from ..language.embeddings import load_embeddings
        from ..training.checkpoint import load_policy
        table: dict | None = None
        for p in embeddings:
            table = {**(table or {}), **load_embeddings(p)}
        net = load_policy_checked(checkpoint, lambda p: load_policy(p, use_ema=True))
        pol = FlowPolicyAdapter(net, embeddings=table, seed=seed, num_steps=num_steps)
    else:
        from .external import make_policy
        pol = make_policy(policy, kwargs)
    if episodes:
        from .cells import load_episodes
        eps = [e for p in episodes for e in load_episodes(p)]
        if callable(getattr(pol, "reset", None)):
            pol.reset(eps)
    return pol


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ectlab.eval.serve",
                                 description="Serve an ectlab model or external policy over openpi's websocket "
                                             "protocol.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="an ectlab policy.pt (or its run directory)")
    src.add_argument("--policy", help="package.module:factory of an external policy")
    ap.add_argument("--kwargs", default="{}", help="JSON object of factory keyword arguments")
    ap.add_argument("--embeddings", nargs="*", default=[], help="instruction embedding tables (checkpoint)")
    ap.add_argument("--episodes", nargs="*", default=[], help="episode files handed to the policy's reset()")
    ap.add_argument("--seed", type=int, default=0, help="flow-noise seed of a checkpoint (as evaluate's)")
    ap.add_argument("--num-steps", type=int, default=None, help="flow integration steps (checkpoint)")
    ap.add_argument("--keys", default=None, help="JSON key map {server key: ectlab source} (default: openpi's "
                                                  "LIBERO names)")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000, help="0: any free port (printed)")
    ap.add_argument("--api-key-env", default=None, help="require 'Authorization: Api-Key $NAME'")
    ap.add_argument("--max-size", type=int, default=DEFAULT_MAX_SIZE, help="largest message in bytes")
    ap.add_argument("--name", default=None)
    ap.add_argument("--torch-threads", type=int, default=None)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    api_key = None
    if a.api_key_env:
        api_key = os.environ.get(a.api_key_env)
        if not api_key:
            ap.error(f"--api-key-env {a.api_key_env}: the variable is not set")
    if a.torch_threads:
        import torch
        torch.set_num_threads(a.torch_threads)
    pol = load_served_policy(checkpoint=a.checkpoint, policy=a.policy, kwargs=json.loads(a.kwargs),
                             embeddings=a.embeddings, episodes=a.episodes, seed=a.seed, num_steps=a.num_steps)
    PolicyServer(pol, keys=json.loads(a.keys) if a.keys else None, host=a.host, port=a.port, api_key=api_key,
                 max_size=a.max_size, name=a.name or a.checkpoint or a.policy).serve_forever()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
