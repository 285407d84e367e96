"""Regenerate the README's generated blocks from result files (never typed by hand).

A block is the text between ``<!-- BEGIN name -->`` and ``<!-- END name -->``. Blocks whose source result
file is missing are left as they are, with a note on how to produce it.
"""

from __future__ import annotations

import functools
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


def _load(rel: str):
    path = ROOT / rel
    return json.loads(path.read_text()) if path.exists() else None


def _commit(commit: str) -> str:
    """A commit as the README shows it: 12 hex digits, and ``+dirty`` when the run's tree had uncommitted code."""
    return commit[:12] + ("+dirty" if commit.endswith("+dirty") else "")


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
        *([f"| our env with highway-env's own neighbour search, steps/s | "
           f"{b['ours_stock_neighbour_search_steps_per_s']} |",
           f"| speed-up of `LoopRoad`'s neighbour search (identical results) | {b['neighbour_search_speedup']} |"]
          if "neighbour_search_speedup" in b else []),
        "",
        f"Measured by `make bench` at commit `{_commit(b['provenance']['git_commit'])}`.",
        *_train_throughput_lines(),
        *_stage_keys_lines(),
    ])


def _stage_keys_lines() -> list[str]:
    k = _load("results/benchmarks/stage_keys.json")
    if k is None:
        return []
    return ["", f"Deciding what `make figures PRESET={k['preset']}` runs (`benchmarks/stage_keys.py`: every stage's "
            f"key and checks over {len(k['runs'])} runs, as a fresh process does it; {k['stages_to_run']} stages to "
            f"run): {k['cached_s']} s, against {k['uncached_s']} s with the key caches disabled, "
            f"{k['speedup']}x (median of {k['reps']}; commit `{_commit(k['provenance']['git_commit'])}`)."]


def _train_throughput_lines() -> list[str]:
    t = _load("results/benchmarks/train_throughput.json")
    if t is None:
        return []
    return ["", "Training throughput (`benchmarks/train_throughput.py`, env steps/s on 2 cores, steady state: a short "
            "and a long run per trainer, process start cancelled; `results/benchmarks/train_throughput.json`):", "",
            "| trainer | steady state | end to end (long run) |", "|---|---|---|",
            f"| synchronous A2C (16 envs, 2 worker processes) | {t['a2c_steps_per_s']} | "
            f"{t['end_to_end_steps_per_s']['a2c']} |",
            f"| asynchronous A3C (2 workers) | {t['a3c_steps_per_s']} | {t['end_to_end_steps_per_s']['a3c']} |",
            f"| ratio (issue 13's bar: >= 2.5; {'met' if t['ratio'] >= 2.5 else 'not met'}) | {t['ratio']} | "
            f"{t['end_to_end_ratio']} |",
            *([f"| the vector env alone (16 envs, 2 workers, random actions: the ceiling of any trainer) | "
               f"{t['env_only_steps_per_s']} ({t['env_only_ratio']}x A3C) | |"] if "env_only_steps_per_s" in t else []),
            *_cpu_budget_lines(t),
            "",
            f"Measured at commit `{_commit(t['provenance']['git_commit'])}`."]


def _cpu_budget_lines(t: dict) -> list[str]:
    """The benchmark's CPU budget per env step and the ceilings it implies (absent in older benchmark files)."""
    b = t.get("cpu_ms_per_env_step")
    if b is None:
        return []
    return ["", "Where a synchronous trainer's CPU goes (one thread, CPU ms per env step, `cpu_budget`) and the most "
            "any such trainer could reach on 2 cores, both always busy with no communication (2 / the sum):", "",
            "| env step | rollout forward (actor, batch 16) | A2C update (actor + critic, forward + backward, Adam) "
            "| the same update of the actor alone |", "|---|---|---|---|",
            f"| {b['env_ms']} | {b['rollout_forward_ms']} | {b['update_ms']} | {b['actor_only_update_ms']} |", "",
            f"Ceiling with the paper's two networks: {t['ceiling_steps_per_s']} steps/s = "
            f"**{t['ceiling_ratio']}x** the A3C rate above; with one shared trunk for actor and critic (a deviation "
            f"not made): {t['ceiling_shared_trunk_steps_per_s']} steps/s = {t['ceiling_shared_trunk_ratio']}x."]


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
        f"(`make bench`, commit `{_commit(b['provenance']['git_commit'])}`).",
    ])


SEED_RUNS = (("default", 0), ("default-seed1", 1), ("default-seed2", 2))
"""The training-seed study of stage 01: the default preset at root seeds 0, 1 and 2 (``config.get_preset``)."""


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


def _stage01_compute(preset: str) -> str | None:
    """Stage 01's training wall time as its model files record it (``info.seconds``, summed over resumed calls; a
    stage record counts only the call that finished the stage), read from the stage's manifest, which holds each
    file's info: the warm start (behaviour cloning and DAgger), the kept RL models, the specialists' candidates that
    the objective choice did not keep, the objective ablation's other runs (seed 0 only), the Q functions. None
    while a model file or a time is missing."""
    p = (_load(f"results/{preset}/01_meta_training/manifest.json") or {}).get("params", {})
    if "models" not in p:
        return None
    others = _other_rl_files(p)
    infos = {"warmstart": p.get("warmstart", {}), **{i.get("file", n): i for n, i in p["models"].items()},
             **{f: info for f, (info, _) in others.items()}, **p.get("q", {})}
    parts = {"warm start": ["warmstart"], "RL models": [i.get("file", n) for n, i in p["models"].items()],
             "candidates not kept": [f for f, (_, role) in others.items() if role == "candidate"],
             "objective ablation": [f for f, (_, role) in others.items() if role == "ablation"],
             "Q_c, Q_r": ["Q_c", "Q_r"]}
    folder = ROOT / "results" / preset / "models"
    out = []
    for label, stems in ((label, stems) for label, stems in parts.items() if stems):
        if not all((folder / f"{stem}.pt").exists() for stem in stems):
            return None
        secs = [infos.get(stem, {}).get("seconds") for stem in stems]
        if None in secs:
            return None
        out.append(f"{label} {sum(secs):.0f} s")
    return ", ".join(out)


def _cold_segments(cold: dict, redone: str = "the RL run or DAgger phase then in progress was redone") -> str:
    """What a cold (or edit) run's record says of its segments across sessions (``tools/cold_figures.py
    --workdir``): how many, how many a stop cut short (``redone``: what the next segment did again), its parks in
    the repository and the new machines' setup they cost, and the ledger's notes (``--note``); empty for a run of
    one segment without notes."""
    segments, parks = cold.get("segments") or [], cold.get("parks") or []
    out = ""
    if len(segments) > 1:
        cut = sum(not seg.get("finished") for seg in segments)
        out += (f" It ran in {len(segments)} segments, of which {cut} ended unfinished (a session's stop: {redone} "
                "in the next segment, and the total counts both)")
        if parks:
            resume = sum(cold.get("resume_setup_seconds") or [])
            out += (f"; it was parked in the repository {len(parks)} time{'s' * (len(parks) != 1)} "
                    "(`tools/cold_figures.py --park`) and went on from "
                    f"there in a fresh clone, whose setup on a new machine ({resume:.0f} s in all) the total leaves "
                    "out")
        out += "."
    notes = [n["text"].rstrip(".") + "." for n in cold.get("notes") or []]
    if notes:
        out += " The run's notes (`tools/cold_figures.py --note`): " + " ".join(notes)
    return out


