"""Snakemake script for rule `evaluate` (and `stress_eval`, `probe_eval`, `mech_evaluate`, `rl_evaluate`): one
model on one suite's stored episodes."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.pipeline import evaluate_model  # noqa: E402

p = snakemake.params
emb = snakemake.input.embeddings
emb = [emb] if isinstance(emb, str) else list(emb)     # the probes add their own table
print(evaluate_model(policy_path=snakemake.input.policy, episode_files=list(snakemake.input.episodes),
                     embeddings=emb, out_path=snakemake.output[0],
                     model_info=dict(p.model_info), n_envs=p.n_envs, n_exec=p.n_exec,
                     settle_steps=p.settle_steps, terminate_on_success=p.terminate_on_success, horizon=p.horizon, torch_threads=p.torch_threads,
                     seed=p.seed))
