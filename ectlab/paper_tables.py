"""Kept for old imports: the paper tables now live in ectlab.report (tables, records, formatting, swap_coverage)."""
from .report.formatting import (ARCH_LABEL, ARCH_ORDER, CELL_LABEL, COARSE_LABEL_TEXT, DECIMALS,  # noqa: F401
                                LABEL_ORDER, METHOD_LABEL, METHOD_ORDER, SUITE_LABEL, SUITE_ORDER, fmt_signed,
                                fmt_signed_ci, sort_rows, write_table)
from .report.records import (EPISODE_KEYS, LABEL_COLUMNS, REQUIRED, TABLE_COLUMNS, model_keys,  # noqa: F401
                             prepare_records, read_labels, read_records)
from .report.swap_coverage import (layout_distance, make_swap_coverage, read_layouts, swap_coverage,  # noqa: F401
                                   swap_coverage_display, swap_distances)
from .report.tables import (REFERENCE, TABLES, counterfactual_main, counterfactual_main_display,  # noqa: F401
                            cross_arch, cross_arch_display, decomposition, decomposition_display, five_cell,
                            five_cell_display, key_deltas, key_deltas_display, label_shares, label_shares_display,
                            make_table, per_seed, per_seed_display, source_completion, source_completion_display,
                            summarise, sweep, sweep_display)

__all__ = [
    "five_cell", "counterfactual_main", "decomposition", "per_seed", "key_deltas", "sweep",
    "cross_arch", "label_shares", "source_completion", "swap_coverage", "swap_distances",
    "layout_distance", "read_records", "read_labels", "read_layouts", "write_table", "make_table",
    "make_swap_coverage", "TABLES", "DECIMALS", "model_keys",
]