def _ratio(ratio: float) -> str:
    """A specialist's return ratio to its driver (``competence_table``), to 2 decimals, or to 3 where 2 would print
    the bar itself: 0.898 misses a 0.9x bar, and "0.90x" would not say so."""
    from colalib.report.competence import DRIVER_RATIO

    return f"{ratio:.3f}x" if round(ratio, 2) == DRIVER_RATIO else f"{ratio:.2f}x"


def block_stage_times() -> str | None:
    t = _load("results/benchmarks/make_test.json")
    cold = _load("results/benchmarks/make_figures_cold.json")
    runs, commits = {}, set()
    for preset, seed in SEED_RUNS:
        for manifest in sorted((ROOT / "results" / preset).glob("*/manifest.json")):
            m = json.loads(manifest.read_text())
            record = _load(str((manifest.parent / "stage.json").relative_to(ROOT))) or {}
            stage_s = f"{record['seconds']:.0f} s" if "seconds" in record else "(no stage record)"
            runs.setdefault((manifest.parent.name,), {})[seed] = f"{stage_s} (`{_commit(m['git_commit'])}`)"
            commits.add(m["git_commit"].removesuffix("+dirty"))
    if not runs:
        return None
    lines = ["Each stage's papermill run (kernel start to end, its `stage.json`) and the commit its manifest records, "
             "per training-seed run:", "", *_seed_table(["stage"], dict(sorted(runs.items())), "not run")]
    compute = [(f"seed {seed}", _stage01_compute(preset)) for preset, seed in SEED_RUNS]
    compute = [f"{label}: {c}" for label, c in compute if c]
    if compute:
        lines += ["", "Stage 01 was resumed from its checkpoints across sessions, and its record counts the last call "
                  "only; its models' files record their training wall time summed over calls (`info.seconds`): "
                  + "; ".join(compute) + "."]
    if cold:
        moves = (cold.get("commits") or [])[1:]  # tools/cold_figures.py --advance
        origin = cold["commits"][0]["commit"] if moves else cold["commit"]
        moved = "".join(f", moved on to `{c['commit'][:12]}` before its segment {c['from_segment'] + 1}"
                        for c in moves)
        run = (f"`make figures PRESET={cold['preset']}` on a fresh clone of `{origin[:12]}`{moved} "
               f"(`tools/cold_figures.py{' --advance' if moves else ''}`, {cold['cpus']} CPUs): "
               f"**{cold['total_seconds'] / 60:.1f} min** in all, of which setup (venv from `environment.lock`) "
               f"{cold['setup_seconds']:.0f} s.")
        if moves:
            run += (" At each move the stages whose code had changed reran, and every model whose key (its "
                    "configuration, parents and code) had not was reused from the clone's cache, so its training "
                    "counts once, in the segments before; the total also counts the stage runs a move made obsolete.")
        lines += ["", f"Cold {run}" if cold["commit"] in commits else
                  "The shipped stages were not produced by one cold run; the last timed cold run, of earlier code "
                  f"than theirs: {run}"]
        if cold.get("jobs", 1) > 1:
            lines[-1] += f" Stages ran up to {cold['jobs']} at a time (`JOBS={cold['jobs']}`)."
        loads = [(seg["seconds"], seg["load_avg_1min_mean"]) for seg in cold.get("segments", [])
                 if seg.get("load_avg_1min_mean") is not None]
        if loads:
            mean = sum(s * v for s, v in loads) / max(sum(s for s, _ in loads), 1e-9)
            lines[-1] += (f" Mean 1-minute load average while it ran: {mean:.2f} on {cold['cpus']} CPUs (over "
                          f"{len(loads)} of its {len(cold['segments'])} segments; the others have no load record).")
        lines[-1] += _cold_segments(cold)
        if "speed_probe_conv_per_s" in cold:
            probe = cold["speed_probe_conv_per_s"]
            lines[-1] += (f" Machine speed that day (`tools/cold_figures.py` PROBE, the actor's first convolution on "
                          f"a batch of 32, one thread): {probe['before']:.1f}/s before, {probe['after']:.1f}/s after.")
    noop = _load("results/benchmarks/make_figures_noop.json")
    if noop:
        ran = noop["stages_run_last_segment"]
        lines += ["", f"`make figures PRESET={noop['preset']}` on a fresh clone of `{noop['commit'][:12]}` whose "
                  f"shipped results were valid (`tools/cold_figures.py --record make_figures_noop.json`): "
                  f"**{noop['total_seconds']:.0f} s** including setup ({noop['setup_seconds']:.0f} s)"
                  + (f"; it ran {', '.join(ran)}." if ran else ", running no stage.")]
    for path in sorted((ROOT / "results" / "benchmarks").glob("make_figures_edit_*.json")):
        edit = json.loads(path.read_text())
        ran = edit["stages_run"]
        lines += ["", f"After an edit of `notebooks/{edit['edit']}.ipynb` (`tools/cold_figures.py --edit "
                  f"{edit['edit']}`: one more code cell, computing nothing), `make figures PRESET={edit['preset']}` "
                  f"on a fresh clone of `{edit['commit'][:12]}` ran {', '.join(ran) if ran else 'no stage'} "
                  f"(**{edit['total_seconds'] / 60:.1f} min** including setup); `make plan` had listed "
                  + ("the same." if sorted(edit["planned"]) == ran else
                     ", ".join(edit["planned"]) + ".")]
        lines[-1] += _cold_segments(edit, redone="the stages then running reran from their start")
    if t:
        at = (f" of `{t['commit']}` on {t['cpus']} CPUs" if "commit" in t else
              " of a commit it did not record (earlier than this code)")
        lines += ["", f"`make test` (smoke stages + unit tests + nbval, after setup), last recorded run{at}: "
                      f"{t['make_test_seconds']} s."]
    return "\n".join(lines)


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


