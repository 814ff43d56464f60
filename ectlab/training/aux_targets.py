"""Privileged training labels for the auxiliary head (``PolicyConfig.aux_head``).

``grasp_place``: per demo, the TCP position (x, y, z) where the gripper command first
closes (the grasp) and where it next opens again (the release), read from the demo's own
proprio (``ee_pos``) and actions (gripper channel, closed > 0).  A demo that never closes
the gripper (a push) uses the TCP position farthest from its start as the grasp point;
one that never re-opens uses its last position as the release.  These are the branch
decisions of a pick-and-place (which object, which destination, where), so a head that
predicts them from the observation tokens at t = 0 must read the layout from the scene.
They come from the recorded demonstration, are used only in the training loss, and are
never a policy input.
"""
from __future__ import annotations

import numpy as np

GRIPPER_CHANNEL = 6      # actions[..., 6]: gripper command, +1 closed / -1 open
EE_POS = slice(0, 3)     # proprio[..., 0:3]: TCP position


def grasp_place(proprio: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """One demo: proprio (T, 14), actions (T, A) -> (6,) grasp xyz, release xyz."""
    pos = np.asarray(proprio, dtype=np.float64)[:, EE_POS]
    closed = np.asarray(actions)[:, GRIPPER_CHANNEL] > 0
    if closed.any():
        g = int(np.argmax(closed))
        after = np.nonzero(~closed[g:])[0]
        r = g + int(after[0]) if after.size else len(pos) - 1
    else:
        g = int(np.argmax(np.linalg.norm(pos - pos[0], axis=1)))
        r = len(pos) - 1
    return np.concatenate([pos[g], pos[r]])


def demo_targets(dataset, kind: str) -> np.ndarray:
    """(n_demos, aux_dim) raw targets of every loaded demo of a :class:`DemoDataset`."""
    if kind != "grasp_place":
        raise ValueError(f"unknown auxiliary target {kind!r}")
    prop, act = dataset.proprio.numpy(), dataset.actions.numpy()
    return np.stack([grasp_place(prop[d.start:d.start + d.length], act[d.start:d.start + d.length])
                     for d in dataset.demos])


def normalized_example_targets(dataset, kind: str):
    """(N, aux_dim) float32 tensor: each example's demo target, z-scored over the demos."""
    import torch
    y = demo_targets(dataset, kind)
    y = (y - y.mean(0)) / (y.std(0) + 1e-6)
    return torch.from_numpy(y.astype(np.float32))[dataset.example_demo]
