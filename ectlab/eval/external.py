"""Bring your own policy: run any importable policy on ectlab's stored episodes.

The interface (the one :func:`ectlab.eval.rollout.evaluate` calls)::

    policy = factory(**kwargs)                # "package.module:factory", kwargs from the config
    policy.reset(episodes)                    # optional: called once with the Episode list
    chunks = policy.act(obs, texts, keys)     # (B, H, 7) float actions in [-1, 1]

``obs`` holds the stored demos' observation keys stacked over the batch:
``agentview_rgb`` / ``eye_in_hand_rgb`` (B, S, S, 3) uint8, ``ee_pos`` (B, 3),
``ee_quat`` (B, 4), ``gripper_qpos`` (B, 1), ``joint_pos`` (B, 6) float32; ``texts`` are
the delivered instructions (B strings); ``keys`` (if ``act`` accepts it) one
``(episode key, chunk index)`` per row.  An action is a 6-d end-effector delta (3
translation, 3 rotation, scaled to [-1, 1] as in the demos' ``actions``) and a gripper
command (-1 open, +1 close).  The first ``eval.n_exec`` actions of every chunk are
executed before the next call.

Records, labels and tables come out exactly as for ectlab's own models; the model fields
are ``arch="external"``, ``method=<name>``.  A chunk that is not (B, H, 7), or holds a NaN
or inf, stops the run with :class:`ectlab.eval.rollout.PolicyActionError` naming the
policy, the episode and the step, and no records are written (the command line exits 1).

Two reference policies ship with it (and test the interface):

* :func:`oracle_policy` -- privileged: in ``reset`` it parses every episode's delivered
  instruction against the ground-truth layout (:mod:`ectlab.eval.oracle`) and plans the
  scripted expert from the episode's initial state; ``act`` replays the plan.
* :func:`replay_policy` -- the pure retriever (:mod:`ectlab.eval.replay`): the nearest
  training demonstration of the nearest demonstrated instruction, replayed open loop.

A policy that lives in another environment is served over openpi's websocket protocol and
reached with ``remote: "ws://host:port"`` instead of ``factory`` (:mod:`ectlab.eval.remote`;
:func:`external_spec` turns either config entry into a factory and its kwargs).

Command line (one suite's episodes)::

    python -m ectlab.eval.external --policy ectlab.eval.external:oracle_policy \\
        --episodes results/episodes/goal/*.hdf5 --out /tmp/oracle_goal.parquet --name oracle
    python -m ectlab.eval.external --remote ws://127.0.0.1:8000 --keys '{...}' \\
        --episodes results/episodes/goal/*.hdf5 --out /tmp/pi0_goal.parquet --name pi0
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np


class PolicySpecError(ValueError):
    """A policy factory spec cannot be imported or does not give a usable policy."""


def load_factory(spec: str):
    """``"package.module:attribute"`` -> the callable it names."""
    if not isinstance(spec, str) or ":" not in spec:
        raise PolicySpecError(f"policy factory must be 'package.module:factory', got {spec!r}")
    mod_name, attr = spec.split(":", 1)
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise PolicySpecError(f"cannot import {mod_name!r} for policy {spec!r}: {e}") from e
    try:
        fn = getattr(mod, attr)
    except AttributeError as e:
        raise PolicySpecError(f"{mod_name!r} has no attribute {attr!r} (policy {spec!r})") from e
    if not callable(fn):
        raise PolicySpecError(f"policy factory {spec!r} is not callable")
    return fn


def make_policy(spec: str, kwargs: dict | None = None):
    """Build a policy from a factory spec and check that it has ``act``."""
    policy = load_factory(spec)(**dict(kwargs or {}))
    if not callable(getattr(policy, "act", None)):
        raise PolicySpecError(f"policy factory {spec!r} returned {type(policy).__name__}, which has no act()")
    return policy


def external_spec(entry: dict) -> tuple[str, dict]:
    """A config entry of ``external_policies`` -> ``(factory spec, kwargs)``: ``factory`` /
    ``kwargs`` as given, or ``remote`` (+ ``keys`` and the remote options) as
    ``ectlab.eval.remote:remote_policy`` and its kwargs."""
    if entry.get("remote") is not None:
        if entry.get("factory") is not None:
            raise PolicySpecError(f"external policy {entry.get('name')!r}: give factory or remote, not both")
        from .remote import remote_spec
        return remote_spec(entry)
    if entry.get("factory") is None:
        raise PolicySpecError(f"external policy {entry.get('name')!r}: needs factory or remote")
    return entry["factory"], dict(entry.get("kwargs") or {})


def evaluate_external(*, policy: str, kwargs: dict | None, name: str, episode_files: Sequence[str], out_path: str,
                      n_envs: int = 8, n_exec: int = 8, settle_steps: int = 10, horizon=None,
                      terminate_on_success: bool = True) -> dict:
    """Roll out the policy ``policy`` (factory spec) on the stored episodes; write parquet records."""
    from .cells import load_episodes
    from .rollout import RolloutConfig, evaluate, write_records
    pol = make_policy(policy, kwargs)
    eps = [e for p in episode_files for e in load_episodes(p)]
    if callable(getattr(pol, "reset", None)):
        pol.reset(eps)
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=settle_steps, n_envs=n_envs,
                        terminate_on_success=bool(terminate_on_success))
    try:
        records = evaluate(pol, eps, cfg,
                           model_info={"arch": "external", "method": str(name), "scale": 100, "seed": 0})
    finally:
        if callable(getattr(pol, "close", None)):
            pol.close()                        # a remote policy's connection
    write_records(records, out_path)          # only complete runs: a failed one leaves no records
    n = len(records)
    return {"episodes": n, "success_rate": sum(r["success"] for r in records) / max(n, 1), "out": str(out_path)}


# ----------------------------------------------------------------------------- reference policies
class OraclePolicy:
    """The privileged oracle through the policy interface (module docstring)."""

    def __init__(self, n_exec: int = 8, horizon: int = 16, settle_steps: int = 10):
        self.n_exec, self.horizon, self.settle_steps = int(n_exec), int(horizon), int(settle_steps)
        self._replay = None

    def reset(self, episodes) -> None:
        from . import instruction_grammar as lang
        from .oracle import ParseError, parse_instruction
        from .scripted import ScriptedPolicy, plan_for_episode
        plans = {}
        for e in episodes:
            try:
                goals = parse_instruction(e.instruction, lang.layout(e.scene))
            except ParseError:
                continue                       # an unparsed instruction: the oracle stays still
            plans[e.key] = plan_for_episode(e, goals, settle_steps=self.settle_steps)
        self._replay = ScriptedPolicy(plans, n_exec=self.n_exec, horizon=self.horizon)

    def act(self, obs: dict, texts: list[str], keys=None) -> np.ndarray:
        if self._replay is None:
            raise RuntimeError("OraclePolicy.reset(episodes) must be called before act()")
        return self._replay.act(obs, texts, keys=keys)


def oracle_policy(n_exec: int = 8, horizon: int = 16, settle_steps: int = 10) -> OraclePolicy:
    return OraclePolicy(n_exec=n_exec, horizon=horizon, settle_steps=settle_steps)


class ReplayPolicy:
    """The nearest-demonstration replay through the policy interface."""

    def __init__(self, demo_files: Sequence[str], embeddings: str | Sequence[str], subsets: str | None = None,
                 scale: int = 100, n_exec: int = 8):
        from ..language.embeddings import load_embeddings
        from .replay import load_demo_bank
        names = None
        if subsets:
            with open(subsets) as fh:
                names = json.load(fh)[str(int(scale))]
        self.bank = load_demo_bank(list(demo_files), names)
        self.embeddings: dict = {}
        for p in [embeddings] if isinstance(embeddings, (str, Path)) else list(embeddings):
            self.embeddings.update(load_embeddings(p))
        self.n_exec = int(n_exec)
        self._replay = None

    def reset(self, episodes) -> None:
        from .replay import NearestDemoReplay
        self._replay = NearestDemoReplay(self.bank, episodes, self.embeddings, n_exec=self.n_exec)

    def act(self, obs: dict, texts: list[str], keys=None) -> np.ndarray:
        if self._replay is None:
            raise RuntimeError("ReplayPolicy.reset(episodes) must be called before act()")
        return self._replay.act(obs, texts, keys=keys)


def replay_policy(demo_files: Sequence[str], embeddings: str | Sequence[str], subsets: str | None = None,
                  scale: int = 100, n_exec: int = 8) -> ReplayPolicy:
    return ReplayPolicy(demo_files, embeddings, subsets, scale, n_exec)


def external_table(record_files):
    """Success per external policy x suite x cell with Wilson 95% intervals, and the share
    of choice labels that are retrieval-like on the counterfactual cells."""
    import pandas as pd

    from ..stats import wilson
    from .choice_labels import record_choices
    from .rollout import read_records
    rows = []
    for p in record_files:
        rec = read_records(p)
        for (name, suite, cell), g in rec.groupby(["method", "suite", "cell"], sort=False):
            k, n = int(g.success.sum()), len(g)
            pr, lo, hi = wilson(k, n)
            labs = [record_choices(r)["choice_label"] for r in g.to_dict("records")]
            retr = sum(lab in ("source_retrieval", "other_task_retrieval") for lab in labs)
            rows.append({"policy": name, "suite": suite, "cell": cell, "n": n, "successes": k, "rate": round(pr, 4),
                         "lo": round(lo, 4), "hi": round(hi, 4), "retrieval_like": retr})
    return pd.DataFrame(rows, columns=["policy", "suite", "cell", "n", "successes", "rate", "lo", "hi",
                                       "retrieval_like"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Run an importable policy on stored ectlab episodes.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--policy", help="package.module:factory")
    src.add_argument("--remote", help="ws://host:port of a policy server (openpi's protocol; ectlab.eval.serve)")
    ap.add_argument("--kwargs", default="{}", help="JSON object of factory keyword arguments (or remote options: "
                                                   "timeout, api_key_env, requests, ...)")
    ap.add_argument("--keys", default=None, help="remote: JSON key map {server key: ectlab source}")
    ap.add_argument("--name", default="external")
    ap.add_argument("--episodes", nargs="+", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--n-exec", type=int, default=8)
    a = ap.parse_args(argv)
    kwargs = json.loads(a.kwargs)
    if a.remote:
        entry = {"name": a.name, "remote": a.remote, **kwargs}
        if a.keys:
            entry["keys"] = json.loads(a.keys)
        policy, kwargs = external_spec(entry)
    else:
        policy = a.policy
    from .remote import RemotePolicyError
    from .rollout import PolicyActionError
    try:
        res = evaluate_external(policy=policy, kwargs=kwargs, name=a.name, episode_files=a.episodes,
                                out_path=a.out, n_envs=a.n_envs, n_exec=a.n_exec)
    except (PolicySpecError, PolicyActionError, RemotePolicyError) as e:
        print(f"ectlab.eval.external: error: {e}\nno records written to {a.out}", file=sys.stderr)
        return 1
    print(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
