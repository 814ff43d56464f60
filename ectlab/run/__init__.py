"""Run plumbing: what every stage's jobs share with the workflow around them, none of it
a stage of its own.

* :mod:`.job` -- the one prelude of every rule script (threads, headless plotting, the
  job log at the file-descriptor level, fault holds);
* :mod:`.progress` -- progress reports of the long loops that stay readable in log files;
* :mod:`.provenance` -- the installed environment as a lock, and its hash;
* :mod:`.code_digest` -- code-aware reruns: the digest of the ``ectlab`` modules a rule
  script imports (``python -m ectlab.run.code_digest``);
* :mod:`.profile` -- the measured profile of a Snakemake run (``bench/run_profile.py``), on
  :mod:`.runlog`, which reads the benchmark files and the Snakemake log.

Nothing is imported here: a rule script's first statement imports :mod:`.job` before
anything heavy, and its code digest holds only the modules it imports.
"""
