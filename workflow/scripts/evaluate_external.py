"""Snakemake script for rule `evaluate_external`: a configured policy on one suite's episodes."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.external import evaluate_external  # noqa: E402

p = snakemake.params
print(evaluate_external(policy=p.policy, kwargs=dict(p.kwargs), name=snakemake.wildcards.name,
                        episode_files=list(snakemake.input.episodes), out_path=snakemake.output[0],
                        n_envs=p.n_envs, n_exec=p.n_exec, settle_steps=p.settle_steps, horizon=p.horizon,
                        terminate_on_success=p.terminate_on_success))
