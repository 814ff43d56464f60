# Workflow profile Snakemake picks up by itself (profiles/default next to the Snakefile).
# A job whose process was killed (kill -9, power loss, a cluster pre-emption) leaves its
# outputs marked incomplete; rerunning them is always safe here, because every stage
# writes to a temporary name and renames at the end, and training resumes from its
# checkpoint.  After a killed Snakemake, `snakemake --unlock` once, then rerun.
rerun-incomplete: true
