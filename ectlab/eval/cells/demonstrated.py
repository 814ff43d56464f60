"""What the training set demonstrates, as the cells need it: every task's training
instruction (:func:`all_task_instructions`, which paraphrases must avoid), the tasks
sharing a scene distribution (:func:`same_scene_family`) and the instructions and goals
demonstrated in one (:func:`family_pairs`)."""
from __future__ import annotations

from ...tasks.spec import TaskSpec
from ...tasks.suites import all_tasks, load_suite


def all_task_instructions() -> set[str]:
    """The training instruction of every task of every suite."""
    return {t.instruction for t in all_tasks()}


def same_scene_family(a: TaskSpec, b: TaskSpec) -> bool:
    """Whether two tasks share one scene distribution (as all Goal tasks do)."""
    return a.fixtures == b.fixtures and a.objects == b.objects and a.noise == b.noise


def family_pairs(spec: TaskSpec) -> tuple[set[str], set[tuple]]:
    """Training instructions and goal lists demonstrated in ``spec``'s scene family."""
    fam = [t for t in load_suite(spec.suite) if same_scene_family(t, spec)]
    return {t.instruction for t in fam}, {tuple(t.goals) for t in fam}
