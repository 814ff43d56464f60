"""Training configuration (a frozen dataclass; JSON round-trip via to_dict / from_dict)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from ..policy.config import PolicyConfig, reject_unknown_keys

MODES = ("standard", "ect_data", "ect_loss", "original_ect_loss")
PAIRED_MODES = ("ect_loss", "original_ect_loss")   # modes trained with the ECT pair loss
PAIR_SAMPLING = ("paper", "balanced")
PAIR_REDUCTION = ("sum", "mean")


@dataclass(frozen=True)
class TrainConfig:
    """One training run.  Paths are used as given (relative to the working directory)."""

    policy: PolicyConfig = field(default_factory=PolicyConfig)   # architecture and flow-matching settings
    mode: str = "standard"               # "standard" | "ect_data" | "ect_loss" (paper Sec. 5.1) | "original_ect_loss" (Sec. 5.3: originals only, ECT loss over natural pairs)
    original_files: tuple[str, ...] = ()  # HDF5 files of the original demonstrations (one per task)
    original_demos: tuple[tuple[str, ...] | None, ...] | None = None  # per original file: demo names to use (None = all), e.g. from nested_subsets
    heldout_demos: tuple[tuple[str, ...], ...] | None = None  # per original file: held-out demo names (validation split, never trained on); None = no validation
    validation_pairs: str | None = None  # pair index whose counterparts of held-out demos form the validation families (None: pair_index); Standard models are validated on them too
    validate_every: int = 0              # also validate (EMA weights) every this many updates; 0 = only at the end
    counterpart_files: tuple[str, ...] = ()  # ect_data without pair_index: every demo of these files joins the pool
    pair_index: str | None = None        # pair-index CSV; ect_loss pairs / ect_data counterparts whose source is a selected original; original_ect_loss: a natural pair index (ectlab.training.natural_pairs) among the selected originals
    embeddings: str | None = None        # save_embeddings() file of the instructions; None = embed with MiniLM at start
    steps: int = 30000                   # optimiser updates in total (the LR schedule spans exactly these)
    batch_size: int = 64                 # examples per update (ect_loss, original_ect_loss: batch_size / 2 pairs)
    lr: float = 3e-4                     # peak learning rate (after warm-up)
    final_lr_ratio: float = 0.1          # cosine decays to lr * final_lr_ratio at the last step (openpi: 0.1)
    warmup_steps: int = 1000             # linear warm-up from lr / warmup_steps to lr over this many updates
    weight_decay: float = 1e-4           # AdamW decoupled weight decay (matrices only; not biases, norms, position tables)
    betas: tuple[float, float] = (0.9, 0.95)  # AdamW betas (openpi)
    eps: float = 1e-8                    # AdamW epsilon
    grad_clip: float = 1.0               # max global gradient L2 norm (<= 0 disables)
    ema_decay: float = 0.99              # EMA of weights, effective decay min(ema_decay, (1+k)/(10+k)) at update k; 0 disables (openpi: 0.99)
    shift_pad: int = 4                   # random-shift augmentation: pad (replicate) + random crop, pixels; 0 disables
    color_jitter: float = 0.0            # colour / brightness / contrast augmentation strength (0 disables; see augment.color_jitter)
    wrist_dropout: float = 0.0           # probability of blanking the wrist image of a training example (0 disables)
    agent_dropout: float = 0.0           # probability of blanking the agent view of a training example (classifier-free
                                         # guidance's unconditional branch, see policy.guidance_weight; 0 disables)
    early_steps: int = 0                 # first-step focus: examples at timesteps t < early_steps of their demo ...
    early_weight: float = 1.0            # ... are drawn early_weight times as often (keyframe-focused imitation); 1 = off
    flow_draws: int = 1                  # (noise, time) draws per encoded observation: the prefix is encoded once and
                                         # the action model trained on K draws (loss: mean over the draws)
    aux_weight: float = 0.0              # weight of the auxiliary head's loss (policy.aux_head), added to the flow loss
    pair_sampling: str = "paper"         # paired modes: "paper" (a pair-index row ~ its source length: an original with
                                         # k counterparts is drawn k times as often) or "balanced" (every original family
                                         # at its ECT-data share, (1 + k) x its length, split over its k pairs)
    pair_transforms: tuple[str, ...] | None = None  # keep only counterparts of these transforms (None: all);
                                         # the per-construction diagnostic (paper Tab. object_transform_diagnostics)
    pair_reduction: str = "sum"          # paired modes: "sum" (the paper's L + L', 2x the per-example mean) or "mean"
    seed: int = 0                        # master seed: initialisation, sampler, noise / time / augmentation draws
    threads: int = 2                     # torch.set_num_threads
    device: str = "auto"                 # "auto" (CUDA if available), "cpu", "cuda", "cuda:1", ...
    checkpoint_every: int = 1000         # also write policy.pt every this many updates (0 = only at the end)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.mode in PAIRED_MODES and (self.batch_size % 2 or not self.pair_index):
            raise ValueError(f"{self.mode} needs an even batch_size and a pair_index")
        if self.mode == "original_ect_loss" and self.counterpart_files:
            raise ValueError("original_ect_loss trains on the original demos only; counterpart_files must be empty")
        if self.steps < 1 or self.batch_size < 1 or self.warmup_steps < 0:
            raise ValueError("steps and batch_size must be >= 1, warmup_steps >= 0")
        if not 0.0 <= self.wrist_dropout < 1.0 or self.color_jitter < 0:
            raise ValueError("wrist_dropout must be in [0, 1) and color_jitter >= 0")
        if not 0.0 <= self.agent_dropout < 1.0:
            raise ValueError("agent_dropout must be in [0, 1)")
        if self.early_steps < 0 or self.early_weight <= 0:
            raise ValueError("early_steps must be >= 0 and early_weight > 0")
        if self.flow_draws < 1:
            raise ValueError("flow_draws must be >= 1")
        if self.aux_weight < 0 or (self.aux_weight > 0 and self.policy.aux_head == "none"):
            raise ValueError("aux_weight must be >= 0, and > 0 only with a policy.aux_head")
        if self.pair_sampling not in PAIR_SAMPLING or self.pair_reduction not in PAIR_REDUCTION:
            raise ValueError(f"pair_sampling must be one of {PAIR_SAMPLING} and pair_reduction one of "
                             f"{PAIR_REDUCTION}; got {self.pair_sampling!r}, {self.pair_reduction!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError("ema_decay must be in [0, 1)")
        object.__setattr__(self, "original_files", tuple(str(p) for p in self.original_files))
        object.__setattr__(self, "counterpart_files", tuple(str(p) for p in self.counterpart_files))
        if self.original_demos is not None:
            if len(self.original_demos) != len(self.original_files):
                raise ValueError("original_demos must have one entry per original file")
            object.__setattr__(self, "original_demos",
                               tuple(None if d is None else tuple(str(n) for n in d) for d in self.original_demos))
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        if self.pair_transforms is not None:
            object.__setattr__(self, "pair_transforms", tuple(str(x) for x in self.pair_transforms))
        if self.heldout_demos is not None:
            if len(self.heldout_demos) != len(self.original_files):
                raise ValueError("heldout_demos must have one entry per original file")
            object.__setattr__(self, "heldout_demos", tuple(tuple(str(n) for n in d) for d in self.heldout_demos))
            if self.original_demos is not None:
                for f, tr, ho in zip(self.original_files, self.original_demos, self.heldout_demos):
                    leak = sorted(set(tr or ()) & set(ho))
                    if leak:
                        raise ValueError(f"{f}: held-out demos {leak} are also in the training selection")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["policy"] = self.policy.to_dict()
        return _lists(d)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        reject_unknown_keys(cls, d, "training config")
        d = dict(d)
        if "policy" in d and isinstance(d["policy"], dict):
            d["policy"] = PolicyConfig.from_dict(d["policy"])
        return cls(**d)

    def replace(self, **kw) -> "TrainConfig":
        return replace(self, **kw)


def _lists(x):
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_lists(v) for v in x]
    return x


def debug_config(**overrides) -> TrainConfig:
    """A tiny configuration for tests and smoke runs (32 px images, ~30k parameters, a few steps)."""
    pol = PolicyConfig(image_size=32, horizon=4, d_model=32, n_heads=2, mlp_ratio=2.0, n_prefix_layers=1,
                       n_action_layers=1, vision_stem=2, vision_channels=(8, 16), vision_groups=4, grid=2, num_inference_steps=3)
    if "policy" in overrides and isinstance(overrides["policy"], dict):
        overrides["policy"] = replace(pol, **overrides["policy"])
    base = dict(policy=pol, steps=10, batch_size=8, lr=1e-3, warmup_steps=2, checkpoint_every=0, threads=2,
                shift_pad=2, ema_decay=0.9)
    base.update(overrides)
    return TrainConfig(**base)
