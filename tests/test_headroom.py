"""The headroom issue's pieces: the switch arm, the headroom table and its gate of the claims, COLA's KL to the meta
policy, the step sweep's table, the experts as DAgger teachers and the experts' cached choice."""

import json

import numpy as np
import pandas as pd
import pytest
import torch
from fakes import FixedClassifier

from colalib.adapt.baselines import SwitchAgent
from colalib.learn.nets import Actor, sample_action
from colalib.pipeline.config import get_preset

SMOKE = get_preset("smoke")


def _actors():
    torch.manual_seed(0)
    a, b = Actor().eval(), Actor().eval()
    with torch.no_grad():  # two policies that disagree: one prefers action 3, the other action 11
        a.head.bias.zero_()
        b.head.bias.zero_()
        a.head.bias[3], b.head.bias[11] = 4.0, 4.0
    return a, b


def test_switch_acts_as_theta_c_where_the_label_is_cloudy_and_theta_r_where_rainy():
    """Over dynamic-weather episodes (driven by a lane follower, so they last) until one whose label changes, at
    every state the switch arm's action is the one theta_c's (label 0) or theta_r's (label 1) distribution gives
    with the episode's generator, drawn in step order: a replay with the label read from the env at each state."""
    from colalib.pipeline.seeding import spawn_seeds
    from colalib.sim.drivers import LaneFollower
    from colalib.sim.env import make_env

    pi_c, pi_r = _actors()
    env, driver, agent = make_env(SMOKE, "dynamic"), LaneFollower(8.0), SwitchAgent(pi_c, pi_r)
    for seed in spawn_seeds(3, 30, 0):
        obs, info = env.reset(seed=seed)
        agent.reset(seed, env)
        gen = torch.Generator().manual_seed(seed)
        labels, done = [], False
        while not done:
            want = sample_action((pi_c, pi_r)[int(info["label"])], obs, gen)
            labels.append(int(info["label"]))
            assert agent.act(obs, info) == want
            obs, _, done, _, info = env.step(driver.action(env))
        assert [t["mode"] for t in agent.trace] == labels
        if set(labels) == {0, 1}:
            break
    assert set(labels) == {0, 1}, "no episode visited both modes"


def test_switch_by_belief_follows_the_filters_most_likely_mode_and_checks_its_inputs():
    from colalib.adapt.belief import VanillaBelief

    pi_c, pi_r = _actors()
    obs = np.random.default_rng(1).integers(0, 256, (6, 84, 84), dtype=np.uint8)
    for p, actor in ((0.2, pi_c), (0.8, pi_r)):
        agent = SwitchAgent(pi_c, pi_r, by="belief", classifier=FixedClassifier(p), belief=VanillaBelief())
        agent.reset(5)
        gen = torch.Generator().manual_seed(5)
        assert [agent.act(obs, {"label": 1 - int(p > 0.5)}) for _ in range(20)] == \
            [sample_action(actor, obs, gen) for _ in range(20)]
        assert agent.trace[-1] == {"belief": p, "mode": int(p > 0.5)}
    with pytest.raises(ValueError, match="by='belief' needs"):
        SwitchAgent(pi_c, pi_r, by="belief")
    with pytest.raises(ValueError, match="by='mode'"):
        SwitchAgent(pi_c, pi_r, by="mode")
    agent = SwitchAgent(pi_c, pi_r)
    agent.reset(0)
    with pytest.raises(ValueError, match="needs the env's info"):
        agent.act(obs, {})


def _episodes(cells: dict, seeds):
    return pd.DataFrame([{"policy": p, "mode": m, "seed": s, "reward": float(r), "collided": False,
                          "mean_speed": 1.0} for (p, m), rs in cells.items() for s, r in zip(seeds, rs)])


