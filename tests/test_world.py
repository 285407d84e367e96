"""The world's mechanisms against hand computations (wet braking, the cornering limit, the traffic's speeds, a camera
that can be switched off), and the experts' choice and premise bars (``colalib.sim.experts``)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from colalib.pipeline.config import WORLDS, World, get_preset
from colalib.pipeline.seeding import cola_seeds, spawn_seeds
from colalib.report import premise
from colalib.sim import experts, weather
from colalib.sim.actions import nearest_action
from colalib.sim.env import DT, DynamicWeatherDriving
from colalib.sim.track import TRAVEL_LANE
from colalib.sim.vehicles import DRAG, MU_DRY, EgoVehicle, G


def _on_the_first_straight(env: DynamicWeatherDriving, speed: float) -> float:
    """Put the ego at the start of the loop's first straight (60 m) at ``speed``; its arc length there."""
    pos, heading, _ = env.track.pose_at(1.0, TRAVEL_LANE)
    env.ego.position, env.ego.heading, env.ego.speed = np.array(pos, dtype=float), heading, speed
    env.ego.on_state_update()
    return env.track.travel_coordinates(env.ego.position, env.ego.lane_index)[0]


@pytest.mark.parametrize("mode", ["cloudy", "rainy"])
def test_full_braking_stops_within_v2_over_2_mu_g(mode):
    """Full brake (8 m/s^2 demanded) from 12 m/s on a straight: the grip caps the deceleration at mu g, so the car
    stops after v^2 / (2 mu g) (+ v dt / 2 for the explicit Euler step) on a wet road; on a dry one the brake's
    8 m/s^2 plus drag is below the grip and sets the distance."""
    env = DynamicWeatherDriving(mode=mode, horizon=400, n_npc=0)
    env.reset(seed=0)
    v0 = 12.0
    s0 = _on_the_first_straight(env, v0)
    brake = nearest_action(-1.0, 0.0)
    steps = 0
    while env.ego.speed > 0 and steps < 200:
        env.step(brake)
        steps += 1
    travelled = env.track.travel_coordinates(env.ego.position, env.ego.lane_index)[0] - s0
    mu = env.grip()
    if mode == "rainy":
        assert mu == pytest.approx(WORLDS["premise"].mu_wet)
        assert travelled == pytest.approx(v0 ** 2 / (2 * mu * G) + v0 * DT / 2, abs=0.1)
    else:
        assert mu == MU_DRY and travelled < v0 ** 2 / (2 * 8.0) + v0 * DT  # the brake, not the grip, limits it
        assert travelled > v0 ** 2 / (2 * (8.0 + DRAG * v0)) - 0.1


def test_the_cornering_limit_caps_the_lateral_acceleration_at_mu_g():
    """A full-steer demand at 14 m/s: v x yaw rate would be far above the grip, so the car slides and turns at
    exactly mu g / v (the bicycle's yaw rate v sin(beta) / (L / 2) otherwise)."""
    for mu in (MU_DRY, WORLDS["premise"].mu_wet):
        car = EgoVehicle(None, np.zeros(2), 0.0, speed=14.0)
        car.mu, car.control = mu, np.array([0.0, 1.0])
        heading0 = car.heading
        car.step(DT)
        assert car.sliding
        assert (car.heading - heading0) / DT == pytest.approx(mu * G / 14.0, rel=1e-12)
    slow = EgoVehicle(None, np.zeros(2), 0.0, speed=3.0)
    slow.control = np.array([0.0, 0.1])
    slow.step(DT)
    beta = np.arctan(0.5 * np.tan(0.1 * 0.35))
    assert not slow.sliding and slow.heading / DT == pytest.approx(3.0 * np.sin(beta) / (slow.LENGTH / 2))


