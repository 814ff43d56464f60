"""The recipe study: candidate training recipes, trained on the default tasks and compared
by ID success and offline validation only (issue: competent policies).

Selection rule, fixed before any result: **ID success on the stored ``id`` episodes,
pooled over the default suites, at the default step budget; ties (within the Wilson
interval) broken by branch accuracy (ECT), then held-out chunk error.**  Swap and Task
episodes are never loaded here.

A *recipe* is ``{"policy": {PolicyConfig overrides}, "train": {TrainConfig overrides},
"data": "default" | "dart", "steps_factor": k (optional, updates x k)}``.  ``data: dart`` trains on DART demonstrations
(:func:`ectlab.expert.dart_perturb`, ``DART_NOISE``) and their counterparts, generated
by :func:`build_data` with the default config's seeds and sizes.

Each run writes ``{out}/{recipe}/{method}_seed{seed}/result.json``: the recipe, CPU
minutes of training (process CPU time, one thread), ID successes per suite, and the last
validation row.  :func:`study_table` gathers them.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Sequence

DART_NOISE = 0.3        # action units (0.3 * 0.02 m = 6 mm per step std), translation only

BASE = {"policy": {}, "train": {}, "data": "default"}
GRIPPER = ("gripper_qpos",)
ROT6D = ("ee_pos", "ee_rot6d", "gripper_qpos", "joint_pos")

RECIPES: dict[str, dict] = {
    "baseline": BASE,
    "rot6d": {"policy": {"proprio_features": ROT6D}, "train": {}, "data": "default"},
    "gripper_only": {"policy": {"proprio_features": GRIPPER}, "train": {}, "data": "default"},
    "gripper_wristdrop": {"policy": {"proprio_features": GRIPPER}, "train": {"wrist_dropout": 0.5},
                          "data": "default"},
    "gripper_wristdrop_color": {"policy": {"proprio_features": GRIPPER},
                                "train": {"wrist_dropout": 0.5, "color_jitter": 0.2}, "data": "default"},
    "gripper_coords": {"policy": {"proprio_features": GRIPPER, "vision_coords": True}, "train": {},
                       "data": "default"},
    "gripper_wristdrop_coords": {"policy": {"proprio_features": GRIPPER, "vision_coords": True},
                                 "train": {"wrist_dropout": 0.5}, "data": "default"},
    "dart": {"policy": {}, "train": {}, "data": "dart"},
    "dart_gripper_wristdrop": {"policy": {"proprio_features": GRIPPER}, "train": {"wrist_dropout": 0.5},
                               "data": "dart"},
    "gripper_wristdrop90": {"policy": {"proprio_features": GRIPPER}, "train": {"wrist_dropout": 0.9},
                            "data": "default"},
    # ECT at matched epochs per branch instead of matched steps: the ECT pool holds about
    # 3x the originals' timesteps (Spatial 4 branches, Goal 2), so 3x the updates
    "gripper_wristdrop_3x": {"policy": {"proprio_features": GRIPPER}, "train": {"wrist_dropout": 0.5},
                             "data": "default", "steps_factor": 3},
}


# The study's fixed task set: the first two tasks of each default suite, as when its
# protocol was fixed (the default run has since moved Goal to five tasks); the data stay
# the workflow's, so the study's demos, subsets and stored episodes are unchanged.
PROTOCOL = {"tasks_per_suite": 2}


def _cfg(config_path: str | None):
    from .config import load_config
    cfg = load_config(config_path or "config/config.yaml")
    cfg.update(PROTOCOL)
    return cfg


def _task_files(cfg: dict, root: str) -> list[str]:
    from .config import n_tasks
    from .tasks.suites import task_names
    return [f"{root}/demos/{s}/{t}.hdf5" for s in cfg["suites"] for t in task_names(s)[: n_tasks(cfg, s)]]


def data_root(variant: str, out: str, results: str = "results") -> str:
    return results if variant == "default" else f"{out}/data_{variant}"


def build_data(variant: str, out: str, config_path: str | None = None) -> str:
    """Demos, counterparts, pair index and subsets of a data variant under ``out``; the
    default variant is the workflow's ``results/`` (built by Snakemake).  Idempotent."""
    if variant == "default":
        return "results"
    if variant != "dart":
        raise ValueError(f"unknown data variant {variant!r}")
    from .counterparts import build_counterparts, merge_pair_indices
    from .demos import generate_demos
    from .seeding import derive_seed
    from .training.subsets import write_subsets
    from .transforms import Transform
    cfg = _cfg(config_path)
    root = data_root(variant, out)
    d, c, sim = cfg["demos"], cfg["counterparts"], cfg["sim"]
    pair_files = []
    for f in _task_files(cfg, root):
        suite, task = Path(f).parent.name, Path(f).stem
        if not os.path.exists(f):
            generate_demos(f, suite, task, d["n_per_task"], d["max_attempts_factor"] * d["n_per_task"],
                           derive_seed(cfg["seed"], suite, task), d["layout_noise"], d["waypoint_noise"],
                           sim["image_size"], sim["control_hz"], sim["physics_dt"], action_noise=DART_NOISE)
        cp = f"{root}/counterparts/{suite}/{task}.hdf5"
        pairs = f"{root}/counterparts/{suite}/{task}_pairs.csv"
        if not os.path.exists(pairs):
            Path(cp).parent.mkdir(parents=True, exist_ok=True)
            build_counterparts(f, cp, pairs, f"{root}/counterparts/{suite}/{task}_summary.json",
                               [Transform.from_dict(t, center=c["center"]) for t in c["transforms"][suite]],
                               sim["image_size"], sim["control_hz"], sim["physics_dt"],
                               max_sources=c["max_sources_per_task"], step_factor=c["replay_step_factor"],
                               step_margin=c["replay_step_margin"])
        pair_files.append(pairs)
    merge_pair_indices(pair_files).to_csv(f"{root}/counterparts/pair_index.csv", index=False)
    Path(f"{root}/subsets").mkdir(parents=True, exist_ok=True)
    write_subsets(_task_files(cfg, root), f"{root}/subsets/subsets.json", [100], cfg["training"]["demos_per_task"],
                  cfg["seed"], heldout_per_task=cfg["training"]["heldout_per_task"])
    return root


