# Shared helpers for all rule files.  `config` has been validated and has its
# defaults filled by the Snakefile before this file is included.

from ectlab.code_digest import script_digest as _script_digest
from ectlab.config import n_tasks
from ectlab.provenance import environment_sha256 as _environment_sha256
from ectlab.seeding import derive_seed
from ectlab.tasks.suites import task_names


def code(script):
    """Digest of the ectlab modules `script` (under workflow/scripts/) imports, passed as
    `params: code=...` so that an edit to library code reruns exactly the jobs it affects."""
    return _script_digest(os.path.join(workflow.basedir, "workflow", "scripts", script))

SUITES = list(config["suites"])


wildcard_constraints:
    suite="|".join(SUITES),
    task=r"[A-Za-z0-9_]+",


def task_ids(suite):
    """Task names used for `suite`: the first `suite_tasks[suite]` (else `tasks_per_suite`)."""
    return list(task_names(suite)[: n_tasks(config, suite)])


def suite_tasks():
    """All (suite, task) pairs in the configured run, in a stable order."""
    return [(suite, task) for suite in SUITES for task in task_ids(suite)]


def task_seed(suite, task):
    """Per-task seed derived from the master seed (stable CRC-32, not hash())."""
    return derive_seed(config["seed"], suite, task)


def demo_path(suite, task):
    return f"results/demos/{suite}/{task}.hdf5"


def all_demo_paths(wildcards=None):
    """Demo files of every configured task (usable directly as a rule input)."""
    return [demo_path(suite, task) for suite, task in suite_tasks()]


# ---- the registry of tables and figures (ectlab.report.registry)
from ectlab.report.registry import ARTIFACTS, artifact as _artifact


def outputs(name, prefix=""):
    """The output files of the registered table / figure `name` as `output:` keywords
    (`prefix` + the file key, e.g. csv, md, tex, png); the first is in the Snakemake report
    with the registered caption (workflow/report/<name>.rst), category and stage."""
    a = _artifact(name)
    out = {}
    for i, (key, path) in enumerate(a.files.items()):
        out[prefix + key] = path if i else report(
            path, caption=f"../report/{a.caption}", category=a.category, subcategory=a.subcategory,
            labels={a.kind: name},
        )
    return out