def block_status() -> str | None:
    """Which shipped default stages are valid for the code of this checkout (``make status PRESET=default``)."""
    pipe, status = _run_status("default")
    rows, stale = [], 0
    for row in status:
        short = _made_at(pipe, row["stage"]) or "(none)"
        state = "valid" if not row["problems"] else "**stale**: " + "; ".join(row["problems"])
        stale += bool(row["problems"])
        rows.append(f"| {row['stage']} | {state} | {short} |")
    head = ("All shipped default results are valid for this code." if not stale else
            f"**{stale} of {len(rows)} shipped default stages {'is' if stale == 1 else 'are'} stale**: their results "
            "come from the commit named beside them, and the code has changed since (`make figures` reruns them).")
    return "\n".join([head, "", "| stage | shipped results (`make status PRESET=default`) | made at commit |",
                      "|---|---|---|", *rows])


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
    base = ROOT / "results/default/01_meta_training"
    if m is None or not (base / "competence.csv").exists():
        return None
    import pandas as pd

    gate = pd.read_csv(base / "warm_start_gate.csv")
    lines = ["Warm start (DAgger student at the chosen temperature vs its teacher, validation seeds, sampled "
             "actions; `warm_start_gate.csv`):", "",
             "| weather | episodes | teacher reward | student reward (greedy) | ratio | teacher crash rate | "
             "student crash rate (greedy) | gate |", "|---|---|---|---|---|---|---|---|"]
    for r in gate.itertuples():
        lines.append(f"| {r.mode} | {r.episodes} | {r.teacher_return:.1f} | {r.student_return:.1f} "
                     f"({r.greedy_return:.1f}) | {r.return_ratio:.2f} | {r.teacher_crash_rate:.2f} | "
                     f"{r.student_crash_rate:.2f} ({r.greedy_crash_rate:.2f}) | "
                     f"{'pass' if r.passed else 'below bar'} |")
    if (base / "warm_start_temperature.csv").exists():
        temp = pd.read_csv(base / "warm_start_temperature.csv")
        lines += ["", "Warm-start temperature (the fitted student's logits / T, temperature seeds, sampled actions; "
                  "`warm_start_temperature.csv`):", "",
                  "| T | weather | episodes | mean reward | crash rate | mean speed V | chosen |",
                  "|---|---|---|---|---|---|---|"]
        for r in temp.itertuples():
            lines.append(f"| {r.temperature:g} | {r.mode} | {r.episodes} | {r.mean_reward:.1f} | {r.crash_rate:.2f} "
                         f"| {r.mean_speed:.2f} | {'yes' if r.chosen else ''} |")
    if (base / "warm_start_standing_car.csv").exists():
        car = pd.read_csv(base / "warm_start_standing_car.csv")
        lines += ["", "Standing car ahead (one traffic car stands in the travel lane in every episode, the event "
                  "behind the students' gate crashes; own validation seeds, sampled actions; a record, not a gate; "
                  "`warm_start_standing_car.csv`):", "",
                  "| weather | episodes x steps | teacher crash rate | student crash rate | teacher reward | "
                  "student reward | student - teacher [95 % CI] |", "|---|---|---|---|---|---|---|"]
        for r in car.itertuples():
            lines.append(f"| {r.mode} | {r.episodes} x {r.steps} | {r.teacher_crash_rate:.2f} | "
                         f"{r.student_crash_rate:.2f} | {r.teacher_return:.1f} | {r.student_return:.1f} | "
                         f"{r.difference:.1f} [{r.difference_ci_lo:.1f}, {r.difference_ci_hi:.1f}] |")
    comp = pd.read_csv(base / "competence.csv")
    lines += ["", "Competence (paired evaluation seeds; `competence.csv`):", "",
              "| policy | weather | crash rate (bar) | mean reward | compared with | reference reward | bar |",
              "|---|---|---|---|---|---|---|"]
    for r in comp.itertuples():
        rule = f"{_ratio(r.ratio)} (>= 0.9x)" if r.rule == "driver" else \
            f"difference {r.difference:.1f} [{r.difference_ci_lo:.1f}, {r.difference_ci_hi:.1f}] > 0"
        lines.append(f"| {r.policy} | {r.mode} | {r.crash_rate:.2f} (<= {r.crash_limit:.2f}) | {r.mean_reward:.1f} | "
                     f"{r.reference}: {rule} | {r.reference_reward:.1f} | {'pass' if r.passed else 'below bar'} |")
    if (base / "objective_choice.csv").exists():
        oc = pd.read_csv(base / "objective_choice.csv")
        lines += ["", "Specialists' training objective, chosen on the snapshot-validation seeds (each candidate's kept "
                  "snapshot; `objective_choice.csv`, `colalib.learn.choice`):", "",
                  "| policy | objective | snapshot (env steps) | validation episodes | mean reward | crash rate | "
                  "mean speed V | chosen |", "|---|---|---|---|---|---|---|---|"]
        for r in oc.itertuples():
            lines.append(f"| {r.policy} | {r.objective} | {r.snapshot_steps} | {r.validation_episodes} | "
                         f"{r.validation_mean_reward:.1f} | {r.validation_crash_rate:.2f} | "
                         f"{r.validation_mean_speed:.2f} | {'yes' if r.chosen else ''} |")
    abl = pd.read_csv(base / "objective_ablation.csv")
    lines += ["", "Objective ablation (same warm start, seeds, budget and snapshot rule; paired evaluation seeds; "
              "`objective_ablation.csv`):", "",
              "| policy | weather | training objective | mean reward [95 % CI] | minus aligned [95 % CI] | "
              "crash rate | mean speed V |", "|---|---|---|---|---|---|---|"]
    for r in abl.itertuples():
        vs = "" if r.objective == "aligned" else \
            f"{r.minus_aligned_mean:.1f} [{r.minus_aligned_ci_lo:.1f}, {r.minus_aligned_ci_hi:.1f}]"
        kept = " (the specialist)" if bool(getattr(r, "chosen", False)) else ""  # chosen: since the objective choice
        lines.append(f"| {r.policy} | {r.mode} | {r.objective}{kept} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] | "
                     f"{vs} | {r.crash_rate:.2f} | {r.mean_speed:.2f} |")
    p = m["params"]
    carried = _descends_from(m["git_commit"], "87647d8")  # since 87647d8 the checkpoint carries the wall time
    resumed = ("counts the training of every session (the checkpoint carries it) plus the snapshot validation of "
               "the session that finished it" if carried else
               "counts only its last part (these models come from code older than 87647d8, whose checkpoints did "
               "not carry the wall time)")
    lines += ["", "Wall times: an RL run resumed from its checkpoint in a later session (stage 01 at default outlasts "
              f"a session) {resumed}; the runs shared the machine with other work. The warm start and Q_c / Q_r ran "
              "in one go.", "",
              "| model | trainer | episodes | snapshot (env steps) | wall time |", "|---|---|---|---|---|",
              f"| warmstart (DAgger, {p['warmstart']['samples']} labelled states) | | | | "
              f"{p['warmstart']['seconds']:.0f} s |"]
    for name, info in p["models"].items():
        shown = name if info.get("objective", "aligned") == "aligned" else f"{name} ({info['objective']})"
        lines.append(f"| {shown} | {info['trainer']} | {info['episodes']} | {info.get('snapshot_steps')} | "
                     f"{info['seconds']:.0f} s |")
    for name, (info, role) in _other_rl_files(p).items():
        why = f"{_objective_of(name)} candidate, not kept" if role == "candidate" else "objective ablation"
        lines.append(f"| {name} ({why}) | a2c | | {info.get('snapshot_steps')} | {info['seconds']:.0f} s |")
    for name, info in p["q"].items():
        lines.append(f"| {name} ({info['samples']} samples) | | | | {info['seconds']:.0f} s |")
    lines += ["", "Transfer checks (95 % bootstrap CIs, paired seeds): " + "; ".join(
        f"{k}: {'yes' if v else 'no'}" for k, v in p["transfer"].items()) + "."]
    snaps = pd.read_csv(base / "snapshot_validation.csv") if (base / "snapshot_validation.csv").exists() else None
    lines += ["", _policy_readings(comp, abl, snaps, p["models"])]
    return "\n".join(lines)


