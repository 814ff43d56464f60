"""Snakemake script for rule `labels` (and `mech_labels`)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.pipeline import label_model_suite  # noqa: E402

p = snakemake.params
print(label_model_suite(records_path=snakemake.input.records, demo_files=list(snakemake.input.demos),
                        out_path=snakemake.output[0], max_per_task=p.max_per_task, metric=p.metric,
                        trained_tasks=list(p.trained_tasks)))