def test_headroom_table_by_hand_and_its_gate():
    from colalib.report.headroom import has_headroom, headroom_table

    seeds = [7, 8, 9, 10]
    meta = [100, 110, 90, 100]
    cells = {("theta_meta", "cloudy"): meta, ("theta_c", "cloudy"): [120, 130, 110, 120],
             ("theta_meta", "dynamic"): meta, ("switch", "dynamic"): [101, 109, 91, 100],
             ("theta_aware", "dynamic"): [150, 160, 140, 150]}
    table = headroom_table(_episodes(cells, seeds), seeds).set_index(["mode", "policy"])
    assert list(table.index) == [("cloudy", "theta_c"), ("dynamic", "switch"), ("dynamic", "theta_aware")]
    c = table.loc[("cloudy", "theta_c")]
    assert c["difference"] == 20.0 and c["ci_lo"] == c["ci_hi"] == 20.0 and c["above_zero"] and not c["gate"]
    s = table.loc[("dynamic", "switch")]
    assert s["difference"] == pytest.approx(0.25) and s["ci_lo"] < 0 and not s["above_zero"] and s["gate"]
    assert has_headroom(table.reset_index()) is False
    cells[("switch", "dynamic")] = [105, 115, 95, 105]
    assert has_headroom(headroom_table(_episodes(cells, seeds), seeds)) is True
    del cells[("switch", "dynamic")]
    assert has_headroom(headroom_table(_episodes(cells, seeds), seeds)) is None


def test_claims_needing_adaptation_are_untested_without_headroom_and_below_bar_comes_first():
    from colalib.report import claims

    rows = pd.DataFrame([{"claim": k, "key": k, "verdict": "reproduced"}
                         for k in ("transfer", "cola_beats", "cola_oracle", "classifier", "episodic_reward_full",
                                   "qmix_worst")])
    judged = claims.judge(rows, {"theta_c"}, headroom=False).set_index("claim")["verdict"]
    assert judged["cola_oracle"] == judged["episodic_reward_full"] == "untested (no headroom)"
    assert judged["cola_beats"].startswith("untested (policies below bar: theta_c")  # below bar comes first
    assert judged["transfer"].startswith("untested (policies below bar")
    assert judged["classifier"] == "reproduced"  # rests on no policy and needs no headroom
    assert judged["qmix_worst"].startswith("untested (policies below bar")
    assert claims.judge(rows, set(), headroom=True)["verdict"].eq("reproduced").all()
    assert {"cola_beats", "cola_oracle", "cola_meta", "regret", "speed", "k_best", "k_variance", "episodic_reward",
            "episodic_reward_full"} == set(claims.NEEDS_HEADROOM)
    assert set(claims.NEEDS_HEADROOM) <= set(claims.PAPER)


def test_a_run_without_headroom_gates_the_pooled_claims(tmp_results):
    from colalib.report import claims

    for preset, lo in (("default", 1.0), ("default-seed1", -1.0)):
        d = tmp_results / "results" / preset / "01_meta_training"
        d.mkdir(parents=True)
        pd.DataFrame([{"mode": "dynamic", "policy": "switch", "reference": "theta_meta", "ci_lo": lo,
                       "above_zero": lo > 0, "gate": True}]).to_csv(d / "headroom.csv", index=False)
    assert claims._Runs(["default"]).headroom() is True
    assert claims._Runs(["default", "default-seed1"]).headroom() is False
    assert claims._Runs(["default-seed2"]).headroom() is True  # no table: a run from before it, not gated


def test_categorical_kl_against_numpy():
    from colalib.adapt.trpo import categorical_kl

    rng = np.random.default_rng(0)
    p, q = rng.normal(size=(5, 18)), rng.normal(size=(5, 18))

    def dense(a, b):
        pa, pb = np.exp(a) / np.exp(a).sum(-1, keepdims=True), np.exp(b) / np.exp(b).sum(-1, keepdims=True)
        return (pa * np.log(pa / pb)).sum(-1)

    got = categorical_kl(torch.as_tensor(p), torch.as_tensor(q)).numpy()
    np.testing.assert_allclose(got, dense(p, q), rtol=1e-10)
    assert float(categorical_kl(torch.as_tensor(p), torch.as_tensor(p)).abs().max()) < 1e-12


@pytest.mark.parametrize("params", ["head", "all"])
def test_colas_kl_to_the_meta_policy_against_a_dense_computation(params):
    """After a step, ``act`` draws the action ``sample_action`` draws from theta_t and records KL(pi_t || pi_meta) at
    the state, equal to a float64 numpy computation from both networks' full forward passes."""
    from colalib.adapt.cola import COLAConfig, ExactCOLA

    torch.manual_seed(1)
    cola = ExactCOLA(Actor(), None, COLAConfig(K=3, params=params, estimator="reinforce"))
    obs = np.random.default_rng(2).integers(0, 256, (3, 6, 84, 84), dtype=np.uint8)
    n = cola.theta.numel()
    cola._apply(0.05 * torch.randn(n, generator=torch.Generator().manual_seed(3)))
    for o in obs:
        gen_a, gen_b = torch.Generator().manual_seed(9), torch.Generator().manual_seed(9)
        assert cola.act(o, gen_a) == sample_action(cola.actor, o, gen_b)
        with torch.no_grad():
            lt, lm = (net(torch.as_tensor(o[None])).double().numpy()[0] for net in (cola.actor, cola.meta))
        pt, pm = np.exp(lt - lt.max()), np.exp(lm - lm.max())
        pt, pm = pt / pt.sum(), pm / pm.sum()
        want = float((pt * np.log(pt / pm)).sum())
        assert want > 1e-6 and cola.last_kl == pytest.approx(want, rel=1e-9)
    cola._apply(None)
    cola.act(obs[0], torch.Generator().manual_seed(0))
    assert cola.last_kl == 0.0


