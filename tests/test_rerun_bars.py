"""tools/rerun_bars.py: each bar of the rerun read from its stage's file, and failed where the file says so."""

from __future__ import annotations

import csv
import json

import pytest

RUN = "default-seed1"
VALID = {s: [] for s in ("00_environment", "01_meta_training", "03_cola_vs_baselines", "05_k_tradeoff")}


def _write(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _competence(policy, mode, passed="True"):
    return {"policy": policy, "mode": mode, "ratio": "0.95", "reference": f"expert_{mode}", "crash_rate": "0.05",
            "crash_limit": "0.1", "passed": passed}


def _speed(setting, moves):
    return {"method": "COLA", "setting": setting, "moves_speed": moves, "speed_minus_unadapted": "-0.02",
            "speed_diff_ci_lo": "-0.03", "speed_diff_ci_hi": "-0.01"}


def passing_run(root):
    """A run's files in which every bar holds."""
    res = root / "results" / RUN
    _write(res / "00_environment/premise_bars.csv", [{"comparison": "cloudy expert in rain", "met": "True"},
                                                     {"comparison": "rain expert in cloudy", "met": "True"}])
    _write(res / "01_meta_training/competence.csv", [_competence("theta_c", "cloudy"), _competence("theta_r", "rainy"),
                                                     _competence("theta_meta", "rainy", "False")])
    _write(res / "01_meta_training/headroom.csv", [
        {"mode": "cloudy", "policy": "theta_c", "difference": "-5", "ci_lo": "-9", "ci_hi": "-1", "episodes": "40",
         "above_zero": "False"},
        {"mode": "dynamic", "policy": "switch", "difference": "12.5", "ci_lo": "3.25", "ci_hi": "21", "episodes": "40",
         "above_zero": "True"}])
    _write(res / "01_meta_training/evaluation_summary.csv", [
        {"policy": "theta_c", "mode": "rainy", "crash_rate": "0.6", "mean_speed": "1.2"},
        {"policy": "theta_r", "mode": "rainy", "crash_rate": "0.05", "mean_speed": "1.1"}])
    _write(res / "03_cola_vs_baselines/summary.csv", [{"method": m, "n": n} for m, n in (
        ("COLA", 100), ("meta", 100), ("switch (belief)", 100), ("MAML", 20), ("oracle", 20))])
    (res / "03_cola_vs_baselines/manifest.json").write_text(json.dumps({"params": {"fewer_arms": ["oracle", "MAML"]}}))
    _write(res / "05_k_tradeoff/sensitivity.csv", [_speed("fixed alpha=0 (= theta_meta)", "False"),
                                                   _speed("fixed alpha=10", "True"),
                                                   {**_speed("K=5", "True"), "method": "MAML"}])
    return res


def met(bars):
    return {bar: ok for bar, _, ok in bars}


def test_every_bar_holds_on_a_run_whose_files_say_so(tool, tmp_path):
    passing_run(tmp_path)
    bars = tool("rerun_bars").run_bars(tmp_path, RUN, VALID)
    assert len(bars) == 8 and all(met(bars).values()), bars
    values = {bar: value for bar, value, _ in bars}
    assert values["switch - theta_meta in dynamic weather: CI above 0"] == "+12.50 [+3.25, +21.00] over 40 episodes"
    assert values["stage 03's main arms: >= 100 paired episodes"] == "fewest 100 (3 arms; MAML 20, oracle 20)"
    # Only COLA's rows count, and only those whose CI excludes 0.
    assert values["a COLA step moves theta_meta's speed (CI excludes 0)"] == "fixed alpha=10: -0.020 [-0.030, -0.010]"


@pytest.mark.parametrize("rel, edit, bar", [
    ("00_environment/premise_bars.csv", {1: {"met": "False"}}, "premise bars of stage 00"),
    ("01_meta_training/competence.csv", {1: {"passed": "False"}}, "theta_r competent in rainy"),
    ("01_meta_training/headroom.csv", {1: {"ci_lo": "-0.5", "above_zero": "False"}},
     "switch - theta_meta in dynamic weather: CI above 0"),
    ("01_meta_training/evaluation_summary.csv", {0: {"crash_rate": "0.05"}},
     "theta_c crashes more often in rain than theta_r"),
    ("03_cola_vs_baselines/summary.csv", {1: {"n": "99"}}, "stage 03's main arms: >= 100 paired episodes"),
    ("05_k_tradeoff/sensitivity.csv", {1: {"moves_speed": "False"}},
     "a COLA step moves theta_meta's speed (CI excludes 0)"),
])
def test_a_bar_fails_where_its_file_says_so_and_only_that_bar(tool, tmp_path, rel, edit, bar):
    path = passing_run(tmp_path) / rel
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    for i, cells in edit.items():
        rows[i].update(cells)
    _write(path, rows)
    ok = met(tool("rerun_bars").run_bars(tmp_path, RUN, VALID))
    assert [b for b, v in ok.items() if not v] == [bar]


def test_a_stale_stage_its_bars_a_missing_file_and_a_file_of_older_code_fail(tool, tmp_path):
    res = passing_run(tmp_path)
    (res / "01_meta_training/headroom.csv").unlink()
    _write(res / "05_k_tradeoff/sensitivity.csv", [{"method": "COLA", "setting": "fixed alpha=1"}])  # no moves_speed
    bars = tool("rerun_bars").run_bars(tmp_path, RUN, {**VALID, "03_cola_vs_baselines": ["no record"]})
    failed = {bar: value for bar, value, ok in bars if not ok}
    assert failed == {
        "stage records valid for this code": "3 of 4 valid (stale: 03_cola_vs_baselines)",
        "stage 03's main arms: >= 100 paired episodes":
            "fewest 100 (3 arms; MAML 20, oracle 20) (from a stage not valid for this code)",
        "switch - theta_meta in dynamic weather: CI above 0":
            f"missing (or lacks a column): results/{RUN}/01_meta_training/headroom.csv",
        "a COLA step moves theta_meta's speed (CI excludes 0)":
            f"missing (or lacks a column): results/{RUN}/05_k_tradeoff/sensitivity.csv"}


def test_the_main_arms_are_those_stage_03_does_not_name_as_run_on_fewer_seeds(tool, tmp_path):
    res = passing_run(tmp_path)
    manifest = res / "03_cola_vs_baselines/manifest.json"
    manifest.write_text(json.dumps({"params": {"fewer_arms": ["oracle"]}}))  # MAML's 20 now counts

    def main_arms():
        return {b: (v, ok) for b, v, ok in tool("rerun_bars").run_bars(tmp_path, RUN, VALID)}[
            "stage 03's main arms: >= 100 paired episodes"]

    assert main_arms() == ("fewest 20 (4 arms; short: MAML; oracle 20)", False)
    manifest.write_text(json.dumps({"params": {}}))  # an older stage 03's manifest
    assert main_arms() == (f"missing (or lacks a column): results/{RUN}/03_cola_vs_baselines/manifest.json", False)


def _record(bench, name, **fields):
    bench.mkdir(parents=True, exist_ok=True)
    (bench / name).write_text(json.dumps({"commit": "a" * 40, "total_seconds": 70.0, "stages_run": [], **fields}))


EDIT_RUN = ["default/05_k_tradeoff", "default/07_report", "default-seed1/05_k_tradeoff", "default-seed1/07_report",
            "default/08_seed_study"]


def test_the_noop_and_edit_records_count_only_at_this_codes_stage_keys(tool, tmp_path):
    bars = tool("rerun_bars")
    bench = tmp_path / "results" / "benchmarks"
    _record(bench, "make_figures_noop.json")
    _record(bench, "make_figures_edit_05_k_tradeoff.json", edit="05_k_tradeoff", stages_run=EDIT_RUN,
            planned=list(reversed(EDIT_RUN)), total_seconds=6000.0)
    keys = {"05_k_tradeoff": "k5"}
    same = bars.record_bars(tmp_path, "default", keys, keys_at=lambda commit, preset: keys)
    assert [ok for *_, ok in same] == [True, True], same
    assert "ran 5 stages (05_k_tradeoff, 07_report, 08_seed_study)" in same[1][1]
    other = bars.record_bars(tmp_path, "default", keys, keys_at=lambda commit, preset: {"05_k_tradeoff": "old"})
    assert [ok for *_, ok in other] == [False, False]
    assert "other stage keys than this code" in other[0][1]


@pytest.mark.parametrize("fields", [
    {"total_seconds": 200.0},  # too slow
    {"stages_run": ["default/07_report"]},  # not a no-op
])
def test_a_noop_record_that_ran_a_stage_or_took_too_long_fails(tool, tmp_path, fields):
    bars = tool("rerun_bars")
    _record(tmp_path / "results" / "benchmarks", "make_figures_noop.json", **fields)
    noop = bars.record_bars(tmp_path, "default", {}, keys_at=lambda commit, preset: {})[0]
    assert noop[2] is False


@pytest.mark.parametrize("stages_run", [
    EDIT_RUN + ["default/01_meta_training"],  # retrained beyond 05's dependants (also off the plan)
    EDIT_RUN[:-1],  # short of the plan
])
def test_an_edit_record_beyond_the_dependants_or_off_its_plan_fails(tool, tmp_path, stages_run):
    bars = tool("rerun_bars")
    _record(tmp_path / "results" / "benchmarks", "make_figures_edit_05_k_tradeoff.json", edit="05_k_tradeoff",
            stages_run=stages_run, planned=EDIT_RUN)
    edit = bars.record_bars(tmp_path, "default", {}, keys_at=lambda commit, preset: {})[1]
    assert edit[2] is False
    assert ("beyond 05_k_tradeoff's dependants: default/01_meta_training" in edit[1]) == (len(stages_run) > 5)


def test_the_smoke_runs_files_hold_every_column_the_bars_read(tool, smoke_run):
    """The bars read the stages' files as the stages write them now (a renamed column would read as missing)."""
    bars = tool("rerun_bars").run_bars(smoke_run.root, "smoke", VALID)
    assert not [value for _, value, _ in bars if value.startswith("missing")], bars


def test_stage_keys_at_a_commit_are_the_keys_of_its_code(tool):
    """HEAD's keys read from a worktree of HEAD are this checkout's (a fresh clone's tree is HEAD's)."""
    from colalib.pipeline.stages import STAGES, Pipeline

    here = Pipeline("smoke")
    assert tool("rerun_bars").stage_keys_at("HEAD", "smoke") == {n: here.key(n) for n in STAGES}
