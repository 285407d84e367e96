"""The bars of a full rerun (issues 56 and 57), each read from the result file of the stage that measured it.

    python tools/rerun_bars.py [--preset default] [--out FILE]

One row per bar and training-seed run (the preset's own run and each of ``STUDY_SEEDS``), then the pipeline's two
bars on the benchmark records of ``tools/cold_figures.py``:

- every stage record valid for this checkout's code (``Pipeline.status``, what `make status` prints);
- every premise bar of stage 00 met (``premise_bars.csv``);
- theta_c in cloudy and theta_r in rain meet their competence rows (stage 01's ``competence.csv``);
- switch - theta_meta in dynamic weather has a CI above 0 (stage 01's ``headroom.csv``);
- theta_c crashes more often in rain than theta_r (stage 01's ``evaluation_summary.csv``; both speeds shown);
- each main arm of stage 03 has at least ``MIN_MAIN_PAIRS`` paired episodes (its ``summary.csv``);
- some COLA step size moves theta_meta's speed by a CI that excludes 0 (stage 05's ``sensitivity.csv``);
- a fresh clone's `make figures` ran no stage, in under ``NOOP_SECONDS`` with setup (``make_figures_noop.json``);
- editing notebook 05 ran stage 05 and its dependants only, as planned (``make_figures_edit_05_k_tradeoff.json``);
  both records count only when made at a commit whose stage keys are this checkout's.

Nothing is computed here but the comparison each bar names; every CI, rate and count is copied from its file. A
bar read from a stage that is not valid for this checkout's code fails (the file is an older code's result).
Prints markdown (what the rerun issue's note quotes); the exit code is 1 when a bar fails.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from coldrun import stage_keys  # noqa: E402

MIN_MAIN_PAIRS = 100
"""Paired episodes of each of stage 03's main arms (issue 56: enough to see a 3 % effect)."""
NOOP_SECONDS = 180.0
EDITED = "05_k_tradeoff"


def read_csv(path: Path, columns: tuple[str, ...] = ()) -> list[dict] | None:
    """The rows of a result file; None when it is missing or lacks a column a bar reads (a file of older code)."""
    if not path.exists():
        return None
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    return rows if set(columns) <= set(reader.fieldnames or ()) else None


def _true(cell: str) -> bool:
    return cell.strip() == "True"


def _ci(row: dict, value: str = "difference") -> str:
    return f"{float(row[value]):+.2f} [{float(row['ci_lo']):+.2f}, {float(row['ci_hi']):+.2f}]"


