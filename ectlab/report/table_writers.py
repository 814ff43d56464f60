"""Small, dependency-free table writers (no ``tabulate``): Markdown and LaTeX (booktabs).

How a table is written, not what it holds: the paper tables are built in
:mod:`ectlab.report.tables`."""

from __future__ import annotations

import numbers

import pandas as pd

__all__ = ["to_markdown", "to_latex", "latex_escape", "write_frame"]


def _cell(value, floatfmt: str) -> str:
    if value is None or (isinstance(value, float) and value != value):  # None / NaN
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return format(float(value), floatfmt)
    return str(value).replace("|", r"\|").replace("\n", " ")


def to_markdown(df: pd.DataFrame, floatfmt: str = ".3f", index: bool = False) -> str:
    """Render ``df`` as a GitHub-flavoured Markdown table.

    Numeric columns are right-aligned, others left-aligned.  Floats are
    formatted with ``floatfmt`` (a :func:`format` spec such as ``".3f"``),
    integers verbatim, missing values as empty cells.  The result ends in a
    newline.
    """
    if index:
        df = df.reset_index()
    headers = [str(c) for c in df.columns]
    rows = [[_cell(v, floatfmt) for v in row] for row in df.itertuples(index=False, name=None)]
    numeric = [pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
               for c in df.columns]
    widths = [max([len(h), 3] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]

    def line(cells):
        padded = [c.rjust(w) if num else c.ljust(w) for c, w, num in zip(cells, widths, numeric)]
        return "| " + " | ".join(padded) + " |"

    rule = "| " + " | ".join(
        ("-" * (w - 1) + ":") if num else ("-" * w) for w, num in zip(widths, numeric)
    ) + " |"
    return "\n".join([line(headers), rule] + [line(r) for r in rows]) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
}


def latex_escape(text: str) -> str:
    """Escape LaTeX's special characters in plain text (``&``, ``%``, ``_``, ...)."""
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def to_latex(df: pd.DataFrame, floatfmt: str = ".3f", caption: str | None = None,
             label: str | None = None, index: bool = False) -> str:
    """Render ``df`` as a booktabs LaTeX ``tabular`` (``\\toprule`` / ``\\midrule`` /
    ``\\bottomrule``).

    Numeric columns are right-aligned (``r``), others left-aligned (``l``).  Cells are
    formatted as in :func:`to_markdown` (floats with ``floatfmt``, integers verbatim,
    missing values empty) and then LaTeX-escaped, headers too.  With a ``caption`` or
    ``label`` the tabular is wrapped in a ``table`` environment.  The output is fully
    determined by the frame (no dates, no paths) and ends in a newline.
    """
    if index:
        df = df.reset_index()
    numeric = [pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
               for c in df.columns]
    spec = "".join("r" if num else "l" for num in numeric) or "l"
    headers = [latex_escape(c) for c in df.columns]
    rows = [[latex_escape(_cell(v, floatfmt).replace(r"\|", "|")) for v in row]
            for row in df.itertuples(index=False, name=None)]
    body = [rf"\begin{{tabular}}{{{spec}}}", r"\toprule", " & ".join(headers) + r" \\", r"\midrule"]
    body += [" & ".join(r) + r" \\" for r in rows]
    body += [r"\bottomrule", r"\end{tabular}"]
    if caption is None and label is None:
        return "\n".join(body) + "\n"
    out = [r"\begin{table}[htbp]", r"\centering"]
    if caption is not None:
        out.append(rf"\caption{{{latex_escape(caption)}}}")
    if label is not None:
        out.append(rf"\label{{{label}}}")
    return "\n".join(out + body + [r"\end{table}"]) + "\n"


def write_frame(df: pd.DataFrame, csv: str, md: str, tex: str | None = None, label: str | None = None,
                floatfmt: str = ".3f", echo: bool = True) -> pd.DataFrame:
    """Write ``df`` as CSV (no index), Markdown and, with ``tex``, booktabs LaTeX (``label``:
    its ``\\label``), floats as ``floatfmt`` in the Markdown / LaTeX; with ``echo`` print it
    (to the job log).  Returns ``df``.  The writer of the stage 1-4 tables."""
    df.to_csv(csv, index=False)
    with open(md, "w", encoding="utf-8") as fh:
        fh.write(to_markdown(df, floatfmt=floatfmt))
    if tex:
        with open(tex, "w", encoding="utf-8") as fh:
            fh.write(to_latex(df, floatfmt=floatfmt, label=label))
    if echo:
        print(df.to_string(index=False))
    return df
