# Shared helpers for all rule files.  `config` has been validated and has its
# defaults filled by the Snakefile before this file is included.

from ectlab.run.code_digest import script_digest as _script_digest
from ectlab.config import n_tasks
from ectlab.eval.cells.registry import CELLS
from ectlab.run.provenance import environment_sha256 as _environment_sha256
from ectlab.seeding import derive_seed
from ectlab.tasks.suites import task_names


def code(script):
    """Digest of the ectlab modules `script` (under workflow/scripts/) imports, passed as
    `params: code=...` so that an edit to library code reruns exactly the jobs it affects."""
    return _script_digest(os.path.join(workflow.basedir, "workflow", "scripts", script))

SUITES = list(config["suites"])


# Every rule's wildcards (no rule repeats them): a model is (arch, method, scale, seed); a
# stored-episode cell is one of ectlab's CELLS.
wildcard_constraints:
    suite="|".join(SUITES),
    task=r"[A-Za-z0-9_]+",
    cell="|".join(CELLS),
    arch="prefix|cross",
    method="standard|ect_data|ect_loss|original_ect_loss|ect_obj_data|ect_obj_loss",
    scale=r"\d+",
    seed=r"\d+",


def model_dir(arch, method, scale, seed):
    """The folder of one imitation model (``model_dir("{arch}", "{method}", "{scale}", "{seed}")``:
    the wildcard pattern the rules use)."""
    return f"results/models/{arch}/{method}/s{scale}/seed{seed}"


#: The wildcard pattern of a model folder, for rule inputs and outputs.
MODEL_DIR = model_dir("{arch}", "{method}", "{scale}", "{seed}")


def sim_params():
    """The simulator settings a job passes on (tracked as params): image size, control rate, physics step."""
    return {k: config["sim"][k] for k in ("image_size", "control_hz", "physics_dt")}


ROLLOUT_KEYS = ("n_envs", "n_exec", "settle_steps", "terminate_on_success", "horizon", "torch_threads")


def rollout_params(only=ROLLOUT_KEYS, without=(), **override):
    """The rollout settings of config `eval` a job passes on (tracked as params): the keys
    `only` of ROLLOUT_KEYS less `without`, then `override` (e.g. another horizon)."""
    out = {k: config["eval"][k] for k in only if k not in without}
    out.update(override)
    return out


TRAIN_KEYS = ("steps", "batch_size", "lr", "warmup_steps", "ema_decay", "horizon", "checkpoint_every", "device",
              "validate_every", "recipe")


def train_params(without=(), **override):
    """The training recipe a training job passes on (tracked as params): the image size and
    TRAIN_KEYS of config `training` less `without`, then `override` (e.g. other steps)."""
    out = {"image_size": config["sim"]["image_size"]}
    out.update({k: config["training"][k] for k in TRAIN_KEYS if k not in without})
    out.update(override)
    return out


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
