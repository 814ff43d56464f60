"""Serve a trained LeRobot policy (ACT; any policy with ``predict_action_chunk``) over ectlab's
wire protocol (openpi's websocket protocol), so ectlab's cells run on it through a
``remote:`` entry.  Runs in the LeRobot environment; from ectlab it imports only
``ectlab.eval.serve`` / ``ectlab.eval.wire`` (numpy, msgpack, websockets)::

    /work/lerobot_venv/bin/python examples/lerobot_act/serve_act.py \\
        outputs/act/checkpoints/last/pretrained_model --port 8765

The observation arrives as ectlab's arrays (the server's default key map: openpi's LIBERO
names carrying the agent view, the wrist view and the 14-d state of the LeRobot export);
the reply is the unnormalised action chunk (B, chunk_size, 7).
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))       # the repo root: ectlab.eval.serve
from ectlab.eval.serve import PolicyServer                            # noqa: E402

STATE = ("ee_pos", "ee_quat", "gripper_qpos", "joint_pos")            # the export's observation.state
CAMERAS = {"observation.images.agentview": "agentview_rgb", "observation.images.wrist": "eye_in_hand_rgb"}


class LeRobotChunkPolicy:
    """ectlab's policy interface (``act(obs, texts) -> (B, H, 7)``) around a LeRobot checkpoint."""

    def __init__(self, path: str, device: str = "cpu"):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        cfg = PreTrainedConfig.from_pretrained(path)
        cfg.device = device
        self.policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg).eval()
        self.pre, self.post = make_pre_post_processors(cfg, pretrained_path=path)
        self.cams = [k for k in cfg.input_features if k in CAMERAS]
        self.metadata = {"image_size": int(cfg.input_features[self.cams[0]].shape[1]),
                         "action_horizon": int(cfg.chunk_size), "lerobot_policy": cfg.type,
                         "action_dim": int(cfg.output_features["action"].shape[0])}

    @torch.no_grad()
    def act(self, obs: dict, texts: list) -> np.ndarray:
        batch = {k: torch.from_numpy(obs[CAMERAS[k]]).permute(0, 3, 1, 2).float() / 255 for k in self.cams}
        batch["observation.state"] = torch.from_numpy(np.concatenate([obs[k] for k in STATE], axis=1)).float()
        batch["task"] = list(texts)
        return self.post(self.policy.predict_action_chunk(self.pre(batch))).float().cpu().numpy()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a LeRobot pretrained_model directory")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8765)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--torch-threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.torch_threads)
    import logging
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    PolicyServer(LeRobotChunkPolicy(a.checkpoint, a.device), host=a.host, port=a.port,
                 name=f"lerobot:{a.checkpoint}").serve_forever()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
