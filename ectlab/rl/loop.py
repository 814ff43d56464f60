"""The PPO loop: ``run_ppo(agent, collect, cfg, out_dir)``.

Update u (0-based) collects a rollout with the current weights (``collect(agent, u)``, a
:class:`~ectlab.rl.ppo.Rollout`) and optimises on it (:func:`~ectlab.rl.ppo.ppo_update`).
With ``cfg.final_rollout`` one more rollout (update index ``cfg.updates``, no optimisation)
measures the final weights, so the curve's first row is the imitation start and its last
the RL result.

Outputs in ``out_dir``:

* ``policy.pt`` -- :func:`ectlab.training.checkpoint.save_checkpoint`'s format: ``model`` holds the
  policy's weights (``ema`` is None, so :func:`~ectlab.training.checkpoint.load_policy` and the
  evaluation read them as any trained policy); ``optimizer`` the RL Adam state, ``step`` the
  number of PPO updates done, ``config`` / ``policy_config`` the start model's training
  configuration (``policy_config.num_inference_steps`` replaced by ``cfg.eval_num_steps``
  when set), ``extra["rl"]`` the RL state: config, value head, log sigma, the curve rows,
  the start checkpoint's identity and whether the run is finished.
* ``curve.csv`` -- one row per rollout (:data:`CURVE_FIELDS`): training-time success of the
  episodes collected at that update (``by_task``: JSON {task: [successes, episodes]} when the
  collector reports it), then the statistics of the optimisation that followed (empty on
  the final rollout's row); ``cpu_seconds`` is this process's CPU time for the row;
  ``outcomes`` the episodes' successes in the collector's episode order ("1"/"0" per episode).
* :func:`run_start_curve` -- the same rollouts (the same scenes and chain noise of every
  update) of the *frozen* start: the paired baseline of the curve (``start_curve.csv``).

Randomness: every draw derives from ``cfg.seed`` and the update index (the collector's
episodes and chain noise, the minibatch order: a ``torch.Generator`` seeded with
``derive_seed(seed, "ppo-minibatch", u)``), so no generator state is carried between updates
and a run resumed from ``policy.pt`` at an update boundary continues bit-exactly on CPU.
"""
from __future__ import annotations

import copy
import csv
import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import torch

from ..io.atomic import atomic_path
from ..seeding import derive_seed
from ..training.config import TrainConfig
from ..training.checkpoint import load_checkpoint, save_checkpoint
from .agent import FlowActorCritic
from .config import ROLLOUT_KEYS, RLConfig
from .ppo import Rollout, make_optimizer, ppo_update

CHECKPOINT = "policy.pt"
CURVE = "curve.csv"
FORMAT = "ectlab.rl/1"
CURVE_FIELDS = ("update", "episodes", "successes", "success_rate", "mean_policy_steps", "transitions", "by_task",
                "policy_lr", "loss", "pg_loss", "value_loss", "entropy", "kl", "approx_kl", "clip_frac", "ratio_mean",
                "first_ratio_max_dev", "grad_norm", "return_mean", "value_mean", "sigma_mean", "optimizer_steps",
                "rollout_seconds", "update_seconds", "cpu_seconds", "outcomes")
_RUNTIME_KEYS = ("checkpoint_every", "device")

Collector = Callable[[FlowActorCritic, int], Rollout]


class _ConstantLR:
    """The RL learning rates are constant; the checkpoint's ``scheduler`` slot says so."""

    def state_dict(self) -> dict:
        return {"kind": "constant"}


def _write_curve(path: Path, rows: list[dict]) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in CURVE_FIELDS})


def _comparable(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in _RUNTIME_KEYS}


@torch.no_grad()
def reference_log_probs(ref: FlowActorCritic, ro: Rollout, batch: int = 256) -> torch.Tensor:
    """log p_ref of every row's chain per chunk entry, summed over the flow steps (N, H, A),
    under ``ref`` (the imitation start, same sigma)."""
    out = []
    for s in range(0, len(ro), batch):
        idx = torch.arange(s, min(s + batch, len(ro)))
        dev = ref.policy.device
        obs = {k: v.index_select(0, idx).to(dev) for k, v in ro.obs.items()}
        out.append(ref.chain_log_prob_terms(ref.encode(obs), ro.chains.index_select(0, idx).to(dev)).sum(1).cpu())
    return torch.cat(out) if out else torch.zeros(0, ref.horizon, ref.action_dim)


