"""Wall time of deciding what `make figures` runs (``colalib.pipeline.runner.schedule``: every stage's key and
checks, for the preset and the training-seed runs its stage 08 reads), with the content-addressed key caches of
``colalib.pipeline.stages`` (``_CLOSURES``, ``_DIGESTS``; emptied before each repetition, so a fresh process's
cost) against the same computation with every cache lookup a miss (how keys were computed before the caches), in
one process. Both must give the same schedule and keys. Writes results/benchmarks/stage_keys.json.

    .venv/bin/python benchmarks/stage_keys.py [--preset default] [--reps 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from colalib.pipeline import results, runner, stages
from colalib.pipeline.stages import Pipeline


class _AlwaysMiss(dict):
    """A cache that stores but never finds: every key recomputed."""

    def __contains__(self, key) -> bool:
        return False


def decide(preset: str) -> tuple[list[tuple[str, list[str]]], dict[str, dict[str, str]]]:
    """What ``run`` would run, and every stage's key of the preset and of its training-seed runs."""
    pipe = Pipeline(preset)
    plan = [(p.preset.name, names) for p, names in runner.schedule(pipe)]
    runs = [pipe, *pipe.seed_pipelines("08_seed_study")]
    return plan, {p.preset.name: {s: p.key(s) for s in stages.STAGES} for p in runs}


def timed(preset: str, reps: int, miss: bool) -> tuple[float, tuple]:
    seconds, out = [], None
    closures, digests = stages._CLOSURES, stages._DIGESTS
    try:
        for _ in range(reps):
            stages._CLOSURES, stages._DIGESTS = (_AlwaysMiss(), _AlwaysMiss()) if miss else ({}, {})
            t0 = time.perf_counter()
            out = decide(preset)
            seconds.append(time.perf_counter() - t0)
    finally:
        stages._CLOSURES, stages._DIGESTS = closures, digests
    return statistics.median(seconds), out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    if args.reps < 1:
        raise SystemExit(f"--reps must be >= 1, got {args.reps}")
    cached_s, cached = timed(args.preset, args.reps, miss=False)
    uncached_s, uncached = timed(args.preset, args.reps, miss=True)
    if cached != uncached:
        raise SystemExit("the key caches changed a key or the schedule: a bug in colalib.pipeline.stages")
    out = {"preset": args.preset, "runs": sorted(cached[1]), "stages_to_run": sum(len(n) for _, n in cached[0]),
           "cached_s": round(cached_s, 2), "uncached_s": round(uncached_s, 2),
           "speedup": round(uncached_s / cached_s, 1), "reps": args.reps}
    results.write_benchmark("stage_keys", out, args)
    print(out)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
