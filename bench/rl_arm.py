"""One RL arm at a config's `rl:` size, outside the workflow: CPU-minutes and the curve.

    python bench/rl_arm.py --policy results/models/prefix/standard/s100/seed0/policy.pt \
        [--config config/config.yaml] [--embeddings results/language/embeddings.npz] \
        [--work results/work/rl_bench/NAME] [--updates N] [--evaluate --model prefix,standard,0]
    python bench/rl_arm.py --start --policy ... --work WORK_START   # the paired start curve
    python bench/rl_arm.py --table OUT WORK[:START] [WORK[:START] ...]
    python bench/rl_arm.py --paired WORK:START [WORK:START ...]   # training-time RL - start

Runs :func:`ectlab.rl.pipeline.rl_job` with the parameters the `rl_train` rule passes
(the config's `rl:` block, n_exec and settle steps resolved from `eval`, every suite's
tasks, the reserved stored-episode indices) on any imitation checkpoint, e.g. one of the
first-step study's models, and prints the process CPU time, the wall time and the
training-time success per update. Resumable: a rerun with the same arguments continues at
the last update boundary (``--updates`` stops earlier; a later call goes on).

``--start`` runs the `rl_start_curve` rule's job instead (:func:`ectlab.rl.pipeline.rl_start_job`):
the frozen start on every update's episodes, into ``WORK/start_curve.csv``, the paired
baseline of a PPO run made with the same arguments; it skips the optimisation an
``--set lr=0 --set value_lr=0`` PPO run would spend (the rows are the same).

``--evaluate`` then rolls the start and the RL model out on every cell of the stored
episodes (the `evaluate` rule's settings) into ``WORK/eval/{before,after}/{suite}.parquet``;
``--partial`` lets ``--evaluate`` take an unfinished run: the checkpoint at its last finished
update N, into ``WORK/eval_uN/`` (never ``WORK/eval/``, so it cannot pass for the finished
model). ``--table`` writes the `rl_table` / `rl_curves` outputs (tab. pirl, the curves figure) of
several such work directories into OUT (``--eval-dir eval_uN`` for partial evaluations;
``WORK:START`` draws the start curve of START dashed beside WORK's). ``--paired`` prints the `rl_training` table (RL
against the frozen start on the same episodes, the later half of the updates, paired
Newcombe interval and McNemar test) of PPO work directories and their start-curve
directories (``start_curve.csv`` from ``--start``, else the ``curve.csv`` of an lr = 0 run),
over the updates both have so far, so unfinished runs can be compared.
"""
from __future__ import annotations

