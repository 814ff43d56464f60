"""Issue 25's target "the loopback oracle through the wire equals the in-process oracle on
every stored episode of the smoke config".

Serves ``ectlab.eval.external:oracle_policy`` with ``python -m ectlab.eval.serve`` (its own
process, 127.0.0.1, any free port, ``--episodes`` every stored file), then per suite rolls
the oracle out on the suite's stored episode files twice -- in-process
(``factory``) and through a ``remote:`` entry (:func:`ectlab.eval.external.evaluate_external`
both times, with the config's ``eval`` settings: ``n_envs``, ``n_exec``, ``settle_steps``,
``horizon``) -- and compares the records field for field (every column, JSON of each value).

Usage (after the episode targets of the smoke config exist)::

    snakemake results/episodes/{suite}/{cell}.hdf5 ... -j1 --configfile config/smoke.yaml
    python bench/remote_oracle_check.py [--config config/smoke.yaml] [--episodes 'results/episodes/*/*.hdf5']
        [--requests auto|batched|pipelined|serial] [--horizon N] [--json OUT]

Prints per suite and in total: episodes compared, identical records, differing fields; exit
status 1 when any record differs.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ectlab.eval import external as X  # noqa: E402
from ectlab.eval.rollout import read_records  # noqa: E402

FACTORY = "ectlab.eval.external:oracle_policy"


def merged_config(path: str) -> dict:
    """config/config.yaml updated by ``path`` (as Snakemake merges them)."""
    def merge(a, b):
        for k, v in b.items():
            a[k] = merge(dict(a.get(k) or {}), v) if isinstance(v, dict) and isinstance(a.get(k), dict) else v
        return a
    base = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    return merge(base, yaml.safe_load(Path(path).read_text()) or {}) if Path(path).resolve() != \
        (REPO / "config" / "config.yaml").resolve() else base


def serve(files: list[str]):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "ectlab.eval.serve", "--policy", FACTORY, "--port", "0",
                             "--episodes", *files], cwd=REPO, env=env, stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"serving .* on (ws://127\.0\.0\.1:\d+)", line)
        if m:
            threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
            return proc, m.group(1), lines
    proc.kill()
    raise SystemExit("the server did not start:\n" + "".join(lines))


def compare(a, b) -> tuple[int, int, dict]:
    """(records, identical records, {field: differing records})."""
    if a.columns.tolist() != b.columns.tolist():
        raise SystemExit(f"columns differ: {a.columns.tolist()} vs {b.columns.tolist()}")
    same, fields = 0, defaultdict(int)
    for ra, rb in zip(a.to_dict("records"), b.to_dict("records")):
        diff = [k for k in ra if json.dumps(ra[k], default=str) != json.dumps(rb[k], default=str)]
        same += not diff
        for k in diff:
            fields[k] += 1
    if len(a) != len(b):
        fields["<number of records>"] = abs(len(a) - len(b))
    return max(len(a), len(b)), same, dict(fields)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="config/smoke.yaml")
    ap.add_argument("--episodes", default="results/episodes/*/*.hdf5", help="glob of the stored episode files")
    ap.add_argument("--requests", default="auto")
    ap.add_argument("--horizon", type=int, default=None, help="override the config's eval.horizon")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    ev = merged_config(a.config)["eval"]
    horizon = a.horizon if a.horizon is not None else ev.get("horizon")
    files = sorted(glob.glob(a.episodes))
    if not files:
        raise SystemExit(f"no episode files match {a.episodes!r}")
    by_suite: dict[str, list[str]] = defaultdict(list)
    for f in files:
        by_suite[Path(f).parent.name].append(f)
    settings = dict(n_envs=int(ev["n_envs"]), n_exec=int(ev["n_exec"]), settle_steps=int(ev["settle_steps"]),
                    horizon=horizon)
    print(f"{len(files)} episode files, {len(by_suite)} suites; {settings}; requests={a.requests}", flush=True)
    proc, url, lines = serve(files)
    out: dict = {"config": a.config, "settings": settings, "requests": a.requests, "suites": {}}
    t_local = t_remote = 0.0
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for suite, fs in sorted(by_suite.items()):
                local, remote = Path(tmp) / f"{suite}_local.parquet", Path(tmp) / f"{suite}_remote.parquet"
                t0 = time.perf_counter()
                X.evaluate_external(policy=FACTORY, kwargs={}, name="oracle", episode_files=fs,
                                    out_path=str(local), **settings)
                t1 = time.perf_counter()
                spec, kw = X.external_spec({"name": "oracle", "remote": url, "requests": a.requests})
                X.evaluate_external(policy=spec, kwargs=kw, name="oracle", episode_files=fs, out_path=str(remote),
                                    **settings)
                t2 = time.perf_counter()
                t_local, t_remote = t_local + t1 - t0, t_remote + t2 - t1
                ra, rb = read_records(local), read_records(remote)
                n, same, fields = compare(ra, rb)
                out["suites"][suite] = {"files": len(fs), "episodes": n, "identical": same, "differing_fields": fields,
                                        "success_local": int(ra.success.sum()), "success_remote": int(rb.success.sum()),
                                        "local_s": round(t1 - t0, 2), "remote_s": round(t2 - t1, 2)}
                print(f"{suite}: {len(fs)} files, {n} episodes, {same} identical, success {int(ra.success.sum())} / "
                      f"{int(rb.success.sum())}, {t1 - t0:.1f} s in-process, {t2 - t1:.1f} s wire"
                      + (f"; differing fields {fields}" if fields else ""), flush=True)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    tot_n = sum(s["episodes"] for s in out["suites"].values())
    tot_same = sum(s["identical"] for s in out["suites"].values())
    out.update(episodes=tot_n, identical=tot_same, local_s=round(t_local, 2), remote_s=round(t_remote, 2),
               server_log=[ln.strip() for ln in lines if "connection " in ln])
    print(f"total: {tot_n} episodes compared, {tot_same} identical ({t_local:.1f} s in-process, "
          f"{t_remote:.1f} s through the wire)")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0 if tot_same == tot_n else 1


if __name__ == "__main__":
    raise SystemExit(main())
