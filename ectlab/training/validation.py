"""Offline validation of a policy on held-out demonstrations (no simulator).

A *validation set* is the held-out split of every task (``results/subsets/subsets.json``
key ``heldout``, never trained on) plus the kept counterparts of those held-out demos
(pair-index rows whose source is held out).  :func:`validate` reports:

* ``heldout_loss``      mean flow-matching loss on held-out original timesteps, with
                        noise and time drawn from a fixed seed (so two models or two
                        checkpoints see the same draws);
* ``chunk_mse`` / ``first_mse``  open-loop error of the decoded chunk: mean squared
                        error (raw action units) of the K-step Euler decode against the
                        recorded chunk, whole chunk / first action;
* ``branch_acc``        branch accuracy.  A *family* is one held-out original with its
                        kept counterparts (same instruction, mirrored / shifted scenes).
                        For every member and probe time t, the decoded chunk's summed
                        translation is compared with every member's recorded summed
                        translation of ``actions[t : t + H]``; the decode is correct when
                        the nearest is its own.  Also per transform
                        (``branch_acc_by_transform``; ``original`` for the source branch);
* ``image_follow``      image reliance: the same decodes with only the agent view
                        replaced by another member's (same t); the share whose nearest
                        recorded translation is that other member's (1 = the agent view
                        alone picks the branch, 0 = it is ignored); ``image_follow_t0``
                        the same at t = 0, where proprio is identical across branches;
* ``probe_cm``          vision probe: ridge regression (closed form) from the policy's
                        agent-view tokens at t = 0 to the planar (x, y) of every object
                        and fixture of the scene, fitted per task on the training demos'
                        (and their counterparts') first frames, evaluated on the
                        held-out families; mean Euclidean error in cm;
* ``branch_acc_t0``     the first-step choice: branch accuracy of the t = 0 decodes only
                        (the same decodes and nearest-translation rule as ``branch_acc``;
                        before the arm moves only the agent view tells the branches
                        apart), with its Wilson 95% interval ``branch_acc_t0_ci``
                        ``[lo, hi]``, per transform (``branch_acc_t0_by_transform``) and
                        the decode count ``n_branch_decodes_t0``;
* ``t0_*``              the noise-decided share: every member (scene) of every family is
                        decoded at t = 0 from ``N_NOISE_DRAWS`` independent noise draws
                        (seeded by the validation seed and the scene's index in the
                        validation set, so independent of how decodes are batched), each
                        draw classified by the nearest recorded translation among the
                        family's members.  ``t0_own_share``: mean over scenes of the share
                        of draws on the scene's own branch; every scene falls in exactly
                        one of ``t0_confident_right`` (all draws on its own branch),
                        ``t0_confident_wrong`` (all draws on one other branch) and
                        ``t0_split_share`` (draws on more than one branch: the sampled
                        noise decides), shares of ``n_t0_scenes`` scenes summing to 1.

Shapes: decoded and recorded chunks are (n, H, A); translations (n, 3).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import torch

from ..io import as_str, json_attr, open_demo_file
from ..policy.config import CAMERA_KEYS
from ..seeding import derive_seed
from ..stats import wilson
from .dataset import DemoDataset, path_key

PROBE_TIMES = (0, 8, 16)        # timesteps at which every family member is decoded
RIDGE_LAMBDA = 10.0             # ridge penalty of the vision probe (on standardised tokens)
MAX_LOSS_EXAMPLES = 512         # held-out timesteps scored for loss / open-loop error
N_NOISE_DRAWS = 16              # noise draws per scene of the t = 0 noise-decided share
MAX_DECODE_BATCH = 512          # rows per policy call of the multi-draw decodes


@dataclass
class Family:
    """Indices into the validation dataset: the original first, then its counterparts."""

    members: list[int]
    transforms: list[str]


@dataclass
class ValidationSet:
    dataset: DemoDataset
    n_originals: int                 # demos [0, n_originals) of ``dataset`` are held-out originals
    families: list[Family]
    probe_train: "FirstFrames | None"  # first frames of the training demos for the vision probe


def _pairs(pair_index: str | None):
    if not pair_index or not os.path.exists(pair_index):
        return None
    from .samplers import read_pair_index
    from ..io.paths import resolve_pair_path
    from pathlib import Path
    df = read_pair_index(pair_index)
    base = Path(pair_index).parent
    return df.assign(source_file=[path_key(resolve_pair_path(p, base)) for p in df["source_file"]],
                     counterpart_file=[resolve_pair_path(p, base) for p in df["counterpart_file"]])


def _with_counterparts(files: Sequence[str], names: Sequence[Sequence[str]], pairs):
    """(files, names) of the originals followed by their kept counterparts, and the rows."""
    files, names = list(files), [list(n) for n in names]
    rows = []
    if pairs is not None:
        wanted = {(path_key(f), n) for f, ns in zip(files, names) for n in ns}
        keep = [(sf, sd) in wanted for sf, sd in zip(pairs["source_file"], pairs["source_demo"])]
        rows = pairs[keep].reset_index(drop=True)
        by_file: dict[str, set[str]] = {}
        for f, n in zip(rows["counterpart_file"], rows["counterpart_demo"]):
            by_file.setdefault(f, set()).add(n)
        for f in sorted(by_file):
            files.append(f)
            names.append(sorted(by_file[f]))
    return files, names, rows


def build_validation_set(original_files: Sequence[str], heldout: Sequence[Sequence[str]],
                         pair_index: str | None, embeddings: Mapping[str, np.ndarray], horizon: int,
                         train_demos: Sequence[Sequence[str]] | None = None) -> ValidationSet:
    """Load the held-out originals (``heldout`` aligned with ``original_files``) and their
    counterparts; ``train_demos`` (aligned too) gives the vision probe's fitting set."""
    pairs = _pairs(pair_index)
    sel = [(f, list(h)) for f, h in zip(original_files, heldout) if h]
    if not sel:
        raise ValueError("the validation split is empty (heldout_per_task = 0?)")
    files, names, rows = _with_counterparts([f for f, _ in sel], [h for _, h in sel], pairs)
    ds = DemoDataset(files, names, horizon=horizon, embeddings=embeddings)
    n_orig = sum(len(h) for _, h in sel)
    fams: list[Family] = []
    for i in range(n_orig):
        d = ds.demos[i]
        fam = Family([i], ["original"])
        if len(rows):
            m = rows[(rows["source_file"] == path_key(d.file)) & (rows["source_demo"] == d.name)]
            for cf, cd, tr in zip(m["counterpart_file"], m["counterpart_demo"], m["transform"]):
                fam.members.append(ds.demo_index(cf, cd))
                fam.transforms.append(str(tr))
        fams.append(fam)
    probe = None
    if train_demos is not None:
        tf, tn, _ = _with_counterparts(original_files, train_demos, pairs)
        probe = first_frames(tf, tn)
    return ValidationSet(ds, n_orig, fams, probe)


