"""Snakemake script for the generated rules `mech_readout` and `mech_patching` (mech.smk):
one diagnosis model; the analysis is the rule's name."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.mech.pipeline import patching_job, readout_job  # noqa: E402

run = {"mech_readout": readout_job, "mech_patching": patching_job}[snakemake.rule]
p = snakemake.params
i = snakemake.input
print(run(policy_path=i.policy, records_path=i.records, labels_path=i.labels,
          episode_files=list(i.episodes), demo_files=list(i.demos), embeddings=i.embeddings,
          out_path=snakemake.output[0], suite=p.suite, trained_tasks=list(p.tasks),
          min_queries=p.min_queries, max_per_task=p.max_per_task, settle_steps=p.settle_steps,
          seed=p.seed, model_info=dict(p.model_info)))