def run_bars(root: Path, run: str, problems: dict[str, list[str]]) -> list[tuple[str, str, bool]]:
    """(bar, value, met) for one training-seed run; ``problems`` is each stage's list from ``Pipeline.status``. A bar
    read from a stage that is not valid for this code fails, its value marked so (the file is an older code's)."""
    res = root / "results" / run
    stale = [s for s, p in problems.items() if p]
    bars = [("stage records valid for this code", f"{len(problems) - len(stale)} of {len(problems)} valid"
             + (f" (stale: {', '.join(stale)})" if stale else ""), not stale)]

    def add(rel: str, bar: str, value: str | None, ok: bool = False) -> None:
        stage = rel.split("/", 1)[0]
        if value is None:
            value = f"missing (or lacks a column): results/{run}/{rel}"
        elif problems.get(stage, ["not checked"]):
            value, ok = f"{value} (from a stage not valid for this code)", False
        bars.append((bar, value, ok))

    rel, bar = "00_environment/premise_bars.csv", "premise bars of stage 00"
    if (rows := read_csv(res / rel, ("comparison", "met"))) is None:
        add(rel, bar, None)
    else:
        unmet = [r["comparison"] for r in rows if not _true(r["met"])]
        add(rel, bar, f"{len(rows) - len(unmet)} of {len(rows)} met" + (f" (unmet: {'; '.join(unmet)})" if unmet
                                                                        else ""), bool(rows) and not unmet)

    rel = "01_meta_training/competence.csv"
    rows = read_csv(res / rel, ("policy", "mode", "ratio", "reference", "crash_rate", "crash_limit", "passed"))
    for policy, mode in (("theta_c", "cloudy"), ("theta_r", "rainy")):
        bar = f"{policy} competent in {mode}"
        if (row := next((r for r in rows or () if (r["policy"], r["mode"]) == (policy, mode)), None)) is None:
            add(rel, bar, None)
            continue
        ratio = f"{float(row['ratio']):.3f}x {row['reference']}" if row["ratio"] else f"vs {row['reference']}"
        add(rel, bar, f"return {ratio}, crash rate {float(row['crash_rate']):.2f} "
                      f"(limit {float(row['crash_limit']):.2f})", _true(row["passed"]))

    rel, bar = "01_meta_training/headroom.csv", "switch - theta_meta in dynamic weather: CI above 0"
    rows = read_csv(res / rel, ("mode", "policy", "difference", "ci_lo", "ci_hi", "episodes", "above_zero"))
    if (row := next((r for r in rows or () if (r["mode"], r["policy"]) == ("dynamic", "switch")), None)) is None:
        add(rel, bar, None)
    else:
        add(rel, bar, f"{_ci(row)} over {row['episodes']} episodes", _true(row["above_zero"]))

    rel, bar = "01_meta_training/evaluation_summary.csv", "theta_c crashes more often in rain than theta_r"
    cells = {(r["policy"], r["mode"]): r for r in read_csv(res / rel, ("policy", "mode", "crash_rate", "mean_speed"))
             or ()}
    if (c := cells.get(("theta_c", "rainy"))) is None or (r := cells.get(("theta_r", "rainy"))) is None:
        add(rel, bar, None)
    else:
        add(rel, bar, f"crash rate {float(c['crash_rate']):.2f} vs {float(r['crash_rate']):.2f}, mean speed V "
                      f"{float(c['mean_speed']):.3f} vs {float(r['mean_speed']):.3f}",
            float(c["crash_rate"]) > float(r["crash_rate"]))

    rel, bar = "03_cola_vs_baselines/summary.csv", f"stage 03's main arms: >= {MIN_MAIN_PAIRS} paired episodes"
    manifest = "03_cola_vs_baselines/manifest.json"  # its costliest arms run on fewer seeds, named there
    few = json.loads((res / manifest).read_text())["params"].get("fewer_arms") if (res / manifest).exists() else None
    if (rows := read_csv(res / rel, ("method", "n"))) is None or few is None:
        add(rel if rows is None else manifest, bar, None)
    else:
        main = {x["method"]: int(x["n"]) for x in rows if x["method"] not in few}
        fewer = ", ".join(f"{x['method']} {x['n']}" for x in rows if x["method"] in few)
        short = [m for m, n in main.items() if n < MIN_MAIN_PAIRS]
        add(rel, bar, f"fewest {min(main.values(), default=0)} ({len(main)} arms"
                      + (f"; short: {', '.join(short)}" if short else "") + f"; {fewer})", bool(main) and not short)

    rel, bar = "05_k_tradeoff/sensitivity.csv", "a COLA step moves theta_meta's speed (CI excludes 0)"
    cols = ("method", "setting", "moves_speed", "speed_minus_unadapted", "speed_diff_ci_lo", "speed_diff_ci_hi")
    if (rows := read_csv(res / rel, cols)) is None:
        add(rel, bar, None)
    else:
        moved = [x for x in rows if x["method"] == "COLA" and _true(x["moves_speed"])]
        add(rel, bar, "; ".join(f"{x['setting']}: {float(x['speed_minus_unadapted']):+.3f} "
                                f"[{float(x['speed_diff_ci_lo']):+.3f}, {float(x['speed_diff_ci_hi']):+.3f}]"
                                for x in moved) or "no step size", bool(moved))
    return bars


