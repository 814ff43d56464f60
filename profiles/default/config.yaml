# Workflow profile Snakemake picks up by itself (profiles/default next to the Snakefile).
# A job whose process was killed (kill -9, power loss, a cluster pre-emption) leaves its
# outputs marked incomplete; rerunning them is always safe here, because every stage
# writes to a temporary name and renames at the end, and training resumes from its
# checkpoint.  After a killed Snakemake, `snakemake --unlock` once, then rerun.
rerun-incomplete: true

# Scheduling overhead of Snakemake's own process (issue 22; measured with
# bench/scheduler_overhead.py, numbers in docs/performance.md).  Snakemake 9's job rate limiter
# (default 100 jobs / 1 s) re-runs the scheduling pass one timespan after every pass that
# leaves ready jobs waiting, and every finished job starts one more such timer chain, so
# with many ready jobs waiting for the two cores the master made tens of passes per
# second (each one statting every ready job's inputs): 22-44% of a core in the default
# run.  A 10 s timespan cuts those passes tenfold; 1000 jobs per 10 s never binds here.
# The Snakefile's onsuccess/onerror hooks cancel the timers still pending at the end, so
# the longer timespan does not delay Snakemake's exit.
max-jobs-per-timespan: "1000/10s"
# The greedy job selector instead of the ILP one, which runs a CBC subprocess for every
# selection (about 5 ms of CPU each here); both rank ready jobs by `priority:` first (the
# training rules set it), then by input size.
scheduler: greedy