@dataclass
class FirstFrames:
    """The t = 0 agent-view frames (n, H, W, 3) uint8 of some demos, their tasks and
    flattened initial layouts (None where a demo has no ``layout``)."""

    agentview: torch.Tensor
    tasks: list[str]
    layouts: list[np.ndarray | None]


def first_frames(files: Sequence[str], names: Sequence[Sequence[str]]) -> FirstFrames:
    """Read only what the vision probe needs: frame 0 and the layout of every named demo."""
    imgs, tasks, lays = [], [], []
    for f, ns in zip(files, names):
        with open_demo_file(f) as h:
            for n in ns:
                g = h["data"][n]
                imgs.append(np.asarray(g["obs"][CAMERA_KEYS[0]][0]))
                t = g.attrs.get("task", h.attrs.get("task", ""))
                tasks.append(as_str(t))
                lays.append(_parse_layout(g.attrs.get("layout")))
    return FirstFrames(torch.from_numpy(np.stack(imgs)), tasks, lays)


def _parse_layout(lay) -> np.ndarray | None:
    if lay is None:
        return None
    lay = json_attr(lay)
    return np.array([lay[k][:2] for k in sorted(lay)], dtype=np.float64).reshape(-1)


# ----------------------------------------------------------------------------- helpers
def decode_chunks(policy, batch: dict, seed: int) -> torch.Tensor:
    """(B, H, A) chunks ``policy`` decodes for ``batch`` from noise seeded by ``seed`` only
    (the same noise for every call with the same batch size: decodes differ by input)."""
    b = batch["lang_emb"].shape[0]
    g = torch.Generator().manual_seed(derive_seed(seed, "validation_decode"))
    noise = torch.randn(b, policy.cfg.horizon, policy.cfg.action_dim, generator=g)
    return policy.sample_actions(batch, noise=noise)


