"""Blocks of ``docs/world.md`` and ``docs/policies.md``: stage 00's premise and mode check, stage 01's warm start,
snapshots, objective choice and competence bars (per seed), and the world and temperature probes of
``docs/history.md``.
"""

from __future__ import annotations

import functools

from docgen.common import (
    ROOT,
    SEED_RUNS,
    _commit,
    _descends_from,
    _load,
    _made_at,
    _objective_of,
    _ordinal,
    _other_rl_files,
    _probed_models,
    _ratio,
    _run_status,
    _seed_table,
)


def block_premise() -> str | None:
    """Stage 00's premise: the privileged experts in every weather and the world issue's bars (``premise.csv``,
    ``premise_bars.csv``, the experts' settings from the manifest), with the stage's key status."""
    stage = ROOT / "results/default/00_environment"
    if not (stage / "premise.csv").exists() or not (stage / "premise_bars.csv").exists():
        return None
    import pandas as pd

    table, bars = pd.read_csv(stage / "premise.csv"), pd.read_csv(stage / "premise_bars.csv")
    chosen = (_load("results/default/00_environment/manifest.json") or {}).get("params", {}).get("experts", {})
    lines = ["The premise, judged by privileged scripted drivers only (stage 00, `results/default/00_environment/"
             "premise.csv`; each expert the best of a small family on validation seeds: "
             + "; ".join(f"{role}: {s['name']}" for role, s in chosen.items()) + "):", "",
             "| expert | weather | episodes | return [95 % CI] | crash rate [95 % CI] | mean speed V [95 % CI] |",
             "|---|---|---|---|---|---|"]
    for r in table.to_dict("records"):
        cells = [f"{r[c]:{f}} [{r[c + '_ci_lo']:{f}}, {r[c + '_ci_hi']:{f}}]"
                 for c, f in (("return", ".1f"), ("crash_rate", ".2f"), ("speed", ".2f"))]
        lines.append(f"| {r['expert']} | {r['weather']} | {r['episodes']} | " + " | ".join(cells) + " |")
    lines += ["", "| premise bar | measured [95 % CI] | bar | met |", "|---|---|---|---|"]
    for r in bars.itertuples():
        lines.append(f"| {r.comparison} | {r.value:.3f} [{r.ci_lo:.3f}, {r.ci_hi:.3f}] | {r.bar} | "
                     f"{'yes' if r.met else '**no**'} |")
    return "\n".join(lines)