def run_one(recipe: str, method: str = "standard", arch: str = "prefix", seed: int = 0, steps: int | None = None,
            out: str = "results/recipe_study", config_path: str | None = None, eval_suites: Sequence[str] | None = None,
            validate_every: int = 0) -> dict:
    """Train one (recipe, method, arch, seed) on the default tasks, evaluate it on the stored
    ``id`` episodes and write ``result.json``; returns its content."""
    import torch
    from .eval.cells import load_episodes
    from .eval.rollout import FlowPolicyAdapter, RolloutConfig, evaluate
    from .language import load_embeddings
    from .training.pipeline import grid_train_config
    from .training.train import load_policy, train
    cfg = _cfg(config_path)
    rec = RECIPES[recipe]
    root = data_root(rec["data"], out)
    if rec["data"] != "default" and not os.path.exists(f"{root}/subsets/subsets.json"):
        build_data(rec["data"], out, config_path)
    tr = cfg["training"]
    steps = int(steps or tr["steps"]) * int(rec.get("steps_factor", 1))
    run_dir = Path(out) / recipe / f"{arch}_{method}_seed{seed}"
    tcfg = grid_train_config(
        arch=arch, method=method, scale=100, seed=seed, demo_files=_task_files(cfg, root),
        subsets=f"{root}/subsets/subsets.json", embeddings="results/language/embeddings.npz",
        pair_index=f"{root}/counterparts/pair_index.csv", image_size=cfg["sim"]["image_size"], steps=steps,
        batch_size=tr["batch_size"], lr=tr["lr"], warmup_steps=tr["warmup_steps"], ema_decay=tr["ema_decay"],
        horizon=tr["horizon"], checkpoint_every=tr["checkpoint_every"], device="cpu", threads=1,
        recipe={"policy": rec["policy"], "train": rec["train"]}, validate_every=validate_every)
    c0 = time.process_time()
    summary = train(tcfg, run_dir)
    cpu_train = time.process_time() - c0
    id_success = eval_id(run_dir / "policy.pt", cfg, eval_suites)
    result = {"recipe": recipe, "spec": rec, "method": method, "arch": arch, "seed": seed, "steps": steps,
              "cpu_minutes_train": round(cpu_train / 60, 2), "ms_per_step": round(summary["ms_per_step"], 1),
              "n_examples": summary["n_examples"], "n_original_demos": summary["n_original_demos"],
              "n_counterpart_demos": summary["n_counterpart_demos"],
              "id": id_success, "validation": summary.get("validation")}
    (run_dir / "result.json").write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    return result


