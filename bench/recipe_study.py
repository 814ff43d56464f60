#!/usr/bin/env python
"""The recipe study (issue: competent policies): train candidate recipes on the default
tasks, score ID success on the stored ``id`` episodes and the offline validation metrics,
and write the table to ``docs/recipe_study.md``.  Swap and Task are never consulted.

    python bench/recipe_study.py run --recipes baseline gripper_only --methods standard ect_data
    python bench/recipe_study.py table            # docs/recipe_study.md from results/recipe_study/

Needs the default run's data stages first:
    snakemake -j2 results/counterparts/pair_index.csv results/subsets/subsets.json \
        results/language/embeddings.npz results/episodes/spatial/id.hdf5 results/episodes/goal/id.hdf5

``run`` trains two jobs at a time (one thread each, as the workflow does on 2 cores); a
finished run (``result.json`` present) is skipped, an interrupted one resumes from its
checkpoint.  Recipes: ``ectlab.studies.recipe.RECIPES``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import subprocess
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    from ectlab.studies.recipe import RECIPES, build_data, load_results, run_one, study_table
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--recipes", nargs="+", default=list(RECIPES))
    r.add_argument("--methods", nargs="+", default=["standard", "ect_data"])
    r.add_argument("--arch", default="prefix")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--steps", type=int, default=None, help="updates (default: the config's)")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--out", default="results/recipe_study")
    r.add_argument("--config", default=None)
    r.add_argument("--protocol", default="recipe", help="task set: recipe (2 per suite) or default (the config's)")
    one = sub.add_parser("one")
    one.add_argument("recipe")
    one.add_argument("method")
    one.add_argument("--arch", default="prefix")
    one.add_argument("--seed", type=int, default=0)
    one.add_argument("--steps", type=int, default=None)
    one.add_argument("--out", default="results/recipe_study")
    one.add_argument("--config", default=None)
    one.add_argument("--protocol", default="recipe")
    rv = sub.add_parser("revalidate", help="recompute the validation of finished runs")
    rv.add_argument("--out", default="results/recipe_study")
    ne = sub.add_parser("n_exec", help="re-score finished runs' ID success with another n_exec (inference setting)")
    ne.add_argument("--out", default="results/recipe_study")
    ne.add_argument("--n-exec", type=int, required=True)
    ne.add_argument("--recipes", nargs="*", default=None)
    t = sub.add_parser("table")
    t.add_argument("--out", default="results/recipe_study")
    t.add_argument("--md", default="docs/recipe_study.md")
    a = ap.parse_args(argv)
    if a.cmd == "one":
        res = run_one(a.recipe, a.method, a.arch, a.seed, a.steps, a.out, a.config, protocol=a.protocol)
        print({k: res[k] for k in ("recipe", "method", "cpu_minutes_train", "id")})
        return 0
    if a.cmd == "revalidate":
        from ectlab.studies.recipe import revalidate
        print(revalidate(a.out), "runs revalidated")
        return 0
    if a.cmd == "n_exec":
        import json
        from ectlab.studies.recipe import eval_id, study_config
        cfg = study_config(None)
        for p in sorted(Path(a.out).glob("*/*/result.json")):
            res = json.loads(p.read_text())
            if a.recipes and res["recipe"] not in a.recipes:
                continue
            res[f"id_nexec{a.n_exec}"] = eval_id(p.parent / "policy.pt", cfg, n_exec=a.n_exec)
            p.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
            print(res["recipe"], res["method"], {k: v["successes"] for k, v in res[f"id_nexec{a.n_exec}"].items()})
        return 0
    if a.cmd == "table":
        df = study_table(load_results(a.out))
        text = Path(a.md).read_text() if Path(a.md).exists() else ""
        begin, end = "<!-- table:begin -->", "<!-- table:end -->"
        table = df.to_markdown(index=False) if len(df) else "(no runs)"
        if begin in text and end in text:
            text = text[: text.index(begin) + len(begin)] + "\n" + table + "\n" + text[text.index(end):]
        else:
            text += f"\n{begin}\n{table}\n{end}\n"
        Path(a.md).write_text(text)
        print(table)
        return 0
    for v in sorted({RECIPES[x]["data"] for x in a.recipes} - {"default"}):
        build_data(v, a.out, a.config)
    # matched-epoch recipes (steps_factor > 1) concern the enlarged ECT pool only
    todo = [(x, m) for x in a.recipes for m in a.methods
            if not (m == "standard" and RECIPES[x].get("steps_factor", 1) > 1)
            and not (Path(a.out) / x / f"{a.arch}_{m}_seed{a.seed}" / "result.json").exists()]
    running: list[tuple[subprocess.Popen, str]] = []
    t0 = time.time()
    while todo or running:
        while todo and len(running) < a.jobs:
            x, m = todo.pop(0)
            log = Path(a.out) / "logs" / f"{x}_{a.arch}_{m}_seed{a.seed}.log"
            log.parent.mkdir(parents=True, exist_ok=True)
            cmd = [sys.executable, __file__, "one", x, m, "--arch", a.arch, "--seed", str(a.seed), "--out", a.out,
                   "--protocol", a.protocol]
            if a.steps:
                cmd += ["--steps", str(a.steps)]
            if a.config:
                cmd += ["--config", a.config]
            running.append((subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT), f"{x}/{m}"))
        time.sleep(2)
        for p, name in list(running):
            if p.poll() is not None:
                running.remove((p, name))
                print(f"[{time.time() - t0:6.0f}s] {name}: exit {p.returncode}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
