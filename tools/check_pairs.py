"""Check that every stage notebook and its jupytext pair (notebooks/NN_*.py, percent format) hold the same cells.

The .py pair is what ruff and reviewers read; the .ipynb is what papermill runs and what the stage key hashes. A
pair that drifted from its notebook would let lint pass on code that never runs. Fix a drift with
``.venv/bin/jupytext --sync notebooks/*.ipynb`` (the newer file of each pair wins). Exit code 1 on any mismatch.
"""

from __future__ import annotations

import sys
from pathlib import Path

import jupytext
import nbformat

ROOT = Path(__file__).resolve().parent.parent


def cells(nb) -> list[tuple[str, str, tuple]]:
    return [(c.cell_type, c.source.strip(), tuple(c.metadata.get("tags", ()))) for c in nb.cells]


def mismatches(root: Path = ROOT) -> list[str]:
    out = []
    for ipynb in sorted((root / "notebooks").glob("[0-9][0-9]_*.ipynb")):
        pair = ipynb.with_suffix(".py")
        if not pair.exists():
            out.append(f"{pair.relative_to(root)} is missing")
            continue
        a, b = cells(nbformat.read(ipynb, as_version=4)), cells(jupytext.read(pair))
        if a != b:
            first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            out.append(f"{pair.relative_to(root)} differs from {ipynb.name} from cell {first} on")
    return out


def main() -> int:
    bad = mismatches()
    for line in bad:
        print(line, file=sys.stderr)
    if bad:
        print("fix: .venv/bin/jupytext --sync notebooks/*.ipynb", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
