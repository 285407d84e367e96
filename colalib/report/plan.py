"""`make figures`, `make plan` and `make reproduce`: the runner's command line (``colalib.pipeline.runner``) with
each stage's predicted time its cold cost from the cost table (``colalib.report.cost``), where this machine has one
(``results/benchmarks/cost_table.json``; else the stage's last record, as ``python -m colalib.pipeline`` predicts).

    python -m colalib.report.plan run|status|plan|reproduce [--preset P] [--jobs N] [--confirm] [stages ...]
"""

from __future__ import annotations

import sys

from colalib.pipeline import runner
from colalib.report import cost


def cold_cost(path=cost.RATES_FILE):
    """A preset -> {stage: predicted cold seconds} from this machine's cost table, None when it has none."""
    try:
        rates = cost.load_rates(path)
    except (FileNotFoundError, ValueError) as err:
        print(f"[plan] {err}; predicting from the stages' last records", file=sys.stderr)
        return None
    return lambda preset: cost.run_stage_seconds(preset, rates)


def main(argv=None) -> int:
    return runner.main(argv, cold=cold_cost())


if __name__ == "__main__":
    sys.exit(main())
