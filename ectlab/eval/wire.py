"""The wire format of remote policies (openpi's websocket protocol), shared by the client
(:mod:`ectlab.eval.remote`) and the server (:mod:`ectlab.eval.serve`).

Protocol (as openpi's ``WebsocketPolicyServer`` / ``WebsocketClientPolicy`` speak it):

1. the client opens a websocket (optional header ``Authorization: Api-Key <key>``);
2. the server sends its metadata (a msgpack map) first;
3. per request the client sends one observation map and receives ``{"actions": (H, A)}``;
   a server that fails sends the error as a *text* frame and closes the connection.

Messages are msgpack with one extension for numpy (:func:`packb` / :func:`unpackb`): an
ndarray travels as the map ``{b"__ndarray__": True, b"data": <raw bytes>, b"dtype":
<dtype.str>, b"shape": [...]}`` and a numpy scalar as ``{b"__npgeneric__": True, b"data":
<item>, b"dtype": <dtype.str>}``; object, void and complex dtypes are refused both ways.

ectlab's own extensions (used only when the server's metadata offers them, so an openpi
server sees exactly its LIBERO client's messages): ``"ectlab/episode"`` / ``"ectlab/chunk"``
(the episode key and chunk index of the row, what :class:`ectlab.eval.FlowPolicyAdapter`
and the reference policies seed and plan by) and ``"ectlab/batch": B`` (every field carries a
leading batch dimension, ``prompt`` is a list, the reply is ``(B, H, A)``).

The key map (:class:`KeyMap`) says which server key carries what: a camera
(``agentview_rgb`` / ``eye_in_hand_rgb``, (S, S, 3) uint8), the instruction
(``"instruction"``, a string), or a list of proprio parts concatenated into one float32
vector (``ee_pos`` 3, ``ee_quat`` 4, ``gripper_qpos`` 1, ``joint_pos`` 6).  The default is
the names of openpi's LIBERO example with ectlab's 14-d state (the LeRobot export's
``observation.state``).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import msgpack
import numpy as np

CAMERAS = ("agentview_rgb", "eye_in_hand_rgb")
PROPRIO = {"ee_pos": 3, "ee_quat": 4, "gripper_qpos": 1, "joint_pos": 6}
INSTRUCTION = "instruction"

DEFAULT_KEYS = {
    "observation/image": "agentview_rgb",
    "observation/wrist_image": "eye_in_hand_rgb",
    "observation/state": ["ee_pos", "ee_quat", "gripper_qpos", "joint_pos"],
    "prompt": "instruction",
}

EPISODE_KEY, CHUNK_KEY, BATCH_KEY = "ectlab/episode", "ectlab/chunk", "ectlab/batch"
PROTOCOL = 1                     # metadata["ectlab"]["protocol"] of ectlab.eval.serve


class WireError(ValueError):
    """A message or key map that does not follow the wire format."""


# ----------------------------------------------------------------------------- msgpack + numpy
_REFUSED_KINDS = ("O", "V", "c")


def _default(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in _REFUSED_KINDS:
            raise WireError(f"cannot send an array of dtype {obj.dtype}")
        return {b"__ndarray__": True, b"data": np.ascontiguousarray(obj).tobytes(), b"dtype": obj.dtype.str,
                b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        if obj.dtype.kind in _REFUSED_KINDS:
            raise WireError(f"cannot send a scalar of dtype {obj.dtype}")
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot pack {type(obj).__name__}")


def _get(obj: dict, name: str):
    return obj[name.encode()] if name.encode() in obj else obj[name]


def _object_hook(obj: dict):
    if b"__ndarray__" in obj or "__ndarray__" in obj:
        dtype = np.dtype(_get(obj, "dtype"))
        if dtype.kind in _REFUSED_KINDS:
            raise WireError(f"refusing an array of dtype {dtype}")
        shape = tuple(int(s) for s in _get(obj, "shape"))
        data = _get(obj, "data")
        if len(data) != int(np.prod(shape, dtype=np.int64)) * dtype.itemsize:
            raise WireError(f"array of shape {shape} and dtype {dtype} cannot hold {len(data)} bytes")
        return np.frombuffer(data, dtype=dtype).reshape(shape)
    if b"__npgeneric__" in obj or "__npgeneric__" in obj:
        dtype = np.dtype(_get(obj, "dtype"))
        if dtype.kind in _REFUSED_KINDS:
            raise WireError(f"refusing a scalar of dtype {dtype}")
        return dtype.type(_get(obj, "data"))
    return obj


def packb(obj) -> bytes:
    """msgpack bytes of ``obj`` (dicts, lists, str, numbers, numpy arrays and scalars)."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def unpackb(data: bytes):
    """The object :func:`packb` packed (arrays come back read-only, without a copy); bytes that
    are not such a message raise :class:`WireError` saying so (msgpack's own errors may have no
    text at all)."""
    try:
        return msgpack.unpackb(data, object_hook=_object_hook, raw=False)
    except WireError:
        raise
    except (ValueError, TypeError, KeyError, msgpack.UnpackException) as e:
        head = bytes(data[:8]) if isinstance(data, (bytes, bytearray, memoryview)) else None
        what = f"{len(data)} bytes, starting {head!r}" if head is not None else type(data).__name__
        raise WireError(f"not a msgpack message ({what}): {type(e).__name__}" + (f": {e}" if str(e) else "")) from e


