"""What a new run changed, claim by claim and policy by policy, against the run a commit shipped.

    python tools/claims_diff.py [--before REF] [--preset default] [--out FILE]

Reads the shipped files at commit ``REF`` (``git show REF:<path>``; default ``HEAD``) and the same files in the
working tree (a run just adopted, e.g. by ``tools/cold_figures.py --adopt``), and prints markdown:

- for every claim of stage 08's ``claims_by_seed.csv``: the pooled verdict before and after, how many seeds agree,
  each training-seed run's verdict (the ``verdict`` column of its stage 07 ``claims.csv``), and the pooled CI
  (``before → after`` where a cell changed; claims only in one of the two files are listed as added or removed);
- for every policy of each training-seed run's stage 01 ``competence.csv``: passed before and after, the return
  ratio to its reference and the crash rate.

It says *what* changed; *why* is the note's to say (an issue's note lists it claim by claim). No number is
computed here: every cell is copied from the two result files.
"""

from __future__ import annotations

import argparse
import csv
import io
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLAIMS = "results/{preset}/08_seed_study/claims_by_seed.csv"
RUN_CLAIMS = "results/{run}/07_report/claims.csv"
COMPETENCE = "results/{run}/01_meta_training/competence.csv"


def read_rows(text: str | None) -> list[dict]:
    return [] if text is None else list(csv.DictReader(io.StringIO(text)))


def at_commit(ref: str, rel: str) -> str | None:
    """A file's text at commit ``ref`` (None when that commit has no such file)."""
    out = subprocess.run(["git", "show", f"{ref}:{rel}"], cwd=ROOT, capture_output=True, text=True)
    return out.stdout if out.returncode == 0 else None


def in_tree(rel: str) -> str | None:
    path = ROOT / rel
    return path.read_text() if path.exists() else None


def before_after(ref: str, rel: str) -> tuple[list[dict], list[dict]]:
    """A CSV result file's rows at commit ``ref`` and in the working tree."""
    return read_rows(at_commit(ref, rel)), read_rows(in_tree(rel))


def _policy(row: dict) -> tuple[str, str]:
    return row["policy"], row["mode"]


def _change(a: str | None, b: str | None) -> str:
    a, b = a or "-", b or "-"
    return a if a == b else f"{a} → {b}"


def _ratio(cell: str) -> str:
    """A return ratio as the README shows it (two decimals; ``-`` for a policy judged against references)."""
    return f"{float(cell):.2f}" if cell else "-"


def claims_table(pooled: tuple[list[dict], list[dict]], runs: dict[str, tuple[list[dict], list[dict]]]) -> str:
    """Markdown: one row per claim of either pooled file (``claims_by_seed.csv`` before, after), in the after file's
    order, then the removed ones; a column per run with the verdict of its own ``claims.csv`` (before, after)."""
    old, new = ({r["claim"]: r for r in rows} for rows in pooled)
    verdicts = {run: tuple({r["claim"]: r["verdict"] for r in rows} for rows in pair) for run, pair in runs.items()}
    lines = ["| claim | pooled verdict | agree | " + " | ".join(runs) + " | pooled CI |",
             "|---" * (4 + len(runs)) + "|"]
    for name in list(new) + [n for n in old if n not in new]:
        a, b = old.get(name), new.get(name)
        label = name + (" (added)" if a is None else " (removed)" if b is None else "")
        cells = [label, _change(a and a["pooled verdict"], b and b["pooled verdict"]),
                 _change(a and a["agree"], b and b["agree"])]
        cells += [_change(v_old.get(name), v_new.get(name)) for v_old, v_new in verdicts.values()]
        cells.append(_change(a and a["pooled (95 % CI)"], b and b["pooled (95 % CI)"]))
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)


def competence_table(runs: dict[str, tuple[list[dict], list[dict]]]) -> str:
    """Markdown: one row per (run, policy, mode) of either file."""
    lines = ["| run | policy | mode | passed | ratio | crash rate | reference |", "|---|---|---|---|---|---|---|"]
    for run, (before, after) in runs.items():
        old, new = {_policy(r): r for r in before}, {_policy(r): r for r in after}
        for k in list(new) + [k for k in old if k not in new]:
            a, b = old.get(k), new.get(k)
            lines.append("| " + " | ".join([
                run, *k, _change(a and a["passed"], b and b["passed"]),
                _change(a and _ratio(a["ratio"]), b and _ratio(b["ratio"])),
                _change(a and a["crash_rate"], b and b["crash_rate"]),
                (b or a)["reference"]]) + " |")
    return "\n".join(lines)


def report(ref: str, preset: str) -> str:
    rel = CLAIMS.format(preset=preset)
    pooled = before_after(ref, rel)
    if not pooled[1]:
        raise SystemExit(f"no {rel} in the working tree: run `make figures PRESET={preset}` (or adopt a run) first")
    from colalib.report.seed_study import study_presets

    runs = study_presets(preset)
    verdicts = {run: before_after(ref, RUN_CLAIMS.format(run=run)) for run in runs}
    comp = {run: before_after(ref, COMPETENCE.format(run=run)) for run in runs}
    return (f"## Claims: `{ref}` → working tree ({rel})\n\n{claims_table(pooled, verdicts)}\n\n"
            f"## Competence (stage 01, each run)\n\n{competence_table(comp)}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="HEAD", help="the commit whose shipped results to compare against")
    parser.add_argument("--preset", default="default")
    parser.add_argument("--out", help="also write the markdown to this file")
    args = parser.parse_args(argv)
    text = report(args.before, args.preset)
    if args.out:
        Path(args.out).write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