def _translation(chunks: torch.Tensor) -> torch.Tensor:
    """(n, H, A) chunks -> (n, 3) summed translation, float64 on CPU."""
    return chunks[:, :, :3].sum(1).double().cpu()


def rows_batch(ds: DemoDataset, rows: np.ndarray) -> dict:
    """The policy-input batch of example ``rows`` (B,) of ``ds``, without augmentation."""
    batch = ds.get_batch(rows)
    return {k: v for k, v in batch.items() if k not in ("index", "instruction_id")}


def _layout_xy(ds: DemoDataset, demo: int) -> tuple[str, np.ndarray] | None:
    """(task, flattened planar positions of the demo's initial layout), None without one."""
    d = ds.demos[demo]
    with open_demo_file(d.file) as f:
        lay = _parse_layout(f["data"][d.name].attrs.get("layout"))
    return None if lay is None else (d.task, lay)


@torch.no_grad()
def _agent_tokens(policy, images: torch.Tensor) -> np.ndarray:
    """Agent-view images (n, H, W, 3) uint8 -> the encoder's tokens, flattened (n, G*G*D)."""
    return policy.tokenizer.vision(images.to(policy.device)).flatten(1).cpu().double().numpy()


def _ridge_fit_predict(x: np.ndarray, y: np.ndarray, xt: np.ndarray, lam: float) -> np.ndarray:
    mu, sd = x.mean(0), x.std(0) + 1e-6
    xs, xts = (x - mu) / sd, (xt - mu) / sd
    ym = y.mean(0)
    # dual form: n is far below the feature count
    k = xs @ xs.T
    alpha = np.linalg.solve(k + lam * np.eye(len(k)), y - ym)
    return ym + (xts @ xs.T) @ alpha


