"""The one registry of the workflow's tables and figures, every stage.

Each :class:`Artifact` names the table or figure, the rule that makes it, its files, the
function that computes it (``builder``, a ``"module:function"`` string so that reading the
registry imports nothing heavy), the inputs and statistics parameters a stage-5 paper
artifact takes and its caption (``workflow/report/<name>.rst``).  The workflow uses it in
two ways: ``workflow/rules/report.smk`` makes one rule per paper table / figure from
:func:`paper_tables` / :func:`paper_figures`, and every rule that writes a registered file
declares its outputs with ``outputs(name)`` from ``workflow/rules/common.smk``, which puts
the first file in the Snakemake report under the registered caption and category.
:func:`ectlab.report.tables.make_table` / :func:`ectlab.report.figures.make_figure` read
the inputs and parameters from here.  ``results/tables/provenance.json`` is not a table.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["Artifact", "ARTIFACTS", "STAGES", "artifact", "paper_tables", "paper_figures", "resolve"]

#: stage number -> the report's subcategory
STAGES = {1: "1 Demonstrations", 2: "2 Counterparts", 3: "3 Training", 4: "4 Evaluation", 5: "5 Paper",
          6: "6 Mechanistic diagnostics", 7: "7 Layout study", 8: "8 RL post-training"}
TABLE_EXTS = ("csv", "md", "tex")
FIGURE_EXTS = ("png", "pdf")


@dataclass(frozen=True)
class Artifact:
    """One table or figure.  ``files``: key -> path (the first is the one in the report);
    ``inputs``: for paper artifacts, the input groups the generated rule reads (``records``,
    ``replay``, ``labels``, ``demos``, ``subsets``); ``params``: the ``stats`` settings it
    takes (``B``, ``seed``, ``alpha``, ``main_scale``); ``latex_caption``: the caption in the
    ``.tex`` of a paper table (``{level}``: the interval level)."""
    name: str
    kind: str                       # "table" | "figure"
    stage: int
    rule: str
    builder: str
    files: dict = field(default_factory=dict)
    inputs: tuple = ()
    params: tuple = ()
    display: str | None = None
    latex_caption: str | None = None
    generated: bool = False         # made by a rule report.smk generates from this registry

    @property
    def caption(self) -> str:
        """The caption file, relative to ``workflow/report/``."""
        return f"{self.name}.rst"

    @property
    def category(self) -> str:
        return "Tables" if self.kind == "table" else "Figures"

    @property
    def subcategory(self) -> str:
        return STAGES[self.stage]



def _table(name, stage, rule, builder, exts=("csv", "md"), **kw) -> Artifact:
    return Artifact(name, "table", stage, rule, builder, {e: f"results/tables/{name}.{e}" for e in exts}, **kw)


def _figure(name, stage, rule, builder, file=None, exts=("png",), **kw) -> Artifact:
    file = file or name
    return Artifact(name, "figure", stage, rule, builder, {e: f"results/figures/{file}.{e}" for e in exts}, **kw)


def _paper_table(name, builder, inputs, params, latex_caption) -> Artifact:
    return _table(name, 5, f"paper_table_{name}", f"ectlab.report.tables:{builder}", TABLE_EXTS, inputs=inputs,
                  params=params, display=f"ectlab.report.tables:{builder}_display", latex_caption=latex_caption,
                  generated=True)


def _paper_figure(name, builder, inputs, params) -> Artifact:
    return _figure(name, 5, f"paper_figure_{name}", f"ectlab.report.figures:{builder}", exts=FIGURE_EXTS,
                   inputs=inputs, params=params, generated=True)


_LIST = [
    # ---- stage 1: demonstrations
    _table("demo_stats", 1, "demo_stats", "ectlab.data.demos:demo_stats_table"),
    _figure("scenes", 1, "scenes_figure", "ectlab.data.figures:scenes_figure"),
    # ---- stage 2: counterparts
    _table("counterpart_yield", 2, "counterpart_yield", "ectlab.data.counterparts:yield_table"),
    _table("object_counterpart_yield", 2, "object_counterpart_yield", "ectlab.data.counterparts:yield_table"),
    _table("object_counterpart_separability", 2, "object_counterpart_separability",
           "ectlab.data.separability:separability_table"),
    _table("counterpart_separability", 2, "counterpart_separability", "ectlab.data.separability:separability_table"),
    _figure("conditional_support", 2, "conditional_support_figure", "ectlab.data.figures:conditional_support_figure"),
    _figure("counterpart_filmstrip", 2, "counterpart_filmstrip", "ectlab.data.figures:counterpart_filmstrip"),
    # ---- stage 3: training
    _figure("training_curves", 3, "training_curves", "ectlab.data.figures:training_curves"),
    _table("validation", 3, "validation_table", "ectlab.training.validation:validation_table"),
    _figure("validation_curves", 3, "validation_table", "ectlab.training.validation:validation_figure",
            file="validation"),
    # ---- stage 4: evaluation
    _table("oracle_check", 4, "oracle_check", "ectlab.eval.pipeline:oracle_table"),
    _table("behaviour_labels", 4, "label_table", "ectlab.eval.pipeline:label_share_table", params=("alpha",)),
    _table("label_threeway", 4, "label_table", "ectlab.eval.pipeline:label_threeway_table", TABLE_EXTS,
           params=("alpha",)),
    _table("label_agreement", 4, "label_table", "ectlab.eval.pipeline:label_agreement_table", TABLE_EXTS),
    _table("stress_probe", 4, "stress_table", "ectlab.eval.pipeline:stress_table", TABLE_EXTS),
    _table("probe_labels", 4, "probe_table", "ectlab.eval.probes:probe_label_table", TABLE_EXTS),
    _table("external_policies", 4, "external_table", "ectlab.eval.external:external_table"),
    _table("position_curve", 4, "posgen_table", "ectlab.eval.posgen:position_curve_table"),
    _figure("position_curve_figure", 4, "posgen_table", "ectlab.eval.posgen:position_curve_figure",
            file="position_curve"),
    # ---- stage 5: the paper's tables and figures
    _paper_table("five_cell", "five_cell", ("records", "replay"), ("alpha",),
                 "Success (%) per suite, model and cell: mean over training seeds, +- seed SD, "
                 "[{level} Wilson interval of the rollouts pooled over seeds]."),
    _paper_table("counterfactual_main", "counterfactual_main", ("records", "replay"),
                 ("B", "seed", "main_scale", "alpha"),
                 "Counterfactual success (%, mean over training seeds) with the successes per seed, and the gain "
                 "over Standard of the same architecture (percentage points) with its {level} seed-level "
                 "hierarchical bootstrap interval (seeds, then rollouts); wins/losses: the stored episodes only "
                 "the model / only Standard solves with the same training seed, with the exact McNemar p-value. "
                 "The CSV also has the Newcombe interval of the pooled rollouts."),
    _paper_table("counterfactual_per_task", "counterfactual_per_task", ("records", "replay"),
                 ("B", "seed", "main_scale", "alpha"),
                 "Counterfactual success (%) per task: the columns of the counterfactual main table (seed-level "
                 "{level} hierarchical bootstrap interval of the gain over Standard, per-seed successes, "
                 "wins/losses with the exact McNemar p-value) for each task of a suite."),
    _paper_table("decomposition", "decomposition", ("records",), ("B", "seed", "alpha", "main_scale"),
                 "ECT data and ECT loss contributions (%): Delta-data = ECT data - Standard, Delta-loss = "
                 "ECT data + ECT loss - ECT data, {level} hierarchical bootstrap intervals (seeds, then "
                 "rollouts)."),
    _paper_table("per_seed", "per_seed", ("records",), ("main_scale",),
                 "Seed-level success rates (%) with their mean and sample standard deviation across seeds."),
    _paper_table("key_deltas", "key_deltas", ("records",), ("B", "seed", "alpha", "main_scale"),
                 "Key ID and Swap deltas of ECT vs Standard (percentage points) with {level} Newcombe and "
                 "hierarchical bootstrap intervals."),
    _paper_table("sweep", "sweep", ("records",), ("alpha",),
                 "Standard models trained on 25/50/100% of the original demonstrations: success (%) per cell, "
                 "{level} Wilson intervals."),
    _paper_table("cross_arch", "cross_arch", ("records",), ("main_scale", "alpha"),
                 "Prefix vs cross architecture per method and cell: success (%) and difference with the {level} "
                 "Newcombe interval."),
    _paper_table("label_shares", "label_shares", ("labels",), ("alpha",),
                 "Automatic coarse behaviour labels: k/N (share % [{level} Wilson interval]) per suite, model "
                 "and cell."),
    _paper_table("source_completion", "source_completion", ("records", "labels"), ("alpha",),
                 "Source completion and NN source (%) of counterfactual rollouts per rule, {level} Wilson "
                 "intervals."),
    _table("swap_coverage", 5, "paper_table_swap_coverage", "ectlab.report.swap_coverage:make_swap_coverage",
           TABLE_EXTS, params=("main_scale",)),
    _table("swap_coverage_episodes", 5, "paper_table_swap_coverage",
           "ectlab.report.swap_coverage:swap_coverage_episodes", TABLE_EXTS),
    _paper_figure("cell_success", "cell_success_figure", ("records",), ("alpha",)),
    _paper_figure("ect_gains", "ect_gains_figure", ("records",), ("main_scale", "alpha")),
    _paper_figure("trajectory_envelope", "trajectory_envelope_figure", ("records", "labels", "demos", "subsets"),
                  ("main_scale",)),
    _paper_figure("label_composition", "label_composition_figure", ("labels",), ("alpha",)),
    # ---- stage 6: mechanistic diagnostics (target `mech`, not part of `all`)
    _table("mech_readout", 6, "mech_readout_table", "ectlab.mech.pipeline:readout_table_from", TABLE_EXTS),
    _figure("mech_kv_executed_task", 6, "mech_readout_figure", "ectlab.mech.pipeline:readout_figure_from",
            exts=FIGURE_EXTS),
    _table("mech_patching", 6, "mech_patching_table", "ectlab.mech.pipeline:patching_tables_from", TABLE_EXTS),
    _table("mech_specificity", 6, "mech_patching_table", "ectlab.mech.pipeline:patching_tables_from", TABLE_EXTS),
    _table("mech_injection", 6, "mech_injection_table", "ectlab.mech.pipeline:injection_table_from", TABLE_EXTS),
    # ---- stage 7: the fixed-budget layout study (target `layout_study`, in `all` by default)
    _table("layout_study", 7, "layout_table", "ectlab.layout_study.tables:write_layout_table", TABLE_EXTS),
    _figure("layout_study_figure", 7, "layout_figure", "ectlab.layout_study.tables:layout_figure",
            file="layout_study"),
    _table("layout_probe", 7, "layout_probe_table", "ectlab.layout_study.probe:write_probe_table"),
    # ---- stage 8: RL post-training (target `rl`, not part of `all`)
    _table("pirl", 8, "rl_table", "ectlab.report.pirl:write_pirl_table", TABLE_EXTS),
    _table("rl_training", 8, "rl_training_table", "ectlab.report.pirl:write_rl_training_table", TABLE_EXTS),
    _figure("rl_curves", 8, "rl_curves", "ectlab.report.pirl:rl_curves_figure"),
]

#: name -> Artifact, in stage order
ARTIFACTS: dict[str, Artifact] = {a.name: a for a in _LIST}
if len(ARTIFACTS) != len(_LIST):
    raise RuntimeError("ectlab.report.registry: duplicate artifact names")


def artifact(name: str) -> Artifact:
    """The registered artifact ``name``; an unknown name raises naming the known ones."""
    try:
        return ARTIFACTS[name]
    except KeyError:
        raise KeyError(f"unknown table or figure {name!r}; known: {sorted(ARTIFACTS)}") from None


def paper_tables() -> list[Artifact]:
    """The stage-5 tables made by the generated ``paper_table_<name>`` rules."""
    return [a for a in ARTIFACTS.values() if a.kind == "table" and a.generated]


def paper_figures() -> list[Artifact]:
    """The stage-5 figures made by the generated ``paper_figure_<name>`` rules."""
    return [a for a in ARTIFACTS.values() if a.kind == "figure" and a.generated]


def resolve(ref: str) -> Callable:
    """The function a ``"module:function"`` reference names."""
    mod, _, fn = ref.partition(":")
    return getattr(importlib.import_module(mod), fn)
