"""Snakemake script for rule `evaluate_replay`: the nearest-demonstration replay reference."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.replay import evaluate_replay  # noqa: E402

p = snakemake.params
print(evaluate_replay(demo_files=list(snakemake.input.demos), subsets=snakemake.input.subsets,
                      episode_files=list(snakemake.input.episodes), embeddings=snakemake.input.embeddings,
                      out_path=snakemake.output[0], n_envs=p.n_envs, n_exec=p.n_exec,
                      settle_steps=p.settle_steps, horizon=p.horizon,
                      terminate_on_success=p.terminate_on_success, scale=p.scale))