def block_world_probe() -> str | None:
    """The calibration probes of candidate worlds (``tools/world_probe.py``: ``results/probes/world_*.json``), each
    world's premise bars on the calibration seeds."""
    files = sorted((ROOT / "results" / "probes").glob("world_*.json"))
    if not files:
        return None
    probes = [_load(str(f.relative_to(ROOT))) for f in files]
    names = [f.stem.removeprefix("world_") for f in files]
    comparisons = [b["comparison"] for b in probes[0]["bars"]]
    lines = ["Candidate worlds probed with privileged experts only (`tools/world_probe.py`; experts chosen on their "
             "validation seeds, bars measured on calibration seeds disjoint from stage 00's premise seeds; each cell "
             "the measured value and whether it meets the bar):", "",
             "| premise bar | " + " | ".join(f"{n} (traffic U{tuple(p['world_fields']['traffic_mps'])} m/s, "
                                             f"{len(p['calibration_seeds'])} seeds)" for n, p in zip(names, probes))
             + " |", "|---|" + "---|" * len(probes)]
    for c in comparisons:
        cells = []
        for p in probes:
            b = next((b for b in p["bars"] if b["comparison"] == c), None)
            cells.append("" if b is None else f"{b['value']:.3f} ({'met' if b['met'] else '**not met**'})")
        lines.append(f"| {c} ({probes[0]['bars'][comparisons.index(c)]['bar']}) | " + " | ".join(cells) + " |")
    commits = sorted({_commit(p["provenance"]["git_commit"]) for p in probes})
    lines += ["", f"Probed at commit {', '.join(f'`{c}`' for c in commits)}."]
    return "\n".join(lines)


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
        rule = f"{_ratio(r.ratio)} (>= 0.9x)" if r.rule != "references" else \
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
            ratio = f" ({_ratio(r.ratio)} {r.reference})" if r.rule != "references" else ""
            rows.setdefault((r.policy, r.mode), {})[seed] = \
                f"{r.mean_reward:.1f}{ratio}, crashes {r.crash_rate:.2f}: {'pass' if r.passed else 'below bar'}"
    lines = ["Competence per training seed (the default preset at root seeds 0, 1, 2, each in its own results "
             "folder; `results/default*/01_meta_training/competence.csv`; mean reward (for the specialists: its "
             "ratio to its own mode's privileged expert, bar >= 0.9x), crash rate, bar):", "",
             *_seed_table(["policy", "weather"], rows, "not run yet"), *_stale_policies_note(found)]
    gates = {seed: ROOT / "results" / name / "01_meta_training" / "warm_start_gate.csv" for name, seed in SEED_RUNS}
    gates = {seed: pd.read_csv(path) for seed, path in gates.items() if path.exists()}
    if gates:
        lines += ["", "The warm starts' gates per training seed (`warm_start_gate.csv`: each DAgger student against "
                  "its expert's teacher on the same validation seeds, sampled actions; bar: return >= 0.9x the "
                  "teacher's, crash rate within 5 points):", ""]
        cells = {}
        for seed, gate in gates.items():
            for r in gate.itertuples():
                cells.setdefault((getattr(r, "role", "agnostic"), r.mode), {})[seed] = (
                    f"{r.return_ratio:.2f}x, crashes {r.student_crash_rate:.2f} vs {r.teacher_crash_rate:.2f} "
                    f"({r.episodes} seeds): {'pass' if r.passed else 'below bar'}")
        lines += _seed_table(["warm start", "weather"], cells, "not run yet")
    missing = [name for name, seed in SEED_RUNS if seed not in found]
    if missing:
        lines += ["", "Not run yet: " + ", ".join(f"`python -m colalib.pipeline run 01_meta_training --preset {m}`"
                                                  for m in missing) + "."]
    return "\n".join(lines)


def block_headroom() -> str | None:
    """Stage 01's headroom table at each training seed (``headroom.csv``): what knowing the mode buys over theta_meta,
    and whether the claims that need adaptation to matter are tested there (``colalib.report.headroom``)."""
    import pandas as pd

    paths = {seed: ROOT / "results" / name / "01_meta_training" / "headroom.csv" for name, seed in SEED_RUNS}
    found = {seed: pd.read_csv(path) for seed, path in paths.items() if path.exists()}
    if not found:
        return None
    rows = {}
    for seed, table in found.items():
        for r in table.itertuples():
            rows.setdefault((r.mode, f"{r.policy} - {r.reference}"), {})[seed] = (
                f"{r.difference:+.1f} [{r.ci_lo:+.1f}, {r.ci_hi:+.1f}]" + (" (gate)" if r.gate else ""))
    gate = {seed: bool(t.loc[t["gate"].astype(bool), "above_zero"].all()) for seed, t in found.items()
            if t["gate"].astype(bool).any()}
    lines = ["Headroom: how much return knowing the mode buys over theta_meta on stage 01's paired evaluation seeds "
             "(`results/default*/01_meta_training/headroom.csv`; paired return difference [95 % CI]). Where the gate "
             "row (the switch arm: theta_c while cloudy, theta_r while rainy) is not above 0, the claims about what "
             "adaptation achieves read *untested (no headroom)*.", "",
             *_seed_table(["weather", "comparison"], rows, "not run yet"), "",
             "Claims needing adaptation tested: " + "; ".join(
                 f"seed {seed}: {'yes' if ok else 'no (no headroom)'}" for seed, ok in gate.items()) + "."]
    return "\n".join(lines)
