"""The ``cost-table`` block of ``docs/pipeline.md``: each default run's stages predicted cold from the cost table
(``colalib.report.cost``, rates from ``results/benchmarks/cost_table.json``), beside each stage's last measured
time, and the largest phases."""

from __future__ import annotations

import sys

from docgen.common import ROOT, _commit, _load


def block_cost_table() -> str | None:
    table = _load("results/benchmarks/cost_table.json")
    if table is None:
        return None
    sys.path.insert(0, str(ROOT))
    from colalib.pipeline.config import get_preset
    from colalib.report import cost

    rates = table["rates"]
    pred = cost.predict(get_preset("default"), rates)
    by_stage = pred.groupby(["stage", "run"], sort=False)["seconds"].sum().unstack("run")
    runs = list(by_stage.columns)
    lines = ["| stage | " + " | ".join(f"{r}: predicted (last record)" for r in runs) + " |",
             "|---|" + "---|" * len(runs)]
    for stage, row in by_stage.iterrows():
        cells = []
        for run in runs:
            record = _load(f"results/{run}/{stage}/stage.json") or {}
            last = f" ({record['seconds'] / 60:.0f})" if "seconds" in record else ""
            cells.append(f"{row[run] / 60:.0f} min{last}" if row[run] == row[run] else "")
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    total = pred["seconds"].sum()
    top = pred.groupby(["stage", "phase"], sort=False)["seconds"].sum().sort_values(ascending=False).head(6)
    lines += ["", f"Predicted cold cost of the three training-seed runs, one stage after the other: "
              f"**{total / 3600:.1f} h** on 2 cores (the runner's two slots overlap stages, which a core left idle "
              "shortens). The largest phases over the three runs: " + "; ".join(
                  f"{stage[:2]} {phase} {secs / 3600:.1f} h" for (stage, phase), secs in top.items()) + ".",
              "", "Rates (`benchmarks/cost_table.py`, each the slope between two sizes of the stages' own code, at "
              f"commit `{_commit(table['provenance']['git_commit'])}`): " + "; ".join(
                  f"{unit} {_rate(v)}" for unit, v in rates.items()) + "."]
    return "\n".join(lines)


def _rate(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds >= 1 else f"{seconds * 1e3:.2f} ms"