import argparse
import csv
import json
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rl_params(cfg: dict) -> dict:
    """What workflow/rules/rl.smk passes to rl_job, from a validated config."""
    from ectlab.config import n_tasks
    from ectlab.tasks.suites import task_names

    rl, ev = cfg["rl"], cfg["eval"]
    block = {k: v for k, v in rl.items() if k not in ("arms", "scale", "threads", "mem_mb", "runtime")}
    block["n_exec"] = rl["n_exec"] if rl["n_exec"] is not None else ev["n_exec"]
    block["settle_steps"] = ev["settle_steps"]
    tasks = [(s, t) for s in cfg["suites"] for t in task_names(s)[: n_tasks(cfg, s)]]
    reserved = max(ev["episodes_per_task"], ev["probe_episodes_per_rule"], cfg["mech"]["episodes_per_task"])
    sim = {k: cfg["sim"][k] for k in ("image_size", "control_hz", "physics_dt")}
    return {"rl": block, "tasks": tasks, "master_seed": cfg["seed"], "reserved": reserved, **sim}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", help="the imitation checkpoint (not with --table)")
    ap.add_argument("--config", default=str(ROOT / "config/config.yaml"))
    ap.add_argument("--embeddings", default="results/language/embeddings.npz")
    ap.add_argument("--work", default=None, help="work directory (default results/work/rl_bench/<policy dir name>)")
    ap.add_argument("--updates", type=int, default=None, help="stop after this many updates in total")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default rl.threads)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override an rl: key (YAML value), e.g. --set lr=5e-6; the config is validated again")
    ap.add_argument("--start", action="store_true", help="the frozen start's paired curve instead of PPO")
    ap.add_argument("--evaluate", action="store_true", help="evaluate start and RL model on every cell")
    ap.add_argument("--partial", action="store_true",
                    help="with --evaluate: an unfinished run's checkpoint at its last update N, into WORK/eval_uN")
    ap.add_argument("--eval-dir", default="eval", help="with --table: the evaluation subdirectory of each WORK")
    ap.add_argument("--model", default=None, help="arch,method,seed of the start model (the tables' labels)")
    ap.add_argument("--table", nargs="+", metavar=("OUT", "WORK[:START]"),
                    help="write tab. pirl and the curves of WORK dirs (START: its frozen start's curve, dashed)")
    ap.add_argument("--paired", nargs="+", metavar="WORK:START", help="print RL - start on the same episodes")
    a = ap.parse_args(argv)
    if a.table:
        return table(a.table[0], a.table[1:], a.config, eval_dir=a.eval_dir)
    if a.paired:
        return paired(a.paired, a.config)
    if not a.policy:
        ap.error("--policy is required (except with --table)")

    from ectlab.config import load_config
    from ectlab.rl.pipeline import rl_job

    cfg = load_config(a.config)
    if a.set:
        import yaml
        from ectlab.config import validate_config

        for kv in a.set:
            key, _, val = kv.partition("=")
            if key not in cfg["rl"]:
                raise SystemExit(f"--set {kv}: rl.{key} is not a key of the rl: block")
            v = yaml.safe_load(val)
            if isinstance(v, str):           # YAML 1.1 reads 5e-6 (no dot) as a string
                try:
                    v = float(v)
                except ValueError:
                    pass
            cfg["rl"][key] = v
        cfg = validate_config(cfg)
    p = rl_params(cfg)
    work = Path(a.work or f"results/work/rl_bench/{Path(a.policy).parent.name}")
    info = {}
    if a.model:
        arch, method, seed = a.model.split(",")
        info = {"arch": arch, "method": method, "scale": int(cfg["rl"]["scale"]), "seed": int(seed)}
    t0, c0 = time.perf_counter(), time.process_time()
    if a.start:
        if a.evaluate:
            ap.error("--start and --evaluate do not go together")
        from ectlab.rl.pipeline import rl_start_job

        rows = rl_start_job(start_policy=a.policy, embeddings=a.embeddings, work_dir=str(work), output=None,
                            threads=a.threads or cfg["rl"]["threads"], max_updates=a.updates, **p)
        print(json.dumps({"rows": len(rows), "wall_s": round(time.perf_counter() - t0, 1),
                          "cpu_s_this_call": round(time.process_time() - c0, 1)}))
        for r in rows:
            print(f"{r['update']}\t{r['successes']}/{r['episodes']}\t{float(r['cpu_seconds']):.0f} CPU-s")
        return 0
    meta_path = work / "config.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    if meta.get("summary", {}).get("finished") and (work / "policy.pt").exists():
        summary = meta["summary"]        # rl_job would start a finished run afresh
        print(f"{work}: RL finished earlier; not rerun")
    else:
        summary = rl_job(start_policy=a.policy, embeddings=a.embeddings, work_dir=str(work), outputs={},
                         threads=a.threads or cfg["rl"]["threads"], max_updates=a.updates, model_info=info, **p)
    if info and meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("model") != info:
            meta["model"] = info
            meta_path.write_text(json.dumps(meta, indent=2, sort_keys=True))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ru = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps({"summary": summary, "wall_s": round(wall, 1), "cpu_s_this_call": round(cpu, 1),
                      "max_rss_mb": round(ru.ru_maxrss / 1024)}, indent=1, default=str))
    curve = work / "curve.csv"
    if curve.exists():
        rows = list(csv.DictReader(curve.open()))
        keys = [k for k in ("update", "successes", "episodes", "success_rate", "approx_kl", "clip_frac",
                            "value_loss", "cpu_seconds") if rows and k in rows[0]]
        print("\t".join(keys))
        for r in rows:
            print("\t".join(str(r[k]) for k in keys))
    if a.evaluate:
        if not summary["finished"] and not a.partial:
            raise SystemExit(f"{work}: RL has not finished (update {summary['end_update']} of "
                             f"{cfg['rl']['updates']}); nothing to evaluate (--partial evaluates that checkpoint)")
        if not a.model:
            raise SystemExit("--evaluate needs --model arch,method,seed")
        sub = "eval" if summary["finished"] else f"eval_u{summary['end_update']}"
        evaluate_both(cfg, a.policy, work / "policy.pt", a.embeddings, work / sub, a.model)
    return 0


