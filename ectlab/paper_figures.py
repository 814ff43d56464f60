"""Kept for old imports: the paper figures now live in :mod:`ectlab.report.figures`."""
from .report.figures import (DPI, ENVELOPE_QUANTILE, ENVELOPE_RESAMPLE, FIGURES, LABEL_COLOR,  # noqa: F401
                             METHOD_COLOR, cell_success_figure, ect_gains_figure, envelope,
                             label_composition_figure, make_figure, medoid, trajectory_envelope_figure)

__all__ = ["cell_success_figure", "ect_gains_figure", "trajectory_envelope_figure", "label_composition_figure",
           "envelope", "medoid", "make_figure", "FIGURES"]
