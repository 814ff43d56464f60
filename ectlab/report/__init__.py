"""Reporting: the paper's tables and figures and the one registry of every table and figure
the workflow makes.

* :mod:`.registry` -- every stage's tables and figures: rule, files, builder, inputs,
  parameters, caption (imports nothing heavy; the only module imported here);
* :mod:`.records` -- reading and validating evaluation records and automatic labels;
* :mod:`.formatting` -- row orders, display labels, rounding, interval text, writing a
  table as CSV, Markdown and LaTeX;
* :mod:`.tables` -- the paper tables (builders, displays, :func:`~.tables.make_table`);
* :mod:`.swap_coverage` -- the swap-coverage table (layout distances of the Swap states);
* :mod:`.figures` -- the paper figures (:func:`~.figures.make_figure`);
* :mod:`.pirl` -- RL post-training: the before / after table and the training curves;
* :mod:`.table_writers` -- dependency-free Markdown and booktabs LaTeX writers, and
  :func:`~.table_writers.write_frame`, the writer of the stage 1-4 tables;
* :mod:`.readme_results` -- the results block of docs/results.md and the README headline
  from a finished run (``python -m ectlab.report.readme_results``).
"""
from .registry import ARTIFACTS, Artifact, artifact, paper_figures, paper_tables

__all__ = ["ARTIFACTS", "Artifact", "artifact", "paper_figures", "paper_tables"]
