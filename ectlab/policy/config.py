"""Architecture configuration of the flow-matching policies."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

ARCHS = ("prefix", "cross")

# Proprio layout (14-d): ee_pos (3), ee_quat (4), gripper_qpos (1), joint_pos (6).
PROPRIO_KEYS = ("ee_pos", "ee_quat", "gripper_qpos", "joint_pos")
PROPRIO_DIMS = (3, 4, 1, 6)
CAMERA_KEYS = ("agentview_rgb", "eye_in_hand_rgb")
# Proprio features the policy may read (``PolicyConfig.proprio_features``), each computed
# from the raw 14-d proprio: the four raw groups (z-scored) and ``ee_rot6d``, the first two
# columns of the TCP rotation matrix (Zhou et al. 2019; continuous, unlike the quaternion,
# whose sign flips for a top-down grasp where w is near 0).  Raw values are not normalised.
PROPRIO_FEATURES = {"ee_pos": 3, "ee_quat": 4, "gripper_qpos": 1, "joint_pos": 6, "ee_rot6d": 6}
# Auxiliary readout heads (``PolicyConfig.aux_head``) and the width of their targets.
AUX_HEADS = {"none": 0, "grasp_place": 6}


def reject_unknown_keys(cls, d: dict[str, Any], what: str) -> None:
    """Raise ValueError naming the keys of ``d`` that are not fields of the dataclass ``cls``
    (the check of every config ``from_dict``; ``what`` names the config in the message)."""
    unknown = set(d) - {f.name for f in fields(cls)}
    if unknown:
        raise ValueError(f"unknown {what} keys: {sorted(unknown)}")


@dataclass(frozen=True)
class PolicyConfig:
    """Everything that fixes the policy's parameters and its sampling procedure."""

    arch: str = "prefix"            # "prefix" (pi0.5-like prefix KV + action expert) or "cross" (GR00T-like DiT head)
    image_size: int = 64            # square input resolution H = W of both cameras (uint8 RGB)
    horizon: int = 16               # H: action-chunk length predicted per call
    action_dim: int = 7             # A: delta EEF pos (3), delta rot axis-angle (3), gripper (1)
    proprio_dim: int = 14           # ee_pos (3) + ee_quat (4) + gripper_qpos (1) + joint_pos (6)
    lang_dim: int = 384             # size of the frozen sentence embedding (all-MiniLM-L6-v2)
    d_model: int = 128              # D: token width everywhere (vision tokens, prefix, action expert / DiT)
    n_heads: int = 4                # attention heads (head dim = d_model / n_heads)
    mlp_ratio: float = 2.0          # hidden width of every transformer MLP = mlp_ratio * d_model
    n_prefix_layers: int = 2        # layers of the observation transformer (prefix encoder / backbone)
    n_action_layers: int = 2        # layers of the action expert (prefix) or DiT blocks (cross)
    vision_stem: int = 4            # first conv is a patchify conv with kernel = stride = vision_stem (ConvNeXt-style stem)
    vision_channels: tuple[int, ...] = (32, 64)  # conv widths: the stem, then one 3x3 stride-2 conv per further entry; each + GroupNorm + GELU
    vision_groups: int = 8          # GroupNorm groups in every conv stage
    grid: int = 4                   # G: each camera becomes a G x G grid of tokens (adaptive average pool)
    num_inference_steps: int = 10   # K: Euler steps from t=0 (noise) to t=1 (actions) at inference
    time_beta_alpha: float = 1.5    # training time t = s * (1 - u), u ~ Beta(alpha, 1) (openpi / GR00T)
    time_s: float = 0.999           # s: upper end of the training time range [0, s]
    mask_padded: bool = False       # if True, chunk steps past the end of a demo are excluded from the loss
    proprio_features: tuple[str, ...] = PROPRIO_KEYS  # what the proprio token reads (PROPRIO_FEATURES keys); () = no proprio token input
    vision_coords: bool = False     # CoordConv: append normalised (x, y) pixel-coordinate channels to every camera image
    vision_keypoints: bool = False  # spatial-softmax keypoints (robomimic / Diffusion Policy): the expected (x, y) of
                                    # every channel of the last conv map, projected to one extra token per camera
    aux_head: str = "none"          # auxiliary readout trained beside the flow loss, never an input: "none" or
                                    # "grasp_place" (the demo's grasp and release TCP positions, 6-d, from its own
                                    # proprio and gripper command; ectlab.training.aux_targets)
    guidance_weight: float = 1.0    # classifier-free guidance on the agent view at inference: v = v_u + w (v_c - v_u),
                                    # v_u decoded with the agent view blanked (train with agent_dropout > 0); 1 = off

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise ValueError(f"policy.arch must be one of {ARCHS}, got {self.arch!r}")
        if self.d_model % self.n_heads:
            raise ValueError(f"policy.d_model ({self.d_model}) must be divisible by n_heads ({self.n_heads})")
        if self.horizon < 1 or self.num_inference_steps < 1:
            raise ValueError("policy.horizon and policy.num_inference_steps must be >= 1")
        if self.vision_stem < 1 or self.image_size % self.vision_stem:
            raise ValueError("policy.image_size must be a multiple of policy.vision_stem")
        if self.vision_feature_size < self.grid:
            raise ValueError(f"vision feature map ({self.vision_feature_size}px) is smaller than grid ({self.grid})")
        if self.aux_head not in AUX_HEADS:
            raise ValueError(f"policy.aux_head must be one of {sorted(AUX_HEADS)}, got {self.aux_head!r}")
        if self.guidance_weight < 0:
            raise ValueError("policy.guidance_weight must be >= 0")
        if any(c % self.vision_groups for c in self.vision_channels):
            raise ValueError("every policy.vision_channels entry must be divisible by vision_groups")
        object.__setattr__(self, "vision_channels", tuple(int(c) for c in self.vision_channels))
        object.__setattr__(self, "proprio_features", tuple(str(k) for k in self.proprio_features))
        bad = [k for k in self.proprio_features if k not in PROPRIO_FEATURES]
        if bad or len(set(self.proprio_features)) != len(self.proprio_features):
            raise ValueError(f"policy.proprio_features must be distinct keys of {sorted(PROPRIO_FEATURES)}, "
                             f"got {list(self.proprio_features)}")

    @property
    def proprio_feature_dim(self) -> int:
        """Width of the proprio token's input (sum of the selected features' sizes)."""
        return sum(PROPRIO_FEATURES[k] for k in self.proprio_features)

    @property
    def vision_feature_size(self) -> int:
        """Side of the last conv feature map: image_size / stem, halved (ceil) per further stage."""
        size = self.image_size // self.vision_stem
        for _ in self.vision_channels[1:]:
            size = (size + 1) // 2
        return size

    @property
    def tokens_per_camera(self) -> int:
        """G*G grid tokens, plus one keypoint token with ``vision_keypoints``."""
        return self.grid * self.grid + int(self.vision_keypoints)

    @property
    def aux_dim(self) -> int:
        """Width of the auxiliary head's target (0: no head)."""
        return AUX_HEADS[self.aux_head]

    @property
    def num_prefix_tokens(self) -> int:
        """P = 2 cameras * tokens_per_camera image tokens + 1 language token + 1 proprio token."""
        return len(CAMERA_KEYS) * self.tokens_per_camera + 2

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["vision_channels"] = list(self.vision_channels)
        d["proprio_features"] = list(self.proprio_features)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PolicyConfig":
        reject_unknown_keys(cls, d, "policy config")
        d = dict(d)
        if "vision_channels" in d:
            d["vision_channels"] = tuple(d["vision_channels"])
        if "proprio_features" in d:
            d["proprio_features"] = tuple(d["proprio_features"])
        return cls(**d)
