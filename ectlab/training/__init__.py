"""Training: in-memory demo dataset, samplers for standard / ECT data / ECT loss,
natural pairs (original data + ECT loss), the ECT pair loss, the training loop with
bit-exact CPU resume, and nested subsets."""
from __future__ import annotations

import os as _os
import sys as _sys

# On a shared 2-core machine (e.g. ``snakemake -j2``), OpenMP worker threads that
# spin-wait make a 2-thread training step >10x slower whenever another process is
# busy; passive waiting avoids that.  It only takes effect if set before torch
# loads its OpenMP runtime, hence here, and never overrides a user's setting.
if "torch" not in _sys.modules:
    _os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .augment import random_shift
from .config import MODES, PAIRED_MODES, TrainConfig, debug_config
from .dataset import DemoDataset, DemoInfo, batch_to
from .losses import LossOutput, ect_pair_loss, standard_loss
from .samplers import IndependentSampler, PairSampler, aligned_timestep, read_pair_index
from .natural_pairs import build_natural_pairs, linear_time_warp, write_natural_pairs
from .subsets import nested_subsets
from .checkpoint import load_checkpoint, load_policy, save_checkpoint
from .data import TrainingData, build_training_data
from .train import EMA, lr_factor, train, train_step

__all__ = ["random_shift", "MODES", "PAIRED_MODES", "TrainConfig", "debug_config", "DemoDataset", "DemoInfo",
           "batch_to", "LossOutput", "ect_pair_loss", "standard_loss", "IndependentSampler", "PairSampler",
           "aligned_timestep", "read_pair_index", "build_natural_pairs", "linear_time_warp", "write_natural_pairs",
           "nested_subsets", "EMA", "TrainingData", "build_training_data", "load_checkpoint", "load_policy",
           "lr_factor", "save_checkpoint", "train", "train_step"]
