"""Studies run from ``bench/``, outside the workflow, that span the stages (data, training,
evaluation) to choose among candidates.

* :mod:`.recipe` -- the recipe study: candidate training recipes compared by ID success
  and offline validation (``bench/recipe_study.py``, docs/recipe_study.md).

The workflow's own study, the fixed-budget layout study, has its rules and is the package
:mod:`ectlab.layout_study`.  Nothing is imported here.
"""
