"""Blocks of ``docs/benchmarks.md`` and ``docs/scale-out.md``: env, training and stage-key throughput, local
evaluation scaling, and the paper preset's cost extrapolated from the default run.
"""

from __future__ import annotations

from docgen.common import ROOT, _commit, _load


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
    arms = _load("results/benchmarks/eval_arms_lockstep.json")
    if arms is not None:
        lines += ["", f"Stage 03's arms in lockstep (`colalib.sim.rollout.run_lockstep`, each arm's `act_batch`; "
                  f"`benchmarks/eval_arms_lockstep.py`: {arms['episodes']} dynamic-weather episodes of at most "
                  f"{arms['horizon']} steps on {arms['workers']} workers, up to {arms['batch']} per worker) against "
                  "the same arm one episode at a time, the same episodes (checked): " + "; ".join(
                      f"{name} {a['lockstep_steps_per_s']} vs {a['one_at_a_time_steps_per_s']} env steps/s "
                      f"(**{a['ratio']}x**)" for name, a in arms["arms"].items())
                  + f"; commit `{_commit(arms['provenance']['git_commit'])}`."]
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
