"""In-memory demonstration dataset (robomimic / LIBERO HDF5 layout).

Every selected demo is read once, fully, into contiguous tensors (images stay uint8):

==================  ======================  ===========================================
attribute           shape / dtype           content
==================  ======================  ===========================================
``agentview``       (N, H, W, 3) uint8      ``obs/agentview_rgb`` of every timestep
``wrist``           (N, H, W, 3) uint8      ``obs/eye_in_hand_rgb``
``proprio``         (N, 14) float32         ee_pos, ee_quat, gripper_qpos, joint_pos
``actions``         (N, A) float32          ``actions``
``chunk_index``     (N, Hc) int64           global row of step k of example n's chunk
``chunk_mask``      (N, Hc) bool            True where step k is a real (not padded) step
``example_demo``    (N,) int64              demo of each example (index into ``demos``)
``example_t``       (N,) int64              timestep of each example inside its demo
``lang_table``      (n_instr, 384) float32  frozen instruction embeddings
==================  ======================  ===========================================

N is the total number of timesteps; every timestep is one example.  The action chunk
of example (demo, t) is ``actions[t : t + Hc]``, padded past the end of the demo by
repeating the demo's last action (openpi / LeRobot convention).  Padded steps are kept
in the loss by default (they teach the policy to hold the final command); the policy's
``mask_padded`` option drops them using ``action_mask``.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import h5py
import numpy as np
import torch

from ..io import as_str as _attr_str
from ..io import demo_names as _sorted_demo_names
from ..io import demo_sort_key, open_demo_file  # noqa: F401 (demo_sort_key re-exported)
from ..policy.config import CAMERA_KEYS, PROPRIO_KEYS
from ..policy.normalization import NormStats
from .augment import camera_dropout, color_jitter, random_shift


def _open_demo(path):
    """A demo or counterpart file, read-only; a missing or corrupt one raises DemoFileError naming it."""
    return open_demo_file(path)


@dataclass(frozen=True)
class DemoInfo:
    """One loaded demo: its file (as given), name, instruction, and rows [start, start + length)."""

    file: str
    name: str
    instruction: str
    suite: str
    task: str
    start: int
    length: int


def path_key(path: str | os.PathLike) -> str:
    """Canonical form of a file path used to match pair-index rows with loaded files."""
    return os.path.realpath(os.fspath(path))


class DemoDataset:
    """All timesteps of the selected demos, in memory (see module docstring).

    Args:
        paths: HDF5 demo files.  A file may be listed more than once; its selections merge.
        demo_names: optional list aligned with ``paths``; entry ``None`` = every demo of that
            file, otherwise the demo group names (``demo_3``) to load.
        horizon: action-chunk length Hc.
        embeddings: {instruction text: (384,) vector}; must cover every instruction.  If
            ``None``, ``embed_fn`` (default :func:`ectlab.language.embeddings.embed_texts`) is called on
            the unique instructions.
    """

    def __init__(self, paths: Sequence[str | os.PathLike], demo_names: Sequence[Sequence[str] | None] | None = None,
                 horizon: int = 16, embeddings: Mapping[str, np.ndarray] | None = None,
                 embed_fn: Callable[[list[str]], np.ndarray] | None = None) -> None:
        paths = [os.fspath(p) for p in paths]
        if demo_names is not None and len(demo_names) != len(paths):
            raise ValueError(f"demo_names has {len(demo_names)} entries for {len(paths)} paths")
        self.horizon = int(horizon)
        # ---- merge selections per file (first-occurrence order), None = all demos
        order: list[str] = []
        shown: dict[str, str] = {}
        sel: dict[str, set[str] | None] = {}
        for i, p in enumerate(paths):
            k = path_key(p)
            names = None if demo_names is None else demo_names[i]
            if k not in sel:
                order.append(k)
                shown[k] = p
                sel[k] = None if names is None else set(names)
            elif sel[k] is not None:
                sel[k] = None if names is None else sel[k] | set(names)
        # ---- pass 1: metadata and sizes
        plan: list[tuple[str, str, str, str, str, int]] = []   # (file, name, instr, suite, task, T)
        img_shape = None
        self.file_attrs: dict[str, dict] = {}
        for k in order:
            with _open_demo(k) as f:
                if "data" not in f:
                    raise ValueError(f"{shown[k]}: no 'data' group (not a demo file)")
                fa = {a: _attr_str(f.attrs[a]) for a in ("suite", "task", "instruction", "env_args") if a in f.attrs}
                self.file_attrs[k] = fa
                avail = _sorted_demo_names(f)
                want = avail if sel[k] is None else sorted(sel[k], key=demo_sort_key)
                missing = [n for n in want if n not in f["data"]]
                if missing:
                    raise KeyError(f"{shown[k]}: demos not found: {missing[:5]}{'...' if len(missing) > 5 else ''}")
                for n in want:
                    g = f["data"][n]
                    T = int(g.attrs["num_samples"]) if "num_samples" in g.attrs else int(g["actions"].shape[0])
                    if T < 1:
                        continue
                    shp = tuple(g["obs"][CAMERA_KEYS[0]].shape[1:])
                    if img_shape is None:
                        img_shape = shp
                    elif shp != img_shape:
                        raise ValueError(f"{shown[k]}/{n}: image shape {shp} differs from {img_shape}")
                    instr = _attr_str(g.attrs.get("instruction", fa.get("instruction", "")))
                    plan.append((k, n, instr, _attr_str(g.attrs.get("suite", fa.get("suite", ""))),
                                 _attr_str(g.attrs.get("task", fa.get("task", ""))), T))
        if not plan:
            raise ValueError("no demos selected")
        n_total = sum(p[-1] for p in plan)
        self.image_shape = img_shape
        adim = None
        # ---- pass 2: read straight into preallocated tensors
        self.agentview = torch.empty((n_total, *img_shape), dtype=torch.uint8)
        self.wrist = torch.empty((n_total, *img_shape), dtype=torch.uint8)
        self.proprio = torch.empty((n_total, 14), dtype=torch.float32)
        demos: list[DemoInfo] = []
        acts: list[np.ndarray] = []
        row = 0
        by_file: dict[str, list[tuple]] = {}
        for p in plan:
            by_file.setdefault(p[0], []).append(p)
        for k in order:
            if k not in by_file:
                continue
            with _open_demo(k) as f:
                for (_, n, instr, suite, task, T) in by_file[k]:
                    g = f["data"][n]
                    for key, dst in zip(CAMERA_KEYS, (self.agentview, self.wrist)):
                        g["obs"][key].read_direct(dst[row:row + T].numpy())
                    self.proprio[row:row + T] = torch.from_numpy(np.concatenate(
                        [np.asarray(g["obs"][pk][()], dtype=np.float32).reshape(T, -1) for pk in PROPRIO_KEYS], 1))
                    a = np.asarray(g["actions"][()], dtype=np.float32)
                    if adim is None:
                        adim = a.shape[1]
                    acts.append(a)
                    demos.append(DemoInfo(shown[k], n, instr, suite, task, row, T))
                    row += T
        self.actions = torch.from_numpy(np.concatenate(acts, 0))
        self.demos = demos
        self._demo_lookup = {(path_key(d.file), d.name): i for i, d in enumerate(demos)}
        self._basename_lookup: dict[tuple[str, str], list[int]] = {}
        for i, d in enumerate(demos):
            self._basename_lookup.setdefault((os.path.basename(d.file), d.name), []).append(i)
        # ---- example indices and chunks
        starts = np.array([d.start for d in demos], dtype=np.int64)
        lengths = np.array([d.length for d in demos], dtype=np.int64)
        self.demo_start, self.demo_length = starts, lengths
        ex_demo = np.repeat(np.arange(len(demos)), lengths)
        ex_t = np.arange(n_total) - starts[ex_demo]
        self.example_demo = torch.from_numpy(ex_demo)
        self.example_t = torch.from_numpy(ex_t)
        steps = ex_t[:, None] + np.arange(self.horizon)[None, :]                     # (N, Hc)
        last = (lengths[ex_demo] - 1)[:, None]
        self.chunk_mask = torch.from_numpy(steps <= last)
        self.chunk_index = torch.from_numpy(starts[ex_demo][:, None] + np.minimum(steps, last))
        # ---- language
        self.instructions = sorted({d.instruction for d in demos})
        instr_id = {s: i for i, s in enumerate(self.instructions)}
        if embeddings is None:
            if embed_fn is None:
                from ..language.embeddings import embed_texts as embed_fn
            table = np.asarray(embed_fn(list(self.instructions)), dtype=np.float32)
        else:
            missing = [s for s in self.instructions if s not in embeddings]
            if missing:
                raise KeyError(f"no embedding for instructions: {missing}")
            table = np.stack([np.asarray(embeddings[s], dtype=np.float32) for s in self.instructions])
        self.lang_table = torch.from_numpy(np.ascontiguousarray(table))
        self.demo_instruction = torch.tensor([instr_id[d.instruction] for d in demos], dtype=torch.long)
        self.example_instruction = self.demo_instruction[self.example_demo]

    # ------------------------------------------------------------------ lookup
    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def num_demos(self) -> int:
        return len(self.demos)

    def demo_index(self, file: str | os.PathLike, name: str) -> int:
        """Index of a loaded demo by (file path, demo name).

        Paths are matched by ``realpath``; a path that does not exist on disk (e.g. written
        relative to another directory) falls back to the file basename when exactly one
        loaded file has that basename.  Raises ``KeyError`` otherwise.
        """
        i = self._demo_lookup.get((path_key(file), name))
        if i is not None:
            return i
        if os.path.exists(file):
            raise KeyError(f"demo {name} of {file} is not loaded")
        cand = self._basename_lookup.get((os.path.basename(os.fspath(file)), name), [])
        if len(cand) == 1:
            return cand[0]
        raise KeyError(f"demo {name} of {file} is not loaded" + (" (ambiguous basename)" if cand else ""))

    def has_demo(self, file: str | os.PathLike, name: str) -> bool:
        try:
            self.demo_index(file, name)
            return True
        except KeyError:
            return False

    def example_index(self, demo: int, t: int | np.ndarray) -> int | np.ndarray:
        """Global row of timestep ``t`` of demo ``demo``."""
        return self.demo_start[demo] + t

    def examples_of(self, demos: Sequence[int]) -> np.ndarray:
        """All example rows of the given demo indices, (n,) int64 (in demo order)."""
        if len(demos) == 0:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([np.arange(self.demo_start[d], self.demo_start[d] + self.demo_length[d])
                               for d in demos]).astype(np.int64)

    def norm_stats(self) -> NormStats:
        """Action min/max and proprio mean/std over every loaded timestep."""
        return NormStats.from_arrays(self.actions.numpy(), self.proprio.numpy())

    # ------------------------------------------------------------------ batches
    def get_batch(self, indices: np.ndarray | torch.Tensor, generator: torch.Generator | None = None,
                  shift_pad: int = 0, color_strength: float = 0.0,
                  wrist_dropout: float = 0.0, agent_dropout: float = 0.0) -> dict[str, torch.Tensor]:
        """Batch dict for example rows ``indices`` (B,) (see :mod:`ectlab.policy.base` for keys).

        ``shift_pad > 0`` applies :func:`~ectlab.training.augment.random_shift` to each camera,
        offsets drawn independently per example and camera from ``generator``;
        ``color_strength > 0`` then applies :func:`~ectlab.training.augment.color_jitter`
        (one draw per example, the same for both cameras' scene) and ``wrist_dropout > 0``
        blanks the wrist image of that share of examples, ``agent_dropout > 0`` the agent view
        (the unconditional branch of classifier-free guidance).  Draws happen only for enabled
        augmentations, so a config without them consumes the generator as before.
        Extra keys: ``index`` (B,) rows, ``instruction_id`` (B,).
        """
        idx = torch.as_tensor(np.asarray(indices), dtype=torch.long)
        av = self.agentview.index_select(0, idx)
        wr = self.wrist.index_select(0, idx)
        if shift_pad > 0:
            av = random_shift(av, shift_pad, generator)
            wr = random_shift(wr, shift_pad, generator)
        if color_strength > 0:
            g_state = None if generator is None else generator.get_state()
            av = color_jitter(av, color_strength, generator)
            if generator is not None:            # same photometric draw for the wrist view
                generator.set_state(g_state)
            wr = color_jitter(wr, color_strength, generator)
        if wrist_dropout > 0:
            wr = camera_dropout(wr, wrist_dropout, generator)
        if agent_dropout > 0:
            av = camera_dropout(av, agent_dropout, generator)
        chunk = self.chunk_index.index_select(0, idx)                               # (B, Hc)
        instr = self.example_instruction.index_select(0, idx)
        return {
            CAMERA_KEYS[0]: av,
            CAMERA_KEYS[1]: wr,
            "proprio": self.proprio.index_select(0, idx),
            "lang_emb": self.lang_table.index_select(0, instr),
            "actions": self.actions[chunk],                                         # (B, Hc, A)
            "action_mask": self.chunk_mask.index_select(0, idx),
            "index": idx,
            "instruction_id": instr,
        }

    def env_args(self) -> dict:
        """``env_args`` of the first loaded file (JSON-decoded), or {}."""
        for fa in self.file_attrs.values():
            if "env_args" in fa:
                try:
                    return json.loads(fa["env_args"])
                except json.JSONDecodeError:
                    return {}
        return {}


def batch_to(batch: dict[str, torch.Tensor], device: torch.device | str) -> dict[str, torch.Tensor]:
    """Move every tensor of a batch to ``device`` (non-blocking where possible)."""
    if torch.device(device).type == "cpu":
        return batch
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}
