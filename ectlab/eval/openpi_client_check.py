"""Drive a policy server with openpi's own client (``openpi-client`` on PyPI), the way
openpi's LIBERO example does: ``WebsocketClientPolicy(host, port)``, the server's metadata,
then one ``infer(obs)`` per observation.  A plain script for a separate environment
(openpi-client pins numpy < 2, so it does not import ectlab)::

    python3 -m venv /work/openpi_venv && /work/openpi_venv/bin/pip install openpi-client==0.1.2 typing_extensions
    python -m ectlab.eval.serve --policy ectlab.eval.external:oracle_policy --episodes ... --port 8000 &
    /work/openpi_venv/bin/python -P ectlab/eval/openpi_client_check.py --port 8000 --n 3

Observations carry the key names of ectlab's default key map (openpi's LIBERO names):
``observation/image`` and ``observation/wrist_image`` (S, S, 3) uint8, ``observation/state``
(14,) float32 (ee_pos, ee_quat, gripper_qpos, joint_pos) and ``prompt``.  They come from
``--obs FILE.npz`` (arrays ``image`` (N, S, S, 3), ``wrist_image``, ``state`` (N, 14),
``prompt`` (N,) str) or, without it, ``--n`` random ones at ``--size`` px.  Prints one JSON
object to stdout: ``metadata``, ``actions`` (N lists of (H, A)), their ``dtype``,
``server_timing`` and the client's versions.  ``-P`` keeps this folder off ``sys.path``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys


def _jsonable(x):
    import numpy as np
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, bytes):
        return x.decode(errors="replace")
    return x


def observations(args):
    import numpy as np
    if args.obs:
        z = np.load(args.obs)
        n = len(z["state"])
        return [{"observation/image": np.ascontiguousarray(z["image"][i]),
                 "observation/wrist_image": np.ascontiguousarray(z["wrist_image"][i]),
                 "observation/state": np.ascontiguousarray(z["state"][i], dtype=np.float32),
                 "prompt": str(z["prompt"][i])} for i in range(n)]
    rng = np.random.default_rng(args.seed)
    s = args.size
    return [{"observation/image": rng.integers(0, 256, (s, s, 3), dtype=np.uint8),
             "observation/wrist_image": rng.integers(0, 256, (s, s, 3), dtype=np.uint8),
             "observation/state": rng.normal(size=14).astype(np.float32),
             "prompt": "put the bowl on the plate"} for _ in range(args.n)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--api-key-env", default=None, help="send 'Authorization: Api-Key $NAME'")
    ap.add_argument("--obs", default=None, help="npz of observations (module docstring)")
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if "ectlab" in sys.modules:
        raise SystemExit("openpi_client_check must run without ectlab")
    from importlib.metadata import version

    import numpy as np
    from openpi_client import websocket_client_policy as wcp
    api_key = os.environ[a.api_key_env] if a.api_key_env else None
    client = wcp.WebsocketClientPolicy(a.host, a.port, api_key=api_key)
    meta = client.get_server_metadata()
    actions, timing, dtypes = [], [], set()
    for obs in observations(a):
        out = client.infer(obs)
        chunk = np.asarray(out["actions"])
        dtypes.add(chunk.dtype.str)
        actions.append(chunk.tolist())
        timing.append(_jsonable(out.get("server_timing")))
    json.dump({"metadata": _jsonable(meta), "actions": actions, "dtype": sorted(dtypes), "server_timing": timing,
               "versions": {p: version(p) for p in ("openpi-client", "numpy", "websockets", "msgpack")}},
              sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