def stage_keys_at(commit: str, preset: str) -> dict[str, str]:
    """Every stage key of ``preset`` in the code of ``commit`` (``coldrun.stage_keys`` on a temporary worktree)."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(tree), commit], cwd=ROOT, check=True)
        try:
            return stage_keys(Path(sys.executable), tree, preset)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=True)


def record_bars(root: Path, preset: str, keys_now: dict[str, str], keys_at=stage_keys_at
                ) -> list[tuple[str, str, bool]]:
    """(bar, value, met) for the no-op and the edit records; ``keys_at(commit, preset)`` gives a commit's keys."""
    from colalib.pipeline.stages import STAGES

    bench = root / "results" / "benchmarks"
    bars, keys = [], {}  # keys by commit: the two records are often made at one commit
    for name, bar in (("make_figures_noop.json", f"fresh clone's `make figures` a no-op in < {NOOP_SECONDS:.0f} s"),
                      (f"make_figures_edit_{EDITED}.json", f"editing notebook {EDITED[:2]} reruns it and its "
                                                           "dependants only")):
        path = bench / name
        if not path.exists():
            bars.append((bar, f"missing: results/benchmarks/{name}", False))
            continue
        rec = json.loads(path.read_text())
        if rec["commit"] not in keys:
            keys[rec["commit"]] = keys_at(rec["commit"], preset)
        same = keys[rec["commit"]] == keys_now
        where = f"at `{rec['commit'][:12]}` ({'this code' if same else 'other stage keys than this code'})"
        ran = rec.get("stages_run") or []
        if name.startswith("make_figures_noop"):
            met = same and not ran and rec["total_seconds"] < NOOP_SECONDS
            bars.append((bar, f"{rec['total_seconds']:.0f} s, {len(ran)} stages run, {where}", met))
            continue
        downstream = {EDITED}
        for s in STAGES:  # STAGES is in dependency order
            if set(STAGES[s].upstream) & downstream:
                downstream.add(s)
        beyond = sorted(k for k in ran if k.split("/", 1)[1] not in downstream)
        met = same and rec.get("edit") == EDITED and sorted(ran) == sorted(rec.get("planned") or []) and not beyond
        bars.append((bar, f"ran {len(ran)} stages ({', '.join(sorted({k.split('/', 1)[1] for k in ran}))})"
                          + (f", beyond {EDITED}'s dependants: {', '.join(beyond)}" if beyond else "")
                          + f", {where}", met))
    return bars


def table(rows: list[tuple[str, str, str, bool]]) -> str:
    lines = ["| run | bar | value | met |", "|---|---|---|---|"]
    lines += [f"| {run} | {bar} | {value.replace('|', '/')} | {'yes' if met else '**no**'} |"
              for run, bar, value, met in rows]
    return "\n".join(lines)


def report(preset: str, root: Path = ROOT) -> tuple[str, bool]:
    from colalib.pipeline.stages import STAGES, Pipeline

    rows = []
    top = Pipeline(preset, root=root)
    for p in [top, *top.study_pipelines()]:
        # A training-seed run has no stage of its own that pools the runs (stage 08): the preset's run does.
        problems = {s["stage"]: s["problems"] for s in p.status() if p is top or STAGES[s["stage"]].seed_runs is None}
        rows += [(p.preset.name, *b) for b in run_bars(root, p.preset.name, problems)]
    rows += [("(pipeline)", *b) for b in record_bars(root, preset, {n: top.key(n) for n in STAGES})]
    failed = sum(not met for *_, met in rows)
    head = f"## The rerun's bars ({preset}): {len(rows) - failed} of {len(rows)} met\n\n"
    return head + table(rows) + "\n", failed == 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--out", help="also write the markdown to this file")
    args = parser.parse_args(argv)
    text, ok = report(args.preset)
    if args.out:
        Path(args.out).write_text(text)
    sys.stdout.write(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
