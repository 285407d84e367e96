"""Stage-01 model cache (keys), missing-model errors, and the multi-process A3C path."""

import dataclasses

import pytest

from colalib.learn import a3c, models, qmodels
from colalib.pipeline.config import get_preset

TINY = dataclasses.replace(get_preset("smoke"), name="unit-tiny", dagger_episodes=1, dagger_steps=12, dagger_rounds=0)


@pytest.fixture(autouse=True)
def fixed_experts(monkeypatch):
    """The mode experts as the first setting of each role's family, instead of their choice on validation seeds
    (``tests/test_headroom.py`` tests the choice and its cache): these tests are about the model files."""
    from colalib.learn import models
    from colalib.sim.experts import ROLES, family

    monkeypatch.setattr(models, "experts", lambda preset: {r: family(r, preset.world)[0] for r in ROLES})


def test_model_cache_reuses_and_invalidates(tmp_results):
    _, _, info1 = models.train_warmstart(TINY, progress=False)
    path = tmp_results / "results" / "unit-tiny" / "models" / "warmstart.pt"
    mtime = path.stat().st_mtime_ns
    _, _, info2 = models.train_warmstart(TINY, progress=False)
    assert info2["key"] == info1["key"] and path.stat().st_mtime_ns == mtime  # loaded, not retrained
    student = tmp_results / "results" / "unit-tiny" / "models" / "dagger_student.pt"
    student_mtime = student.stat().st_mtime_ns
    _, _, info_t = models.train_warmstart(dataclasses.replace(TINY, warm_temperatures=(0.5,)), progress=False)
    assert info_t["key"] != info1["key"] and info_t["temperature"] == 0.5  # a new choice ...
    assert info_t["student_key"] == info1["student_key"] and student.stat().st_mtime_ns == student_mtime  # same fit
    _, _, info3 = models.train_warmstart(dataclasses.replace(TINY, dagger_steps=14), progress=False)
    assert info3["key"] != info1["key"] and path.stat().st_mtime_ns != mtime
    assert info3["student_key"] != info1["student_key"] and student.stat().st_mtime_ns != student_mtime


def test_a_current_warm_start_loads_without_the_student(tmp_results, monkeypatch):
    """Shipped results may hold warmstart.pt alone: loading it neither needs nor refits the DAgger student."""
    _, _, info1 = models.train_warmstart(TINY, progress=False)
    (tmp_results / "results" / "unit-tiny" / "models" / "dagger_student.pt").unlink()
    assert info1["student_key"] == models.student_key(TINY)
    monkeypatch.setattr(models.dagger, "train", lambda *a, **k: pytest.fail("the student was refitted"))
    _, _, info2 = models.train_warmstart(TINY, progress=False)
    assert info2["key"] == info1["key"]


def test_warm_start_is_the_student_at_the_chosen_temperature(tmp_results):
    import torch

    from colalib.learn import temperature

    actor, _, info = models.train_warmstart(TINY, progress=False)
    student, _ = models.train_student(TINY, progress=False)
    assert info["temperature"] in TINY.warm_temperatures
    assert {(r["temperature"], r["mode"]) for r in info["temperature_rows"]} == \
        {(t, m) for t in TINY.warm_temperatures for m in ("cloudy", "rainy")}
    assert info["temperature"] == temperature.pick_temperature(info["temperature_rows"])
    assert info["temperature_seeds"] == models.temperature_seeds(TINY)
    assert not set(info["temperature_seeds"]) & set(models.validation_seeds(TINY, TINY.gate_episodes))
    want = models.rounded(temperature.sharpen(student, info["temperature"]).state_dict())
    for k, v in actor.state_dict().items():
        torch.testing.assert_close(v, want[k], rtol=0, atol=0)


def test_missing_model_names_the_make_target(tmp_results):
    with pytest.raises(FileNotFoundError, match="make figures PRESET=unit-tiny"):
        models.load_actor_critic(TINY, "theta_meta")
    with pytest.raises(ValueError, match="unknown RL model"):
        models.train_rl(TINY, "theta_x", None)


def test_two_worker_a3c_runs_and_leaves_the_warm_start_alone():
    import torch

    from colalib.learn.nets import Actor, Critic

    torch.manual_seed(0)
    init = (Actor(), Critic())
    before = {k: v.clone() for k, v in init[0].state_dict().items()}
    cfg = a3c.A3CConfig(mode="cloudy", max_steps=60, workers=2, horizon=20, n_npc=2, seed=0)
    actor, critic, curve = a3c.train(cfg, init=init, progress=False)
    assert len(curve) >= 2 and {c["worker"] for c in curve} <= {0, 1}
    assert curve[-1]["steps"] >= 40
    assert actor is not init[0]
    for k, v in init[0].state_dict().items():  # the caller's nets are not trained in place
        torch.testing.assert_close(v, before[k], rtol=0, atol=0)
    assert any(not torch.equal(v, before[k]) for k, v in actor.state_dict().items())