def run_ppo(agent: FlowActorCritic, collect: Collector, cfg: RLConfig, out_dir: str | os.PathLike, *,
            train_config: TrainConfig | None = None, start_info: dict | None = None, inputs: dict | None = None,
            resume: bool = True, resume_finished: bool = True, max_updates: int | None = None,
            log: Callable[[str], None] | None = print) -> dict:
    """Run (or resume) PPO; returns a summary (module docstring).

    ``agent`` holds the start weights when called (the KL reference is copied from them
    before a checkpoint is resumed).  ``train_config``: the start model's training
    configuration (written into the checkpoint; default ``TrainConfig(policy=agent.policy.cfg)``);
    ``start_info``: the start checkpoint's identity (e.g. path and SHA-256) -- a checkpoint
    resumes only under an equal ``cfg`` (but ``checkpoint_every``) and ``start_info``;
    ``resume_finished=False`` starts afresh over a finished run.  ``max_updates`` stops after
    that many updates in total (a later call resumes)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tcfg = train_config or TrainConfig(policy=agent.policy.cfg)
    if cfg.eval_num_steps is not None:
        tcfg = replace(tcfg, policy=replace(tcfg.policy, num_inference_steps=int(cfg.eval_num_steps)))
    start_info = dict(start_info or {})
    ref = None
    if cfg.kl_coef > 0:
        ref = copy.deepcopy(agent).eval()
        for p in ref.parameters():
            p.requires_grad_(False)
    opt = make_optimizer(agent, cfg)
    rows: list[dict] = []
    start, finished = 0, False
    ckpt_path = out / CHECKPOINT
    fresh_reason = None
    if resume and ckpt_path.exists():
        ck = load_checkpoint(ckpt_path)
        rl = (ck.get("extra") or {}).get("rl")
        if rl is None or rl.get("format") != FORMAT:
            fresh_reason = "not an RL checkpoint"
        elif _comparable(rl["config"]) != _comparable(cfg.to_dict()):
            a, b = _comparable(rl["config"]), _comparable(cfg.to_dict())
            fresh_reason = "rl config differs in " + ", ".join(sorted(k for k in set(a) | set(b)
                                                                       if a.get(k) != b.get(k)))
        elif rl.get("start") != start_info:
            fresh_reason = "the start checkpoint differs"
        elif rl.get("finished") and not resume_finished:
            fresh_reason = "the run is finished and the job reran"
        if fresh_reason is None:
            agent.policy.load_state_dict(ck["model"])
            agent.value_head.load_state_dict(rl["value_head"])
            with torch.no_grad():
                agent.log_sigma.copy_(rl["log_sigma"])
            opt.load_state_dict(ck["optimizer"])
            start, finished, rows = int(ck["step"]), bool(rl.get("finished")), list(rl.get("curve") or [])
        elif log:
            log(f"{ckpt_path}: not resumed ({fresh_reason}); starting from the imitation weights")

    def checkpoint(n_done: int, done: bool) -> None:
        extra = {"rl": {"format": FORMAT, "config": cfg.to_dict(), "value_head": agent.value_head.state_dict(),
                        "log_sigma": agent.log_sigma.detach().clone(), "curve": rows, "start": start_info,
                        "finished": bool(done)}}
        save_checkpoint(ckpt_path, policy=agent.policy, ema=None, optimizer=opt, scheduler=_ConstantLR(),
                        step=n_done, rng={}, cfg=tcfg, extra=extra, inputs=inputs)
        _write_curve(out / CURVE, rows)

    def rollout(u: int) -> tuple[Rollout, dict]:
        t0, c0 = time.perf_counter(), time.process_time()
        agent.eval()
        ro = collect(agent, u)
        if ref is not None:
            ro.ref_logp_dims = reference_log_probs(ref, ro)
        st = ro.stats
        row = {"update": u, "episodes": int(st.get("episodes", 0)), "successes": int(st.get("successes", 0)),
               "success_rate": st.get("successes", 0) / max(1, st.get("episodes", 0)),
               "mean_policy_steps": st.get("mean_policy_steps", ""), "transitions": len(ro),
               "by_task": json.dumps(st["by_task"], sort_keys=True) if "by_task" in st else "",
               "outcomes": st.get("outcomes", ""),
               "rollout_seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}
        return ro, row

    end = cfg.updates if max_updates is None else min(cfg.updates, int(max_updates))
    t_start = time.perf_counter()
    for u in range(start, end):
        ro, row = rollout(u)
        t1, c1 = time.perf_counter(), time.process_time()
        policy_lr = 0.0 if u < cfg.critic_warmup else cfg.lr
        gen = torch.Generator().manual_seed(derive_seed(cfg.seed, "ppo-minibatch", u))
        stats = ppo_update(agent, opt, ro, cfg, gen, policy_lr=policy_lr)
        lr_mean = stats.pop("policy_lr_mean")
        row.update(stats, policy_lr=lr_mean, update_seconds=time.perf_counter() - t1)
        row["cpu_seconds"] += time.process_time() - c1
        rows.append(row)
        if log:
            log(f"update {u + 1}/{cfg.updates}: success {row['successes']}/{row['episodes']} "
                f"({row['success_rate']:.1%}), {len(ro)} transitions, pg {stats.get('pg_loss', 0):.4f}, "
                f"value {stats.get('value_loss', 0):.4f}, kl {stats.get('approx_kl', 0):.2e}, "
                f"clip {stats.get('clip_frac', 0):.3f}, {row['rollout_seconds']:.1f}s + {row['update_seconds']:.1f}s")
        if (u + 1) % cfg.checkpoint_every == 0 and u + 1 < end:
            checkpoint(u + 1, False)
    done_updates = max(start, end)
    if done_updates == cfg.updates and not finished:
        if cfg.final_rollout and not any(r["update"] == cfg.updates for r in rows):
            _, row = rollout(cfg.updates)
            rows.append(row)
            if log:
                log(f"final rollout: success {row['successes']}/{row['episodes']} ({row['success_rate']:.1%})")
        finished = True
    if end > start or finished or not ckpt_path.exists() or fresh_reason is not None:
        checkpoint(done_updates, finished)
    return {"out_dir": str(out), "start_update": start, "end_update": done_updates, "finished": finished,
            "seconds": time.perf_counter() - t_start, "fresh_reason": fresh_reason,
            "first_success": rows[0]["success_rate"] if rows else None,
            "last_success": rows[-1]["success_rate"] if rows else None,
            "cpu_seconds": sum(float(r.get("cpu_seconds") or 0) for r in rows)}


START_CURVE = "start_curve.csv"


def rollout_settings(cfg: RLConfig) -> dict:
    """The settings that decide a frozen policy's rollouts (:data:`ROLLOUT_KEYS`)."""
    d = cfg.to_dict()
    return {k: d[k] for k in ROLLOUT_KEYS}


