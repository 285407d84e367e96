"""The paper's tables as Markdown and LaTeX files, written from result DataFrames."""

from __future__ import annotations

from pathlib import Path

from colalib.pipeline import results


def to_markdown(df) -> str:
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def _tex_escape(s: str) -> str:
    return (str(s).replace("\\", "\\textbackslash{}").replace("%", "\\%").replace("&", "\\&")
            .replace("_", "\\_").replace("#", "\\#").replace("±", "$\\pm$"))


def to_latex(df) -> str:
    cols = [_tex_escape(c) for c in df.columns]
    lines = ["\\begin{tabular}{" + "l" * len(cols) + "}", "\\toprule", " & ".join(cols) + " \\\\", "\\midrule"]
    lines += [" & ".join(_tex_escape(v) for v in row) + " \\\\" for row in df.itertuples(index=False)]
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def save_table(df, stem: str, preset: str) -> list[Path]:
    """Write ``<figure_dir>/<stem>.md`` and ``.tex``."""
    out = []
    for ext, text in (("md", to_markdown(df)), ("tex", to_latex(df))):
        path = results.figure_dir(preset) / f"{stem}.{ext}"
        results.write_bytes(path, text.encode())
        out.append(path)
    return out
