"""The texts the frozen language model embeds: every instruction string a stage delivers to
a policy (the configured tasks' training instructions and the stored evaluation episodes'
delivered texts), for the ``embed_instructions`` rule.  It reads episode files through the
I/O layer (:func:`ectlab.io.delivered_texts`), not through :mod:`ectlab.eval`, so that the
rule's code digest, and with it every model trained on the embeddings, does not change
with the evaluation code."""
from __future__ import annotations

from ..io import delivered_texts
from ..tasks.suites import load_suite


def configured_training_instructions(suites, tasks_per_suite) -> list[str]:
    """Training instructions of the configured tasks (the first ``tasks_per_suite`` of each
    suite), those of the demonstrations and so of their counterparts; ``tasks_per_suite``
    is one count for every suite or a {suite: count} mapping."""
    n = (lambda s: int(tasks_per_suite[s])) if isinstance(tasks_per_suite, dict) else (lambda s: int(tasks_per_suite))
    return sorted({t.instruction for s in suites for t in load_suite(s)[:n(s)]})


def all_instructions(suites, tasks_per_suite, episode_files=()) -> list[str]:
    """Training instructions plus every text the stored evaluation episodes deliver
    (paraphrases of the ``sem`` cell, new instructions of the ``task`` cell)."""
    texts = set(configured_training_instructions(suites, tasks_per_suite))
    if episode_files:
        texts |= set(delivered_texts(episode_files))
    return sorted(texts)
