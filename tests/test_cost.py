"""The cost table: phases counted by hand from a preset, predictions as count x rate, the RL budget of the models
that start from their own expert, the runner's plan from the table, the episodes it counts against those the smoke
notebooks drove, and the smoke prediction against the smoke run's measured stage times."""

import dataclasses
import json

import pandas as pd
import pytest

from colalib.learn import models
from colalib.pipeline import runner
from colalib.pipeline.config import get_preset
from colalib.pipeline.stages import STAGES, Pipeline
from colalib.report import cost

DEFAULT = get_preset("default")
SMOKE_TOLERANCE = 0.5
"""The smoke prediction may be off by this share of a stage's measured time (issue 59)."""


def _phase(table, stage, name):
    (ph,) = [p for p in table if p.stage == stage and p.name == name]
    return ph


def test_phases_count_the_presets_work_by_hand():
    p = DEFAULT
    table = cost.phases(p)
    assert {ph.stage for ph in table} == set(STAGES) and all(ph.unit in cost.UNITS for ph in table)
    # DAgger of the cloudy expert: (rounds + 1) rounds of episodes x steps in its one weather ...
    assert _phase(table, "01_meta_training", "DAgger cloudy: recorded states").count == 5 * 24 * 600
    # ... and of the mode-agnostic rule in all three; round k fits k + 1 rounds' training states FIT_EPOCHS times.
    assert _phase(table, "01_meta_training", "DAgger agnostic: recorded states").count == 5 * 24 * 3 * 600
    fits = _phase(table, "01_meta_training", "DAgger agnostic: fits").count
    assert fits == pytest.approx(24 * 3 * 600 * (1 + 2 + 3 + 4 + 5) * cost.FIT_EPOCHS * 0.85)
    # RL: the expert-started models on expert_rl_steps, the meta family on its own budgets.
    assert _phase(table, "01_meta_training", "RL theta_c").count == p.expert_rl_steps == 100_000
    assert _phase(table, "01_meta_training", "RL theta_aware").count == p.expert_rl_steps
    assert _phase(table, "01_meta_training", "RL theta_base").count == p.rl_steps
    assert _phase(table, "01_meta_training", "RL theta_meta").unit == "meta_step"
    assert _phase(table, "01_meta_training", "RL theta_meta").count == p.meta_steps
    # snapshot choice: snapshots x validation episodes x the model's modes x H (theta_meta: both modes of Z)
    assert _phase(table, "01_meta_training", "snapshot choice theta_meta").count == 6 * 30 * 2 * 1200
    assert _phase(table, "01_meta_training", "snapshot choice theta_c").count == 2 * 30 * 1 * 1200
    # root seed 0 runs the objective ablation (clip and sign for both specialists); a seed run does not.
    assert any(ph.name == "RL theta_r (sign)" for ph in table)
    assert not any("(sign)" in ph.name for ph in cost.phases(get_preset("default-seed1")))
    # stage 03: the main arms on cola_main_episodes, MAML and the oracle on cola_episodes
    assert _phase(table, "03_cola_vs_baselines", "COLA").count == 100 * 1200
    assert _phase(table, "03_cola_vs_baselines", "oracle").count == 20 * 1200
    assert _phase(table, "03_cola_vs_baselines", "switch, switch (belief)").count == 2 * 100 * 1200


def test_predict_multiplies_counts_by_rates_for_every_run():
    rates = {unit: 0.0 for unit in cost.UNITS} | {"a2c_step": 1e-3, "stage": 10.0}
    table = cost.predict(DEFAULT, rates)
    assert set(table["run"]) == {"default", "default-seed1", "default-seed2"}
    seed0 = table[table["run"] == "default"]
    a2c_steps = seed0.loc[seed0["unit"] == "a2c_step", "count"].sum()
    assert seed0["seconds"].sum() == pytest.approx(a2c_steps * 1e-3 + 9 * 10.0)  # nine stages' fixed cost
    assert "08_seed_study" not in set(table.loc[table["run"] == "default-seed1", "stage"])
    stages = cost.stage_seconds(DEFAULT, rates)
    assert stages["default/07_report"] == 10.0 and len(stages) == 9 + 8 + 8


