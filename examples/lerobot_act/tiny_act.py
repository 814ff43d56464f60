"""Write an untrained, tiny LeRobot ACT checkpoint (config, weights, pre/post processors with
made-up normalisation stats) shaped like ectlab's LeRobot export: two S x S cameras, the
14-d state, 7-d actions.  For the opt-in test of ``serve_act.py``; runs in the LeRobot venv::

    /work/lerobot_venv/bin/python examples/lerobot_act/tiny_act.py OUT_DIR [--image-size 32] [--chunk 4]
"""
import argparse

import torch


def main(argv=None) -> int:
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--image-size", type=int, default=32)
    ap.add_argument("--chunk", type=int, default=4)
    a = ap.parse_args(argv)
    torch.manual_seed(0)
    s = a.image_size
    cams = ("observation.images.agentview", "observation.images.wrist")
    inputs = {c: PolicyFeature(type=FeatureType.VISUAL, shape=(3, s, s)) for c in cams}
    inputs["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(14,))
    cfg = ACTConfig(input_features=inputs, output_features={"action": PolicyFeature(type=FeatureType.ACTION,
                                                                                    shape=(7,))},
                    device="cpu", chunk_size=a.chunk, n_action_steps=a.chunk, pretrained_backbone_weights=None,
                    dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1, n_decoder_layers=1,
                    n_vae_encoder_layers=1, latent_dim=8, push_to_hub=False)
    stats = {c: {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)} for c in cams}
    stats["observation.state"] = {"mean": torch.zeros(14), "std": torch.ones(14)}
    stats["action"] = {"mean": torch.zeros(7), "std": torch.full((7,), 0.5)}
    policy = ACTPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(a.out)
    pre.save_pretrained(a.out)
    post.save_pretrained(a.out)
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
