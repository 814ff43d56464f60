"""Code-aware reruns: the module closure of a rule script and its digest; the heavy stages'
closures hold no evaluation, report or mech module; ``python -m ectlab.run.code_digest``."""
import shutil
from pathlib import Path

import pytest

from ectlab.run.code_digest import (ROOT, _module_name, closure_reasons, explain, main, module_closure, module_rules,
                                rule_scripts, script_digest)

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "workflow" / "scripts"


def rel(paths):
    return {str(p.relative_to(ROOT)) for p in paths}


def test_closure_follows_absolute_relative_and_function_level_imports():
    demos = rel(module_closure(SCRIPTS / "demos.py"))
    assert {"__init__.py", "data/__init__.py", "data/demos.py", "data/expert.py", "sim/env.py", "tasks/suites.py"} <= demos
    assert "training/train.py" not in demos and "policy/base.py" not in demos
    train = rel(module_closure(SCRIPTS / "train.py"))
    # train.py imports validation inside a function, validation imports samplers relatively
    assert {"training/train.py", "training/validation.py", "training/samplers.py", "policy/layers.py"} <= train
    replay = rel(module_closure(SCRIPTS / "evaluate_replay.py"))
    assert "eval/replay.py" in replay and "eval/replay.py" not in rel(module_closure(SCRIPTS / "evaluate.py"))


def test_digest_changes_with_a_module_in_the_closure_only(tmp_path):
    root = tmp_path / "ectlab"
    shutil.copytree(ROOT, root, ignore=shutil.ignore_patterns("__pycache__"))
    s = SCRIPTS / "evaluate_replay.py"
    d0 = script_digest(s, root)
    assert d0 == script_digest(s, root) and len(d0) == 16
    assert d0 == script_digest(s)                    # same sources, same digest, wherever they lie
    (root / "report" / "figures.py").write_text((root / "report" / "figures.py").read_text() + "\n# unrelated\n")
    assert script_digest(s, root) == d0
    (root / "eval" / "replay.py").write_text((root / "eval" / "replay.py").read_text() + "\n# edit\n")
    assert script_digest(s, root) != d0


# ----------------------------------------------------------------------------- the heavy stages' closures
#: the stages whose jobs take hours and that everything downstream waits for: no edit to the
#: evaluation, label, probe, report or mech code may rerun them (issue 27).  mech_train.py is
#: the mech study's copy of train.py and is held to the same rule, and so are the layout
#: study's demos, selections, natural pairs, embeddings and training (its evaluation entry
#: points live in ectlab.layout_study.evaluation, apart from the training ones).
HEAVY = ("demos.py", "counterparts.py", "embed_instructions.py", "train.py", "mech_train.py",
         "layout_demos.py", "layout_selections.py", "layout_natural_pairs.py", "layout_embeddings.py",
         "layout_train.py")
FORBIDDEN = ("ectlab.eval", "ectlab.report", "ectlab.mech")      # the README tool is ectlab.report.readme_results
#: {script: {module under FORBIDDEN: why the stage needs it}} -- written by hand, kept short.
#: Empty: the one evaluation module a heavy stage used, the scene validity check the
#: counterpart stage shares with the cells, lives in ectlab.tasks.validity, and the
#: embedding stage reads delivered texts through ectlab.io.delivered_texts.
ALLOWED: dict[str, dict[str, str]] = {s: {} for s in HEAVY}


def names(script, root=ROOT):
    return {_module_name(f, root) for f in module_closure(script, root)}


def forbidden(mods, script):
    return sorted(m for m in mods if m.startswith(FORBIDDEN) and m not in ALLOWED[script])


def test_every_rule_script_is_parsed_and_digests_its_own_script():
    """Every script under workflow/scripts/ is some rule's script, and every rule's
    ``code(...)`` param names the script the rule runs (else its digest covers another
    script's imports); every script's closure is computed and holds the job prelude."""
    rules = rule_scripts(REPO / "workflow")
    assert {r.script for r in rules} == {p.name for p in SCRIPTS.glob("*.py")}
    assert [r for r in rules if r.code != r.script] == []
    assert {"demos", "counterparts", "embed_instructions", "train", "evaluate", "labels"} <= {r.name for r in rules}
    for s in SCRIPTS.glob("*.py"):
        assert "ectlab.run.job" in names(s), s.name


@pytest.mark.parametrize("script", HEAVY)
def test_heavy_stage_closure_holds_no_evaluation_report_or_mech_module(script):
    mods = names(SCRIPTS / script)
    bad = forbidden(mods, script)
    assert not bad, f"{script}: {bad}\n" + "\n".join(
        ln for ln in explain(SCRIPTS / script).splitlines() if ln.split()[0] in bad)
    assert not {"ectlab.eval.labels", "ectlab.eval.probes", "ectlab.eval.rollout"} & mods


