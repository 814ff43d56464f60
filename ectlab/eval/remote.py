"""A policy served in another process or on another machine, over openpi's websocket
protocol (:mod:`ectlab.eval.wire`): pi0 / pi0.5 under openpi's ``serve_policy.py``, a
LeRobot policy behind a few-line server, or an ectlab model under ``python -m ectlab.eval.serve``.

:class:`RemotePolicy` has the external-policy interface (:mod:`ectlab.eval.external`), so it
runs wherever an external policy does: config ``external_policies: [{name: pi0, remote:
"ws://127.0.0.1:8000", keys: {...}}]`` or ``python -m ectlab.eval.external --remote
ws://127.0.0.1:8000``.  Per lockstep batch it turns every env's observation into the
server's keys (:class:`ectlab.eval.wire.KeyMap`; default openpi's LIBERO names), sends it,
and takes the reply's ``actions`` (H, 7) as that env's chunk.

Requests (``requests``): ``"batched"`` -- one message for the whole lockstep batch (an
ectlab extension, used when the server's metadata offers it: ``python -m ectlab.eval.serve``
does); ``"pipelined"`` -- one message per env, up to ``max_in_flight`` sent before the
first reply is read (any openpi server; replies come back in order on one connection);
``"serial"`` -- one at a time; ``"auto"`` (default) -- batched if offered, else pipelined.

Checks, each an error naming the server and, for a request, the episode and policy step
(the episode's chunk index): the metadata's ``image_size`` and ``action_dim`` against the
episodes (at ``reset``) and against ectlab's 7-d action; a reply that is an error string
(the server's traceback) or not a msgpack message, a connection closed or lost (a killed
server) mid-episode, no reply within ``timeout`` seconds, a chunk that is not (H >= 1, 7)
or has non-finite values, chunks of unequal lengths in one lockstep batch.  The rollout
stops at the first of them (:class:`RemotePolicyError`) and no records are written, so a
rerun starts the job over.
"""
from __future__ import annotations

import os
import time
from typing import Mapping

import numpy as np

from .wire import CHUNK_KEY, EPISODE_KEY, KeyMap, WireError, packb, unpackb

ACTION_DIM = 7
REQUEST_MODES = ("auto", "batched", "pipelined", "serial")


class RemotePolicyError(RuntimeError):
    """The remote policy failed (the message names the server, and the episode and step)."""