@torch.no_grad()
def run_start_curve(agent: FlowActorCritic, collect: Collector, cfg: RLConfig, out_dir: str | os.PathLike, *,
                    start_info: dict | None = None, log: Callable[[str], None] | None = print,
                    max_updates: int | None = None) -> list[dict]:
    """The paired baseline of an RL curve: the *unchanged* start policy rolled out on every
    update's episodes (``collect(agent, u)`` for u = 0 .. updates - 1, and ``updates`` with
    ``cfg.final_rollout``), i.e. the same scenes and the same chain noise as :func:`run_ppo`
    draws at each update, so row u of the two curves differ only by what PPO changed
    (row 0 is the same rollout in both).  Writes ``out_dir/start_curve.csv`` (the curve's
    fields, no optimisation statistics) after every update, with its settings
    (:func:`rollout_settings`) and ``start_info`` in ``start_curve.json``; a rerun keeps the
    rows of a partial file made under the same settings and start, and goes on from there.
    ``max_updates``: stop once that many rows are on file (a later call goes on)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT, "settings": rollout_settings(cfg), "start": dict(start_info or {})}
    meta_path, curve_path = out / "start_curve.json", out / START_CURVE
    rows: list[dict] = []
    if meta_path.exists() and curve_path.exists():
        try:
            same = json.loads(meta_path.read_text()) == json.loads(json.dumps(meta))
        except ValueError:
            same = False
        if same:
            with curve_path.open(newline="") as f:
                rows = [dict(r) for r in csv.DictReader(f)]
        elif log:
            log(f"{curve_path}: made under other settings or another start; starting afresh")
    if not rows:
        with atomic_path(meta_path) as tmp:
            tmp.write_text(json.dumps(meta, indent=2, sort_keys=True))
    last = cfg.updates if cfg.final_rollout else cfg.updates - 1
    stop = last + 1 if max_updates is None else min(last + 1, int(max_updates))
    agent.eval()
    for u in range(len(rows), stop):
        t0, c0 = time.perf_counter(), time.process_time()
        st = collect(agent, u).stats
        rows.append({"update": u, "episodes": int(st.get("episodes", 0)), "successes": int(st.get("successes", 0)),
                     "success_rate": st.get("successes", 0) / max(1, st.get("episodes", 0)),
                     "mean_policy_steps": st.get("mean_policy_steps", ""),
                     "by_task": json.dumps(st["by_task"], sort_keys=True) if "by_task" in st else "",
                     "outcomes": st.get("outcomes", ""), "rollout_seconds": time.perf_counter() - t0,
                     "cpu_seconds": time.process_time() - c0})
        _write_curve(curve_path, rows)
        if log:
            log(f"start policy, update {u}/{last}: success {rows[-1]['successes']}/{rows[-1]['episodes']}")
    return rows
