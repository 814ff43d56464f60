#!/usr/bin/env python
"""Milliseconds per training update: today's implementation vs. the b70cc45 one, and the
real input pipeline vs. pre-made synthetic tensors, all in the same run.

Three pipelines, each with its own model, optimiser, EMA, sampler and generator from the
same seed, run in interleaved blocks (A, B, C, A, B, C, ...):

* ``b70cc45`` -- the implementation of b70cc45 (:mod:`ectlab.training.reference`: the
  per-example random-shift loop, per-tensor gradient clipping, ``AdamW.step()`` and EMA);
* ``current`` -- today's ``DemoDataset.get_batch`` + ``ectlab.training.train_step``;
* ``synthetic`` -- today's ``train_step`` on one fixed batch already on the device.

Real pipeline = sampler draw + in-memory gather + augmentation (random shift, and wrist /
agent dropout or colour jitter as configured) + embedding lookup + host-to-device copy +
the update (loss, backward, clipping, AdamW, scheduler, EMA).  Reported per pipeline: the
median wall time and the median process CPU time per update (all threads; robust to a
busy machine), the speed-up b70cc45 / current (target of issue 22: >= 1.5), the ratio
current / synthetic (the input pipeline's share; target <= 1.1), and whether b70cc45 and
current ended with bit-identical weights, EMA weights and optimiser state (they ran the
same updates on the same batches; the CPU fast path must not change a bit).

    python bench/train_speed.py                         # synthetic HDF5 in a temp dir
    python bench/train_speed.py --data results/demos/spatial/*.hdf5 --arch cross
    python bench/train_speed.py --recipe config/config.yaml --data results/demos/spatial/*.hdf5 \\
        --steps 40 --warmup 4                           # the main grid's model, recipe, batch, threads

``--profile N`` adds torch.profiler's split of N updates of each implementation into data
assembly, vision encoder, tokens, prefix / backbone, action model, loss, clipping, AdamW,
EMA and scheduler (forward and backward; backward ops counted for the part whose forward
op created them).  ``--recipe CONFIG`` applies CONFIG's ``training.recipe`` (policy and train overrides, e.g.
``proprio_features: [gripper_qpos]``, ``wrist_dropout: 0.5``), its ``training.batch_size``
and ``training.threads`` (flags given explicitly win).  Instruction embeddings are random
vectors (the speed does not depend on them), so the language model is not loaded.
"""
from __future__ import annotations

import os

# Passive OpenMP waiting (see ectlab/training/__init__.py); must precede the torch import.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ectlab.policy import PolicyConfig, make_policy
from ectlab.seeding import derive_seed
from ectlab.training import (DemoDataset, IndependentSampler, PairSampler, TrainConfig, batch_to,
                             ect_pair_loss, standard_loss, train_step)
from ectlab.training import reference
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos
from ectlab.training.train import EMA, make_optimizer, make_scheduler, resolve_device


def random_embed(texts: list[str]) -> np.ndarray:
    rng = np.random.default_rng(0)
    e = rng.normal(size=(len(texts), 384)).astype(np.float32)
    return e / np.linalg.norm(e, axis=1, keepdims=True)


def read_recipe(path: str) -> tuple[dict, dict, int | None, int | None]:
    """(policy overrides, train overrides, batch_size, threads) of a workflow config."""
    import yaml
    tr = yaml.safe_load(Path(path).read_text())["training"]
    recipe = tr.get("recipe") or {}
    return dict(recipe.get("policy") or {}), dict(recipe.get("train") or {}), tr.get("batch_size"), tr.get("threads")


