"""Helpers every document's blocks share: the repository root, result-file loading, the per-seed table, the
commit and ratio formats, the cached pipeline status, and the one block writer (``write_blocks``).

A block is the text between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` of a markdown document. A block
function returns its body from result files (never typed by hand), or None when its source file is missing,
which leaves the block as it is.
"""

from __future__ import annotations

import functools
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
"""The repository root (tests point it at a temporary folder)."""


def block_pattern(name: str) -> re.Pattern:
    """The block ``name`` of a document: group 1 its BEGIN line, group 2 its END line."""
    return re.compile(rf"(<!-- BEGIN {name} -->\n)(?:.*?\n)?(<!-- END {name} -->)", re.S)


def block_body(text: str, name: str) -> str | None:
    """The text between block ``name``'s markers in ``text`` (None when it has no such block)."""
    found = re.search(rf"<!-- BEGIN {name} -->\n(.*?)\n?<!-- END {name} -->", text, re.S)
    return None if found is None else found.group(1).rstrip("\n")


def write_blocks(path: Path, blocks: dict) -> list[str]:
    """Rewrite the blocks of the document at ``path`` (name -> function returning the body, or None to keep it) and
    nothing else, atomically: a new file takes the old one's place (a hard link to the old file keeps the old text).
    Returns the names of the blocks the document lacks."""
    from colalib.pipeline.results import write_bytes  # atomic: a stopped run never leaves half a document

    text, missing = path.read_text(), []
    for name, fn in blocks.items():
        body = fn()
        if body is None:
            continue
        text, n = block_pattern(name).subn(lambda m, body=body: m.group(1) + body + "\n" + m.group(2), text)
        if n == 0:
            missing.append(name)
    write_bytes(path, text.encode())
    return missing


def _load(rel: str):
    path = ROOT / rel
    return json.loads(path.read_text()) if path.exists() else None


def _commit(commit: str) -> str:
    """A commit as the README shows it: 12 hex digits, and ``+dirty`` when the run's tree had uncommitted code."""
    return commit[:12] + ("+dirty" if commit.endswith("+dirty") else "")


SEED_RUNS = (("default", 0), ("default-seed1", 1), ("default-seed2", 2))


def _seed_table(lead: list[str], rows: dict[tuple, dict[int, str]], missing: str) -> list[str]:
    """A markdown table: the columns ``lead``, then one per training-seed run (``SEED_RUNS``); ``rows`` maps each
    row's lead cells to its cells by root seed (``missing`` where a seed has none)."""
    names = [*lead, *(f"seed {seed}" for _, seed in SEED_RUNS)]
    return ["| " + " | ".join(names) + " |", "|" + "---|" * len(names),
            *("| " + " | ".join([*key, *(cells.get(seed, missing) for _, seed in SEED_RUNS)]) + " |"
              for key, cells in rows.items())]


def _objective_of(stem: str) -> str:
    """The training objective of a model file's stem (``colalib.learn.models.model_file``: the name, with
    ``_<objective>`` appended unless it is ``aligned``)."""
    from colalib.pipeline.config import OBJECTIVE_NAMES

    return next((o for o in OBJECTIVE_NAMES if o != "aligned" and stem.endswith(f"_{o}")), "aligned")


def _other_rl_files(p: dict) -> dict[str, tuple[dict, str]]:
    """The RL model files of stage 01's manifest ``params`` other than the kept models' (``models[n].file``): file
    stem -> (its info, ``"candidate"`` for a specialist's candidate the objective choice did not keep, else
    ``"ablation"`` for an objective-ablation run), in the ablation's order with the candidates after it."""
    kept = {info.get("file", name) for name, info in p["models"].items()}
    others = {**{f: (i, "ablation") for f, i in p.get("objective_ablation", {}).items()},
              **{f: (i, "candidate") for f, i in p.get("objective_choice", {}).get("candidate_models", {}).items()}}
    return {f: entry for f, entry in others.items() if f not in kept}


def _ratio(ratio: float) -> str:
    """A specialist's return ratio to its driver (``competence_table``), to 2 decimals, or to 3 where 2 would print
    the bar itself: 0.898 misses a 0.9x bar, and "0.90x" would not say so."""
    from colalib.report.competence import EXPERT_RATIO

    return f"{ratio:.3f}x" if round(ratio, 2) == EXPERT_RATIO else f"{ratio:.2f}x"


@functools.cache
def _run_status(name: str) -> tuple:
    """``Pipeline(name).status()`` of this checkout, with the pipeline: computed once per run and run of this script
    (it hashes every shipped output), for the status block, the first screen's warning and the stale seed runs."""
    sys.path.insert(0, str(ROOT))
    from colalib.pipeline.stages import Pipeline

    pipe = Pipeline(name, root=ROOT)
    return pipe, pipe.status()


def _made_at(pipe, stage: str) -> str | None:
    """The commit a stage's shipped results were made at (its ``manifest.json``), as the README shows it; None
    without a manifest."""
    manifest = _load(str((pipe.stage_dir(stage) / "manifest.json").relative_to(ROOT)))
    commit = manifest["git_commit"] if manifest else None
    return f"`{_commit(commit)}`" if commit else None


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def _descends_from(commit: str, ancestor: str) -> bool:
    """Whether the code at ``commit`` (a manifest's ``git_commit``, maybe ``+dirty``) contains commit ``ancestor``;
    False when git cannot tell (a shallow clone), so that the README never claims more than it knows."""
    done = subprocess.run(["git", "merge-base", "--is-ancestor", ancestor, commit.split("+")[0]], cwd=ROOT,
                          capture_output=True)
    return done.returncode == 0


def _probed_models(probe: dict, runs) -> tuple[str, str]:
    """Whose models a probe measured, for its block: ``("the shipped", "")`` when it finished after stage 01 of
    every run it probed made that run's shipped models, else ``("an earlier run's", note)`` with a note naming the
    runs whose stage 01 retrained after it. A probe is a record of what it measured and is not rerun when stage 01
    retrains, so its block must not keep calling the replaced models the shipped ones."""
    done = probe["provenance"].get("finished_utc", "")
    made = {run: (_load(f"results/{run}/01_meta_training/stage.json") or {}).get("finished_utc") for run in runs}
    later = {run: t for run, t in sorted(made.items()) if t and t > done}
    if not later:
        return "the shipped", ""
    return "an earlier run's", (f" This probe finished on {done[:10] or 'an unrecorded date'}, before the shipped "
                                "stage 01 results of " + ", ".join(f"{run} ({t[:10]})" for run, t in later.items())
                                + " were made: it measured the models they replaced, not the shipped ones.")


def _times(ratio: float) -> str:
    """A ratio as the readings write it: ``276x``, ``3,375x``, ``0.52x``."""
    return f"{ratio:,.0f}x" if ratio >= 10 else f"{ratio:.2g}x"


def _figure_md(name: str) -> str | None:
    path = ROOT / "paper_figures" / name
    return path.read_text().strip() if path.exists() else None


def _run_claims(name: str) -> Path:
    """A training seed run's own claims table (its stage 07 ``claims.csv``)."""
    return ROOT / "results" / name / "07_report" / "claims.csv"
