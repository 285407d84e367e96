"""Regenerate the generated blocks of README.md and of every document in docs/ from result files (never typed by
hand).

A block is the text between ``<!-- BEGIN name -->`` and ``<!-- END name -->``; ``DOCUMENTS`` says which blocks each
document holds and which function (``tools/docgen``) makes each. A block whose source result file is missing is left
as it is. ``tests/test_report.py`` checks that every block equals what this script makes of the result files now.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from docgen import bench, cola, cost, headline, pipeline_doc, policies  # noqa: E402
from docgen.common import ROOT, write_blocks  # noqa: E402

DOCUMENTS = {
    "README.md": {"costs": headline.block_costs, "headline": headline.block_headline,
                  "premise": policies.block_premise, "headroom": policies.block_headroom,
                  "status": pipeline_doc.block_status},
    "docs/world.md": {"premise": policies.block_premise, "mode-check": policies.block_mode_check},
    "docs/policies.md": {"policies": policies.block_policies, "seed-competence": policies.block_seed_competence,
                         "headroom": policies.block_headroom},
    "docs/cola.md": {"cola-step": cola.block_cola_step, "cola": cola.block_cola, "maml-probe": cola.block_maml_probe,
                     "oracle-probe": cola.block_oracle_probe, "k-tradeoff": cola.block_k_tradeoff,
                     "speed": cola.block_speed},
    "docs/claims.md": {"claims": cola.block_claims},
    "docs/belief.md": {"classifier": cola.block_classifier},
    "docs/pipeline.md": {"status": pipeline_doc.block_status, "stage-times": pipeline_doc.block_stage_times,
                         "cost-table": cost.block_cost_table, "clone": pipeline_doc.block_clone},
    "docs/benchmarks.md": {"bench": bench.block_bench},
    "docs/scale-out.md": {"paper-cost": bench.block_paper_cost, "scaling": bench.block_scaling},
    "docs/history.md": {"world-probe": policies.block_world_probe,
                        "temperature-probe": policies.block_temperature_probe},
}
"""Each document (relative to the repository root) and its blocks, by name."""

VOLATILE = frozenset({"costs", "stage-times"})
"""Blocks that quote the last `make test` (``results/benchmarks/make_test.json``, rewritten at the end of every
`make test`): a checkout that ran `make test` since its documents were generated differs there, and nowhere else."""

BLOCKS = {name: fn for blocks in DOCUMENTS.values() for name, fn in blocks.items()}
"""Every block by name (a name in two documents, like ``status``, is one block with one text)."""


def main() -> int:
    for doc, blocks in DOCUMENTS.items():
        for name in write_blocks(ROOT / doc, blocks):
            print(f"{doc} has no block {name!r}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
