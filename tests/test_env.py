"""The driving env: API, rewards, determinism, cloning, bad input, and that the mode matters."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from highway_env.road.road import Road, RoadNetwork

import colalib
from colalib.sim import weather
from colalib.sim.actions import ACTION_NAMES, ACTIONS, nearest_action
from colalib.sim.drivers import FAST_MPS, SLOW_MPS, LaneFollower, run_episode
from colalib.sim.env import DynamicWeatherDriving
from colalib.sim.reward import f_cp, f_dts, f_smr
from colalib.sim.track import N_LANES, get_track


def make(**kw):
    kw.setdefault("horizon", 100)
    return DynamicWeatherDriving(**kw)


# -- rewards -------------------------------------------------------------------------------------------
def test_f_smr_pieces():
    assert f_smr(-0.1) == -0.005
    assert f_smr(0.0) == 0.0
    assert f_smr(3.0) == pytest.approx(1.0)
    assert f_smr(30.0) == pytest.approx(100.0)
    assert f_smr(40.0) == pytest.approx(50.0)
    assert f_smr(50.0) == pytest.approx(0.0)
    assert f_smr(60.0) == pytest.approx(-200.0)


def test_f_cp():
    assert f_cp(1200, 1200, 0) == pytest.approx(0.0)
    assert f_cp(1200, 1200, 10) == pytest.approx(-1.0)
    assert f_cp(300, 1200, 5) == pytest.approx(-100 - 900 - 0.5)


def test_f_dts():
    assert f_dts(0) == pytest.approx(-0.005 * 1e-7)
    assert f_dts(16) == pytest.approx(-0.005 * 1e-7 * np.exp(16))
    assert f_dts(100) == pytest.approx(-0.25)
    assert f_dts(0, "printed") == f_dts(10**6, "printed") == pytest.approx(-0.25)
    with pytest.raises(ValueError, match="dts_formula"):
        f_dts(1, "other")


def test_terminal_reward_adds_terms():
    env = make(mode="cloudy", horizon=400)
    env.reset(seed=5)
    sharp_left = ACTION_NAMES.index("Sharp Left")
    total_smr = 0.0
    for _ in range(400):
        _, r, terminated, truncated, info = env.step(sharp_left)
        assert not truncated
        if terminated:
            break
        total_smr += r
        assert r == pytest.approx(f_smr(info["speed"]))
    assert terminated and info["collided"] and info["off_road"]
    expected = f_smr(info["speed"]) + f_cp(info["t"], 400, info["n_out"]) + f_dts(info["n_slow"])
    assert r == pytest.approx(expected)
    assert info["f_cp"] < -100


def test_horizon_ends_episode_with_completion_bonus():
    env = make(mode="cloudy", horizon=30)
    env.reset(seed=1)
    driver = LaneFollower(SLOW_MPS)
    for t in range(30):
        _, r, terminated, _, info = env.step(driver.action(env))
        assert terminated == (t == 29)
    assert info["f_cp"] == pytest.approx(-0.1 * info["n_out"]) and not info["collided"]


# -- API ------------------------------------------------------------------------------------------------
def test_registered_and_checker():
    env = gym.make(colalib.ENV_ID, horizon=40)
    assert env.observation_space.shape == (6, 84, 84)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(gym.make(colalib.ENV_ID, horizon=40, render_mode="rgb_array", render_size=96).unwrapped)


def test_action_table():
    assert ACTIONS.shape == (18, 2) and len(ACTION_NAMES) == 18
    np.testing.assert_array_equal(ACTIONS[1], [0.0, -0.5])  # Turn Left
    np.testing.assert_array_equal(ACTIONS[10], [0.75, 1.0])  # Sharp Right
    np.testing.assert_array_equal(ACTIONS[17], [-1.0, 0.0])  # Emergency Brake
    assert nearest_action(1.0, 0.0) == 3 and nearest_action(-1.0, 0.0) == 17


def test_observation_and_info():
    env = make(mode="dynamic")
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.uint8 and obs.shape == (6, 84, 84)
    np.testing.assert_array_equal(obs[:3], obs[3:])  # previous == current at reset
    obs, _, _, _, info = env.step(3)
    for key in ("z", "label", "speed", "speed_mps", "out_of_lane", "collided", "t"):
        assert key in info
    assert info["t"] == 1 and info["label"] == weather.label(info["z"])
    np.testing.assert_allclose(info["z"], weather.mode_at(0.05, info["w0"], 1.0))
    assert info["speed"] == pytest.approx(0.1 * info["speed_mps"])


def test_weather_changes_the_image_not_the_state():
    frames = {}
    for mode in ("cloudy", "rainy"):
        env = make(mode=mode)
        env.reset(seed=2)
        for _ in range(5):
            _, _, _, _, info = env.step(9)
        frames[mode] = env.last_frame.astype(float)
        assert info["z"].tolist() == (weather.Z_CLOUDY if mode == "cloudy" else weather.Z_RAINY).tolist()
    assert np.abs(frames["cloudy"] - frames["rainy"]).mean() > 10


def test_seeded_determinism():
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 18, 80)
    runs = []
    for _ in range(2):
        env = make(mode="dynamic", horizon=80)
        obs, _ = env.reset(seed=123)
        out = [obs]
        rewards = []
        for a in actions:
            obs, r, terminated, _, _ = env.step(int(a))
            out.append(obs)
            rewards.append(r)
            if terminated:
                break
        runs.append((np.stack(out), np.array(rewards)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    other, _ = make(mode="dynamic").reset(seed=124)
    assert not np.array_equal(other, runs[0][0][0])


def test_clone_is_independent_and_faithful():
    env = make(mode="dynamic", horizon=200)
    twin = make(mode="dynamic", horizon=200)
    env.reset(seed=9)
    twin.reset(seed=9)
    driver = LaneFollower(SLOW_MPS)
    for _ in range(20):
        a = driver.action(env)
        env.step(a)
        twin.step(a)
    clone = env.clone()
    assert clone.track is env.track and clone.road is not env.road and clone.ego is not env.ego
    future = []
    for _ in range(30):  # stepping the clone must not move the original
        obs, r, *_ = clone.step(driver.action(clone))
        future.append((obs, r))
    np.testing.assert_array_equal(env.ego.position, twin.ego.position)
    for obs_c, r_c in future:  # and the original then has exactly the clone's future
        a = driver.action(env)
        obs, r, *_ = env.step(a)
        obs_t, r_t, *_ = twin.step(a)
        np.testing.assert_array_equal(obs, obs_t)
        np.testing.assert_array_equal(obs, obs_c)
        assert r == r_c == r_t


# -- bad input ------------------------------------------------------------------------------------------
def test_bad_actions():
    env = make()
    env.reset(seed=0)
    for bad in (18, -1, 1.5, "3", True, np.array([1, 2])):
        with pytest.raises(ValueError, match="action must be an integer in 0..17"):
            env.step(bad)
    env.step(np.int64(4))  # numpy integers are fine


def test_step_before_reset_and_after_end():
    with pytest.raises(RuntimeError, match="before reset"):
        make().step(0)
    env = make(horizon=1)
    env.reset(seed=0)
    env.step(0)
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step(0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mode": "foggy"}, "unknown weather mode 'foggy'"),
        ({"mode": [1, 2]}, "fixed mode"),
        ({"horizon": 0}, "horizon H must be an integer >= 1"),
        ({"horizon": 2.5}, "horizon H"),
        ({"delta_t": 0}, "delta_t"),
        ({"n_npc": -1}, "n_npc"),
        ({"dts_formula": "x"}, "dts_formula"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DynamicWeatherDriving(**kwargs)


# -- track ----------------------------------------------------------------------------------------------
def test_fast_lane_lookup_equals_highway_env():
    """LoopNetwork's tabled lookup vs RoadNetwork's full search: both score candidate lanes with the same lane
    methods (the track's own lanes), so the answer is the same lane index on any CPU; the table only skips lanes
    that cannot win."""
    track = get_track()
    rng = np.random.default_rng(0)
    lo, hi = track.map_to_world_bounds(10.0)
    for _ in range(500):
        p, h = rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)
        assert track.network.get_closest_lane_index(p, h) == RoadNetwork.get_closest_lane_index(track.network, p, h)
    for _ in range(500):  # where the cars are: on and near the road, any heading
        p, h0, _ = track.pose_at(rng.uniform(0.0, track.length), int(rng.integers(N_LANES)))
        p, h = p + rng.normal(0.0, 3.0, 2), h0 + rng.normal(0.0, 0.5)
        assert track.network.get_closest_lane_index(p, h) == RoadNetwork.get_closest_lane_index(track.network, p, h)


def test_loop_arcs_equal_highway_env_circular_lanes():
    """LoopArc's scalar math vs CircularLane's numpy: the same formulas, but numpy's vectorised norm/arctan2 and
    the math module's scalar ones may round differently in the last bit on some CPUs (seen on one with AVX-512),
    so the two code paths are compared to 1e-12 relative (a wrong formula is off by far more)."""
    from highway_env.road.lane import CircularLane

    from colalib.sim.road import LoopArc

    arcs = [lane for lane in get_track().network.lanes_list() if isinstance(lane, CircularLane)]
    assert arcs and all(isinstance(lane, LoopArc) for lane in arcs)
    rng = np.random.default_rng(0)
    for lane in arcs:
        points = lane.center + rng.normal(0.0, 1.5 * lane.radius, (2000, 2))  # on, near and far from the arc
        np.testing.assert_allclose([lane.local_coordinates(p) for p in points],
                                   [CircularLane.local_coordinates(lane, p) for p in points], rtol=1e-12, atol=1e-12)
        sr = list(zip(rng.uniform(-20.0, lane.length + 20.0, 2000), rng.normal(0.0, 4.0, 2000)))
        np.testing.assert_allclose([lane.position(s, r) for s, r in sr],
                                   [CircularLane.position(lane, s, r) for s, r in sr], rtol=1e-12, atol=1e-12)


def test_weather_table_equals_the_schedule():
    """The per-episode table is weather.mode_at on a vector of times, the schedule the same function on one time:
    one code path (only exactly rounded IEEE operations: *, /, floor, mod, abs, clip), so equal to the bit."""
    env = make(horizon=300, delta_t=0.7)
    for w0 in (-150.0, -20.5, 99.9):
        env.reset(seed=1, options={"w0": w0})
        for t in range(env.horizon + 4):  # the table's steps, then past its end
            np.testing.assert_array_equal(env.z_at(t), weather.mode_at(t * 0.05, w0, 0.7))
        z = env.z_at(5)
        z[:] = -1.0  # a copy: the caller cannot change the schedule
        np.testing.assert_array_equal(env.z_at(5), weather.mode_at(5 * 0.05, w0, 0.7))


def test_traffic_cars_drive_as_highway_env_idm(monkeypatch):
    """TrafficVehicle's act / steering_control (scalar clips) vs highway-env's: every car's state after every step
    is the same (10 cars, so they follow, brake and crash). Equal to the bit on any CPU: a clip returns one of its
    inputs (no rounding), and every other operation is the same call in both."""
    from highway_env.vehicle.behavior import IDMVehicle

    from colalib.sim.vehicles import TrafficVehicle

    def record():
        env = DynamicWeatherDriving(mode="dynamic", horizon=400, n_npc=10)
        driver, states = LaneFollower(), []
        for seed in range(2):
            env.reset(seed=seed)
            done = False
            while not done:
                _, _, done, _, _ = env.step(driver.action(env))
                states.append([(*v.position, v.heading, v.speed, v.crashed) for v in env.road.vehicles])
        return states

    monkeypatch.setattr(TrafficVehicle, "GAP", "stock")  # the gap along the lanes is tested below
    ours = record()
    monkeypatch.setattr(TrafficVehicle, "act", IDMVehicle.act)
    monkeypatch.setattr(TrafficVehicle, "steering_control", IDMVehicle.steering_control)
    stock = record()
    assert len(ours) > 400 and ours == stock


def test_idm_gap_along_the_lanes_equals_stock_on_one_lane_and_unfreezes_the_arc_ends(monkeypatch):
    """TrafficVehicle.idm_acceleration is the stock IDM formula: given the stock distance it returns the stock
    acceleration (every car, every step of recorded traffic). With ``GAP = "along_lanes"`` the distance is the
    along-the-lanes one, so the two differ only where the car ahead is on another segment. On the default preset's
    6th rainy gate episode (teacher driving) stock IDM freezes a car at an arc's end with no car within 30 m ahead
    for 100+ steps; along the lanes no car stands still with an empty road ahead."""
    from highway_env.vehicle.behavior import IDMVehicle

    from colalib.learn import dagger, models
    from colalib.pipeline.config import get_preset
    from colalib.sim.env import make_env
    from colalib.sim.vehicles import TrafficVehicle

    env = DynamicWeatherDriving(mode="dynamic", horizon=300, n_npc=10, world="capped")
    env.reset(seed=0)
    driver, compared, other_segment = LaneFollower(), 0, 0
    done = False
    while not done:
        for v in env.road.vehicles:
            if not isinstance(v, TrafficVehicle):
                continue
            front, _ = env.road.neighbour_vehicles(v, v.lane_index)
            stock = IDMVehicle.acceleration(v, v, front)
            ours = v.idm_acceleration(front, v.lane_distance_to(front) if front is not None else np.inf)
            assert ours == pytest.approx(stock, rel=1e-12, abs=1e-12)
            compared += front is not None
            if front is not None:
                _, along = env.road.front_gap(v, v.lane_index)
                if env.track.segment_of(front.lane_index) != env.track.segment_of(v.lane_index):
                    other_segment += 1
                else:
                    assert along == pytest.approx(v.lane_distance_to(front), abs=1e-9)
        _, _, done, _, _ = env.step(driver.action(env))
    assert compared > 1000 and other_segment > 50, (compared, other_segment)

    preset = dataclasses.replace(get_preset("default"), world="capped")  # the world the scene was recorded in
    seed = models.validation_seeds(preset, preset.gate_episodes)[5]

    def longest_freeze(gap):
        monkeypatch.setattr(TrafficVehicle, "GAP", gap)
        env = make_env(preset, "rainy", horizon=450)
        teacher = dagger.default_teacher()  # the teacher the scene was recorded with
        obs, info = env.reset(seed=seed)
        teacher.reset(seed, env)
        u = env.unwrapped
        still = {}
        longest, done = 0, False
        while not done:
            for k, v in enumerate(u.road.vehicles):
                if v is u.ego:
                    continue
                front, ahead = u.road.front_gap(v, v.lane_index)
                empty = front is None or ahead > 30.0
                still[k] = still.get(k, 0) + 1 if v.speed < 0.1 and empty else 0
                longest = max(longest, still[k])
            obs, _, done, _, info = env.step(teacher.act(obs, info))
        return longest

    assert longest_freeze("stock") > 50
    assert longest_freeze("along_lanes") == 0


def test_following_is_when_the_car_ahead_lowers_the_speed_command():
    """``LaneFollower.following`` (the DAgger loss weight's flag) is True exactly when the throttle command is below
    the free-road command for the driver's target speed; never on an empty road."""
    from colalib.sim.vehicles import A_MAX, DRAG

    driver = LaneFollower(10.0)
    for n_npc, expect_some in ((0, False), (10, True)):
        env = DynamicWeatherDriving(mode="cloudy", horizon=1200, n_npc=n_npc, world="capped")
        env.reset(seed=1)  # a seed in which the driver catches up with cars that then slow it
        flags, done = [], False
        while not done:
            throttle, _ = driver.command(env)
            free = float(np.clip(DRAG * 10.0 / A_MAX + 0.5 * (10.0 - env.ego.speed), -1, 1))
            flags.append(driver.following(env))
            if flags[-1]:
                assert throttle < free
            else:
                assert throttle == free
            _, _, done, _, _ = env.step(driver.action(env))
        assert any(flags) == expect_some


def test_feed_forward_cruise_settles_at_the_target_speed_in_every_weather():
    """cruise_gain = 0 (the DAgger teacher): on a free road the throttle is DRAG * v / A_MAX, the same in every
    state, and the car's dynamics bring it to the target speed, in rain as in cloud."""
    from colalib.sim.vehicles import A_MAX, DRAG

    driver = LaneFollower(10.0, cruise_gain=0.0)
    for mode in ("cloudy", "rainy"):
        env = DynamicWeatherDriving(mode=mode, horizon=500, n_npc=0)
        env.reset(seed=1)
        for _ in range(500):
            assert driver.command(env)[0] == DRAG * 10.0 / A_MAX
            env.step(driver.action(env))
        assert abs(env.ego.speed - 10.0) < 0.2, (mode, env.ego.speed)


def test_one_sided_feedback_adds_throttle_only_below_the_band_on_a_free_road():
    """``LaneFollower.up_gain``: on a free road the throttle is the feed-forward plus up_gain x (target - band - v)
    while slower than target - band, and the feed-forward alone above it (never less: no braking)."""
    from colalib.sim.vehicles import A_MAX, DRAG

    driver = LaneFollower(13.0, cruise_gain=0.0, up_gain=0.5, up_band=1.0, dither=True)
    env = DynamicWeatherDriving(mode="cloudy", horizon=600, n_npc=0)
    env.reset(seed=1)
    driver.reset(1, env)
    seen_below = seen_above = False
    for _ in range(600):
        v, ff = env.ego.speed, DRAG * 13.0 / A_MAX
        want = min(ff + 0.5 * max(0.0, 12.0 - v), 1.0)
        assert driver.command(env)[0] == pytest.approx(want, abs=1e-12)
        seen_below |= v < 12.0
        seen_above |= v > 12.0
        env.step(driver.action(env))
    assert seen_below and seen_above
    with pytest.raises(ValueError, match="up_gain=-1"):
        LaneFollower(13.0, up_gain=-1.0)


def test_curve_limit_is_a_braking_profile_into_each_arc_ahead():
    """``LaneFollower.curve_accel``: on a free road the target is min(target_speed, min over the arcs starting
    within v^2 / (2 b) + 0.5 v ahead (or under the car) of sqrt(curve_accel R + 2 b max(d - 0.5 v, 0))), reached
    with ``FOLLOW_GAIN``, computed here from the track's segments; with no arc in the preview the command is the
    plain one; it keeps the car on the road in rain, where the same driver without it drifts off."""
    from highway_env.road.lane import CircularLane

    from colalib.pipeline.config import WORLDS
    from colalib.sim.drivers import FOLLOW_GAIN
    from colalib.sim.track import TRAVEL_LANE
    from colalib.sim.vehicles import A_MAX, DRAG

    driver = LaneFollower(13.0, cruise_gain=0.0, up_gain=0.5, curve_accel=4.0, curve_brake=2.0)  # the teacher's
    plain = LaneFollower(13.0, cruise_gain=0.0, up_gain=0.5)
    env = DynamicWeatherDriving(mode="rainy", horizon=800, n_npc=0)
    env.reset(seed=1)
    driver.reset(1, env)
    plain.reset(1, env)
    track, limited, free = env.track, 0, 0
    for _ in range(800):
        v = env.ego.speed
        s = track.travel_coordinates(env.ego.position, env.ego.lane_index)[0]
        allowed = [np.sqrt(4.0 * seg.lanes[TRAVEL_LANE].radius + 4.0 * max(seg.s0 + shift - s - 0.5 * v, 0.0))
                   for seg in track.segments for shift in (0.0, track.length)
                   if isinstance(seg.lanes[TRAVEL_LANE], CircularLane) and seg.s0 + seg.length + shift > s
                   and seg.s0 + shift < s + v * v / 4.0 + 0.5 * v]
        v_c = min(allowed, default=np.inf)
        if v_c < 13.0:
            want = float(np.clip(DRAG * v_c / A_MAX + FOLLOW_GAIN * (v_c - v), -1.0, 1.0))
            assert driver.command(env)[0] == pytest.approx(want, abs=1e-12)
            limited += 1
        else:
            assert driver.command(env) == plain.command(env)
            free += 1
        assert not env.step(driver.action(env))[4]["collided"], env.t
    assert limited > 50 and free > 20  # at 13 m/s the preview (48 m) spans most straights
    assert 4.0 < WORLDS["premise"].mu_wet * 9.81
    env.reset(seed=1)  # the same episode without the limit slides off a wet arc
    plain = LaneFollower(13.0, cruise_gain=0.0, up_gain=0.5)
    plain.reset(1, env)
    assert any(env.step(plain.action(env))[4]["collided"] for _ in range(800))
    with pytest.raises(ValueError, match="curve_accel=-1"):
        LaneFollower(13.0, curve_accel=-1.0)


def test_dither_rounds_the_throttle_so_its_mean_is_the_command():
    """``LaneFollower.dither``: a straight command between two throttle levels (0.55 between Bear Forward 0.5 and
    Accelerate Forward 0.75) is the upper one with probability (0.55 - 0.5) / 0.25 = 0.2 and the lower one
    otherwise; a command on a level, a brake and a command above the column's top level are never dithered; the
    draws repeat with the seed; without dither the nearest action comes back."""
    from colalib.sim.actions import ACTION_NAMES, nearest_action

    names = {name: i for i, name in enumerate(ACTION_NAMES)}
    driver = LaneFollower(11.0, cruise_gain=0.0, dither=True)
    with pytest.raises(RuntimeError, match="reset"):
        driver._discrete(0.55, 0.0)
    driver.seed_dither(3)
    draws = np.array([driver._discrete(0.55, 0.0) for _ in range(20_000)])
    assert set(np.unique(draws)) == {names["Bear Forward"], names["Accelerate Forward"]}
    share = float(np.mean(draws == names["Accelerate Forward"]))
    assert abs(share - 0.2) < 4 * np.sqrt(0.2 * 0.8 / len(draws)), share
    driver.seed_dither(3)
    assert [driver._discrete(0.55, 0.0) for _ in range(50)] == draws[:50].tolist()
    for throttle, steer in ((0.5, 0.0), (-0.3, 0.0), (-1.0, 0.4), (0.9, 0.5), (0.55, -0.5)):
        assert all(driver._discrete(throttle, steer) == nearest_action(throttle, steer) for _ in range(200))
    assert LaneFollower(11.0, cruise_gain=0.0)._discrete(0.55, 0.0) == names["Bear Forward"]


def test_fast_neighbour_search_equals_highway_env():
    """LoopRoad.neighbour_vehicles vs the stock Road method on recorded traffic, for every car and every lane of
    its segment (10 IDM cars, so cars meet on shared and connected lanes). Both project the cars with the same lane
    methods and compare the same numbers, so the same vehicles come back on any CPU."""
    env = DynamicWeatherDriving(mode="rainy", horizon=300, n_npc=10)
    driver, checked, with_front = LaneFollower(), 0, 0
    for seed in range(2):
        env.reset(seed=seed)
        done = False
        while not done:
            for v in env.road.vehicles:
                a, b, _ = v.lane_index
                for lane_index in {*((a, b, i) for i in range(N_LANES)), getattr(v, "target_lane_index", None)}:
                    if lane_index is None:
                        continue
                    ours = env.road.neighbour_vehicles(v, lane_index)
                    stock = Road.neighbour_vehicles(env.road, v, lane_index)
                    assert ours[0] is stock[0] and ours[1] is stock[1]
                    checked += 1
                    with_front += ours[0] is not None
            _, _, done, _, _ = env.step(driver.action(env))
    assert checked > 5000 and with_front > 1000


def test_gap_ahead_is_the_distance_along_the_loop():
    """drivers.gap_ahead on recorded traffic (10 IDM cars, the teacher driving) against an independent reference:
    both cars' arc lengths along the loop's travel lanes (each projected onto its own segment's travel lane, plus
    the travel-lane lengths of the segments before it), their difference modulo the loop's length, minus a car
    length. Many steps have the car ahead on the next
    segment, where the old projection onto the ego's own lane wrapped round an arc's circle (a car past the end came
    out 100+ m behind, and the teacher braked for it): the test counts them, and that projection's error there."""
    from colalib.sim.drivers import gap_ahead
    from colalib.sim.track import TRAVEL_LANE

    env = DynamicWeatherDriving(mode="cloudy", horizon=600, n_npc=10, world="capped")
    travel = [seg.lanes[TRAVEL_LANE] for seg in env.track.segments]
    start = np.concatenate([[0.0], np.cumsum([lane.length for lane in travel])])  # along the travel lane

    def along(vehicle):  # arc length along the travel lanes of the loop
        k = env.track.segment_of(vehicle.lane_index)
        return start[k] + travel[k].local_coordinates(vehicle.position)[0]

    driver, checked, next_segment, wrapped = LaneFollower(), 0, 0, 0
    for seed in range(2):
        env.reset(seed=seed)
        done = False
        while not done:
            ego, track = env.ego, env.track
            front, gap = gap_ahead(env)
            if front is not None:
                ref = (along(front) - along(ego)) % start[-1] - ego.LENGTH
                assert abs(gap - ref) < 0.5, (seed, gap, ref)
                checked += 1
                if track.segment_of(front.lane_index) != track.segment_of(ego.lane_index):
                    next_segment += 1
                    lane = track.lane(track.segment_of(ego.lane_index), TRAVEL_LANE)
                    old = lane.local_coordinates(front.position)[0] - lane.local_coordinates(ego.position)[0]
                    wrapped += abs(old - ego.LENGTH - ref) > 5.0
            _, _, done, _, _ = env.step(driver.action(env))
    assert checked > 400 and next_segment > 50 and wrapped > 0, (checked, next_segment, wrapped)


def test_track_is_a_closed_two_lane_loop_with_curves():
    track = get_track()
    kinds = {type(seg.lanes[0]).__name__ for seg in track.segments}
    assert kinds == {"StraightLane", "LoopArc"}  # LoopArc: highway-env's CircularLane, faster (same numbers)
    assert all(len(seg.lanes) == 2 for seg in track.segments)
    start, _, _ = track.pose_at(0.0)
    end, _, _ = track.pose_at(track.length - 1e-6)
    assert np.linalg.norm(start - end) < 1e-3


# -- the mode matters for control ------------------------------------------------------------------------
@pytest.mark.spread  # twelve 600-step episodes: a unit of its own for the pytest-xdist workers (tests/conftest.py)
def test_fast_driver_loses_in_rain_but_not_in_cloud():
    seeds = (0, 2, 3)
    reward = {}
    for mode in ("cloudy", "rainy"):
        env = make(mode=mode, horizon=600)
        for speed in (FAST_MPS, SLOW_MPS):
            reward[mode, speed] = np.mean([run_episode(env, LaneFollower(speed), s)["reward"] for s in seeds])
    assert reward["cloudy", FAST_MPS] > reward["cloudy", SLOW_MPS]
    assert reward["rainy", FAST_MPS] < reward["rainy", SLOW_MPS] - 100


def _standing_car_ahead(mode: str, gap0: float, seed: int = 2) -> DynamicWeatherDriving:
    """An env whose only traffic car stands (crashed, speed 0) ``gap0`` m ahead of the ego's front bumper on the
    travel lane."""
    from colalib.sim.track import TRAVEL_LANE

    env = DynamicWeatherDriving(mode=mode, horizon=400, n_npc=1)
    env.reset(seed=seed)
    ego, car = env.ego, next(v for v in env.road.vehicles if v is not env.ego)
    lane = env.track.lane(env.track.segment_of(ego.lane_index), TRAVEL_LANE)
    s = lane.local_coordinates(ego.position)[0] + ego.LENGTH + gap0
    car.position, car.heading, car.speed, car.crashed = lane.position(s, 0.0), lane.heading_at(s), 0.0, True
    car.on_state_update()
    return env


def test_clear_distance_rule_allows_the_speed_of_a_stop_within_the_gap():
    """gap_rule = clear_distance: the allowed speed is sqrt(2 clear_decel (gap - STANDSTILL_M)) by hand, whatever
    the car ahead's speed (the time-gap rule scales with it); the teacher in rain stops behind a standing car
    without touching it; a bad rule or deceleration names the fix."""
    from colalib.sim.drivers import STANDSTILL_M
    from colalib.sim.track import TRAVEL_LANE

    clear, timed = LaneFollower(10.0, gap_rule="clear_distance", clear_decel=3.0), LaneFollower(10.0)
    for gap0 in (15.0, 30.0):
        env = _standing_car_ahead("rainy", gap0)
        ego, car = env.ego, next(v for v in env.road.vehicles if v is not env.ego)
        lane = env.track.lane(env.track.segment_of(ego.lane_index), TRAVEL_LANE)
        s = lane.local_coordinates(ego.position)[0]
        gap = lane.local_coordinates(car.position)[0] - s - ego.LENGTH
        assert abs(gap - gap0) < 1e-6
        ego.speed = 10.0
        safe = 6.0 + 1.5 * 10.0
        for speed in (0.0, 6.0):
            car.speed = speed
            assert clear._gap_speed(env) == pytest.approx(np.sqrt(2 * 3.0 * (gap0 - STANDSTILL_M)))
            assert timed._gap_speed(env) == (np.inf if gap >= safe else pytest.approx(speed * gap / safe))
    car.speed = 0.0
    for _ in range(300):
        _, _, done, _, info = env.step(clear.action(env))
        assert not info["collided"] and not done
    gap_end = lane.local_coordinates(car.position)[0] - lane.local_coordinates(ego.position)[0] - ego.LENGTH
    assert ego.speed < 0.5 and 0.0 < gap_end < STANDSTILL_M + 2.0, (ego.speed, gap_end)
    with pytest.raises(ValueError, match="gap_rule"):
        LaneFollower(gap_rule="distance")
    with pytest.raises(ValueError, match="clear_decel"):
        LaneFollower(gap_rule="clear_distance", clear_decel=0.0)


def test_privileged_state_by_hand_behind_a_standing_car_and_on_an_empty_road():
    """The asymmetric critic's features (``privileged_state``) against hand-computed values: a car standing 20 m
    ahead of an ego at 10 m/s in rain, and the same ego with no car within SENSING_M."""
    from colalib.sim.drivers import PRIVILEGED_FEATURES, SENSING_M, STANDSTILL_M, privileged_state

    env = _standing_car_ahead("rainy", 20.0)
    env.ego.speed = 10.0
    f = dict(zip(PRIVILEGED_FEATURES, privileged_state(env).tolist()))
    assert len(privileged_state(env)) == len(PRIVILEGED_FEATURES)
    assert f["speed"] == pytest.approx(1.0) and f["gap"] == pytest.approx(20.0 / SENSING_M)
    assert f["front_speed"] == 0.0 and f["has_front"] == 1.0 and f["closing_speed"] == pytest.approx(1.0)
    assert f["stop_margin"] == pytest.approx((10.0 - np.sqrt(2 * 3.0 * (20.0 - STANDSTILL_M))) / 10.0, rel=1e-5)
    assert f["wetness"] == pytest.approx(1.0) and f["time"] == 0.0 and f["sliding"] == 0.0
    assert [f["clouds"], f["rain"], f["puddles"]] == pytest.approx((weather.Z_RAINY / weather.Z_MAX).tolist())
    env.step(ACTION_NAMES.index("Bear Forward"))
    assert privileged_state(env)[PRIVILEGED_FEATURES.index("time")] == pytest.approx(1 / 400)
    far = _standing_car_ahead("cloudy", SENSING_M + 5.0)
    g = dict(zip(PRIVILEGED_FEATURES, privileged_state(far).tolist()))
    assert (g["gap"], g["has_front"], g["closing_speed"], g["stop_margin"]) == (1.0, 0.0, 0.0, -3.0)
    assert g["wetness"] == 0.0 and g["rain"] == 0.0
