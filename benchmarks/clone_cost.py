"""What a clone of this repository holds and costs: the bytes tracked at HEAD by kind (the model files under
``results/*/models/``, the other results, ``paper_figures/``, everything else), the size of a clone's ``.git`` (the
whole history), and the wall time of ``git clone --no-local`` of HEAD's branch into a temporary folder (objects
packed and copied as a transfer does, but from this disk: a network clone adds the transfer of ``.git``'s bytes).
Writes results/benchmarks/clone.json, which docs/pipeline.md's clone block prints.

    .venv/bin/python benchmarks/clone_cost.py
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from colalib.pipeline import results

MB = 1e6


def tracked_bytes(root: Path, rev: str = "HEAD") -> dict[str, int]:
    """Bytes of the files tracked at ``rev``, by kind: ``models`` (``results/*/models/``), ``other_results``,
    ``paper_figures``, ``other``."""
    out = subprocess.run(["git", "ls-tree", "-r", "-l", "-z", rev], cwd=root, capture_output=True, text=True,
                         check=True).stdout
    kinds = {"models": 0, "other_results": 0, "paper_figures": 0, "other": 0}
    for entry in filter(None, out.split("\0")):
        meta, path = entry.split("\t", 1)
        size = meta.split()[3]
        if size == "-":  # a submodule
            continue
        parts = path.split("/")
        if parts[0] == "results" and len(parts) > 2 and parts[2] == "models":
            kind = "models"
        elif parts[0] == "results":
            kind = "other_results"
        elif parts[0] == "paper_figures":
            kind = "paper_figures"
        else:
            kind = "other"
        kinds[kind] += int(size)
    return kinds


def _dir_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args = ap.parse_args(argv)
    root = results.ROOT
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(["git", "clone", "--quiet", "--no-local", str(root), str(Path(tmp) / "clone")], check=True)
        seconds = time.perf_counter() - t0
        git_mb = _dir_bytes(Path(tmp) / "clone" / ".git") / MB
        commits = int(subprocess.run(["git", "rev-list", "--count", "HEAD"], cwd=Path(tmp) / "clone",
                                     capture_output=True, text=True, check=True).stdout)
    kinds = tracked_bytes(root)
    out = {"clone_seconds": round(seconds, 1), "git_mb": round(git_mb, 1), "commits": commits,
           "tracked_mb": {k: round(v / MB, 1) for k, v in kinds.items()},
           "tracked_total_mb": round(sum(kinds.values()) / MB, 1)}
    results.write_benchmark("clone", out, args)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
