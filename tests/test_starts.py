"""The specialists' start choice (``colalib.learn.starts``): the better warm start on the validation seeds, ties to
the own expert's, and RL runs grouped by their start."""

import pytest

from colalib.learn import models, starts
from colalib.learn.nets import Actor
from colalib.pipeline.config import get_preset

WET = {"name": "17 m/s, curves at 0.9 x wet grip", "target_speed": 17.0, "curve_accel": 3.97}
EXPERTS = {"rainy": WET, "agnostic": {**WET, "target_speed": 14.0}, "cloudy": {"target_speed": 17.0}, "aware": {}}


def _warm(*roles):
    return {role: (Actor(), None, {"key": f"key-{role}"}) for role in roles}


@pytest.fixture
def scored(monkeypatch):
    """``models.choose_snapshot`` with given mean returns per candidate (in the order passed), applying its rule."""
    monkeypatch.setattr(models, "experts", lambda preset: EXPERTS)
    calls, scores = [], []

    def choose(preset, name, snapshots, progress=True):
        calls.append((name, len(snapshots)))
        rows = [{"model": name, "snapshot": i, "steps": s["steps"], "mode": "rainy_region", "episodes": 3,
                 "mean_reward": scores[i], "crash_rate": 0.0, "mean_speed": 1.0} for i, s in enumerate(snapshots)]
        return max(range(len(snapshots)), key=lambda i: (scores[i], i)), rows

    monkeypatch.setattr(models, "choose_snapshot", choose)
    return calls, scores


@pytest.mark.parametrize("agnostic, own, chosen", [(157.3, 136.8, "agnostic"), (136.8, 157.3, "rainy"),
                                                   (150.0, 150.0, "rainy")])
def test_the_better_warm_start_on_the_validation_seeds_ties_to_the_own_experts(scored, agnostic, own, chosen):
    calls, scores = scored
    scores += [agnostic, own]
    role, rows = starts.choose_start(get_preset("smoke"), "theta_r", _warm("agnostic", "rainy", "cloudy"))
    assert role == chosen and calls == [("theta_r", 2)]
    assert [list(r) for r in rows] == [starts.COLUMNS] * 2
    assert [(r["candidate"], r["candidate_key"], r["mean_reward"], r["chosen"]) for r in rows] == [
        ("agnostic", "key-agnostic", agnostic, chosen == "agnostic"), ("rainy", "key-rainy", own, chosen == "rainy")]


def test_one_warm_start_built_or_no_candidates_is_no_choice(scored):
    calls, _ = scored
    p = get_preset("smoke")
    assert starts.choose_start(p, "theta_r", _warm("agnostic")) == ("rainy", [])  # warm_role's
    assert starts.choose_start(p, "theta_meta", _warm("agnostic", "rainy")) == ("agnostic", [])
    assert calls == []


def test_train_models_starts_each_specialist_from_its_chosen_warm_start_in_the_runs_order(monkeypatch):
    monkeypatch.setattr(models, "experts", lambda preset: EXPERTS)
    calls = []

    def train(preset, runs, init=None, progress=True):
        calls.append((list(runs), None if init is None else init[2]["key"]))
        return {models.model_file(*r): (r, init) for r in runs}

    monkeypatch.setattr(models, "train_models", train)
    warm = _warm("agnostic", "rainy", "cloudy")
    runs = [("theta_r", "aligned"), ("theta_meta", "aligned"), ("theta_c", "aligned"), ("theta_r", "clip")]
    out = starts.train_models(get_preset("smoke"), runs, {"theta_r": "agnostic", "theta_c": "cloudy"}, warm)
    assert list(out) == ["theta_r", "theta_meta", "theta_c", "theta_r_clip"]
    # theta_c's chosen start is warm_role's own: it trains with the others from their files' warm starts
    assert sorted(calls, key=str) == sorted([([("theta_meta", "aligned"), ("theta_c", "aligned")], None),
                                             ([("theta_r", "aligned"), ("theta_r", "clip")], "key-agnostic")], key=str)
    assert out["theta_r_clip"][1] is warm["agnostic"] and out["theta_c"][1] is None