def test_sweep_table_by_hand():
    from colalib.report.sweep import sweep_table

    seeds = [1, 2, 3]
    rows = []
    for setting, speeds, kl in (("fixed alpha=0 (= theta_meta)", [1.0, 1.0, 1.0], 0.0),
                                ("fixed alpha=10", [1.2, 1.3, 1.1], 0.02), ("fixed alpha=1", [1.0, 1.01, 0.99], 1e-4)):
        rows += [{"method": "COLA", "setting": setting, "seed": s, "reward": 10 * v, "mean_speed": v,
                  "collided": False, "mean_kl": kl} for s, v in zip(seeds, speeds)]
    rows += [{"method": "MAML", "setting": "alpha=0.01 (main)", "seed": s, "reward": 5.0, "mean_speed": 1.0,
              "collided": False, "mean_kl": np.nan} for s in seeds]
    t = sweep_table(pd.DataFrame(rows), seeds).set_index("setting")
    assert list(t.index)[:3] == ["fixed alpha=0 (= theta_meta)", "fixed alpha=10", "fixed alpha=1"]
    big = t.loc["fixed alpha=10"]
    assert big["mean_kl"] == 0.02 and big["speed_minus_unadapted"] == pytest.approx(0.2) and big["moves_speed"]
    assert big["return_minus_unadapted"] == pytest.approx(2.0) and big["unadapted"] == "fixed alpha=0 (= theta_meta)"
    assert not t.loc["fixed alpha=1", "moves_speed"]  # +0.01 / -0.01 / 0: the CI holds 0
    assert np.isnan(t.loc["alpha=0.01 (main)", "mean_kl"]) and pd.isna(t.loc["alpha=0.01 (main)", "unadapted"])


def test_an_experts_dagger_teacher_keeps_its_speed_and_curve_limit_and_records_its_weathers():
    from colalib.learn import dagger, models
    from colalib.sim.experts import family

    for role in ("cloudy", "aware"):
        setting = family(role, "premise")[3]
        t = dagger.expert_teacher(setting)
        assert t.target_speed == setting["target_speed"]
        assert (t.curve_accel, t.curve_grip) == (setting.get("curve_accel", 0.0), setting.get("curve_grip", 0.0))
        base = dagger.default_teacher()
        assert (t.cruise_gain, t.dither, t.up_gain, t.gap_rule) == (base.cruise_gain, base.dither, base.up_gain,
                                                                   base.gap_rule)
    with pytest.raises(ValueError, match="weathers"):
        dagger.DaggerConfig(weathers=("foggy",))
    assert models.ROLE_WEATHERS["cloudy"] == ("cloudy",) and len(models.ROLE_WEATHERS["agnostic"]) == 3
    assert {models.WARM_STARTS[n] for n in ("theta_meta", "theta_base", "theta_maml")} == {"agnostic"}
    assert (models.WARM_STARTS["theta_c"], models.WARM_STARTS["theta_r"]) == ("cloudy", "rainy")
    dagger.DaggerConfig(weathers=("cloudy_region",))  # a mode's region is a weather DAgger records in