def test_the_world_sets_the_traffic_speeds_and_the_wet_grip():
    for name, world in WORLDS.items():
        env = DynamicWeatherDriving(mode="rainy", horizon=50, n_npc=6, world=name)
        for seed in range(5):
            env.reset(seed=seed)
            cars = [v for v in env.road.vehicles if v is not env.ego]
            lo, hi = world.traffic_mps
            assert len(cars) == 6 and all(lo <= c.target_speed <= hi and lo <= c.speed <= hi for c in cars)
        assert env.grip() == pytest.approx(MU_DRY - (MU_DRY - world.mu_wet) * weather.wetness(weather.Z_RAINY))
    with pytest.raises(ValueError, match="unknown world 'dry'"):
        DynamicWeatherDriving(world="dry")
    with pytest.raises(ValueError, match="unknown world"):
        get_preset("default").__class__(**{**get_preset("smoke").to_dict(), "world": "dry"})
    assert isinstance(WORLDS["capped"], World) and WORLDS["capped"].traffic_mps == (6.0, 10.0)


def test_a_world_with_an_unknown_wetness_model_fails_when_the_env_is_built(monkeypatch):
    import colalib.sim.env as env_module

    monkeypatch.setitem(env_module.WORLDS, "soaked", World(traffic_mps=(12.0, 18.0), wetness="soaked"))
    with pytest.raises(ValueError, match="world 'soaked' has wetness model 'soaked'; use one of"):
        DynamicWeatherDriving(world="soaked")


def test_without_the_camera_the_episode_is_the_same():
    """``observe=False`` renders nothing (black observations) and changes no step of the dynamics or the reward."""
    from colalib.sim.drivers import LaneFollower

    runs = []
    for observe in (True, False):
        env = DynamicWeatherDriving(mode="dynamic", horizon=150, n_npc=6, observe=observe)
        obs, _ = env.reset(seed=3)
        driver = LaneFollower(15.0)
        driver.reset(3, env)
        infos = []
        for _ in range(150):
            obs, r, done, _, info = env.step(driver.action(env))
            infos.append((r, info["speed"], info["lateral"], info["collided"]))
            if done:
                break
        runs.append((infos, obs))
    assert runs[0][0] == runs[1][0]
    assert not runs[1][1].any() and runs[0][1].any()


def test_a_grip_aware_curve_limit_follows_the_true_grip():
    """``curve_grip`` plans with curve_grip x mu(z(t)) g: in cloudy weather it equals the fixed rule at that share of
    the dry grip, in rain the one at that share of the wet grip."""
    from colalib.sim.drivers import LaneFollower

    for mode in ("cloudy", "rainy"):
        env = DynamicWeatherDriving(mode=mode, horizon=300, n_npc=0)
        env.reset(seed=4)
        aware = LaneFollower(20.0, curve_grip=0.9)
        fixed = LaneFollower(20.0, curve_accel=0.9 * env.grip() * G)
        for _ in range(300):
            assert aware.command(env) == pytest.approx(fixed.command(env), abs=1e-12)
            env.step(aware.action(env))
    with pytest.raises(ValueError, match="curve_grip=1.5"):
        LaneFollower(10.0, curve_grip=1.5)


def test_the_family_and_the_roles():
    assert len(experts.family("cloudy", "premise")) == len(experts.TARGETS_MPS) * len(experts.GRIP_SHARES)
    agnostic = experts.family("agnostic", "premise")
    assert len(agnostic) == 2 * len(experts.family("rainy", "premise"))
    wet = experts.family("rainy", "premise")[0]
    assert wet["curve_accel"] == pytest.approx(experts.GRIP_SHARES[0] * WORLDS["premise"].mu_wet * G, abs=1e-4)
    assert all("curve_grip" in s for s in experts.family("aware", "premise"))
    with pytest.raises(ValueError, match="unknown expert role"):
        experts.family("sunny", "premise")