def _policy_readings(comp, abl, snaps, models: dict) -> str:
    """What the tables above say in words, by fixed rules (the README's prose quotes no number of them): the bars
    that pass and any policy exactly at its crash limit; which of its snapshots each RL run kept (chosen on the
    validation seeds, ``snapshot_validation.csv``); and which objective-ablation runs differ from their aligned run
    by a paired CI that excludes 0."""
    below = [f"{r.policy} in {r.mode}" for r in comp.itertuples() if not r.passed]
    at_limit = [f"{r.policy} in {r.mode}" for r in comp.itertuples() if r.passed and r.crash_rate == r.crash_limit]
    text = (f"Readings (generated from these tables): at seed 0, {int(comp['passed'].sum())} of {len(comp)} "
            "competence bars pass" + (f"; below bar: {', '.join(below)}" if below else "")
            + (f"; exactly at its crash limit: {', '.join(at_limit)}" if at_limit else "") + ".")
    if snaps is not None:
        kept = []
        for name, info in models.items():
            steps = sorted(snaps.loc[snaps["model"] == info.get("file", name), "steps"].unique())
            if info.get("snapshot_steps") in steps:
                kept.append(f"{name} {_ordinal(steps.index(info['snapshot_steps']) + 1)} of {len(steps)}")
        if kept:
            text += " Snapshot kept by each RL run (by env steps): " + ", ".join(kept) + "."
    from colalib.report.claims import _side  # the claims' rule: a CI above, below or around the threshold

    resolved = [f"{r.policy} with {r.objective} ({r.minus_aligned_mean:+.1f} [{r.minus_aligned_ci_lo:+.1f}, "
                f"{r.minus_aligned_ci_hi:+.1f}])" for r in abl.itertuples()
                if r.objective != "aligned" and _side(r.minus_aligned_ci_lo, r.minus_aligned_ci_hi) != "?"]
    text += (" Objective ablation: no run trained with another objective differs from its aligned run by a CI "
             "that excludes 0." if not resolved else
             " Objective ablation: runs that differ from their aligned run by a CI that excludes 0: "
             + "; ".join(resolved) + ".")
    return text


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def _descends_from(commit: str, ancestor: str) -> bool:
    """Whether the code at ``commit`` (a manifest's ``git_commit``, maybe ``+dirty``) contains commit ``ancestor``;
    False when git cannot tell (a shallow clone), so that the README never claims more than it knows."""
    done = subprocess.run(["git", "merge-base", "--is-ancestor", ancestor, commit.split("+")[0]], cwd=ROOT,
                          capture_output=True)
    return done.returncode == 0


def block_cola() -> str | None:
    m = _load("results/default/03_cola_vs_baselines/manifest.json")
    path = ROOT / "results/default/03_cola_vs_baselines/summary.csv"
    if m is None or not path.exists():
        return None
    import pandas as pd

    s = pd.read_csv(path)
    paired = pd.read_csv(ROOT / "results/default/03_cola_vs_baselines/paired_differences.csv")
    rule_path = ROOT / "results/default/03_cola_vs_baselines/regret_rule.csv"
    rule = pd.read_csv(rule_path).set_index("method") if rule_path.exists() else pd.DataFrame()
    hist_path = ROOT / "results/default/03_cola_vs_baselines/action_histogram.csv"
    top = (pd.read_csv(hist_path).sort_values("share", ascending=False).groupby("method").first()
           if hist_path.exists() else pd.DataFrame())
    lines = ["| method | episodes | mean reward [95 % CI] | mean speed V | crash rate | "
             "regret slope change [95 % CI] | most frequent action (share of steps) |",
             "|---|---|---|---|---|---|---|"]
    for r in s.itertuples():
        sc = (f"{rule.loc[r.method, 'mean']:+.4f} [{rule.loc[r.method, 'ci_lo']:+.4f}, "
              f"{rule.loc[r.method, 'ci_hi']:+.4f}]" if r.method in rule.index else "")
        act = (f"{top.loc[r.method, 'action_name']} ({top.loc[r.method, 'share']:.2f})"
               if r.method in top.index else "")
        lines.append(f"| {r.method} | {r.n} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] | {r.mean_speed:.2f} | "
                     f"{r.crash_rate:.2f} | {sc} | {act} |")
    lines += ["", "| paired difference | mean [95 % CI] |", "|---|---|"]
    lines += [f"| {r.comparison} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] |" for r in paired.itertuples()]
    step_path = ROOT / "results/default/03_cola_vs_baselines/step_choice.csv"
    if step_path.exists():
        lines += ["", "COLA's step rule, chosen on validation seeds disjoint from the evaluation seeds "
                  "(`step_choice.csv`):", "", "| step rule | episodes | mean reward | crash rate | chosen |",
                  "|---|---|---|---|---|"]
        lines += [f"| {r.label} | {r.episodes} | {r.mean_return:.1f} | {r.crash_rate:.2f} | "
                  f"{'yes' if r.chosen else ''} |" for r in pd.read_csv(step_path).itertuples()]
    tab = _figure_md("tab_episodic.md") if _load("results/default/04_filter_ablation/manifest.json") else None
    if tab is not None:
        lines += ["", "Table episodic (`paper_figures/tab_episodic.md`):", "", tab]
    lines += ["", _cola_readings(s, paired, top)]
    return "\n".join(lines)


def _cola_readings(summary, paired, top) -> str:
    """Stage 03's tables in words, by fixed rules: the paired differences whose CI excludes 0 (and which way),
    the COLA issue's oracle bar (oracle - meta > 0), the methods that crashed, and Q-mix's most frequent action
    against its 60 % bar."""
    from colalib.report.claims import _side  # the claims' rule: a CI above, below or around the threshold

    side = {r.comparison: _side(r.ci_lo, r.ci_hi) for r in paired.itertuples()}
    diffs = {s: [f"{r.comparison} {r.mean:+.1f} [{r.ci_lo:+.1f}, {r.ci_hi:+.1f}]" for r in paired.itertuples()
                 if side[r.comparison] == s] for s in ("yes", "no")}
    open_ = [c for c, s in side.items() if s == "?"]
    text = ("Readings (generated from these tables): paired differences above 0: " + ("; ".join(diffs["yes"]) or
            "none") + "; below 0: " + ("; ".join(diffs["no"]) or "none") + "; CI containing 0: "
            + (", ".join(open_) or "none") + ".")
    if "oracle - meta" in side:
        text += f" The oracle bar (oracle - meta > 0) is {'met' if side['oracle - meta'] == 'yes' else 'not met'}."
    crashed = [f"{r.method} {r.crash_rate:.2f}" for r in summary.itertuples() if r.crash_rate > 0]
    text += " Crash rates above 0: " + (", ".join(crashed) or "none") + "."
    if "Q-mix" in top.index:
        share = top.loc["Q-mix", "share"]
        text += (f" Q-mix's most frequent action takes {share * 100:.0f} % of its steps "
                 f"({'below' if share < 0.6 else 'not below'} the 60 % bar).")
    return text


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


