"""Blocks of ``docs/pipeline.md``: the stage wall times of every training-seed run with the records of the
timed cold, no-op and edit runs (``tools/cold_figures.py``), and the shipped results' status for this code.
"""

from __future__ import annotations

import json

from docgen.common import ROOT, SEED_RUNS, _commit, _load, _made_at, _other_rl_files, _run_status, _seed_table


def _stage01_compute(preset: str) -> str | None:
    """Stage 01's training wall time as its model files record it (``info.seconds``, summed over resumed calls; a
    stage record counts only the call that finished the stage), read from the stage's manifest, which holds each
    file's info (the intermediate files themselves are not shipped): the warm start (behaviour cloning and DAgger),
    the kept RL models, the specialists' candidates that the objective choice did not keep, the objective ablation's
    other runs (seed 0 only), the Q functions. None while a time is missing."""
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
    out = []
    for label, stems in ((label, stems) for label, stems in parts.items() if stems):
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


def block_clone() -> str | None:
    """What a clone holds and costs (``benchmarks/clone_cost.py``: ``results/benchmarks/clone.json``)."""
    c = _load("results/benchmarks/clone.json")
    if c is None:
        return None
    t = c["tracked_mb"]
    return "\n".join([
        "| what a clone holds | MB |", "|---|---|",
        f"| model files tracked at HEAD (`results/*/models/`) | {t['models']:.1f} |",
        f"| other results tracked at HEAD | {t['other_results']:.1f} |",
        f"| `paper_figures/` | {t['paper_figures']:.1f} |",
        f"| code, notebooks, tests, docs | {t['other']:.1f} |",
        f"| `.git` of a fresh clone (the whole history, {c['commits']} commits) | {c['git_mb']:.1f} |",
        "",
        f"`git clone --no-local` from this machine's disk took {c['clone_seconds']:.1f} s (a network clone adds the "
        f"transfer of `.git`); `benchmarks/clone_cost.py`, commit `{_commit(c['provenance']['git_commit'])}`."])