def test_the_experts_are_chosen_on_validation_seeds_only(monkeypatch):
    """Every episode of the choice runs on the validation stream, disjoint from the premise seeds and every
    evaluation stream; each role keeps the setting of the best mean return (here: the highest target speed)."""
    preset = get_preset("default")
    seen = []

    def fake_drive(preset, weather, agent, seeds, n_jobs, progress, name):
        seen.extend(seeds)
        return pd.DataFrame({"seed": seeds, "reward": agent.target_speed + 0.0 * np.arange(len(seeds)),
                             "collided": False, "mean_speed": 1.0})

    monkeypatch.setattr(experts, "_drive", fake_drive)
    chosen, table = experts.choose_experts(preset)
    assert set(seen) == set(experts.validation_seeds(preset))
    evaluation = (set(experts.premise_seeds(preset, preset.premise_episodes)) | set(cola_seeds(preset))
                  | set(spawn_seeds(preset.seed, preset.eval_episodes, 7)) | set(spawn_seeds(preset.seed, 30, 1)))
    assert not set(seen) & evaluation
    assert {r: s["target_speed"] for r, s in chosen.items()} == {r: max(experts.TARGETS_MPS) for r in experts.ROLES}
    assert table.groupby("role")["chosen"].sum().eq(1).all()


def _episodes(cells: dict) -> pd.DataFrame:
    rows = [{"expert": e, "weather": w, "seed": i, "reward": r, "collided": c, "mean_speed": v}
            for (e, w), eps in cells.items() for i, (r, c, v) in enumerate(eps)]
    return pd.DataFrame(rows)


def test_premise_bars_by_hand():
    cells = {("cloudy", "cloudy"): [(200.0, False, 1.3), (220.0, False, 1.3)],
             ("cloudy", "rainy"): [(-900.0, True, 1.2), (150.0, False, 1.1)],
             ("rainy", "cloudy"): [(140.0, False, 1.1), (168.0, False, 1.1)],
             ("rainy", "rainy"): [(150.0, False, 1.1), (150.0, False, 1.1)],
             ("aware", "dynamic"): [(180.0, False, 1.2), (190.0, False, 1.2)],
             ("agnostic", "dynamic"): [(150.0, False, 1.1), (160.0, False, 1.1)],
             ("switch", "dynamic"): [(170.0, False, 1.2), (172.0, False, 1.2)]}
    bars = premise.premise_bars(_episodes(cells)).set_index("comparison")
    label = bars.loc["switch of the cloudy and rain experts by the true label - mode-agnostic expert, dynamic: return "
                     "(paired)"]
    assert (label["value"], label["ci_lo"], label["ci_hi"]) == (16.0, 12.0, 20.0) and label["met"]
    assert bars.loc["cloudy expert in rain: crash rate", "value"] == 0.5
    assert bars.loc["cloudy expert in rain: crash rate", "met"]
    assert bars.loc["rain expert in cloudy: return / cloudy expert's (paired)", "value"] == pytest.approx(154 / 210)
    assert bars.loc["mode-aware / mode-agnostic expert, dynamic: return (paired)", "value"] == pytest.approx(370 / 310)
    diff = bars.loc["mode-aware - mode-agnostic expert, dynamic: return (paired)"]
    assert diff["value"] == 30.0 and diff["ci_lo"] == 30.0 and diff["met"]
    assert bars.loc["mean speed V: cloudy expert in cloudy / rain expert in rain (paired seeds)",
                    "value"] == pytest.approx(1.3 / 1.1)
    assert bars["met"].all()
    table = premise.premise_table(_episodes(cells)).set_index(["expert", "weather"])
    assert table.loc[("cloudy", "rainy"), "crash_rate"] == 0.5 and table.loc[("cloudy", "rainy"), "return"] == -375


def test_paired_ratio_against_a_loop_over_the_same_resamples():
    from colalib.report import stats

    rng = np.random.default_rng(5)
    a, b = rng.normal(10, 2, 30), rng.normal(8, 2, 30)
    got = stats.paired_ratio(a, b, n_boot=500, seed=3)
    idx = np.random.default_rng(3).integers(0, 30, size=(500, 30))
    ratios = [a[i].mean() / b[i].mean() for i in idx]
    assert got["ratio"] == pytest.approx(a.mean() / b.mean(), rel=1e-12)
    assert (got["ci_lo"], got["ci_hi"]) == pytest.approx(tuple(np.quantile(ratios, [0.025, 0.975])), rel=1e-9)
    with pytest.raises(ValueError, match="paired samples"):
        stats.paired_ratio([1.0], [1.0, 2.0])