def block_oracle_probe() -> str | None:
    """The oracle's settings probed on stage 03's validation seeds (``tools/oracle_probe.py``, its summary json)."""
    m = _load("results/probes/oracle_default.json")
    if m is None:
        return None

    import importlib.util

    spec = importlib.util.spec_from_file_location("oracle_probe", Path(__file__).with_name("oracle_probe.py"))
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)

    def setting(v: str) -> str:
        parsed = probe.parse_variant(v)
        if parsed is None:
            return "unadapted theta_meta"
        rollouts, replan, rule, size = parsed
        step = (f"stage 03's ({m['step']})" if rule is None else
                f"{'trust region, KL' if rule == 'trust_region' else 'fixed, alpha'} {size:g}")
        return f"{rollouts} futures, re-solved every {replan} steps, step {step}"

    def cost(r: dict) -> str:
        cpu = r.get("cpu_seconds_per_episode")
        return f"{cpu:.0f}" if cpu is not None and cpu == cpu else f"({r['seconds_per_episode']:.0f} wall)"

    n = len(m["validation_seeds"])
    whose, note = _probed_models(m, ["default"])
    lines = [f"The oracle's settings, probed on {n} of stage 03's validation seeds (disjoint from its evaluation "
             f"seeds) with {whose} theta_meta, each paired with it unadapted (`tools/oracle_probe.py`, "
             f"`results/probes/oracle_default.json`, summarised at commit "
             f"{_commit(m['provenance']['git_commit'])}); stage 03 runs "
             f"{m['stage03_setting'].replace('/', ' futures, re-solved every ')} steps. CPU seconds are one "
             f"process's per H-step episode.{note}", "",
             "| oracle setting | episodes | mean return | crash rate | CPU s per episode | "
             "setting - meta [95 % CI] |", "|---|---|---|---|---|---|"]
    for r in m["variants"]:
        diff = (f"{r['minus_meta']:+.1f} [{r['minus_meta_ci_lo']:+.1f}, {r['minus_meta_ci_hi']:+.1f}]"
                if "minus_meta" in r else "")
        lines.append(f"| {setting(r['variant'])} | {r['episodes']} | {r['mean_return']:.1f} | "
                     f"{r['crash_rate']:.2f} | {cost(r)} | {diff} |")
    if m.get("not_run"):
        lines += ["", "Not run yet (the probe resumes from its episodes file): "
                  + "; ".join(setting(v) for v in m["not_run"]) + "."]
    return "\n".join(lines)


def block_temperature_probe() -> str | None:
    """The trained RL models at sharpened temperatures on validation-stream seeds (``tools/temperature_probe.py``)."""
    m = _load("results/probes/temperature.json")
    if m is None:
        return None
    seeds = {name: seed for name, seed in SEED_RUNS}
    whose, note = _probed_models(m, sorted({r["run"] for r in m["cells"]}))
    lines = [f"{whose[0].upper()}{whose[1:]} RL models with their logits divided by a temperature T "
             f"(`tools/temperature_probe.py`, `results/probes/temperature.json`, summarised at commit "
             f"{_commit(m['provenance']['git_commit'])}): {m['seeds_per_cell']} episodes per cell in the model's own "
             "weather, sampled actions, on seeds of the validation stream after those stage 01 chose on (disjoint "
             f"from every evaluation stream), paired with T = 1 (the model as trained).{note}", "",
             "| seed | model | T | mean return | crashes | mean speed | T - (T = 1) [95 % CI] |",
             "|---|---|---|---|---|---|---|"]
    for r in m["cells"]:
        diff = (f"{r['minus_t1']:+.1f} [{r['minus_t1_ci_lo']:+.1f}, {r['minus_t1_ci_hi']:+.1f}]"
                if "minus_t1" in r else "")
        lines.append(f"| {seeds.get(r['run'], r['run'])} | {r['model']} | {r['temperature']:g} | "
                     f"{r['mean_return']:.1f} | {r['crashes']} of {r['episodes']} | {r['mean_speed']:.3f} | {diff} |")
    return "\n".join(lines)


def _times(ratio: float) -> str:
    """A ratio as the readings write it: ``276x``, ``3,375x``, ``0.52x``."""
    return f"{ratio:,.0f}x" if ratio >= 10 else f"{ratio:.2g}x"


def block_maml_probe() -> str | None:
    """The size of MAML's inner step in training and online (``tools/maml_probe.py``, its json)."""
    m = _load("results/probes/maml_step_default.json")
    if m is None:
        return None
    train, online = m["training"], m["online"]
    kl = [r["kl_median"] for r in train]
    whose, note = _probed_models(m, ["default"])
    lines = [f"MAML's inner step (alpha {m['alpha']:g}), measured by `tools/maml_probe.py` "
             f"(`results/probes/maml_step_default.json`, commit {_commit(m['provenance']['git_commit'])}): in "
             f"training, {len(train)} inner steps of the trainer from {whose} theta_MAML, each on its support "
             f"batch of {train[0]['batch']} states, moved the policy by a median KL(adapted || theta_MAML) of "
             f"{min(kl):.4f} to {max(kl):.4f} nats per state; online, on windows of the last K = {m['K']} steps of "
             "one episode (stage 03's validation seeds):", "",
             "| episode seed | return | crashed | KL at the current state (nats): median | mean | "
             "P(repeat the previous action): adapted | theta_MAML |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['seed']} | {r['return']:.1f} | {'yes' if r['collided'] else 'no'} | {r['kl_median']:.2f} | "
              f"{r['kl_mean']:.2f} | {r['p_repeat_adapted']:.2f} | {r['p_repeat_base']:.2f} |" for r in online]
    if online:  # readings by fixed rules: the online KL against the training one, the crashes and the repeats
        on, on_mean = [r["kl_median"] for r in online], [r["kl_mean"] for r in online]
        tr_mean = [r["kl_mean"] for r in train]
        more = sum(r["p_repeat_adapted"] > r["p_repeat_base"] for r in online)
        crashed = sum(bool(r["collided"]) for r in online)
        lines += ["", f"Readings (generated from this table): online, the median KL per state is {min(on):.2g} to "
                  f"{max(on):.2g} nats (training: {min(kl):.2g} to {max(kl):.2g}); the mean KL per state, which "
                  f"the few states where the step moves the policy most carry, is {_times(min(on_mean) / max(tr_mean))}"
                  f" to {_times(max(on_mean) / min(tr_mean))} the training step's ({min(tr_mean):.2g} to "
                  f"{max(tr_mean):.2g} nats; the smallest online mean over the largest training one, and the largest "
                  f"over the smallest); the adapted agent crashed in {crashed} of {len(online)} episodes; the adapted "
                  f"policy repeats its previous action more often than theta_MAML in {more} of {len(online)} episodes."]
    return "\n".join(lines + (["", note.strip()] if note else []))