def test_the_specialists_train_in_their_regions_and_theta_r_starts_from_the_same_drivers_student():
    import dataclasses

    from colalib.learn import models

    p = get_preset("smoke")
    paper = dataclasses.replace(p, specialist_weathers="stationary")
    assert (models.rl_mode(p, "theta_c"), models.rl_mode(p, "theta_r")) == ("cloudy_region", "rainy_region")
    assert (models.rl_mode(paper, "theta_c"), models.rl_mode(paper, "theta_r")) == ("cloudy", "rainy")
    assert {models.rl_mode(p, n) for n in ("theta_meta", "theta_base", "theta_maml", "theta_aware")} == {
        "meta", "dynamic", "maml"}
    assert models.role_weathers(p, "cloudy") == ("cloudy_region",) and models.role_weathers(paper, "cloudy") == (
        "cloudy",)
    assert models.role_modes(p, "rainy") == ("rainy_region",) and models.role_modes(p, "agnostic") == (
        "cloudy", "rainy")
    assert models.role_weathers(p, "agnostic") == ("cloudy", "rainy", "dynamic")
    assert models.model_modes(p, "theta_c") == ("cloudy_region",) and models.model_modes(p, "theta_meta") == (
        "cloudy", "rainy")
    wet = {"name": "17 m/s, curves at 0.9 x wet grip", "target_speed": 17.0, "curve_accel": 3.97}
    experts = {"rainy": wet, "agnostic": {**wet, "name": "another name"}, "cloudy": {}, "aware": {}}
    assert models.warm_role(p, "theta_r", experts) == "agnostic"  # the same driver: its student on more states
    assert models.warm_role(p, "theta_r", {**experts, "agnostic": {**wet, "target_speed": 14.0}}) == "rainy"
    assert models.warm_role(p, "theta_r") == "rainy" and models.warm_role(p, "theta_c", experts) == "cloudy"
    assert models.warm_role(dataclasses.replace(p, teachers="one"), "theta_c") == "agnostic"
    # the budget follows the nominal role: theta_r from the mode-agnostic student keeps the expert-started budget
    assert models.rl_budget(p, "theta_r")[0] == p.expert_rl_steps
    with pytest.raises(ValueError, match="specialist_weathers"):
        dataclasses.replace(p, specialist_weathers="regional")


def test_record_round_records_only_the_configured_weathers_on_the_same_seeds(monkeypatch):
    from colalib.learn import dagger

    seen = []

    def fake_episode(preset, mode, seed, steps, *a, **k):
        seen.append((mode, seed))
        return {"obs": dagger.FramePairs.from_obs([np.zeros((6, 84, 84), np.uint8)]), "label": np.zeros(1, int),
                "following": np.zeros(1, bool), "return": 0.0, "length": 1, "collided": False}

    monkeypatch.setattr(dagger, "_episode", fake_episode)
    dagger.record_round(SMOKE, dagger.DaggerConfig(episodes_per_mode=2, hazard=0), 0, None, n_jobs=1)
    every = list(seen)
    seen.clear()
    dagger.record_round(SMOKE, dagger.DaggerConfig(episodes_per_mode=2, weathers=("rainy",), hazard=0), 0, None,
                        n_jobs=1)
    assert seen == [(m, s) for m, s in every if m == "rainy"] and len(seen) == 2


def test_the_experts_choice_is_computed_once_and_recomputed_when_its_inputs_change(tmp_path, monkeypatch):
    import dataclasses

    from colalib.sim import experts

    calls = []

    def fake_choose(preset, n_jobs=2, progress=True):
        calls.append(preset.expert_val_episodes)
        return ({"cloudy": {"name": "x", "target_speed": 17.0}},
                pd.DataFrame([{"role": "cloudy", "mean_return": 1.5, "chosen": True}]))

    monkeypatch.setattr(experts, "choose_experts", fake_choose)
    a, ta = experts.chosen_experts(SMOKE, tmp_path)
    b, tb = experts.chosen_experts(SMOKE, tmp_path)
    assert calls == [1] and a == b and ta.equals(tb)
    assert json.loads((tmp_path / "experts.json").read_text())["experts"] == a
    experts.chosen_experts(dataclasses.replace(SMOKE, eval_episodes=9), tmp_path)  # a field it does not read
    assert calls == [1]
    experts.chosen_experts(dataclasses.replace(SMOKE, expert_val_episodes=2), tmp_path)
    assert calls == [1, 2]


def test_the_headroom_probe_refuses_to_start_or_reuse_a_model_it_does_not_probe(tool):
    probe = tool("headroom_probe")
    with pytest.raises(SystemExit, match=r"not probed: \['theta_meta'\]"):
        probe.main(["--preset", "smoke", "--models", "theta_c", "--reuse", "theta_meta"])
    with pytest.raises(SystemExit, match=r"not probed: \['theta_r'\]"):
        probe.main(["--preset", "smoke", "--models", "theta_c", "--start", "theta_r=warmstart"])