def bit_identical(a: dict, b: dict) -> bool:
    """Every tensor of two (nested) state dicts has the same dtype, shape and bytes."""
    if isinstance(a, torch.Tensor):
        return (isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape
                and torch.equal(a.reshape(-1).view(torch.uint8), b.reshape(-1).view(torch.uint8)))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(bit_identical(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(bit_identical(x, y) for x, y in zip(a, b))
    return a == b


PARTS = ("data assembly", "vision encoder", "tokens (lang / proprio / positions)", "prefix / backbone",
         "action model", "loss", "zero_grad", "clip", "AdamW", "EMA", "clip + AdamW + EMA (flat)", "scheduler",
         "unattributed")


GRAD_PARTS = ("vision encoder", "tokens (lang / proprio / positions)", "prefix / backbone", "action model", "loss")


def profile_split(run: dict, n: int) -> dict[str, tuple[float, float]]:
    """{part: (forward or own ms, backward ms) per update} of ``n`` updates of a pipeline.

    torch.profiler with ``record_function`` labels around the data assembly, the vision
    encoder, the tokenizer, the observation encoder (prefix / backbone), the action model
    (``velocity``), the loss, zero_grad, clipping, AdamW, the EMA, the flat update and the
    scheduler (patched onto this run's objects for the duration); a backward op counts
    for the part whose forward op created its autograd node (same sequence number).
    Profiler overhead inflates small operations, so read the shares, not the times."""
    from contextlib import ExitStack

    from torch.profiler import ProfilerActivity, profile, record_function

    import ectlab.training.flat_update as flat_update

    def labelled(fn, name):
        def wrapped(*a, **k):
            with record_function("PART:" + name):
                return fn(*a, **k)
        return wrapped

    policy, opt = run["policy"], run["opt"]
    with ExitStack() as undo:
        def patch(obj, attr, name):
            had = attr in vars(obj)
            old = getattr(obj, attr)
            setattr(obj, attr, labelled(old, name))
            undo.callback(lambda: setattr(obj, attr, old) if had else delattr(obj, attr))

        patch(policy.tokenizer.vision, "forward", "vision encoder")
        patch(policy.tokenizer, "forward", "tokens (lang / proprio / positions)")
        patch(policy, "encode", "prefix / backbone")
        patch(policy, "velocity", "action model")
        patch(opt, "zero_grad", "zero_grad")
        patch(opt, "step", "AdamW")
        patch(run["sched"], "step", "scheduler")
        patch(torch.nn.utils, "clip_grad_norm_", "clip")
        patch(reference, "ema_update", "EMA")
        patch(flat_update.FlatUpdate, "step", "clip + AdamW + EMA (flat)")
        get_batch, loss_fn = run["get_batch"], run["loss_fn"]
        run["get_batch"] = labelled(get_batch, "data assembly")
        run["loss_fn"] = labelled(loss_fn, "loss")
        undo.callback(lambda: run.update(get_batch=get_batch, loss_fn=loss_fn))
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(n):
                run["one"]()
    events = sorted(prof.events(), key=lambda e: e.time_range.start)

    def part_of(e) -> str | None:
        while e is not None:
            if e.name.startswith("PART:"):
                return e.name[5:]
            e = e.cpu_parent
        return None

    own = dict.fromkeys(PARTS, 0.0)
    back = dict.fromkeys(PARTS, 0.0)
    seq_part: dict[int, str] = {}
    for e in events:
        if e.name.startswith("PART:"):
            inner = part_of(e.cpu_parent)
            own[e.name[5:]] += e.cpu_time_total
            if inner is not None:
                own[inner] -= e.cpu_time_total
        elif not e.name.startswith("autograd::engine") and e.sequence_nr >= 0:
            # an op reports the autograd sequence number its node would get; the last op
            # (in start order) reporting a number is the one that created that node
            p = part_of(e)
            if p in GRAD_PARTS:
                seq_part[e.sequence_nr] = p
    for e in events:
        if e.name.startswith("autograd::engine::evaluate_function"):
            back[seq_part.get(e.sequence_nr, "unattributed")] += e.cpu_time_total
    return {k: (own[k] / 1000 / n, back[k] / 1000 / n) for k in PARTS if own[k] or back[k]}


def print_split(name: str, split: dict[str, tuple[float, float]]) -> None:
    total = sum(a + b for a, b in split.values())
    print(f"profile of one update, {name} (torch.profiler; {total:.1f} ms attributed; % of it):")
    print(f"  {'part':38s} {'fwd/own':>8s} {'bwd':>7s} {'share':>6s}")
    for k, (a, b) in split.items():
        print(f"  {k:38s} {a:8.2f} {b:7.2f} {100 * (a + b) / total:5.1f}%")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="*", default=None, help="HDF5 demo files (default: synthetic temp files)")
    ap.add_argument("--arch", choices=("prefix", "cross"), default="prefix")
    ap.add_argument("--mode", choices=("standard", "ect_loss"), default="standard",
                    help="ect_loss uses the pair sampler (synthetic data only: mirrored counterparts)")
    ap.add_argument("--recipe", default=None, metavar="CONFIG",
                    help="apply this workflow config's training.recipe, batch_size and threads")
    ap.add_argument("--batch", type=int, default=None, help="batch size (default 64, or the --recipe config's)")
    ap.add_argument("--image-size", type=int, default=64, help="image size of the synthetic HDF5 files")
    ap.add_argument("--steps", type=int, default=30, help="measured updates per pipeline")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--block", type=int, default=5, help="updates per interleaved block")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default 2, or the --recipe config's)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="also profile N updates of b70cc45 and current and print the split per part")
    args = ap.parse_args(argv)

    pol_kw: dict = {}
    train_kw: dict = {}
    batch_size, threads = 64, 2
    if args.recipe:
        pol_kw, train_kw, cfg_batch, cfg_threads = read_recipe(args.recipe)
        batch_size = cfg_batch or batch_size
        threads = cfg_threads or threads
    batch_size = args.batch or batch_size
    threads = args.threads or threads
    torch.set_num_threads(threads)
    device = resolve_device(args.device)
    tmp = None
    pair_index = None
    if args.data:
        paths = [str(p) for p in args.data]
        if args.mode == "ect_loss":
            ap.error("--mode ect_loss needs the synthetic data (no pair index for --data)")
    else:
        tmp = tempfile.TemporaryDirectory(prefix="ectlab_bench_")
        d = Path(tmp.name)
        paths = []
        for i in range(4):
            p = write_synthetic_demos(d / f"task_{i}.hdf5", n_demos=5, lengths=[100, 120, 90, 110, 130],
                                      image_size=args.image_size, task=f"task_{i}",
                                      instruction=f"synthetic instruction {i}", seed=i)
            paths.append(str(p))
        if args.mode == "ect_loss":
            import pandas as pd
            frames = [write_mirrored_counterparts(p, p.replace(".hdf5", "_cp.hdf5"), 10) for p in paths]
            paths += [p.replace(".hdf5", "_cp.hdf5") for p in paths]
            pair_index = pd.concat(frames)

    t0 = time.perf_counter()
    probe = DemoDataset(paths[:1], [["demo_0"]] if args.data else None, horizon=1, embed_fn=random_embed)
    size = probe.image_shape[0]
    cfg = TrainConfig.from_dict({
        **TrainConfig().to_dict(), **train_kw,
        "policy": {**PolicyConfig(arch=args.arch, image_size=size).to_dict(), **pol_kw},
        "batch_size": batch_size, "steps": 10_000, "mode": args.mode, "threads": threads,
        "pair_index": "given" if args.mode == "ect_loss" else None})
    ds = DemoDataset(paths, horizon=cfg.policy.horizon, embed_fn=random_embed)
    load_s = time.perf_counter() - t0
    loss_fn = ect_pair_loss if args.mode == "ect_loss" else standard_loss
    aug = (cfg.shift_pad, cfg.color_jitter, cfg.wrist_dropout, cfg.agent_dropout)

    def make_run(get_batch, step_fn):
        """A pipeline: its own model / optimiser / EMA / sampler / generator from the same seed."""
        torch.manual_seed(args.seed)
        policy = make_policy(cfg.policy)
        policy.set_norm_stats(ds.norm_stats())
        policy.to(device).train()
        opt = make_optimizer(policy, cfg)
        sched = make_scheduler(opt, cfg)
        ema = EMA(policy, cfg.ema_decay)
        gen = torch.Generator().manual_seed(derive_seed(args.seed, "bench"))
        if args.mode == "ect_loss":
            sampler = PairSampler(pair_index, ds, cfg.batch_size, seed=args.seed)
        else:
            sampler = IndependentSampler(np.arange(len(ds)), cfg.batch_size, seed=args.seed)
        run = {"policy": policy, "opt": opt, "sched": sched, "ema": ema, "gen": gen, "sampler": sampler,
               "get_batch": get_batch, "loss_fn": loss_fn, "step_fn": step_fn, "step": 0}

        def one(batch=None) -> None:
            b = batch_to(run["get_batch"](sampler.sample(), gen), device) if batch is None else batch
            run["step_fn"](policy, opt, sched, ema, b, run["loss_fn"], gen, cfg.grad_clip, run["step"])
            run["step"] += 1
        run["one"] = one
        return run

    old = make_run(lambda idx, gen: reference.get_batch(ds, idx, gen, *aug), reference.train_step)
    new = make_run(lambda idx, gen: ds.get_batch(idx, gen, *aug), train_step)
    syn = make_run(lambda idx, gen: ds.get_batch(idx, gen, *aug), train_step)
    fixed = batch_to(ds.get_batch(syn["sampler"].sample(), syn["gen"], *aug), device)
    pipelines = {"b70cc45": lambda: old["one"](), "current": lambda: new["one"](),
                 "synthetic": lambda: syn["one"](fixed)}
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    for _ in range(args.warmup):
        for fn in pipelines.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in pipelines}
    cpu: dict[str, list[float]] = {k: [] for k in pipelines}
    done = 0
    while done < args.steps:
        n = min(args.block, args.steps - done)
        for name, fn in pipelines.items():
            for _ in range(n):
                sync()
                t, c = time.perf_counter(), time.process_time()
                fn()
                sync()
                times[name].append(time.perf_counter() - t)
                cpu[name].append(time.process_time() - c)
        done += n
    pipe: dict[str, list[float]] = {"b70cc45": [], "current": []}
    gen = torch.Generator().manual_seed(1)
    sampler = IndependentSampler(np.arange(len(ds)), cfg.batch_size, seed=1)
    for _ in range(args.steps):
        for name, gb in (("b70cc45", lambda i: reference.get_batch(ds, i, gen, *aug)),
                         ("current", lambda i: ds.get_batch(i, gen, *aug))):
            idx = sampler.sample()
            t = time.process_time()
            batch_to(gb(idx), device)
            sync()
            pipe[name].append(time.process_time() - t)
    same = all(bit_identical(a, b) for a, b in (
        (old["policy"].state_dict(), new["policy"].state_dict()), (old["ema"].state_dict(), new["ema"].state_dict()),
        (old["opt"].state_dict(), new["opt"].state_dict()), (old["gen"].get_state(), new["gen"].get_state())))

    med = {k: 1000 * statistics.median(v) for k, v in times.items()}
    mn = {k: 1000 * min(v) for k, v in times.items()}
    cmed = {k: 1000 * statistics.median(v) for k, v in cpu.items()}
    policy = new["policy"]
    print(f"device={device} threads={torch.get_num_threads()} OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')} "
          f"arch={args.arch} mode={args.mode} batch={cfg.batch_size} image={size}x{size} "
          f"params={policy.num_parameters():,} examples={len(ds)} load={load_s:.1f}s")
    print(f"recipe: proprio_features={list(cfg.policy.proprio_features)} shift_pad={cfg.shift_pad} "
          f"color_jitter={cfg.color_jitter} wrist_dropout={cfg.wrist_dropout} agent_dropout={cfg.agent_dropout}"
          + (f" (from {args.recipe})" if args.recipe else ""))
    print(f"{'ms per update':14s} {'wall median':>12s} {'wall min':>9s} {'CPU median':>11s}")
    for k in pipelines:
        print(f"{k:14s} {med[k]:12.1f} {mn[k]:9.1f} {cmed[k]:11.1f}")
    print(f"speed-up b70cc45 / current: {cmed['b70cc45'] / cmed['current']:.3f} (CPU time), "
          f"{med['b70cc45'] / med['current']:.3f} (wall median), {mn['b70cc45'] / mn['current']:.3f} (wall min)"
          f"  target >= 1.5")
    print(f"input pipeline alone (CPU ms/batch, median): b70cc45 {1000 * statistics.median(pipe['b70cc45']):.2f}, "
          f"current {1000 * statistics.median(pipe['current']):.2f}")
    print(f"ratio current/synthetic: {cmed['current'] / cmed['synthetic']:.3f} (CPU time), "
          f"{med['current'] / med['synthetic']:.3f} (wall median)  target <= 1.1")
    n_up = args.warmup + args.steps
    print(f"b70cc45 and current after {n_up} updates each: weights, EMA, optimiser state and generator "
          f"{'bit-identical' if same else 'DIFFER'}")
    if args.profile:
        for name, run in (("b70cc45", old), ("current", new)):
            print_split(name, profile_split(run, args.profile))
    if tmp is not None:
        tmp.cleanup()
    return 0 if same or device.type != "cpu" else 1


if __name__ == "__main__":
    sys.exit(main())
