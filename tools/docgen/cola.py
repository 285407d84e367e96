"""Blocks of ``docs/cola.md``, ``docs/belief.md`` and ``docs/claims.md``: stage 03's methods and paired
differences, the online step's cost, the MAML and oracle probes, Table K and the sensitivity rows (stage 05),
Table speed (stage 06), the classifier (stage 02), and stage 08's claims per seed.
"""

from __future__ import annotations

from pathlib import Path

from docgen.common import ROOT, _commit, _figure_md, _load, _probed_models, _run_claims, _times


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


def block_oracle_probe() -> str | None:
    """The oracle's settings probed on stage 03's validation seeds (``tools/oracle_probe.py``, its summary json)."""
    m = _load("results/probes/oracle_default.json")
    if m is None:
        return None

    import importlib.util

    path = Path(__file__).resolve().parents[1] / "oracle_probe.py"
    spec = importlib.util.spec_from_file_location("oracle_probe", path)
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
    choice = _load("results/default/03_cola_vs_baselines/step_choice.json")  # stage 03's step, on validation seeds
    rule = (choice or {}).get("config", {})
    # FastCOLA.warm_up reads nothing, but the trust-region rule's line search evaluates KL on D_z's segments, so the
    # fast path's first step reads D_z's trunk features inside the timer (the fix waits for a stage-key batch).
    fast_reads = rule.get("step_rule") == "trust_region" and rule.get("line_search", True)
    lines = ["Table K (`paper_figures/tab_k_tradeoff.md`, COLA reward mean ± std over the paired episodes):", "",
             tab, "", ("Which parameters adapt (same seeds, short episodes, one episode per worker process; seconds "
                       "per step = each episode's wall time in its worker over its steps, after the worker has read "
                       "what the exact paths need of D_z (`warm_up`: the head's trunk features, the all-parameter "
                       "path's frames), so their figures are the online steps' cost"
                       + ("; the fast path's are not: under the main step rule (trust region) its line search reads "
                          "D_z's trunk features at the first step, inside the timer, a one-time read its "
                          "`warm_up` does not do ahead, so over these short episodes its seconds per step are mostly "
                          "that read" if fast_reads else "")
                       + "; with `JOBS=2` another stage may have shared the cores, which slows all three alike):"), "",
             "| variant | adapted parameters | episodes x steps | mean reward | seconds per step |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.variant} | {r.adapted_parameters:,} | {r.episodes} x {r.steps // max(r.episodes, 1)} | "
              f"{r.reward_mean:.1f} | {r.seconds_per_step:.3f} |" for r in c.itertuples()]
    sens = ROOT / "results/default/05_k_tradeoff/sensitivity.csv"
    if sens.exists():
        chosen = choice is not None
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