def _figure_md(name: str) -> str | None:
    path = ROOT / "paper_figures" / name
    return path.read_text().strip() if path.exists() else None


def _run_claims(name: str) -> Path:
    """A training seed run's own claims table (its stage 07 ``claims.csv``)."""
    return ROOT / "results" / name / "07_report" / "claims.csv"


def block_claims() -> str | None:
    """Stage 08's ``claims.md`` (every claim per training seed and pooled) once the seed study is shipped; until
    then the root-seed-0 run's own table (its stage 07 ``claims.csv``), said to be one seed."""
    import pandas as pd

    from colalib.report.tables import to_markdown

    text = _figure_md("claims.md")
    if (ROOT / "results/default/08_seed_study/manifest.json").exists() and text is not None:
        return text[text.index("| claim"):]
    if not _run_claims("default").exists():
        return None
    import inspect

    from colalib.report import stats

    table = pd.read_csv(_run_claims("default"))
    summary = ROOT / "results/default/03_cola_vs_baselines/summary.csv"
    n = pd.read_csv(summary)["n"] if summary.exists() else None
    episodes = "" if n is None else \
        f"stage 03 compares {n.min() if n.min() == n.max() else f'{n.min()}-{n.max()}'} paired episodes per method, "
    n_boot = inspect.signature(stats.bootstrap_ci).parameters["n_boot"].default
    return ("**Seed 0 only**: the training-seed study (stage 08: root seeds 0, 1, 2, per seed and "
            "pooled) is not shipped yet, so this is the root-seed-0 run's own table "
            f"(`results/default/07_report/claims.csv`, `colalib.report.claims`; {episodes}95 % paired-bootstrap CIs, "
            f"{n_boot:,} resamples).\n\n" + to_markdown(table).strip())


def block_k_tradeoff() -> str | None:
    tab = _figure_md("tab_k_tradeoff.md")
    cost = ROOT / "results/default/05_k_tradeoff/params_cost.csv"
    if tab is None or not cost.exists():
        return None
    import pandas as pd

    c = pd.read_csv(cost)
    timing = cost.with_name("params_timing.csv")  # results made before the cost moved to its own file carry it here
    if "seconds_per_step" not in c and timing.exists():
        c = c.merge(pd.read_csv(timing), on="variant")
    lines = ["Table K (`paper_figures/tab_k_tradeoff.md`, COLA reward mean ± std over the paired episodes):", "",
             tab, "", ("Which parameters adapt (same seeds, short episodes, one episode per worker process; seconds "
                       "per step = each episode's wall time in its worker over its steps, after the worker has read "
                       "what the variant needs of D_z (`warm_up`: the head's trunk features, the all-parameter "
                       "path's frames), so the figures are the online steps' cost; with `JOBS=2` another stage "
                       "may have shared the cores, which slows all three alike):"), "",
             "| variant | adapted parameters | episodes x steps | mean reward | seconds per step |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.variant} | {r.adapted_parameters:,} | {r.episodes} x {r.steps // max(r.episodes, 1)} | "
              f"{r.reward_mean:.1f} | {r.seconds_per_step:.3f} |" for r in c.itertuples()]
    sens = ROOT / "results/default/05_k_tradeoff/sensitivity.csv"
    if sens.exists():
        chosen = (ROOT / "results/default/03_cola_vs_baselines/step_choice.json").exists()
        lines += ["", "Step-size sensitivity (dynamic weather, the evaluation seeds of notebook 03" + (
            "; COLA's main step was chosen on validation seeds in stage 03, these rows are reported, not chosen "
            "from):" if chosen else "; results of the code before the validation choice: the steps were set):"), "",
                  "| method | setting | mean reward [95 % CI] | mean speed V | crash rate |", "|---|---|---|---|---|"]
        sv = pd.read_csv(sens)
        lines += [f"| {r.method} | {r.setting} | {r.mean:.1f} [{r.ci_lo:.1f}, {r.ci_hi:.1f}] | {r.mean_speed:.2f} | "
                  f"{r.crash_rate:.2f} |" for r in sv.itertuples()]
        main = sv[sv["setting"].str.endswith("(main)")].set_index("method")["mean"]
        best = sv.loc[sv.groupby("method")["mean"].idxmax()].set_index("method")
        beaten = [m for m in best.index if m != "COLA" and best.loc[m, "mean"] > main["COLA"]]
        lines += ["", "Best setting per method: " + "; ".join(
            f"{m} {best.loc[m, 'setting']} ({best.loc[m, 'mean']:.1f})" for m in best.index) + "."]
        if beaten:
            lines.append(f"At its best step size {', '.join(beaten)} scores above COLA's main setting "
                         f"({main['COLA']:.1f}) on these seeds: Fig. compare and the claims table use the main "
                         "settings" + (" (COLA's chosen on validation seeds, MAML's its meta-training step)."
                                       if chosen else ", which were set, not tuned."))
    return "\n".join(lines)


def block_speed() -> str | None:
    tab = _figure_md("tab_speed.md")
    path = ROOT / "results/default/06_knowledge_transfer/summary.csv"
    if tab is None or not path.exists():
        return None
    import pandas as pd

    s = pd.read_csv(path)
    lines = ["Table speed (`paper_figures/tab_speed.md`; paper: 1.26 / 1.07 / 1.53):", "", tab, "",
             "| weather | adaptation | mean speed V [95 % CI] | mean reward | crash rate |", "|---|---|---|---|---|"]
    lines += [f"| {r.mode} | {r.variant} | {r.mean:.3f} [{r.ci_lo:.3f}, {r.ci_hi:.3f}] | {r.reward_mean:.1f} | "
              f"{r.crash_rate:.2f} |" for r in s.itertuples()]
    return "\n".join(lines)


SCALING_ROWS = ("ray", "joblib", "joblib, 4 tasks per worker")