def test_q_fits_in_two_processes_equal_one_after_the_other(tmp_results):
    import numpy as np
    import torch

    from colalib.learn.nets import Actor, Critic

    rng = np.random.default_rng(0)
    actor, critic = Actor(), Critic()
    jobs = {}
    for name in ("Q_c", "Q_r"):
        trajs = [{"frames": rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8), "actions": rng.integers(0, 18, T),
                  "rewards": rng.normal(0.0, 0.5, T).astype(np.float32), "out_of_lane": rng.random(T) < 0.1,
                  "terminal": {"f_smr": 0.1, "f_cp": -100.0, "f_dts": 0.0, "collided": True}} for T in (30, 20)]
        jobs[name] = (trajs, actor, critic, f"parent-{name}")
    serial = qmodels.fit_q_models(TINY, jobs, n_jobs=1, progress=False)
    for name in jobs:
        (tmp_results / "results" / "unit-tiny" / "models" / f"{name}.pt").unlink()
    parallel = qmodels.fit_q_models(TINY, jobs, n_jobs=2)
    for name in jobs:
        for (k, a), b in zip(serial[name][0].state_dict().items(), parallel[name][0].state_dict().values()):
            torch.testing.assert_close(a, b, rtol=0, atol=0, msg=k)
        assert serial[name][1]["key"] == parallel[name][1]["key"] and parallel[name][1]["samples"] == 50
        assert serial[name][1]["support"] == parallel[name][1]["support"]
        assert 1 <= serial[name][1]["support"]["mean_supported_actions"] <= 18
    path = tmp_results / "results" / "unit-tiny" / "models" / "Q_c.pt"
    mtime = path.stat().st_mtime_ns
    qmodels.fit_q_models(TINY, jobs, n_jobs=2)  # both cached: loaded, not refitted
    assert path.stat().st_mtime_ns == mtime
    q, pi = qmodels.load_q(TINY, "Q_c")  # Q and the behaviour policy of its replay (Q-mix's support)
    for (k, a), b in zip(pi.state_dict().items(), models.rounded(actor.state_dict()).values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=k)
    with pytest.raises(ValueError, match="n_jobs must be >= 1"):
        qmodels.fit_q_models(TINY, jobs, n_jobs=0)


def test_model_files_hold_float16_and_load_the_rounded_weights(tmp_results):
    import torch

    from colalib.learn.nets import Actor, Critic

    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    path = models.save(models.model_dir(TINY) / "theta_c.pt", "k", {"config": {"a": 1}}, actor=actor, critic=critic)
    raw = torch.load(path, weights_only=True)
    assert all(v.dtype == torch.float16 for v in raw["actor"].values())
    a, c, info = models.load_actor_critic(TINY, "theta_c")
    for net, ref in ((a, actor), (c, critic)):
        for k, v in net.state_dict().items():
            want = models.rounded(ref.state_dict())[k]
            assert v.dtype == torch.float32 and torch.equal(v, want), k
            assert (v - ref.state_dict()[k]).abs().max() <= 1e-3 * ref.state_dict()[k].abs().max() + 1e-7
    assert info == {"config": {"a": 1}}
    assert path.stat().st_size < 0.55 * (sum(p.numel() for p in actor.parameters()) +
                                          sum(p.numel() for p in critic.parameters())) * 4


def test_snapshot_choice_takes_the_best_mean_validation_return_over_the_models_modes(monkeypatch):
    """choose_snapshot on three snapshots whose (fake) validation return is written in the actor's head bias:
    theta_meta is scored by its mean over cloudy and rainy, a tie goes to the later snapshot, and the rows say
    what each snapshot scored on which seeds."""
    import pandas as pd
    import torch

    from colalib.learn import lockstep
    from colalib.learn.nets import Actor

    calls = []

    def fake_evaluate(preset, mode, actor, seeds, n_jobs=2, desc=None, **kw):
        calls.append((mode, list(seeds)))
        score = float(actor.head.bias[0].detach()) + (10.0 if mode == "rainy" else 0.0)
        return pd.DataFrame({"seed": seeds, "reward": [score] * len(seeds), "collided": [False] * len(seeds),
                             "mean_speed": [0.5] * len(seeds)})

    monkeypatch.setattr(lockstep, "evaluate_policy", fake_evaluate)
    snaps = []
    for steps, score in ((100, 1.0), (200, 3.0), (300, 3.0)):
        actor = Actor()
        with torch.no_grad():
            actor.head.bias[0] = score
        snaps.append({"steps": steps, "actor": actor.state_dict()})
    best, rows = models.choose_snapshot(TINY, "theta_meta", snaps)
    assert best == 2  # 3.0 ties at 200 and 300 steps: the later one
    assert [(r["snapshot"], r["mode"]) for r in rows] == [(i, m) for i in range(3) for m in ("cloudy", "rainy")]
    assert rows[1]["mean_reward"] == 11.0 and rows[2]["steps"] == 200
    assert {tuple(s) for _, s in calls} == {tuple(models.validation_seeds(TINY))}
    best, _ = models.choose_snapshot(TINY, "theta_c", snaps[:2])
    assert best == 1 and calls[-1][0] == models.rl_mode(TINY, "theta_c") == "cloudy_region"  # its training weather


