"""Regenerate the README's generated blocks from result files (never typed by hand).

A block is the text between ``<!-- BEGIN name -->`` and ``<!-- END name -->``. Blocks whose source result
file is missing are left as they are, with a note on how to produce it.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


def _load(rel: str):
    path = ROOT / rel
    return json.loads(path.read_text()) if path.exists() else None


def block_bench() -> str | None:
    b = _load("results/benchmarks/env_throughput.json")
    if b is None:
        return None
    return "\n".join([
        "| measurement (one process, 2-core machine) | value |",
        "|---|---|",
        f"| DynamicWeatherDriving-v0 steps/s (random actions, dynamic weather) | {b['ours_steps_per_s']} |",
        f"| highway-env racetrack-v0 steps/s (4x84x84 grayscale) | {b['racetrack_gray84_steps_per_s']} |",
        f"| ratio (goal >= 1.0) | {b['ratio']} |",
        f"| weather effect per 80x80 frame | {b['weather_effect_us_per_80x80_frame']} us |",
        "",
        f"Measured by `make bench` at commit `{b['provenance']['git_commit'][:12]}`.",
    ])


def block_cola_step() -> str | None:
    b = _load("results/benchmarks/cola_step.json")
    if b is None:
        return None
    return "\n".join([
        "| online step (classifier + belief + adaptation + action), one thread, K = 10 | ms per frame |",
        "|---|---|",
        f"| fast path (precomputed d_z,t and G_t, head) | {b['fast_head_ms_per_frame']} |",
        f"| exact path, head (CG online) | {b['exact_head_ms_per_frame']} |",
        f"| exact path, all 1.68 M actor parameters (analytic Fisher products) | {b['exact_all_ms_per_frame']} |",
        f"| naive reference (KL double-backprop, 10 CG iterations, all parameters) | {b['naive_all_ms_per_frame']} |",
        "",
        f"Fast path speed-up over the naive reference: {b['speedup_fast_vs_naive']}x; offline precompute "
        f"{b['fast_precompute_s_per_step']} s per step; store {b['fast_store_mb_per_1201_steps']} MB for H = 1200 "
        f"(`make bench`, commit `{b['provenance']['git_commit'][:12]}`).",
    ])


def block_stage_times() -> str | None:
    rows = []
    t = _load("results/benchmarks/make_test.json")
    note = f"\n\n`make test` (smoke notebooks + tests, after setup): {t['make_test_seconds']} s." if t else ""
    for preset in ("default",):
        for manifest in sorted((ROOT / "results" / preset).glob("*/manifest.json")):
            m = json.loads(manifest.read_text())
            commit = m["git_commit"]
            short = commit[:12] + ("+dirty" if commit.endswith("+dirty") else "")
            p = m.get("params") or {}
            extra = ""
            if "models" in p:  # stage 01 reuses cached models; their training time is in the model files
                train = sum(v["seconds"] for v in p["models"].values()) + p["warmstart"]["seconds"]
                train += sum(v["seconds"] for v in p.get("q", {}).values())
                extra = f" (+ {train:.0f} s of model training, cached)"
            rows.append(f"| {manifest.parent.name} | {preset} | {m['wall_time_s']:.0f} s{extra} | `{short}` |")
    if not rows:
        return None
    return "\n".join(["| stage | preset | wall time | commit |", "|---|---|---|---|", *rows]) + note


def block_mode_check() -> str | None:
    path = ROOT / "results/default/00_environment/mode_check_summary.csv"
    if not path.exists():
        return None
    import pandas as pd

    s = pd.read_csv(path)
    lines = ["| weather | scripted driver | episodes | mean reward [95 % CI] | mean speed V | crash rate |",
             "|---|---|---|---|---|---|"]
    for r in s.itertuples():
        lines.append(f"| {r.mode} | {r.driver} | {r.n} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] | "
                     f"{r.mean_speed:.2f} | {r.crash_rate:.2f} |")
    return "\n".join(lines)


def block_classifier() -> str | None:
    m = _load("results/default/02_classifier/manifest.json")
    lat = _load("results/benchmarks/classifier_latency.json")
    if m is None:
        return None
    import pandas as pd

    p = m["params"]
    lo, hi = p["test_accuracy_ci_episodes"]
    beliefs = pd.read_csv(ROOT / "results/default/02_classifier/belief_summary.csv")
    lines = [
        "| quantity (default preset) | paper | ours |",
        "|---|---|---|",
        f"| classifier test accuracy [95 % CI over test episodes] | 91.7 % | {100 * p['test_accuracy']:.2f} % "
        f"[{100 * lo:.2f}, {100 * hi:.2f}] ({p['frames']} frames in all splits) |",
    ]
    paper = {"bayes": "91.18 %", "classifier": "90.41 %", "switching": "(not in the paper)"}
    for r in beliefs.itertuples():
        ci = f"[{100 * r.ci_lo:.2f}, {100 * r.ci_hi:.2f}]"
        lines.append(f"| episodic accuracy, {r.belief}, scripted driver [95 % CI] | {paper.get(r.belief, '')} | "
                     f"{100 * r.episodic_accuracy:.2f} % {ci} ({r.episodes} episodes) |")
    if lat is not None:
        ms = lat["classifier_ms_per_frame"]
        lines.append(f"| classifier inference, one thread (`make bench`) | | {ms} ms per frame |")
    secs = p["seconds"]
    lines += ["", f"Stage 02 times: data {secs['data']:.0f} s, training {secs['train']:.0f} s, "
              f"belief episodes {secs['beliefs']:.0f} s."]
    return "\n".join(lines)


def block_policies() -> str | None:
    m = _load("results/default/01_meta_training/manifest.json")
    path = ROOT / "results/default/01_meta_training/evaluation_summary.csv"
    if m is None or not path.exists():
        return None
    import pandas as pd

    s = pd.read_csv(path)
    lines = ["| policy | weather | episodes | mean reward [95 % CI] | mean speed V | crash rate |",
             "|---|---|---|---|---|---|"]
    for r in s.itertuples():
        lines.append(f"| {r.policy} | {r.mode} | {r.n} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] | "
                     f"{r.mean_speed:.2f} | {r.crash_rate:.2f} |")
    p = m["params"]
    lines += ["", "| model | episodes | wall time |", "|---|---|---|",
              f"| warmstart (behaviour cloning, {p['warmstart']['samples']} samples) | | "
              f"{p['warmstart']['seconds']:.0f} s |"]
    for name, info in p["models"].items():
        lines.append(f"| {name} | {info['episodes']} | {info['seconds']:.0f} s |")
    for name, info in p["q"].items():
        lines.append(f"| {name} ({info['samples']} samples) | | {info['seconds']:.0f} s |")
    lines += ["", "Checks (95 % bootstrap CIs, paired seeds): " + "; ".join(
        f"{k}: {'yes' if v else 'no'}" for k, v in {**p["learned"], **p["transfer"]}.items()) + "."]
    return "\n".join(lines)


def block_cola() -> str | None:
    m = _load("results/default/03_cola_vs_baselines/manifest.json")
    path = ROOT / "results/default/03_cola_vs_baselines/summary.csv"
    if m is None or not path.exists():
        return None
    import pandas as pd

    s = pd.read_csv(path)
    paired = pd.read_csv(ROOT / "results/default/03_cola_vs_baselines/paired_differences.csv")
    ex = m["params"]["exponents"]
    lines = ["| method | episodes | mean reward [95 % CI] | mean speed V | crash rate | regret exponent |",
             "|---|---|---|---|---|---|"]
    for r in s.itertuples():
        beta = f"{ex[r.method]:.2f}" if r.method in ex else ""
        lines.append(f"| {r.method} | {r.n} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] | {r.mean_speed:.2f} | "
                     f"{r.crash_rate:.2f} | {beta} |")
    lines += ["", "| paired difference | mean [95 % CI] |", "|---|---|"]
    lines += [f"| {r.comparison} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] |" for r in paired.itertuples()]
    t = _load("results/default/04_filter_ablation/manifest.json")
    if t is not None:
        tab = (ROOT / "paper_figures/tab_episodic.md").read_text().strip()
        lines += ["", "Table episodic (`paper_figures/tab_episodic.md`):", "", tab]
    return "\n".join(lines)


BLOCKS = {"classifier": block_classifier, "cola": block_cola, "cola-step": block_cola_step,
          "policies": block_policies, "bench": block_bench, "stage-times": block_stage_times,
          "mode-check": block_mode_check}


def main() -> int:
    text = README.read_text()
    for name, fn in BLOCKS.items():
        body = fn()
        if body is None:
            continue
        pattern = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(\n<!-- END {name} -->)", re.S)
        text, n = pattern.subn(lambda m, body=body: m.group(1) + body + m.group(2), text)
        if n == 0:
            print(f"README has no block {name!r}", file=sys.stderr)
    README.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