def revalidate(out: str = "results/recipe_study", missing_only: bool = True) -> int:
    """Recompute the validation of finished runs from their ``policy.pt`` with the
    current validation code and their data variant's pair index (also for Standard runs);
    update ``result.json``.  ``missing_only``: only runs without a branch accuracy (those
    trained before Standard jobs were validated on counterpart families).  Returns the
    number of runs updated."""
    import torch
    from .language import load_embeddings
    from .training.config import TrainConfig
    from .training.train import load_policy
    from .training.validation import build_validation_set, validate
    torch.set_num_threads(1)
    emb = load_embeddings("results/language/embeddings.npz")
    n = 0
    for p in sorted(Path(out).glob("*/*/result.json")):
        res = json.loads(p.read_text())
        if missing_only and (res.get("validation") or {}).get("branch_acc") is not None:
            continue
        cfg = TrainConfig.from_dict(json.loads((p.parent / "config.json").read_text()))
        root = data_root(RECIPES[res["recipe"]]["data"], out)
        vs = build_validation_set(cfg.original_files, cfg.heldout_demos, f"{root}/counterparts/pair_index.csv", emb,
                                  cfg.policy.horizon, train_demos=[list(x) for x in cfg.original_demos])
        res["validation"] = {"step": cfg.steps, **validate(load_policy(p.parent / "policy.pt"), vs, seed=cfg.seed)}
        p.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
        n += 1
    return n


def eval_id(policy_path, cfg: dict, suites: Sequence[str] | None = None, n_exec: int | None = None) -> dict:
    """ID successes per suite of one checkpoint on the stored ``id`` episodes (only those)."""
    import torch
    from .eval.cells import load_episodes
    from .eval.rollout import FlowPolicyAdapter, RolloutConfig, evaluate
    from .language import load_embeddings
    from .training.train import load_policy
    ev = cfg["eval"]
    torch.set_num_threads(1)
    adapter = FlowPolicyAdapter(load_policy(policy_path), embeddings=load_embeddings("results/language/embeddings.npz"),
                                seed=cfg["seed"])
    out = {}
    for suite in suites or cfg["suites"]:
        eps = load_episodes(f"results/episodes/{suite}/id.hdf5")
        recs = evaluate(adapter, eps, RolloutConfig(horizon=ev["horizon"], n_exec=int(n_exec or ev["n_exec"]),
                                                     settle_steps=ev["settle_steps"], n_envs=ev["n_envs"],
                                                     terminate_on_success=ev["terminate_on_success"],
                                                     torch_threads=1))
        per_task: dict[str, list[int]] = {}
        for r in recs:
            per_task.setdefault(r["task"], []).append(int(bool(r["success"])))
        out[suite] = {"n": len(recs), "successes": int(sum(r["success"] for r in recs)),
                      "per_task": {t: [sum(v), len(v)] for t, v in sorted(per_task.items())}}
    return out


def load_results(out: str = "results/recipe_study") -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(out).glob("*/*/result.json"))]


def study_table(results: Sequence[dict], alpha: float = 0.05):
    """One row per run: recipe, method, CPU minutes, ID per suite and pooled (Wilson
    interval), validation metrics."""
    import pandas as pd
    from .stats import wilson
    rows = []
    for r in results:
        v = r.get("validation") or {}
        n = sum(s["n"] for s in r["id"].values())
        k = sum(s["successes"] for s in r["id"].values())
        _, lo, hi = wilson(k, n, alpha)
        row = {"recipe": r["recipe"], "arch": r["arch"], "method": r["method"], "seed": r["seed"],
               "steps": r["steps"], "cpu_min": r["cpu_minutes_train"]}
        for suite, s in r["id"].items():
            row[f"id_{suite}"] = f"{s['successes']}/{s['n']}"
        row.update({"id_pooled": round(k / max(n, 1), 3), "id_ci": f"[{lo:.2f}, {hi:.2f}]",
                    "heldout_loss": _r(v.get("heldout_loss")), "chunk_mse": _r(v.get("chunk_mse"), 4),
                    "branch_acc": _r(v.get("branch_acc")), "image_follow": _r(v.get("image_follow")),
                    "image_follow_t0": _r(v.get("image_follow_t0")), "probe_cm": _r(v.get("probe_cm"), 1)})
        rows.append(row)
    df = pd.DataFrame(rows)
    if len(df):
        df = df.sort_values(["method", "id_pooled"], ascending=[True, False]).reset_index(drop=True)
    return df


def _r(x, nd=3):
    return None if x is None else round(float(x), nd)