def test_a_run_killed_in_its_second_model_keeps_the_first(tmp_results, monkeypatch):
    """train_models saves each model as soon as it is trained: a run that dies in the second of two trainings keeps
    the first (loaded, not retrained, next time) and trains only the second."""
    import torch

    from colalib.learn.nets import Actor, Critic

    torch.manual_seed(0)
    init = (Actor(), Critic(), {"key": "warm"})
    runs = [("theta_c", "aligned"), ("theta_r", "aligned")]
    trained = []

    def fake_job(preset, name, objective, actor, critic, init_key, progress):
        if name == "theta_r" and not trained[1:]:
            trained.append("killed")
            raise KeyboardInterrupt  # the session ends in the second training
        trained.append(name)
        key = models._rl_plan(preset, name, objective, init_key)[1]
        return actor, critic, {"key": key, "curve": []}

    monkeypatch.setattr(models, "rl_job", fake_job)
    with pytest.raises(KeyboardInterrupt):
        models.train_models(TINY, runs, init, progress=False, backend="joblib")
    assert (models.model_dir(TINY) / "theta_c.pt").exists() and not (models.model_dir(TINY) / "theta_r.pt").exists()
    out = models.train_models(TINY, runs, init, progress=False, backend="joblib")
    assert trained == ["theta_c", "killed", "theta_r"] and list(out) == ["theta_c", "theta_r"]


def test_a_privileged_critic_run_ships_a_camera_critic(tmp_results, monkeypatch):
    """With ``CRITIC_INPUT = "privileged"`` the RL run trains with the state critic and the model file holds a camera
    critic fitted afterwards on the chosen snapshot (what COLA and Q-mix read); the setting is part of the key."""
    import torch

    from colalib.learn.nets import Actor, Critic

    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    key_camera = models._rl_plan(TINY, "theta_r", "aligned", "warm")[1]
    monkeypatch.setattr(models, "CRITIC_INPUT", "privileged")
    assert models._rl_plan(TINY, "theta_r", "aligned", "warm")[1] != key_camera
    actor_state, critic_state, info = models.rl_job(TINY, "theta_r", "aligned", actor.state_dict(),
                                                    critic.state_dict(), "warm")
    Critic().load_state_dict({k: v.float() for k, v in critic_state.items()})  # a camera critic's weights
    assert info["config"]["critic_input"] == "privileged" and info["camera_critic_steps"] > 0
    assert any(not torch.equal(v.float(), critic.state_dict()[k].half().float()) for k, v in critic_state.items())


def test_model_keys_hold_the_model_fields_of_the_preset_and_not_its_module():
    """A later stage's size (a model-independent field) retrains nothing; any other field of the preset, and the
    code a model runs, retrains it; the preset module's code is not part of a model key."""
    from colalib.pipeline import config, fingerprint

    keys = lambda p: (models.student_key(p), models._rl_plan(p, "theta_c", "aligned", "warm")[1],  # noqa: E731
                      qmodels._q_key(p, "Q_c", [{}] * 3, "parent"))
    base = keys(TINY)
    for name in sorted(config.MODEL_INDEPENDENT_FIELDS):
        value = getattr(TINY, name)
        other = (value + 1 if isinstance(value, int) else ("aligned",) if name == "specialist_objectives"
                 else value + (value[0],) if isinstance(value, tuple) and value
                 else value + ((("fixed", 0.5),) if name == "cola_steps" else (1,)))
        assert other != value, name
        assert keys(dataclasses.replace(TINY, **{name: other})) == base, name
    for name, other in (("horizon", TINY.horizon + 1), ("seed", 1), ("n_npc", TINY.n_npc + 1)):
        assert all(a != b for a, b in zip(keys(dataclasses.replace(TINY, **{name: other})), base)), name
    for name, other in (("val_episodes", TINY.val_episodes + 1), ("warm_temperatures", (0.5,))):
        moved = [a != b for a, b in zip(keys(dataclasses.replace(TINY, **{name: other})), base)]
        assert moved == [False, True, True], name  # the student reads the env's fields only
    assert "colalib.pipeline.config" in models.MODEL_CODE_EXCLUDE
    assert models.model_key(TINY, "x", ("colalib.learn.dagger",)) == models.make_key(
        "x", fingerprint.code_hash("colalib.learn.dagger", exclude=models.MODEL_CODE_EXCLUDE), TINY.model_fields())
