"""tools/temperature_probe.py: the RL models at sharpened temperatures, on validation-stream seeds (smoke models)."""

import json

import pandas as pd
import pytest


def test_probe_seeds_follow_the_seeds_stage01_chose_on_and_avoid_every_evaluation_stream(tool):
    from colalib.learn import models
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.seeding import cola_seeds, cola_validation_seeds, spawn_seeds

    mod = tool("temperature_probe")
    preset = get_preset("default")
    seeds = mod.probe_seeds(preset, 60)
    assert len(set(seeds)) == 60
    assert seeds[:5] == models.validation_seeds(preset, 35)[30:]
    used = set(models.validation_seeds(preset)) | set(spawn_seeds(preset.seed, preset.eval_episodes, 7))
    used |= set(cola_seeds(preset)) | set(cola_validation_seeds(preset)) | set(models.temperature_seeds(preset))
    used |= set(models.standing_car_seeds(preset))
    assert not set(seeds) & used


def test_probe_pairs_each_temperature_with_the_model_as_trained_and_resumes(tool, tmp_path, monkeypatch, smoke_run):
    mod = tool("temperature_probe")
    args = ["--runs", "smoke", "--models", "theta_c", "--temperatures", "0.5", "--seeds", "2", "--jobs", "1",
            "--out", str(tmp_path)]
    assert mod.main(args) == 0
    summary = json.loads((tmp_path / "temperature.json").read_text())
    cells = summary["cells"]
    assert [(c["model"], c["temperature"]) for c in cells] == [("theta_c", 1.0), ("theta_c", 0.5)]
    eps = pd.read_csv(tmp_path / "temperature_episodes.csv")
    assert set(eps["mode"]) == {"cloudy"} and len(eps) == 4
    by = {t: g.sort_values("seed")["reward"].to_numpy() for t, g in eps.groupby("temperature")}
    assert cells[1]["minus_t1"] == pytest.approx((by[0.5] - by[1.0]).mean(), abs=1e-9)
    assert cells[1]["minus_t1_ci_lo"] <= cells[1]["minus_t1"] <= cells[1]["minus_t1_ci_hi"]
    assert cells[0]["crashes"] == int(eps[eps["temperature"] == 1.0]["collided"].sum())
    # a rerun evaluates nothing and writes the same cells
    monkeypatch.setattr("colalib.learn.lockstep.evaluate_policy", lambda *a, **k: pytest.fail("evaluated again"))
    assert mod.main(args) == 0
    assert json.loads((tmp_path / "temperature.json").read_text())["cells"] == cells
    with pytest.raises(SystemExit, match="positive"):
        mod.main([*args[:-2], "--temperatures", "0", "--out", str(tmp_path)])


def test_teacher_ce_probe_trains_chooses_and_compares_on_the_probe_seeds_and_resumes(tool, tmp_path, monkeypatch,
                                                                                  smoke_run):
    """tools/teacher_ce_probe.py at smoke: a run with the teacher term, its snapshot chosen as stage 01 chooses, and
    the paired comparison with the shipped model and the bar; a rerun resumes from the finished checkpoint."""
    mod = tool("teacher_ce_probe")
    from colalib.pipeline.config import get_preset

    args = ["--preset", "smoke", "--model", "theta_c", "--coef", "0.5", "--seeds", "2", "--jobs", "1",
            "--out", str(tmp_path)]
    assert mod.main(args) == 0
    out = json.loads((tmp_path / "teacher_ce_smoke_theta_c_0.5.json").read_text())
    preset = get_preset("smoke")
    # its snapshots are chosen as stage 01 chooses theta_c's: in its training weather, the cloudy mode's region
    assert len(out["validation"]) == preset.snapshots and {r["mode"] for r in out["validation"]} == {"cloudy_region"}
    assert out["probe_seeds"] == tool("temperature_probe").probe_seeds(preset, 2) and out["driver_mps"] == 14.0
    assert set(out["policies"]) == {"probe", "shipped", "driver"}
    pol = out["policies"]
    assert out["probe_minus_shipped"]["mean"] == pytest.approx(pol["probe"]["mean_return"]
                                                               - pol["shipped"]["mean_return"], abs=1e-6)
    assert out["probe_minus_bar"]["mean"] == pytest.approx(pol["probe"]["mean_return"]
                                                           - 0.9 * pol["driver"]["mean_return"], abs=1e-6)
    # the rerun resumes from the finished checkpoint: no env step of training, the same choice and numbers
    monkeypatch.setattr("colalib.learn.a2c._update", lambda *a, **k: pytest.fail("trained again"))
    assert mod.main(args) == 0
    again = json.loads((tmp_path / "teacher_ce_smoke_theta_c_0.5.json").read_text())
    assert again["policies"] == out["policies"] and again["snapshot"] == out["snapshot"]
    with pytest.raises(SystemExit, match="coef"):
        mod.main([*args[:4], "--coef", "0", "--out", str(tmp_path)])