def block_scaling() -> str | None:
    b = _load("results/benchmarks/eval_scaling.json")
    if b is None:
        return None
    lines = ["| backend | env steps/s, 1 worker | 2 workers | speed-up (goal >= 1.8) | speed-up min - max |",
             "|---|---|---|---|---|"]
    lines += [f"| {k} | {b[k]['steps_per_s_1_worker']} | {b[k]['steps_per_s_2_workers']} | {b[k]['speedup']} | "
              f"{' - '.join(str(x) for x in b[k].get('speedup_min_max', []))} |" for k in SCALING_ROWS if k in b]
    lines += ["", f"`benchmarks/eval_scaling.py`: {b['episodes']} episodes of at most {b['horizon']} steps, medians "
              f"of {b.get('repeats', 1)} alternating repeats, commit `{_commit(b['provenance']['git_commit'])}`. "
              "Median "
              "speed-up >= 1.8: " + "; ".join(f"{k} {'yes' if b[k]['speedup'] >= 1.8 else 'no'}"
                                              for k in SCALING_ROWS if k in b)
              + ". The spread between repeats is large on this machine (its speed drifts between runs)."]
    ls = _load("results/benchmarks/eval_lockstep.json")
    if ls is not None:
        lines += ["", f"Camera policies in lockstep (`colalib.learn.lockstep`, `benchmarks/eval_lockstep.py`: "
                  f"{ls['episodes']} episodes of at most {ls['horizon']} steps on {ls['workers']} workers, up to "
                  f"{ls['batch']} envs per worker, one batched forward per step): {ls['lockstep_steps_per_s']} env "
                  f"steps/s vs {ls['one_at_a_time_steps_per_s']} one episode at a time with `PolicyAgent` "
                  f"(**{ls['ratio']}x**), the same episodes (checked on every round); commit "
                  f"`{_commit(ls['provenance']['git_commit'])}`."]
    return "\n".join(lines)


def block_paper_cost() -> str | None:
    m3 = _load("results/default/03_cola_vs_baselines/manifest.json")
    m1 = _load("results/default/01_meta_training/manifest.json")
    if m3 is None or m1 is None:
        return None
    import sys as _sys

    _sys.path.insert(0, str(ROOT))
    from colalib.pipeline.config import get_preset

    d, p = get_preset("default"), get_preset("paper")
    scale = p.cola_episodes / d.cola_episodes
    workers = 2  # the default run's evaluation processes
    lines = ["| work | default run (measured) | paper preset (x episodes or steps) | CPU-hours at paper scale |",
             "|---|---|---|---|"]
    # The paper preset's oracle also rolls out more futures and re-solves more often.
    oracle = (p.oracle_rollouts / d.oracle_rollouts) * (d.oracle_replan / p.oracle_replan)
    for method, sec in m3["params"]["seconds"].items():
        f = scale * (oracle if method == "oracle" else 1.0)
        lines.append(f"| stage 03 evaluation, {method} | {sec:.0f} s x {workers} processes, "
                     f"{d.cola_episodes} episodes | x {f:.0f} | {sec * workers * f / 3600:.1f} |")
    models = m1["params"]["models"]
    per_step = sum(v["seconds"] for v in models.values()) * 2 / (  # the 2 cores of the default run
        sum(v["config"]["max_steps"] for v in models.values()))
    from colalib.learn.choice import SPECIALISTS

    specialist_runs = len(SPECIALISTS) * len(p.specialist_objectives)  # each under every candidate objective
    total_steps = (1 + specialist_runs) * p.rl_steps + 2 * p.meta_steps  # + theta_base; theta_meta, theta_MAML
    lines.append(f"| stage 01 RL ({3 + specialist_runs} runs) | {per_step * 1000:.1f} CPU-ms per env step | "
                 f"{total_steps:,} steps | "
                 f"{per_step * total_steps / 3600:.0f} |")
    return "\n".join(lines)


@functools.cache
def _stale_policies() -> dict[int, str]:
    """The training-seed runs whose stage 01 results are not valid for this checkout's code (``make status
    PRESET=<run>``), by root seed: the commit they were made at, or that a rerun has started (no manifest)."""
    stale = {}
    for name, seed in SEED_RUNS:
        pipe, status = _run_status(name)
        if next(r for r in status if r["stage"] == "01_meta_training")["problems"]:
            made = _made_at(pipe, "01_meta_training")
            stale[seed] = f"made at {made}" if made else "its record is gone: a rerun of it has started"
    return stale


def _stale_policies_note(found: dict) -> list[str]:
    """A line under a per-seed competence table naming each shown seed whose stage 01 is stale for the code: its
    column is an earlier code's policies, not this code's (``_stale_policies``)."""
    stale = {seed: made for seed, made in _stale_policies().items() if seed in found}
    if not stale:
        return []
    cols = ", ".join(f"seed {seed} ({made})" for seed, made in stale.items())
    return ["", f"Stale for this code: {cols}. {'That column shows' if len(stale) == 1 else 'Those columns show'} "
            "the policies of an earlier code, not this code's; `make figures` retrains "
            f"{'it' if len(stale) == 1 else 'them'} (`make status PRESET=default-seed<N>`)."]


def _seed_competence() -> dict:
    """Each training-seed run's stage 01 ``competence.csv`` as a table, by root seed (the runs that have one)."""
    import pandas as pd

    paths = {seed: ROOT / "results" / name / "01_meta_training" / "competence.csv" for name, seed in SEED_RUNS}
    return {seed: pd.read_csv(path) for seed, path in paths.items() if path.exists()}


def block_seed_competence() -> str | None:
    """Stage 01's competence bars at each root seed of the study, side by side (each seed's ``competence.csv``)."""
    import pandas as pd

    found = _seed_competence()
    if not found:
        return None
    rows = {}
    for seed, comp in found.items():
        for r in comp.itertuples():
            ratio = f" ({_ratio(r.ratio)} {r.reference})" if r.rule == "driver" else ""
            rows.setdefault((r.policy, r.mode), {})[seed] = \
                f"{r.mean_reward:.1f}{ratio}, crashes {r.crash_rate:.2f}: {'pass' if r.passed else 'below bar'}"
    lines = ["Competence per training seed (the default preset at root seeds 0, 1, 2, each in its own results "
             "folder; `results/default*/01_meta_training/competence.csv`; mean reward (for the specialists: its "
             "ratio to the best privileged scripted driver in that weather, bar >= 0.9x), crash rate, bar):", "",
             *_seed_table(["policy", "weather"], rows, "not run yet"), *_stale_policies_note(found)]
    gates = {seed: ROOT / "results" / name / "01_meta_training" / "warm_start_gate.csv" for name, seed in SEED_RUNS}
    gates = {seed: pd.read_csv(path) for seed, path in gates.items() if path.exists()}
    if gates:
        lines += ["", "The warm start's gate per training seed (`warm_start_gate.csv`: the DAgger student against the "
                  "privileged teacher on the same validation seeds, sampled actions; bar: return >= 0.9x the "
                  "teacher's, crash rate within 5 points):", ""]
        cells = {}
        for seed, gate in gates.items():
            for r in gate.itertuples():
                cells.setdefault((r.mode,), {})[seed] = (
                    f"{r.return_ratio:.2f}x, crashes {r.student_crash_rate:.2f} vs {r.teacher_crash_rate:.2f} "
                    f"({r.episodes} seeds): {'pass' if r.passed else 'below bar'}")
        lines += _seed_table(["weather"], cells, "not run yet")
    missing = [name for name, seed in SEED_RUNS if seed not in found]
    if missing:
        lines += ["", "Not run yet: " + ", ".join(f"`python -m colalib.pipeline run 01_meta_training --preset {m}`"
                                                  for m in missing) + "."]
    return "\n".join(lines)