class RemotePolicy:
    """The external-policy interface over a websocket (module docstring)."""

    def __init__(self, url: str, keys: Mapping | None = None, action_key: str = "actions", timeout: float = 60.0,
                 connect_timeout: float = 10.0, api_key_env: str | None = None, requests: str = "auto",
                 max_in_flight: int = 8, max_size: int = 64 * 2**20):
        if not isinstance(url, str) or not url.startswith(("ws://", "wss://")):
            raise ValueError(f"remote policy url must start with ws:// or wss://, got {url!r}")
        if requests not in REQUEST_MODES:
            raise ValueError(f"requests must be one of {REQUEST_MODES}, got {requests!r}")
        self.url = url
        self.keymap = KeyMap(keys)
        self.action_key = str(action_key)
        self.timeout, self.connect_timeout = float(timeout), float(connect_timeout)
        self.api_key_env = api_key_env
        self.requests = requests
        self.max_in_flight = max(1, int(max_in_flight))
        self.max_size = int(max_size)
        self._ws = None
        self.metadata: dict | None = None
        self.stats = {"requests": 0, "rows": 0, "seconds": 0.0}

    # ------------------------------------------------------------------ connection
    def _fail(self, what: str, where: str | None = None) -> RemotePolicyError:
        self.close()
        return RemotePolicyError(f"remote policy {self.url}: " + (f"{where}: " if where else "") + what)

    def connect(self) -> dict:
        """Open the connection (retrying refused connections for ``connect_timeout`` seconds)
        and read the server's metadata; returns it."""
        if self._ws is not None:
            return self.metadata
        from websockets.exceptions import InvalidStatus, WebSocketException
        from websockets.sync.client import connect
        headers = None
        if self.api_key_env:
            key = os.environ.get(self.api_key_env)
            if not key:
                raise self._fail(f"environment variable {self.api_key_env} (api_key_env) is not set")
            headers = {"Authorization": f"Api-Key {key}"}
        import inspect
        extra = {"legacy": True} if "legacy" in inspect.signature(connect).parameters else {}  # websockets >= 17
        deadline = time.monotonic() + self.connect_timeout
        while True:
            try:
                ws = connect(self.url, compression=None, max_size=self.max_size, additional_headers=headers,
                             proxy=None, open_timeout=max(1.0, self.connect_timeout), **extra)
                break
            except (ConnectionRefusedError, ConnectionResetError) as e:
                if time.monotonic() >= deadline:
                    raise self._fail(f"cannot connect ({type(e).__name__}) within {self.connect_timeout:g} s; "
                                     "is the server running?") from e
                time.sleep(0.2)
            except InvalidStatus as e:
                code = e.response.status_code
                hint = " (wrong or missing API key: api_key_env)" if code in (401, 403) else ""
                raise self._fail(f"the server refused the connection: HTTP {code}{hint}") from e
            except (OSError, WebSocketException, TimeoutError) as e:
                raise self._fail(f"cannot connect: {type(e).__name__}: {e}") from e
        self._ws = ws
        try:
            first = ws.recv(timeout=self.timeout)
        except Exception as e:
            raise self._fail(f"no metadata from the server: {type(e).__name__}: {e}") from e
        if isinstance(first, str):
            raise self._fail(f"the server sent an error instead of its metadata:\n{first}")
        try:
            meta = unpackb(first)
        except Exception as e:
            raise self._fail(f"unreadable metadata: {type(e).__name__}: {e}") from e
        self.metadata = meta if isinstance(meta, dict) else {}
        ad = self.metadata.get("action_dim")
        if ad is not None and int(ad) != ACTION_DIM:
            raise self._fail(f"the server's actions are {int(ad)}-d (metadata action_dim), ectlab's are "
                             f"{ACTION_DIM}-d (6-d end-effector delta + gripper)")
        wanted = (self.metadata.get("ectlab") or {}).get("keys") if isinstance(self.metadata.get("ectlab"), dict) \
            else None
        if wanted:
            missing = sorted(set(wanted) - set(self.keymap.keys))
            if missing:
                raise self._fail(f"the server reads the key(s) {missing}, which the key map {self.keymap.to_json()} "
                                 "does not send")
        return self.metadata

    def close(self) -> None:
        ws, self._ws = self._ws, None
        if ws is not None:
            try:
                ws.close()
            except Exception:
                pass

    def __del__(self):
        self.close()

    @property
    def _ectlab(self) -> dict:
        e = (self.metadata or {}).get("ectlab")
        return e if isinstance(e, dict) else {}

    def mode(self) -> str:
        """The request mode in use (``auto`` resolved against the server's metadata)."""
        self.connect()
        offered = bool(self._ectlab.get("batch"))
        if self.requests == "batched" and not offered:
            raise self._fail("requests='batched' but the server does not offer batches (metadata ectlab.batch)")
        if self.requests == "auto":
            return "batched" if offered else "pipelined"
        return self.requests

    def _check_image_size(self, size: int, where: str | None = None) -> None:
        want = (self.metadata or {}).get("image_size")
        if want is not None and int(want) != int(size):
            raise self._fail(f"the server expects {int(want)} px images (metadata image_size), the episodes render "
                             f"{int(size)} px: render the episodes at {int(want)} px (sim.image_size) or serve a "
                             f"policy made for {int(size)} px", where)

    # ------------------------------------------------------------------ policy interface
    def reset(self, episodes) -> None:
        """Connect and check the episodes' image size against the server's metadata."""
        self.connect()
        for s in sorted({int(e.image_size) for e in episodes}):
            self._check_image_size(s)

    def act(self, obs: dict, texts: list[str], keys=None) -> np.ndarray:
        self.connect()
        b = len(texts)
        where = [(f"episode {keys[j][0]}, step {keys[j][1]}" if keys else f"row {j}") for j in range(b)]
        cam = next((v for v in self.keymap.keys.values() if isinstance(v, str) and v in obs), None)
        if cam is not None:
            self._check_image_size(np.asarray(obs[cam]).shape[1], where[0])
        try:
            mode = self.mode()
            msgs = self.keymap.encode(obs, texts, batched=mode == "batched")
        except WireError as e:
            raise self._fail(str(e), where[0]) from e
        with_keys = bool(self._ectlab.get("episode_keys")) and keys is not None
        t0 = time.perf_counter()
        if mode == "batched":
            if with_keys:
                msgs[EPISODE_KEY] = [str(k[0]) for k in keys]
                msgs[CHUNK_KEY] = [int(k[1]) for k in keys]
            chunks = self._check(self._roundtrip([msgs], [where[0] + (f" (batch of {b})" if b > 1 else "")])[0],
                                 where, batch=b)
            self.stats["requests"] += 1
        else:
            if with_keys:
                for m, k in zip(msgs, keys):
                    m[EPISODE_KEY], m[CHUNK_KEY] = str(k[0]), int(k[1])
            replies = self._roundtrip(msgs, where, window=self.max_in_flight if mode == "pipelined" else 1)
            rows = [self._check(r, [w])[0] for r, w in zip(replies, where)]
            lengths = {len(r) for r in rows}
            if len(lengths) > 1:
                raise self._fail(f"chunks of different lengths {sorted(lengths)} in one lockstep batch", where[0])
            chunks = np.stack(rows)
            self.stats["requests"] += b
        self.stats["rows"] += b
        self.stats["seconds"] += time.perf_counter() - t0
        return chunks

    # ------------------------------------------------------------------ transport
    def _roundtrip(self, msgs: list, where: list[str], window: int = 1) -> list:
        from websockets.exceptions import ConnectionClosed
        ws = self._ws
        replies: list = []
        sent = cur = 0
        try:
            while len(replies) < len(msgs):
                while sent < len(msgs) and sent - len(replies) < window:
                    cur = sent
                    ws.send(packb(msgs[sent]))
                    sent += 1
                cur = len(replies)
                try:
                    data = ws.recv(timeout=self.timeout)
                except TimeoutError:
                    raise self._fail(f"no reply within {self.timeout:g} s (timeout)", where[cur]) from None
                if isinstance(data, str):
                    raise self._fail(f"the server answered with an error:\n{data.rstrip()}", where[cur])
                replies.append(data)
        except ConnectionClosed as e:
            rc = e.rcvd
            if rc is None:          # the socket dropped: a killed server process, a network failure
                raise self._fail("the connection was lost mid-episode (no close frame: the server process died or "
                                 "the network failed)", where[min(cur, len(where) - 1)]) from None
            why = f"code {rc.code}" + (f", {rc.reason!r}" if rc.reason else "")
            if rc.code == 1009:
                why += "; the message is over the server's size limit (python -m ectlab.eval.serve --max-size)"
            raise self._fail(f"the server closed the connection mid-episode ({why})", where[min(cur, len(where) - 1)]) \
                from None
        except OSError as e:
            raise self._fail(f"the connection was lost mid-episode ({type(e).__name__}: {e}; the server process died "
                             "or the network failed)", where[min(cur, len(where) - 1)]) from None
        return replies

    def _check(self, data: bytes, where: list[str], batch: int | None = None) -> np.ndarray:
        """A reply -> float64 chunks (B, H, 7), or an error naming the row."""
        try:
            msg = unpackb(data)
        except Exception as e:
            raise self._fail(f"unreadable reply: {type(e).__name__}: {e}", where[0]) from None
        if not isinstance(msg, dict) or self.action_key not in msg:
            got = sorted(msg) if isinstance(msg, dict) else type(msg).__name__
            raise self._fail(f"the reply has no {self.action_key!r} (got {got})", where[0])
        try:
            a = np.asarray(msg[self.action_key], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise self._fail(f"{self.action_key!r} is not a numeric array: {e}", where[0]) from None
        want = "(H, 7)" if batch is None else f"({batch}, H, 7)"
        a = a[None] if batch is None and a.ndim == 2 else a
        if a.ndim != 3 or a.shape[0] != len(where) or a.shape[1] < 1 or a.shape[2] != ACTION_DIM:
            shape = tuple(np.asarray(msg[self.action_key]).shape)
            raise self._fail(f"a chunk of shape {shape}, expected {want} (7: 6-d end-effector delta + gripper)",
                             where[0])
        bad = ~np.isfinite(a).all(axis=(1, 2))
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise self._fail("a chunk with non-finite values (NaN or inf)", where[j])
        return a


def remote_policy(url: str, keys: Mapping | None = None, **options) -> RemotePolicy:
    """Factory of :class:`RemotePolicy` (``ectlab.eval.remote:remote_policy``)."""
    return RemotePolicy(url, keys, **options)


REMOTE_OPTIONS = ("action_key", "timeout", "connect_timeout", "api_key_env", "requests", "max_in_flight", "max_size")


def remote_spec(entry: Mapping) -> tuple[str, dict]:
    """A config entry ``{name, remote, keys?, <options>}`` -> ``(factory, kwargs)``."""
    kw = {"url": entry["remote"]}
    if entry.get("keys") is not None:
        kw["keys"] = dict(entry["keys"])
    kw.update({k: entry[k] for k in REMOTE_OPTIONS if entry.get(k) is not None})
    return "ectlab.eval.remote:remote_policy", kw