def evaluate_both(cfg: dict, start: str, rl_policy: Path, embeddings: str, out: Path, model: str) -> None:
    """The `evaluate` rule on every suite and cell, for the start and the RL model."""
    from ectlab.eval.pipeline import evaluate_model

    arch, method, seed = model.split(",")
    ev = cfg["eval"]
    for stage, pol in (("before", start), ("after", str(rl_policy))):
        for suite in cfg["suites"]:
            path = out / stage / f"{suite}.parquet"
            if path.exists():
                continue
            path.parent.mkdir(parents=True, exist_ok=True)
            info = {"arch": arch, "method": method, "scale": cfg["rl"]["scale"], "seed": int(seed)}
            if stage == "after":
                info["stage"] = "rl"
            c0 = time.process_time()
            evaluate_model(policy_path=pol, episode_files=[f"results/episodes/{suite}/{c}.hdf5" for c in ev["cells"]],
                           embeddings=embeddings, out_path=str(path), model_info=info, n_envs=ev["n_envs"],
                           n_exec=ev["n_exec"], settle_steps=ev["settle_steps"],
                           terminate_on_success=ev["terminate_on_success"], horizon=ev["horizon"],
                           torch_threads=ev["torch_threads"], seed=cfg["seed"])
            print(f"{stage} {suite}: {time.process_time() - c0:.0f} CPU-s -> {path}")


def table(out: str, works: list[str], config: str, eval_dir: str = "eval") -> int:
    """tab. pirl and the curves figure of the work directories ``works`` (their ``eval_dir`` records)."""
    from ectlab.config import load_config
    from ectlab.report import pirl

    cfg = load_config(config)
    pairs = [w.partition(":") for w in works]
    works = [w for w, _, _ in pairs]
    starts = [_start_curve(s) for _, sep, s in pairs if sep]
    if starts and len(starts) != len(works):
        raise SystemExit("--table: give a START for every WORK or for none")
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    before = sorted(str(p) for w in works for p in Path(w, eval_dir, "before").glob("*.parquet"))
    after = sorted(str(p) for w in works for p in Path(w, eval_dir, "after").glob("*.parquet"))
    if not before or not after:
        raise SystemExit(f"--table: no records in {eval_dir}/before and {eval_dir}/after of {', '.join(works)}")
    df = pirl.write_pirl_table(before, after, str(o / "pirl.csv"), str(o / "pirl.md"), str(o / "pirl.tex"),
                               alpha=cfg["stats"]["alpha"])
    print(df.to_string(index=False))
    models = []
    for w in works:
        info = json.loads(Path(w, "config.json").read_text())["model"]
        models.append((info["arch"], info["method"], info["scale"], info["seed"]))
    curves = pirl.rl_curves_figure([str(Path(w, "curve.csv")) for w in works], models, o / "rl_curves.png",
                                   alpha=cfg["stats"]["alpha"], start_files=[str(s) for s in starts] or None)
    curves.to_csv(o / "rl_curves.csv", index=False)
    return 0


def _start_curve(start: str) -> Path:
    """START's paired baseline: ``start_curve.csv`` (``--start``), else an lr = 0 run's ``curve.csv``."""
    sp = Path(start, "start_curve.csv")
    return sp if sp.exists() else Path(start, "curve.csv")


def paired(pairs: list[str], config: str) -> int:
    """Print the `rl_training` table of ``WORK:START`` pairs over the updates both curves have."""
    import tempfile

    import pandas as pd

    from ectlab.config import load_config
    from ectlab.report.pirl import rl_training_table

    cfg = load_config(config)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, pair in enumerate(pairs):
            work, sep, start = pair.partition(":")
            if not sep:
                raise SystemExit(f"--paired {pair}: expected WORK:START")
            sp = _start_curve(start)
            cp = Path(work, "curve.csv")
            for f in (cp, sp):
                if not f.exists():
                    raise SystemExit(f"--paired {pair}: {f} does not exist")
            rl, st = (pd.read_csv(f, dtype={"outcomes": str}) for f in (cp, sp))
            common = sorted(set(rl["update"]) & set(st["update"]))
            if not common:
                raise SystemExit(f"--paired {pair}: {cp} and {sp} have no update in common")
            files = []
            for name, df in (("rl", rl), ("start", st)):
                f = Path(tmp, f"{i}_{name}.csv")
                df[df["update"].isin(common)].to_csv(f, index=False)
                files.append(str(f))
            meta = Path(work, "config.json")
            info = json.loads(meta.read_text()).get("model", {}) if meta.exists() else {}
            model = (info.get("arch", "?"), info.get("method", Path(work).name), info.get("scale", 0),
                     info.get("seed", 0))
            t = rl_training_table([files[0]], [files[1]], [model], alpha=cfg["stats"]["alpha"])
            t.insert(0, "work", Path(work).name)
            rows.append(t)
    print(pd.concat(rows).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