def test_no_evaluation_module_enters_a_heavy_rules_digest():
    """The same, per module over every rule: the rules whose digest a module enters; for
    every module under ectlab.eval (and report, mech) none of the heavy stages' rules."""
    heavy = {r.name for r in rule_scripts(REPO / "workflow") if r.script in HEAVY}
    assert {"demos", "counterparts", "embed_instructions", "train", "layout_counterparts", "mech_embeddings",
            "embed_probe_instructions", "mech_train", "layout_demos", "layout_selections", "layout_natural_pairs",
            "layout_embeddings", "layout_train"} <= heavy
    by_module = module_rules(REPO / "workflow")
    assert {"evaluate", "labels", "label_table"} <= by_module["ectlab.eval.labels"]
    wide = {m: sorted(rules & heavy) for m, rules in by_module.items() if m.startswith(FORBIDDEN)}
    assert {m: r for m, r in wide.items() if r} == {}


def test_policy_modules_are_in_every_training_closure():
    """Editing ectlab/policy/ changes the digest of every training job (train, mech_train,
    layout_train) and of the evaluation that loads the checkpoints."""
    policy = {_module_name(f) for f in (ROOT / "policy").glob("*.py")}
    assert len(policy) >= 5
    for s in ("train.py", "mech_train.py", "layout_train.py", "evaluate.py"):
        assert policy <= names(SCRIPTS / s), s


def test_eval_edits_keep_heavy_digests_and_policy_edits_change_train(tmp_path):
    """Issue 27's target on the digests the rules carry: editing every module under
    ectlab/eval/ (in a copy of the package) changes no heavy stage's digest, and the
    evaluation's; editing ectlab/policy/ changes the training digest."""
    root = tmp_path / "ectlab"
    shutil.copytree(ROOT, root, ignore=shutil.ignore_patterns("__pycache__"))
    scripts = [SCRIPTS / s for s in HEAVY] + [SCRIPTS / s for s in ("evaluate.py", "labels.py", "layout_evaluate.py",
                                                                     "layout_oracle.py")]
    d0 = {s.name: script_digest(s, root) for s in scripts}
    for f in (root / "eval").rglob("*.py"):
        f.write_text(f.read_text() + "\n# an edit\n")
    d1 = {s.name: script_digest(s, root) for s in scripts}
    assert {s: d1[s] for s in HEAVY} == {s: d0[s] for s in HEAVY}
    assert all(d1[s] != d0[s] for s in ("evaluate.py", "labels.py", "layout_evaluate.py", "layout_oracle.py"))
    f = root / "policy" / "layers.py"
    f.write_text(f.read_text() + "\n# an edit\n")
    assert script_digest(SCRIPTS / "train.py", root) != d1["train.py"]
    assert script_digest(SCRIPTS / "demos.py", root) == d1["demos.py"]


def test_a_new_lazy_import_is_caught_and_explained(tmp_path, capsys):
    """A function-level import of an evaluation module in the embedding stage's library
    code widens its closure: the check names it, and --explain prints the chain with the
    lazy hop."""
    root = tmp_path / "ectlab"
    shutil.copytree(ROOT, root, ignore=shutil.ignore_patterns("__pycache__"))
    f = root / "language" / "texts.py"
    f.write_text(f.read_text() + "\n\ndef _late():\n    from ..eval.labels import label_records\n"
                 "    return label_records\n")
    s = SCRIPTS / "embed_instructions.py"
    mods = names(s, root)
    assert "ectlab.eval.labels" in forbidden(mods, "embed_instructions.py")
    why = closure_reasons(s, root)[root / "eval" / "labels.py"]
    assert why.importer == f and why.lazy and why.name.startswith("ectlab.eval.labels")
    line = next(ln for ln in explain(s, root).splitlines() if ln.startswith("ectlab.eval.labels "))
    assert "ectlab.language.texts:" in line and "(lazy)" in line and line.endswith("> ectlab.eval.labels")
    # the command line, on the installed package: a rule name, a script name or a path
    for target in ("embed_instructions", "embed_instructions.py", str(s)):
        assert main(["--explain", target, "--workflow", str(REPO / "workflow")]) == 0
        out = capsys.readouterr().out
        head, *rows = out.splitlines()
        assert f"{len(module_closure(s))} ectlab modules" in head and "embed_instructions" in head
        assert len(rows) == len(module_closure(s))
        assert any(r.startswith("ectlab.io.episodes ") and "ectlab.language.texts:" in r for r in rows)
    assert main(["--module", "ectlab.eval.labels", "--workflow", str(REPO / "workflow")]) == 0
    out = capsys.readouterr().out
    assert "  labels\n" in out and "  train\n" not in out and "  embed_instructions\n" not in out
