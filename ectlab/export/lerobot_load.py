"""Load an ectlab LeRobot export with LeRobot itself and dump what a trainer would see.

Runs in a Python environment that has ``lerobot`` installed (LeRobot pins an older torch
than ectlab, so it cannot share ectlab's environment); it imports nothing from ectlab::

    /path/to/lerobot-venv/bin/python -P ectlab/export/lerobot_load.py EXPORT_DIR OUT.npz

(``-P``, Python >= 3.11: keep this folder off ``sys.path``, where ectlab's ``lerobot.py``
would shadow the ``lerobot`` package.)

Writes, for every episode, the ``observation.state`` and ``action`` of all its frames as
``LeRobotDataset.__getitem__`` returns them, the decoded camera frames (uint8, H x W x 3)
and the task text, plus a ``DataLoader`` batch shape and an action chunk fetched with
``delta_timestamps`` (16 steps).  ``tests/test_export_lerobot.py`` compares them with the
source HDF5 when ``ECTLAB_LEROBOT_PYTHON`` names such an interpreter.
"""
import json
import sys

import numpy as np


def main(root: str, out: str) -> int:
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id = "ectlab/export"
    ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    cams = list(ds.meta.camera_keys)
    arrays, meta = {}, {"version": ds.meta.info["codebase_version"], "num_episodes": ds.num_episodes,
                        "num_frames": len(ds), "cameras": cams, "tasks": {}}
    bounds = ds.meta.episodes
    for ep in range(ds.num_episodes):
        lo, hi = int(bounds["dataset_from_index"][ep]), int(bounds["dataset_to_index"][ep])
        items = [ds[i] for i in range(lo, hi)]
        arrays[f"ep{ep}_state"] = np.stack([it["observation.state"].numpy() for it in items])
        arrays[f"ep{ep}_action"] = np.stack([it["action"].numpy() for it in items])
        for c in cams:     # (3, H, W) float in [0, 1] -> (H, W, 3) uint8
            arrays[f"ep{ep}_{c}"] = np.stack([(it[c].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                                              for it in items])
        meta["tasks"][str(ep)] = items[0]["task"]
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)))
    meta["batch"] = {k: list(v.shape) for k, v in batch.items() if hasattr(v, "shape")}
    chunked = LeRobotDataset(repo_id, root=root, video_backend="pyav",
                             delta_timestamps={"action": [k / ds.fps for k in range(16)]})
    arrays["chunk0"] = chunked[0]["action"].numpy()
    np.savez(out, meta=np.array(json.dumps(meta)), **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
