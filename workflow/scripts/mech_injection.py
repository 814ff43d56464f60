"""Snakemake script for rule `mech_injection`: persistent injection, one diagnosis model."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.mech.pipeline import injection_job  # noqa: E402

p = snakemake.params
print(injection_job(policy_path=snakemake.input.policy, episode_file=snakemake.input.episodes,
                    embeddings=snakemake.input.embeddings, records_out=snakemake.output.records,
                    out_path=snakemake.output.outcomes, suite=p.suite, tasks=list(p.tasks),
                    n_rollouts=p.n_rollouts, n_envs=p.n_envs, n_exec=p.n_exec, settle_steps=p.settle_steps,
                    horizon=p.horizon, terminate_on_success=p.terminate_on_success,
                    torch_threads=p.torch_threads, seed=p.seed, model_info=dict(p.model_info)))