# ----------------------------------------------------------------------------- metrics
@torch.no_grad()
def validate(policy, vs: ValidationSet, seed: int = 0, probe_times: Sequence[int] = PROBE_TIMES) -> dict:
    """All metrics of the module docstring for ``policy`` (put in eval mode by the caller)."""
    ds = vs.dataset
    out: dict = {}
    # ---- held-out loss and open-loop error on original timesteps
    orig_rows = ds.examples_of(list(range(vs.n_originals)))
    rng = np.random.Generator(np.random.PCG64(derive_seed(seed, "validation_rows")))
    if len(orig_rows) > MAX_LOSS_EXAMPLES:
        orig_rows = np.sort(rng.choice(orig_rows, MAX_LOSS_EXAMPLES, replace=False))
    batch = rows_batch(ds, orig_rows)
    g = torch.Generator().manual_seed(derive_seed(seed, "validation_loss"))
    out["heldout_loss"] = float(policy.loss(batch, generator=g).mean())
    pred = decode_chunks(policy, batch, seed)
    err = (pred - batch["actions"].to(pred.device)).pow(2)
    out["chunk_mse"] = float(err.mean())
    out["first_mse"] = float(err[:, 0].mean())
    out["n_heldout_demos"] = int(vs.n_originals)
    # ---- branch accuracy and image reliance
    fams = [f for f in vs.families if len(f.members) > 1]
    out["n_families"] = len(fams)
    if fams:
        correct, by_tr, follow, follow0 = [], {}, [], []
        correct0, by_tr0 = [], {}
        for fam in fams:
            for t in probe_times:
                if any(t >= ds.demo_length[m] for m in fam.members):
                    continue
                rows = np.array([ds.example_index(m, t) for m in fam.members])
                b = rows_batch(ds, rows)
                gt = b["actions"][:, :, :3].sum(1).double()                      # (k, 3)
                dec = decode_chunks(policy, b, seed)[:, :, :3].sum(1).double().cpu()   # (k, 3)
                nearest = torch.cdist(dec, gt).argmin(1).numpy()
                for j, tr in enumerate(fam.transforms):
                    ok = bool(nearest[j] == j)
                    correct.append(ok)
                    by_tr.setdefault(tr, []).append(ok)
                    if t == 0:
                        correct0.append(ok)
                        by_tr0.setdefault(tr, []).append(ok)
                # agent view of member j replaced by member (j + s) % k, every shift s
                k = len(fam.members)
                for s in range(1, k):
                    perm = [(j + s) % k for j in range(k)]
                    bs = dict(b)
                    bs[CAMERA_KEYS[0]] = b[CAMERA_KEYS[0]][perm]
                    near = torch.cdist(decode_chunks(policy, bs, seed)[:, :, :3].sum(1).double().cpu(), gt).argmin(1)
                    hits = (near.numpy() == np.array(perm)).tolist()
                    follow += hits
                    if t == 0:
                        follow0 += hits
        out["branch_acc"] = float(np.mean(correct)) if correct else None
        out["branch_acc_by_transform"] = {k: float(np.mean(v)) for k, v in sorted(by_tr.items())}
        out["image_follow"] = float(np.mean(follow)) if follow else None
        out["image_follow_t0"] = float(np.mean(follow0)) if follow0 else None
        out["n_branch_decodes"] = len(correct)
        # ---- the first-step choice: t = 0 branch accuracy and the noise-decided share
        if 0 not in probe_times:
            for fam in fams:
                b = rows_batch(ds, np.array([ds.example_index(m, 0) for m in fam.members]))
                nearest = torch.cdist(_translation(decode_chunks(policy, b, seed)),
                                      _translation(b["actions"])).argmin(1).numpy()
                for j, tr in enumerate(fam.transforms):
                    correct0.append(bool(nearest[j] == j))
                    by_tr0.setdefault(tr, []).append(correct0[-1])
        out.update(_t0_branch_acc(correct0, by_tr0))
        out.update(noise_decided_t0(policy, ds, fams, seed))
    # ---- vision probe
    if vs.probe_train is not None:
        out["probe_cm"] = _vision_probe(policy, vs)
    return out


def _t0_branch_acc(correct0: Sequence[bool], by_tr0: Mapping[str, Sequence[bool]]) -> dict:
    if not correct0:
        return {"branch_acc_t0": None, "branch_acc_t0_ci": None, "branch_acc_t0_by_transform": {},
                "n_branch_decodes_t0": 0}
    p, lo, hi = wilson(int(np.sum(correct0)), len(correct0))
    return {"branch_acc_t0": p, "branch_acc_t0_ci": [lo, hi],
            "branch_acc_t0_by_transform": {k: float(np.mean(v)) for k, v in sorted(by_tr0.items())},
            "n_branch_decodes_t0": len(correct0)}


def _repeat_rows(ctx, n: int):
    """Every tensor of a (nested list / tuple / dict) context repeated ``n`` times along dim 0,
    row by row (the layout of ``np.repeat``)."""
    if isinstance(ctx, torch.Tensor):
        return ctx.repeat_interleave(n, 0)
    if isinstance(ctx, Mapping):
        return {k: _repeat_rows(v, n) for k, v in ctx.items()}
    if isinstance(ctx, (list, tuple)):
        return type(ctx)(_repeat_rows(v, n) for v in ctx)
    raise TypeError(f"cannot repeat a policy context of type {type(ctx).__name__}")


def _to(batch: dict, device) -> dict:
    return {k: v.to(device) for k, v in batch.items()}


def scene_noise(seed: int, scene: int, n_draws: int, horizon: int, action_dim: int) -> torch.Tensor:
    """(n_draws, H, A) standard-normal noise of one scene: seeded by ``seed`` and the scene's
    index only, so a scene gets the same draws whatever else is decoded with it."""
    g = torch.Generator().manual_seed(derive_seed(seed, "validation_t0_draws", int(scene)))
    return torch.randn(n_draws, horizon, action_dim, generator=g)