def test_the_label_switch_acts_as_the_driver_of_the_true_label():
    from colalib.sim.agent import ConstantAgent
    from colalib.sim.switch import LabelSwitch

    env = DynamicWeatherDriving(mode="dynamic", horizon=40)
    switch = LabelSwitch(ConstantAgent(3), ConstantAgent(7))
    obs, info = env.reset(seed=5)
    switch.reset(5, env)
    assert [switch.act(obs, {**info, "label": lab}) for lab in (0, 1, 1, 0)] == [3, 7, 7, 3]
    with pytest.raises(ValueError, match="reads the true label"):
        switch.act(obs)


def test_the_worlds_wetness_model_sets_the_grip_and_the_critics_wetness():
    """At W(t)'s cloudy-labelled (67, 27, 17): the rain model's road is wet (0.676 by hand), the mode model's dry."""
    from colalib.sim.drivers import PRIVILEGED_FEATURES, privileged_state

    z = (67.0, 27.0, 17.0)
    for name, wet in (("premise", 0.676), ("label_grip", 0.0)):
        env = DynamicWeatherDriving(mode=z, horizon=20, n_npc=0, observe=False, world=name)
        env.reset(seed=0)
        assert env.wetness() == pytest.approx(wet) and weather.label(z) == 0
        assert env.grip() == pytest.approx(MU_DRY - (MU_DRY - WORLDS[name].mu_wet) * wet)
        assert privileged_state(env)[PRIVILEGED_FEATURES.index("wetness")] == pytest.approx(wet)


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_the_mode_region_grid_holds_the_weathers_of_the_schedule(tool, world):
    probe = tool("mode_region_probe")
    rows = probe.grid(world)
    assert len({tuple(r["z"]) for r in rows}) == len(rows)  # each weather once
    assert {r["label"] for r in rows} == {0, 1}
    for r in rows:
        assert r["z"] == weather.z_of(r["W"], r["d"]).tolist()
        assert r["label"] == weather.label(r["z"]) and r["wetness"] == weather.wetness(r["z"], WORLDS[world].wetness)


@pytest.mark.parametrize("region", list(weather.REGIONS))
def test_a_region_env_holds_one_weather_of_its_label_per_episode(region):
    env = DynamicWeatherDriving(mode=region, horizon=30, observe=False)
    seen = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        z0 = env.z_at(0)
        for _ in range(5):
            _, _, done, _, info = env.step(0)
        np.testing.assert_array_equal(env.z_at(env.t), z0)  # stationary within the episode
        assert info["label"] == weather.REGIONS[region] and env.grip() == pytest.approx(
            MU_DRY - (MU_DRY - env.mu_wet) * weather.wetness(z0, WORLDS[env.world].wetness))
        seen.add(tuple(z0))
    assert len(seen) > 2  # the weathers differ between episodes
    _, info = env.reset(seed=4)
    z4 = env.z_at(0)
    env.reset(seed=4)
    np.testing.assert_array_equal(env.z_at(0), z4)  # a function of the seed
    with pytest.raises(ValueError, match="rainy_region"):
        DynamicWeatherDriving(mode="rain_region")


def test_the_mode_region_probe_goes_on_from_its_own_file_only(tool, tmp_path):
    import argparse
    import json

    probe = tool("mode_region_probe")
    preset = get_preset("smoke")
    args = argparse.Namespace(seeds=4, learned=["theta_c"])
    path = tmp_path / "mode_region_smoke.json"
    assert probe.resumed(path, preset, args) == ([], {})
    kept = {"cells": [{"policy": "theta_c", "z": [0.0, 0.0, 0.0]}], "crashes": {"switch": []},
            "provenance": {"params": {"preset": "smoke", "seeds": 4, "learned": ["theta_c"]}}}
    path.write_text(json.dumps(kept))
    assert probe.resumed(path, preset, args) == (kept["cells"], kept["crashes"])
    with pytest.raises(SystemExit, match="holds another probe"):
        probe.resumed(path, preset, argparse.Namespace(seeds=30, learned=["theta_c"]))