def _short(verdict: str) -> str:
    return verdict.split(" (")[0]


PARKED_RUN = "results/benchmarks/cold_run.json"
"""The ledger of a default run parked between sessions (``tools/cold_figures.py --park``: ``PARKED``)."""


def _stale_default_stages() -> list[str]:
    """The shipped default stages whose results are not valid for this checkout's code (``make status``)."""
    return [row["stage"] for row in _run_status("default")[1] if row["problems"]]


def _headline_preface(stale: list[str], n_stages: int, run: dict | None) -> str | None:
    """The warning above the first screen while shipped stages are stale for the code (``stale`` of ``n_stages``),
    and the state of the parked run (``run``, ``PARKED_RUN``) that will replace them; None when all are valid."""
    if not stale:
        return None
    text = (f"**Not yet the results of this code**: {len(stale)} of {n_stages} shipped default stages "
            f"{'is' if len(stale) == 1 else 'are'} stale "
            f"({', '.join(stale)}; the status block under *Shipped results and this code*). The verdicts and bars "
            "below are the shipped run's, made at the commits that block names.")
    if run is not None:
        hours, n = sum(s["seconds"] for s in run["segments"]) / 3600, len(run["segments"])
        text += (f" A full default run of this code is under way, carried between sessions in the repository "
                 f"(`{PARKED_RUN}`): {n} segment{'s' * (n != 1)}, {hours:.1f} h of run time so far, parked last "
                 f"at `{_commit(run['parks'][-1]['commit'])}`; the stages it has finished are the valid rows of that "
                 "block.")
    return text


def block_headline() -> str:
    """The first screen: what reproduced and what did not (stage 08's ``claims_by_seed.csv``: the verdict pooled over
    the training seeds, how many seeds agree, each seed's verdict) and how many competence bars each seed's policies
    pass (``competence.csv``): the claims are only tested where they do. While shipped stages are stale, a warning
    comes first (``_headline_preface``)."""
    sys.path.insert(0, str(ROOT))
    from colalib.pipeline.stages import STAGES

    preface = _headline_preface(_stale_default_stages(), len(STAGES), _load(PARKED_RUN))
    body = _headline_body()
    return body if preface is None else f"{preface}\n\n{body}"


def _headline_body() -> str:
    """The first screen's tables (``block_headline``)."""
    import pandas as pd

    path = ROOT / "results/default/08_seed_study/claims_by_seed.csv"
    if not path.exists():
        return _headline_before_study()
    table = pd.read_csv(path)
    seeds = [c for c in table.columns if c.startswith("seed ")]
    lines = ["What reproduced (`results/default/08_seed_study/claims_by_seed.csv`; `paper_figures/claims.md` has the "
             "CIs):", "", "| claim | pooled over the seeds | seeds agreeing | " + " | ".join(seeds) + " |",
             "|---|---|---|" + "---|" * len(seeds)]
    for _, r in table.iterrows():
        lines.append(f"| {r['claim']} | {r['pooled verdict']} | {r['agree']} | "
                     + " | ".join(_short(str(r[c]).split(": ")[0]) for c in seeds) + " |")
    return "\n".join(lines + ["", _competence_line()])


def _competence_line() -> str:
    """How many competence bars each training seed's policies pass, and which (a compact table: pass or below bar,
    the specialists' ratio to their driver, any crash rate), under either headline."""
    found = _seed_competence()
    cells = [f"seed {seed}: " + (f"{int(found[seed]['passed'].sum())} of {len(found[seed])} bars pass"
                                 if seed in found else "not run") for _, seed in SEED_RUNS]
    line = ("Competence of the policies under the claims (`results/default*/01_meta_training/competence.csv`; the "
            "numbers and the bars are under Policies): " + "; ".join(cells) + ".")
    rows = {}
    for seed, comp in found.items():
        for r in comp.itertuples():
            detail = [f"{_ratio(r.ratio)} {r.reference}"] if r.rule == "driver" else []
            detail += [f"crashes {r.crash_rate:.2f}"] if r.crash_rate > 0 else []
            rows.setdefault((r.policy, r.mode), {})[seed] = (
                ("pass" if r.passed else "**below bar**") + (f" ({', '.join(detail)})" if detail else ""))
    return "\n".join([line, *(["", *_seed_table(["policy", "weather"], rows, "not run"), *_stale_policies_note(found)]
                               if rows else [])])


def _headline_before_study() -> str:
    """The first screen before the seed study is shipped: each training seed run's own verdicts (its stage 07
    ``claims.csv``), one column per run shipped so far, and the competence bars of every seed."""
    import pandas as pd

    runs = [(name, seed) for name, seed in SEED_RUNS if _run_claims(name).exists()]
    if not runs:
        return "No default run is shipped yet (`make figures` makes one)."
    verdicts = {seed: pd.read_csv(_run_claims(name)).set_index("claim")["verdict"] for name, seed in runs}
    claims = list(dict.fromkeys(c for v in verdicts.values() for c in v.index))
    lines = ["What reproduced in each training seed run shipped so far (`results/default*/07_report/claims.csv`; "
             "seed 0's CIs are in the claims table below; stage 08's three-seed study, with the pooled verdicts, is "
             "not shipped yet):", "", "| claim | " + " | ".join(f"seed {seed}" for _, seed in runs) + " |",
             "|---|" + "---|" * len(runs)]
    lines += [f"| {c} | " + " | ".join(_short(str(v.get(c, "not in this run"))) for v in verdicts.values()) + " |"
              for c in claims]
    return "\n".join(lines + ["", _competence_line()])


BLOCKS = {"headline": block_headline, "paper-cost": block_paper_cost, "claims": block_claims,
          "k-tradeoff": block_k_tradeoff,
          "speed": block_speed, "scaling": block_scaling, "classifier": block_classifier, "cola": block_cola,
          "oracle-probe": block_oracle_probe, "temperature-probe": block_temperature_probe,
          "maml-probe": block_maml_probe,
          "cola-step": block_cola_step, "policies": block_policies, "seed-competence": block_seed_competence,
          "bench": block_bench,
          "stage-times": block_stage_times, "mode-check": block_mode_check, "status": block_status}


def main() -> int:
    text = README.read_text()
    for name, fn in BLOCKS.items():
        body = fn()
        if body is None:
            continue
        pattern = re.compile(rf"(<!-- BEGIN {name} -->\n)(?:.*?\n)?(<!-- END {name} -->)", re.S)
        text, n = pattern.subn(lambda m, body=body: m.group(1) + body + "\n" + m.group(2), text)
        if n == 0:
            print(f"README has no block {name!r}", file=sys.stderr)
    from colalib.pipeline.results import write_bytes  # atomic: a stopped run never leaves half a README

    write_bytes(README, text.encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