@torch.no_grad()
def noise_decided_t0(policy, ds: DemoDataset, fams: Sequence[Family], seed: int = 0,
                     n_draws: int = N_NOISE_DRAWS, max_batch: int = MAX_DECODE_BATCH) -> dict:
    """The ``t0_*`` metrics of the module docstring: every member of every family in
    ``fams`` (families of at least two members) decoded at t = 0 from ``n_draws`` noise
    draws (:func:`scene_noise`, scene = the member's demo index in ``ds``), in calls of at
    most ``max_batch`` rows."""
    scenes = [(fi, j, m) for fi, fam in enumerate(fams) for j, m in enumerate(fam.members)]
    if not scenes:
        return {"t0_own_share": None, "t0_split_share": None, "t0_confident_right": None,
                "t0_confident_wrong": None, "n_t0_scenes": 0}
    h, a = policy.cfg.horizon, policy.cfg.action_dim
    rows = np.array([ds.example_index(m, 0) for _, _, m in scenes])
    noise = torch.cat([scene_noise(seed, m, n_draws, h, a) for _, _, m in scenes])      # (S * n, H, A)
    per = max(1, max_batch // n_draws)                  # scenes per policy call
    dec = []
    for s0 in range(0, len(scenes), per):
        z = noise[s0 * n_draws:(s0 + per) * n_draws]
        if hasattr(policy, "encode"):          # encode each scene once, its context repeated per draw
            b = rows_batch(ds, rows[s0:s0 + per])
            ctx = _repeat_rows(policy.encode(_to(b, policy.device)), n_draws)
            a = policy.sample_actions({"lang_emb": b["lang_emb"].repeat_interleave(n_draws, 0)}, noise=z, context=ctx)
        else:
            a = policy.sample_actions(rows_batch(ds, np.repeat(rows[s0:s0 + per], n_draws)), noise=z)
        dec.append(_translation(a))
    dec = torch.cat(dec).view(len(scenes), n_draws, 3)                                 # (S, n, 3)
    gt = {fi: _translation(ds.actions[ds.chunk_index[torch.as_tensor(
        [ds.example_index(m, 0) for m in fam.members])]]) for fi, fam in enumerate(fams)}
    own, right, wrong, split = [], 0, 0, 0
    for s, (fi, j, _) in enumerate(scenes):
        near = torch.cdist(dec[s], gt[fi]).argmin(1).numpy()                          # (n,)
        own.append(float(np.mean(near == j)))
        if len(set(near.tolist())) > 1:
            split += 1
        elif near[0] == j:
            right += 1
        else:
            wrong += 1
    n = len(scenes)
    return {"t0_own_share": float(np.mean(own)), "t0_split_share": split / n, "t0_confident_right": right / n,
            "t0_confident_wrong": wrong / n, "n_t0_scenes": n}


def _vision_probe(policy, vs: ValidationSet) -> float | None:
    pt, ds = vs.probe_train, vs.dataset
    tr = [j for j, lay in enumerate(pt.layouts) if lay is not None]
    te = [(m, _layout_xy(ds, m)) for fam in vs.families for m in fam.members]
    te = [(m, lay) for m, lay in te if lay is not None]
    if not tr or not te:
        return None
    x_tr = _agent_tokens(policy, pt.agentview[tr])
    rows = torch.as_tensor([ds.example_index(m, 0) for m, _ in te], dtype=torch.long)
    x_te = _agent_tokens(policy, ds.agentview.index_select(0, rows))
    errs = []
    for task in sorted({lay[0] for _, lay in te}):
        itr = [i for i, j in enumerate(tr) if pt.tasks[j] == task]
        ite = [i for i, (_, lay) in enumerate(te) if lay[0] == task]
        if len(itr) < 3:
            continue
        y_tr = np.stack([pt.layouts[tr[i]] for i in itr])
        y_te = np.stack([te[i][1][1] for i in ite])
        if y_tr.shape[1] != y_te.shape[1]:
            continue
        pred = _ridge_fit_predict(x_tr[itr], y_tr, x_te[ite], RIDGE_LAMBDA)
        errs.append(np.linalg.norm((pred - y_te).reshape(len(ite), -1, 2), axis=-1).reshape(-1))
    return float(100 * np.concatenate(errs).mean()) if errs else None


def heldout_from_subsets(subsets: str | Mapping, files: Sequence[str]) -> list[list[str]]:
    """The held-out demo names of each of ``files`` from a subsets.json (missing: [])."""
    if not isinstance(subsets, Mapping):
        with open(subsets) as fh:
            subsets = json.load(fh)
    held = subsets.get("heldout", {})
    return [list(held.get(str(f), [])) for f in files]


# ----------------------------------------------------------------------------- tables / figures
VALIDATION_COLUMNS = ("heldout_loss", "chunk_mse", "first_mse", "branch_acc", "image_follow", "image_follow_t0",
                      "probe_cm", "branch_acc_t0", "branch_acc_t0_lo", "branch_acc_t0_hi", "t0_own_share",
                      "t0_split_share", "t0_confident_wrong")


def _model_id(path: str) -> dict:
    """arch / method / scale / seed from ``results/models/{arch}/{method}/s{scale}/seed{seed}/validation.json``."""
    parts = str(path).replace("\\", "/").split("/")
    return {"arch": parts[-5], "method": parts[-4], "scale": int(parts[-3].lstrip("s")),
            "seed": int(parts[-2].replace("seed", ""))}


def validation_table(paths: Sequence[str]):
    """One row per model: the final validation row (every metric of :func:`validate`, and
    branch accuracy per transform as ``branch_acc_<transform>``; the Wilson interval of
    ``branch_acc_t0`` as ``branch_acc_t0_lo`` / ``_hi``; metrics a file predates are None).
    A missing or unreadable file raises ``ValueError`` naming it."""
    import pandas as pd
    rows = []
    for p in paths:
        try:
            hist = json.loads(open(p).read())
            last = hist[-1]
        except (OSError, ValueError, IndexError, KeyError) as e:
            raise ValueError(f"{p}: not a validation file ({type(e).__name__}: {e})") from e
        row = {**_model_id(p), "step": last["step"]}
        ci = last.get("branch_acc_t0_ci") or (None, None)
        flat = {**last, "branch_acc_t0_lo": ci[0], "branch_acc_t0_hi": ci[1]}
        row.update({k: flat.get(k) for k in VALIDATION_COLUMNS})
        for tr, v in (last.get("branch_acc_by_transform") or {}).items():
            row[f"branch_acc_{tr}"] = v
        rows.append(row)
    df = pd.DataFrame(rows)
    order = {"standard": 0, "ect_data": 1, "ect_loss": 2, "original_ect_loss": 3}
    return df.sort_values(["arch", "method", "scale", "seed"],
                          key=lambda c: c.map(order) if c.name == "method" else c,
                          ascending=[True, True, False, True]).reset_index(drop=True)


def validation_figure(paths: Sequence[str], out_png: str) -> None:
    """Held-out loss, branch accuracy (dotted, crosses: at t = 0 only) and image reliance
    against updates, one line per model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..data.figures import save_figure
    colors = {"standard": "tab:blue", "ect_data": "tab:orange", "ect_loss": "tab:green",
              "original_ect_loss": "tab:purple"}
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=100)
    for p in paths:
        m = _model_id(p)
        hist = json.loads(open(p).read())
        steps = [r["step"] for r in hist]
        style = "-" if m["arch"] == "prefix" else "--"
        for ax, key in zip(axes, ("heldout_loss", "branch_acc", "image_follow")):
            ys = [r.get(key) for r in hist]
            if any(y is not None for y in ys):
                ax.plot(steps, [np.nan if y is None else y for y in ys], style, marker=".", lw=0.9,
                        color=colors.get(m["method"], "k"),
                        label=f"{m['arch']} {m['method']} s{m['scale']} seed{m['seed']}")
        ys = [r.get("branch_acc_t0") for r in hist]
        if any(y is not None for y in ys):
            axes[1].plot(steps, [np.nan if y is None else y for y in ys], ":", marker="x", ms=3, lw=0.9,
                         color=colors.get(m["method"], "k"))
    for ax, title in zip(axes, ("held-out flow-matching loss",
                                "branch accuracy (held-out families;\ndotted, x: at t = 0 only)",
                                "image reliance (agent view swapped)")):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("update", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[1].set_ylim(0, 1.02)
    axes[2].set_ylim(0, 1.02)
    if axes[0].lines:
        axes[0].legend(fontsize=5, ncol=2)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)