def test_rl_budget_of_expert_started_models():
    assert models.rl_budget(DEFAULT, "theta_c") == (100_000, 2)  # 6 snapshots per 300k: one per 50k
    assert models.rl_budget(DEFAULT, "theta_aware") == (100_000, 2)
    assert models.rl_budget(DEFAULT, "theta_base") == (300_000, 6)
    assert models.rl_budget(DEFAULT, "theta_meta") == (200_000, 6)
    one = dataclasses.replace(DEFAULT, teachers="one")  # every model from the mode-agnostic warm start
    assert models.rl_budget(one, "theta_c") == (300_000, 6)
    assert models.a2c_config(DEFAULT, "theta_r").max_steps == 100_000
    assert models.a2c_config(DEFAULT, "theta_r").snapshots == 2


def test_the_plan_predicts_real_stages_from_the_cost_table(tmp_path):
    rates = {unit: 1e-4 for unit in cost.UNITS}
    pipe = Pipeline("smoke", root=tmp_path)
    batches = [(pipe, ["02_classifier", "03_cola_vs_baselines"])]
    cold = lambda preset: cost.run_stage_seconds(preset, rates)  # noqa: E731 (what colalib.report.plan passes)
    stages, total = runner.predicted(batches, cold)
    want = cost.stage_seconds(get_preset("smoke"), rates)
    names = ("02_classifier", "03_cola_vs_baselines")  # the two sums add the phases in their own order
    assert sorted(stages) == [f"smoke/{n}" for n in names] and {v[1] for v in stages.values()} == {"cost table"}
    assert [stages[f"smoke/{n}"][0] for n in names] == pytest.approx([want[f"smoke/{n}"] for n in names], rel=1e-12)
    assert total == pytest.approx(sum(v for v, _ in stages.values()))
    stop = runner.confirmation_needed(batches, max_minutes=total / 60 / 2, cold=cold)
    assert "from the cost table" in stop and "smoke/03_cola_vs_baselines  (" in stop


def test_the_plan_command_reads_this_machines_cost_table(tmp_path, capsys):
    from colalib.report import plan

    assert plan.cold_cost(tmp_path / "none.json") is None
    assert "predicting from the stages' last records" in capsys.readouterr().err
    (tmp_path / "rates.json").write_text(json.dumps({"rates": {unit: 1e-4 for unit in cost.UNITS}}))
    got = plan.cold_cost(tmp_path / "rates.json")(get_preset("smoke"))
    assert got == cost.run_stage_seconds(get_preset("smoke"), {unit: 1e-4 for unit in cost.UNITS})


def test_load_rates_names_the_fix(tmp_path):
    with pytest.raises(FileNotFoundError, match="benchmarks/cost_table.py"):
        cost.load_rates(tmp_path / "none.json")
    (tmp_path / "part.json").write_text(json.dumps({"rates": {"stage": 1.0}}))
    with pytest.raises(ValueError, match="no rate for"):
        cost.load_rates(tmp_path / "part.json")


def _ran_cold(stage_dir) -> bool:
    """Whether a stage's record is of a cold run: False for stage 01 loading its models from the cache (its warm
    starts then took less time than their files record for their training)."""
    if stage_dir.name != "01_meta_training":
        return True
    params = json.loads((stage_dir / "manifest.json").read_text())["params"]
    return params["seconds"]["warm_start_and_gate"] >= sum(w["seconds"] for w in params["warmstarts"].values())


def test_the_smoke_prediction_is_within_half_of_the_smoke_run(smoke_run):
    """The smoke stages' predicted cold time (this machine's cost table, one stage after the other) within
    SMOKE_TOLERANCE of the sum of the smoke run's measured stage times (its ``stage.json`` records), on a machine
    doing nothing but ``make test`` (measured: 475 s idle, 712 s beside the unit tests, against 519 s predicted; beside
    a default run on the same 2 cores it took 1515 s, and this fails, as it should: the rates are an idle machine's)."""
    dirs = {s: smoke_run.stage_dir(s) for s in STAGES}
    if not _ran_cold(dirs["01_meta_training"]):
        pytest.skip("the smoke run's stage 01 loaded its models from the cache (a fresh clone's make test runs cold)")
    measured = {s: json.loads((d / "stage.json").read_text())["seconds"] for s, d in dirs.items()}
    want = cost.stage_seconds(get_preset("smoke"), cost.load_rates())
    predicted, total = sum(want[f"smoke/{s}"] for s in STAGES), sum(measured.values())
    per_stage = {s: (round(want[f"smoke/{s}"]), round(measured[s])) for s in STAGES}
    assert abs(predicted - total) <= SMOKE_TOLERANCE * total, (
        f"predicted {predicted:.0f} s, measured {total:.0f} s; per stage (predicted, measured): {per_stage}")


