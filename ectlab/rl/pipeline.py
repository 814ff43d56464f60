"""RL post-training as the workflow runs it: one job per (arch, method, scale, seed).

The start is the imitation checkpoint's EMA weights (what its evaluation rolled out,
:func:`ectlab.training.checkpoint.load_policy`); the job trains in a work directory that
survives an interrupted job (a rerun resumes at the last update boundary,
:func:`ectlab.rl.loop.run_ppo`) and copies ``policy.pt``, ``curve.csv`` and
``config.json`` to the declared outputs when it has finished.
"""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import torch

from ..io.atomic import atomic_write_json
from ..seeding import derive_seed
from .config import RLConfig


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build_agent(start_policy: str | os.PathLike, cfg: RLConfig):
    """(agent at the start weights, the start model's TrainConfig, the start checkpoint)."""
    from ..eval.policy_adapter import load_policy_checked
    from ..training.config import TrainConfig
    from ..training.checkpoint import load_checkpoint, load_policy
    from ..training.train import resolve_device
    from .agent import FlowActorCritic
    dev = resolve_device(cfg.device)
    policy = load_policy_checked(start_policy, lambda p: load_policy(p, use_ema=True, device=dev))
    ck = load_checkpoint(start_policy)
    torch.manual_seed(derive_seed(cfg.seed, "rl-init"))       # the value head's initialisation
    agent = FlowActorCritic(policy, flow_steps=cfg.flow_steps, noise_scale=cfg.noise_scale,
                            learn_noise=cfg.learn_noise, noise_min=cfg.noise_min, noise_max=cfg.noise_max,
                            value_grad_encoder=cfg.value_grad_encoder)
    return agent, TrainConfig.from_dict(ck["config"]), ck


def _setup(start_policy, embeddings, rl, tasks, master_seed, image_size, control_hz, physics_dt, reserved,
           threads):
    """(cfg, agent, start TrainConfig, start checkpoint, collector, tasks, start identity) of an RL job."""
    from ..language.embeddings import load_embeddings
    from .rollouts import SimCollector
    torch.set_num_threads(int(threads))
    cfg = RLConfig.from_block(rl, reserved_episodes=int(reserved))
    agent, tcfg, ck = build_agent(start_policy, cfg)
    if agent.policy.cfg.image_size != int(image_size):
        raise ValueError(f"{start_policy}: the policy reads {agent.policy.cfg.image_size}px images, sim.image_size "
                         f"is {image_size}")
    table: dict = {}
    for p in [embeddings] if isinstance(embeddings, (str, os.PathLike)) else list(embeddings):
        table.update(load_embeddings(p))
    tasks = [tuple(t) for t in tasks]
    collector = SimCollector(cfg, tasks, table, master_seed=master_seed, image_size=image_size,
                             control_hz=control_hz, physics_dt=physics_dt)
    start_info = {"path": str(start_policy), "sha256": file_sha256(start_policy)}
    return cfg, agent, tcfg, ck, collector, tasks, start_info


def rl_start_job(*, start_policy: str, embeddings, rl: dict, tasks: list, master_seed: int, image_size: int,
                 control_hz: float, physics_dt: float, reserved: int, work_dir: str, output: str,
                 threads: int = 1, max_updates: int | None = None) -> list[dict]:
    """The paired baseline of one RL job: the frozen start policy on every update's episodes
    (:func:`ectlab.rl.loop.run_start_curve`), resumable in ``work_dir``; copies
    ``start_curve.csv`` to ``output`` when complete (``output`` None: not copied).
    Arguments as :func:`rl_job`."""
    from .loop import START_CURVE, run_start_curve
    cfg, agent, _, _, collector, _, start_info = _setup(
        start_policy, embeddings, rl, tasks, master_seed, image_size, control_hz, physics_dt, reserved, threads)
    try:
        rows = run_start_curve(agent, collector, cfg, work_dir, start_info=start_info, max_updates=max_updates)
    finally:
        collector.close()
    complete = len(rows) == (cfg.updates + 1 if cfg.final_rollout else cfg.updates)
    if output is not None and complete:
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(Path(work_dir) / START_CURVE, output)
    return rows


def rl_job(*, start_policy: str, embeddings, rl: dict, tasks: list, master_seed: int, image_size: int,
           control_hz: float, physics_dt: float, reserved: int, work_dir: str, outputs: dict, threads: int = 1,
           model_info: dict | None = None, max_updates: int | None = None) -> dict:
    """Post-train one imitation checkpoint with PPO (module docstring).

    ``rl``: the ``rl:`` config block with ``n_exec`` resolved (:class:`RLConfig` fields; the
    workflow-only keys are ignored); ``tasks``: [(suite, task)] trained on; ``embeddings``:
    one embeddings file or several (merged), holding every training instruction;
    ``reserved``: stored evaluation episode indices per task whose scenes RL avoids;
    ``outputs``: keys ``policy``, ``curve``, ``config`` (missing keys are not copied)."""
    from .loop import run_ppo
    cfg, agent, tcfg, ck, collector, tasks, start_info = _setup(
        start_policy, embeddings, rl, tasks, master_seed, image_size, control_hz, physics_dt, reserved, threads)
    work = Path(work_dir)
    try:
        summary = run_ppo(agent, collector, cfg, work, train_config=tcfg, start_info=start_info,
                          inputs=ck.get("inputs"), resume_finished=False, max_updates=max_updates)
    finally:
        collector.close()
    meta = {"rl": cfg.to_dict(), "tasks": [list(t) for t in tasks], "master_seed": int(master_seed),
            "start": start_info, "model": dict(model_info or {}), "summary": summary}
    atomic_write_json(work / "config.json", meta, indent=2, sort_keys=True)
    if summary["finished"]:
        for key, name in (("policy", "policy.pt"), ("curve", "curve.csv"), ("config", "config.json")):
            if key in outputs:
                Path(outputs[key]).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(work / name, outputs[key])
    return summary