# ----------------------------------------------------------------------------- key map
class KeyMap:
    """Server key -> what it carries (module docstring); ``keys=None`` is :data:`DEFAULT_KEYS`."""

    def __init__(self, keys: Mapping | None = None):
        keys = dict(DEFAULT_KEYS if keys is None else keys)
        if not keys:
            raise WireError("the key map is empty")
        self.keys: dict[str, str | tuple[str, ...]] = {}
        for k, v in keys.items():
            if not isinstance(k, str) or not k:
                raise WireError(f"server keys must be non-empty strings, got {k!r}")
            if isinstance(v, str) and v in CAMERAS + (INSTRUCTION,):
                self.keys[k] = v
            elif isinstance(v, str) and v in PROPRIO:
                self.keys[k] = (v,)
            elif isinstance(v, (list, tuple)) and v and all(isinstance(p, str) and p in PROPRIO for p in v):
                self.keys[k] = tuple(v)
            else:
                raise WireError(f"key map entry {k!r}: {v!r} is none of {list(CAMERAS)}, {INSTRUCTION!r} or a list "
                                f"of proprio parts {list(PROPRIO)}")
        if sum(v == INSTRUCTION for v in self.keys.values()) > 1:
            raise WireError("the key map names the instruction more than once")

    def __repr__(self) -> str:
        return f"KeyMap({self.to_json()!r})"

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.keys.items()}

    # client side: ectlab's batch -> server messages
    def encode(self, obs: Mapping[str, np.ndarray], texts: Sequence[str], rows=None, batched: bool = False):
        """One message per row (``rows``: indices, default all), or one batched message."""
        rows = list(range(len(texts))) if rows is None else list(rows)
        out = {}
        for k, v in self.keys.items():
            if v == INSTRUCTION:
                out[k] = [str(texts[j]) for j in rows]
            elif isinstance(v, tuple):
                missing = [p for p in v if p not in obs]
                if missing:
                    raise WireError(f"key map entry {k!r} needs {missing}, which the observation lacks")
                out[k] = np.concatenate([np.asarray(obs[p], dtype=np.float32).reshape(len(texts), -1)[rows]
                                         for p in v], axis=1)
            else:
                if v not in obs:
                    raise WireError(f"key map entry {k!r} needs {v!r}, which the observation lacks")
                out[k] = np.ascontiguousarray(np.asarray(obs[v])[rows])
        if batched:
            out[BATCH_KEY] = len(rows)
            return out
        return [{k: x[i] for k, x in out.items()} for i in range(len(rows))]

    # server side: a message -> ectlab's batch
    def decode(self, msg: Mapping) -> tuple[dict[str, np.ndarray], list[str], int, bool]:
        """``(obs, texts, B, batched)`` of one message (single messages get a batch of one)."""
        if not isinstance(msg, Mapping):
            raise WireError(f"an observation must be a map, got {type(msg).__name__}")
        batched = BATCH_KEY in msg
        b = msg[BATCH_KEY] if batched else 1
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b < 1:
            raise WireError(f"{BATCH_KEY!r} must be a positive whole number, got {b!r}")
        b = int(b)
        missing = [k for k in self.keys if k not in msg]
        if missing:
            raise WireError(f"the observation lacks the key(s) {missing} (it has {sorted(msg)})")
        obs: dict[str, np.ndarray] = {}
        texts = [""] * b
        for k, v in self.keys.items():
            x = msg[k]
            if v == INSTRUCTION:
                if batched and not (isinstance(x, (list, tuple)) or (isinstance(x, np.ndarray) and x.ndim == 1)):
                    # (a string would split into characters)
                    raise WireError(f"{k!r}: a batched request needs a list of {b} instructions, "
                                    f"got {type(x).__name__}")
                texts = [str(t) for t in (x if batched else [x])]
                if len(texts) != b:
                    raise WireError(f"{k!r}: {len(texts)} instructions for a batch of {b}")
                continue
            a = np.asarray(x)
            a = a if batched else a[None]
            if a.shape[0] != b:
                raise WireError(f"{k!r}: leading dimension {a.shape[0]} for a batch of {b}")
            if isinstance(v, tuple):
                dims = [PROPRIO[p] for p in v]
                a = a.reshape(b, -1)
                if a.shape[1] != sum(dims):
                    raise WireError(f"{k!r}: a {a.shape[1]}-d vector, the key map's {list(v)} make {sum(dims)}")
                if a.dtype.kind not in "biuf":
                    raise WireError(f"{k!r}: a state must be numeric, got dtype {a.dtype}")
                if not np.isfinite(a).all():   # a NaN state would come back as a chunk of NaN actions
                    rows = sorted({int(r) for r in np.argwhere(~np.isfinite(a))[:, 0]})
                    raise WireError(f"{k!r}: non-finite values (NaN or inf) in the state"
                                    + (f" of batch rows {rows}" if batched else ""))
                for p, part in zip(v, np.split(a.astype(np.float32), np.cumsum(dims)[:-1], axis=1)):
                    obs[p] = part
            else:
                if a.ndim != 4 or a.shape[-1] != 3 or a.dtype != np.uint8:
                    raise WireError(f"{k!r}: an image must be (S, S, 3) uint8, got {a.shape[1:]} {a.dtype}")
                obs[v] = np.array(a)              # a writable copy (torch warns on read-only buffers)
        return obs, texts, b, batched
