"""Code-aware reruns: the module closure of a rule script and its digest."""
import shutil
from pathlib import Path

from ectlab.code_digest import ROOT, module_closure, script_digest

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "workflow" / "scripts"


def rel(paths):
    return {str(p.relative_to(ROOT)) for p in paths}


def test_closure_follows_absolute_relative_and_function_level_imports():
    demos = rel(module_closure(SCRIPTS / "demos.py"))
    assert {"__init__.py", "demos.py", "expert.py", "sim/env.py", "tasks/suites.py"} <= demos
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