def test_the_cost_tables_episodes_are_those_the_smoke_notebooks_drove(smoke_run):
    """Every evaluation phase that leaves an episode table counts the episodes the smoke notebooks wrote there (less
    the rows a stage reads from an upstream one), times the horizon they ran: the table's counts mirror the
    notebooks' loops, so a notebook that drives more or fewer episodes than the table counts fails here."""
    p = get_preset("smoke")
    table = {(ph.stage, ph.name): ph.count for ph in cost.phases(p)}

    def rows(stage, name, keep=lambda df: slice(None)):
        df = pd.read_csv(smoke_run.stage_dir(stage) / name)
        return len(df[keep(df)])

    def summed(stage, name):  # a table of one row per candidate with its episodes
        return pd.read_csv(smoke_run.stage_dir(stage) / name)["episodes"].sum()

    H, s00, s01, s03, s05 = p.horizon, "00_environment", "01_meta_training", "03_cola_vs_baselines", "05_k_tradeoff"
    arms = {"COLA": ["COLA"], "meta, base, aware": ["meta", "base", "aware"], "Q-mix": ["Q-mix"],
            "switch, switch (belief)": ["switch", "switch (belief)"], "MAML": ["MAML"], "oracle": ["oracle"]}
    def not_main(method):  # stage 05's sensitivity rows it drove itself (the main setting's are stage 03's)
        return lambda df: (df["method"] == method) & ~df["setting"].str.contains("(main)", regex=False)

    want = {
        (s00, "mode check (fast, slow drivers)"): rows(s00, "mode_check.csv") * p.check_horizon,
        (s00, "experts' choice"): summed(s00, "expert_validation.csv") * H,
        (s00, "premise table"): rows(s00, "premise_episodes.csv") * H,
        (s01, "evaluation cells"): rows(s01, "evaluation_episodes.csv") * H,
        (s01, "objective ablation evaluation"): rows(s01, "objective_ablation_episodes.csv",
                                                     lambda df: ~df["chosen"]) * H,
        (s01, "standing car (agnostic)"): rows(s01, "warm_start_standing_car_episodes.csv") * p.dagger_steps,
        (s03, "step choice (validation)"): summed(s03, "step_choice.csv") * H,
        **{(s03, arm): rows(s03, "episodes.csv", lambda df, m=methods: df["method"].isin(m)) * H
           for arm, methods in arms.items()},
        ("04_filter_ablation", "filters x classifiers (the main one read from stage 03)"): rows(
            "04_filter_ablation", "episodes.csv",
            lambda df: (df["filter"] != "Bayesian filter") | (df["classifier"] != "full")) * H,
        (s05, "K x weather"): rows(s05, "episodes.csv", lambda df: df["source"] == 5) * H,
        (s05, "step sweep"): rows(s05, "sensitivity_episodes.csv", not_main("COLA")) * H,
        (s05, "MAML alphas"): rows(s05, "sensitivity_episodes.csv", not_main("MAML")) * H,
        ("06_knowledge_transfer", "variants x weather"): rows("06_knowledge_transfer", "episodes.csv") * H,
    }
    assert {k: (table[k], n) for k, n in want.items() if table[k] != n} == {}  # (counted, driven) where they differ
    gate = sum(c for (stage, name), c in table.items() if stage == s01 and name.startswith("gate "))
    assert gate == rows(s01, "warm_start_gate_episodes.csv") * H
    params = table[(s05, "all vs head parameters")] + table[(s05, "all vs head parameters: the fast path")]
    assert params == rows(s05, "params_episodes.csv") * p.all_params_horizon
