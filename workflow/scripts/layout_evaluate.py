"""Snakemake script for rule `layout_evaluate`: one layout-study model on its cells."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.evaluation import evaluate_layout_model  # noqa: E402

p = snakemake.params
print(evaluate_layout_model(policy_path=snakemake.input.policy, episode_files=list(snakemake.input.episodes),
                            embeddings=snakemake.input.embeddings, out_path=snakemake.output[0], model=p.model,
                            seed=p.seed, n_envs=p.n_envs, n_exec=p.n_exec, settle_steps=p.settle_steps,
                            horizon=p.horizon, terminate_on_success=p.terminate_on_success,
                            torch_threads=p.torch_threads, eval_seed=p.eval_seed))
