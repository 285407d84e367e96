"""The DAgger warm start: teacher labels, loss weights, the stopping rule, determinism and the gate's rule."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from colalib.learn import dagger, dagger_rounds, temperature
from colalib.learn.nets import Actor
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.sim.actions import N_ACTIONS

SMOKE = get_preset("smoke")


def _flat(net):
    return torch.cat([p.detach().reshape(-1) for p in net.parameters()])


def test_class_weights_by_hand():
    labels = np.array([0, 0, 0, 1])  # counts 3 and 1, mean 2: weights (1.5)^-.5 and (0.5)^-.5, 0 elsewhere
    w = dagger.class_weights(labels, balance=0.5).numpy()
    np.testing.assert_allclose(w[:2], [1.5 ** -0.5, 0.5 ** -0.5], rtol=1e-6)
    assert w.shape == (N_ACTIONS,) and not w[2:].any()
    np.testing.assert_array_equal(dagger.class_weights(labels, balance=0.0).numpy()[:2], [1.0, 1.0])


def test_weighted_loss_by_hand():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.5, 0.5, 0.0]])
    labels = torch.tensor([0, 2])
    sw, cw = torch.tensor([4.0, 1.0]), torch.tensor([1.0, 1.0, 3.0])
    ce = [-np.log(np.exp(2) / (np.exp(2) + 1 + np.exp(-1))), -np.log(1 / (2 * np.exp(0.5) + 1))]
    w = [4.0 * 1.0, 1.0 * 3.0]
    total = w[0] * ce[0] + w[1] * ce[1]
    assert float(dagger.weighted_loss(logits, labels, sw, cw, "sum")) == pytest.approx(total, rel=1e-6)
    assert float(dagger.weighted_loss(logits, labels, sw, cw)) == pytest.approx(total / sum(w), rel=1e-6)


def test_state_weights_keep_the_teachers_action_mix_and_class_weights_do_not():
    """The reason for weighting states, not labels: fit one state's action distribution (free logits) to labels
    drawn from p. With state weights the minimiser is the labels' frequencies; with class weights w it is
    w_a p_a renormalised, which is what made a class-balanced student brake at random."""
    labels = torch.as_tensor(np.random.default_rng(0).choice(3, 3000, p=[0.7, 0.25, 0.05]))
    freq = np.bincount(labels.numpy(), minlength=3) / len(labels)

    def minimiser(sample_w, class_w):
        logits = torch.zeros(3, requires_grad=True)
        opt = torch.optim.LBFGS([logits], max_iter=200, tolerance_grad=1e-10, tolerance_change=1e-12)

        def closure():
            opt.zero_grad()
            loss = dagger.weighted_loss(logits.expand(len(labels), 3), labels, sample_w, class_w)
            loss.backward()
            return loss

        opt.step(closure)
        return torch.softmax(logits.detach(), 0).numpy()

    state_w = torch.full((len(labels),), 4.0)  # one state: its weight is the same for every label
    np.testing.assert_allclose(minimiser(state_w, torch.ones(3)), freq, atol=1e-4)
    cw = dagger.class_weights(labels.numpy(), balance=0.5)[:3]
    biased = cw.numpy() * freq
    np.testing.assert_allclose(minimiser(torch.ones(len(labels)), cw), biased / biased.sum(), atol=1e-4)


def test_teacher_round_labels_every_state_with_the_teachers_action():
    """With beta = 1 and no noise the episode is the teacher's own drive; with a student driving (beta = 0) the
    executed actions are the student's but every label is still the teacher's choice in the visited state."""
    from colalib.sim.drivers import run_episode
    from colalib.sim.env import make_env

    ep = dagger._episode(SMOKE, "rainy", 5, 40, None, 1.0, 0.0, dagger.teacher(dagger.DaggerConfig()))
    ref = run_episode(make_env(SMOKE, "rainy", horizon=40), dagger.teacher(dagger.DaggerConfig()), 5)
    assert ep["return"] == ref["reward"] and ep["length"] == ref["steps"]
    assert ep["following"].shape == ep["label"].shape and ep["following"].dtype == bool
    torch.manual_seed(0)
    student = Actor()
    ep = dagger._episode(SMOKE, "cloudy", 6, 25, student, 0.0, 0.0, dagger.teacher(dagger.DaggerConfig()))
    env = make_env(SMOKE, "cloudy", horizon=25)
    teacher = dagger.teacher(dagger.DaggerConfig())
    obs, _ = env.reset(seed=6)
    teacher.reset(6, env)  # as _episode resets its teacher (which seeds a dithering one's draws)
    gen = torch.Generator().manual_seed(6)
    for t in range(ep["length"]):
        np.testing.assert_array_equal(obs, ep["obs"][t])
        assert ep["label"][t] == teacher.action(env)
        with torch.no_grad():
            a = int(torch.multinomial(torch.softmax(student(torch.as_tensor(obs[None]).float() / 127.5 - 1)[0], 0),
                                      1, generator=gen))
        obs, *_ = env.step(a)


def test_dithered_teacher_round_is_its_own_drive_and_mixes_the_throttle_levels():
    """The dithering teacher (``TEACHER_DITHER``) at 11 m/s: the recorded teacher round (beta = 1) is its own drive
    from the episode seed (``run_episode`` seeds it by ``reset``), and its straight free-road labels mix Bear Forward
    and Accelerate Forward (11 m/s: feed-forward 0.55); the same seed gives the same labels."""
    from colalib.sim.actions import ACTION_NAMES
    from colalib.sim.drivers import run_episode
    from colalib.sim.env import make_env

    cfg = dagger.DaggerConfig(teacher=dataclasses.replace(dagger.default_teacher(), target_speed=11.0))
    ep = dagger._episode(SMOKE, "cloudy", 5, 200, None, 1.0, 0.0, dagger.teacher(cfg))
    ref = run_episode(make_env(SMOKE, "cloudy", horizon=200), dagger.teacher(cfg), 5)
    assert ep["return"] == ref["reward"] and ep["length"] == ref["steps"]
    names = [ACTION_NAMES[a] for a in ep["label"]]
    assert "Accelerate Forward" in names and "Bear Forward" in names
    again = dagger._episode(SMOKE, "cloudy", 5, 200, None, 1.0, 0.0, dagger.teacher(cfg))
    np.testing.assert_array_equal(again["label"], ep["label"])


def test_the_teacher_is_the_teacher_constants_and_each_call_gives_a_fresh_copy():
    t = dagger.DaggerConfig().teacher
    assert (t.target_speed, t.cruise_gain, t.gap_rule, t.dither, t.up_gain, t.curve_accel) == (
        dagger.TEACHER_MPS, dagger.TEACHER_CRUISE_GAIN, dagger.TEACHER_GAP_RULE, dagger.TEACHER_DITHER,
        dagger.TEACHER_UP_GAIN, dagger.TEACHER_CURVE_ACCEL)
    cfg = dagger.DaggerConfig()
    first = dagger.teacher(cfg)
    first.seed_dither(3)
    second = dagger.teacher(cfg)
    assert second == first and second is not first and second is not cfg.teacher
    assert second._dither_rng is None and cfg.teacher._dither_rng is None  # seeding a copy leaves the rest alone


def test_perturbed_segments_are_driven_by_the_reckless_driver_and_labelled_by_the_teacher():
    """perturb = 1: every segment executes the reckless driver's action, and every label is still the teacher's."""
    from colalib.sim.drivers import run_episode
    from colalib.sim.env import make_env

    cfg = dagger.DaggerConfig(perturb=1.0, perturb_steps=7)
    ep = dagger._episode(SMOKE, "cloudy", 3, 30, None, 1.0, 0.0, dagger.teacher(cfg),
                         (cfg.perturb, cfg.perturb_steps, dagger.reckless(cfg)))
    ref = run_episode(make_env(SMOKE, "cloudy", horizon=30), dagger.reckless(cfg), 3)
    assert ep["return"] == ref["reward"] and ep["length"] == ref["steps"]
    env = make_env(SMOKE, "cloudy", horizon=30)
    env.reset(seed=3)
    teacher, reckless = dagger.teacher(cfg), dagger.reckless(cfg)
    for t in range(ep["length"]):
        assert ep["label"][t] == teacher.action(env)
        env.step(reckless.action(env))


def test_hazard_puts_a_standing_car_in_the_travel_lane_and_lets_it_go():
    """rate = 1: at the drawn step a car stands in the travel lane the drawn distance ahead (the teacher stops
    behind it without a crash); once the ego has waited ``hold`` steps within ``near`` m it drives on; rate = 0
    records the same episode as no hazard; bad settings name the fix."""
    from colalib.sim.drivers import gap_ahead
    from colalib.sim.env import make_env
    from colalib.sim.hazards import Hazard
    from colalib.sim.track import TRAVEL_LANE

    preset = get_preset("default")
    teacher = dagger.teacher(dagger.DaggerConfig())
    env = make_env(preset, "rainy", horizon=400)
    env.reset(seed=0)
    teacher.reset(0, env)
    hz = Hazard(1.0, 400, hold=40, ahead=(70.0, 70.0), first=10)
    hz.reset(np.random.default_rng(1))
    standing, released = False, False
    for t in range(400):
        on = hz.update(env, t)
        if hz.car is not None and t == hz.start:
            u = env.unwrapped
            s_ego = u.track.travel_coordinates(u.ego.position, u.ego.lane_index)[0]
            s_car = u.track.travel_coordinates(hz.car.position, hz.car.lane_index)[0]
            assert hz.car.lane_index[2] == TRAVEL_LANE and hz.car.speed == 0.0
            assert abs((s_car - s_ego) % u.track.length - 70.0) < 1e-6
        if on and hz.since is not None:
            standing = True
            front, gap = gap_ahead(env)
            assert front is hz.car and hz.car.speed < 0.1 and gap > 0
        if standing and not on:
            released = True
            assert not hz.car.crashed
            break
        _, _, done, _, info = env.step(teacher.action(env))
        assert not info["collided"] and not done
    assert standing and released
    cfg = dagger.DaggerConfig()
    a = dagger._episode(SMOKE, "cloudy", 3, 30, None, 1.0, 0.0, dagger.teacher(cfg))
    b = dagger._episode(SMOKE, "cloudy", 3, 30, None, 1.0, 0.0, dagger.teacher(cfg), None, Hazard(0.0, 30))
    assert a["return"] == b["return"] and np.array_equal(a["label"], b["label"])
    with pytest.raises(ValueError, match="hazard rate"):
        Hazard(1.5, 30)
    with pytest.raises(ValueError, match="hold"):
        Hazard(0.5, 30, hold=0)


def test_random_shift_moves_both_frames_together_within_the_pad():
    x = torch.arange(2 * 6 * 84 * 84, dtype=torch.float32).reshape(2, 6, 84, 84) % 251
    assert torch.equal(dagger.shift(x, 0, torch.Generator().manual_seed(0)), x)
    y = dagger.shift(x.to(torch.uint8), 3, torch.Generator().manual_seed(1))
    assert y.dtype == torch.uint8 and y.shape == (2, 6, 84, 84)
    x8 = x.to(torch.uint8)
    for b in range(2):  # some offset (dy, dx) in [-3, 3]^2 reproduces the interior of every channel at once
        hits = [(dy, dx) for dy in range(-3, 4) for dx in range(-3, 4)
                if torch.equal(y[b, :, 3:-3, 3:-3], x8[b, :, 3 + dy:81 + dy, 3 + dx:81 + dx])]
        assert len(hits) >= 1


def test_fit_stops_on_the_held_out_loss_and_keeps_the_best_epoch():
    rng = np.random.default_rng(0)
    n = 64
    data = {"obs": rng.integers(0, 255, (n, 6, 84, 84), dtype=np.uint8), "label": rng.integers(0, 3, n),
            "following": np.arange(n) % 3 == 0,
            "val": np.arange(n) % 4 == 0}  # random labels: the held-out loss soon stops improving
    cfg = dagger.DaggerConfig(max_epochs=8, patience=2, batch_size=32, lr=1e-3)
    threads = torch.get_num_threads()
    actor, curve = dagger.fit(Actor(), data, cfg, seed=0, progress=False)
    assert torch.get_num_threads() == threads  # fit_threads only inside the fit
    init, once = Actor(), dagger.replace(cfg, max_epochs=1)  # one epoch on one thread and on two: the same fit
    one, _ = dagger.fit(init, data, dagger.replace(once, fit_threads=1), seed=0, progress=False)
    two, _ = dagger.fit(init, data, once, seed=0, progress=False)
    torch.testing.assert_close(_flat(one), _flat(two), rtol=1e-3, atol=1e-5)  # but for the float reduction order
    with pytest.raises(ValueError, match="fit_threads must be >= 1"):
        dagger.DaggerConfig(fit_threads=0)
    losses = [c["val_loss"] for c in curve]
    assert len(curve) < cfg.max_epochs  # stopped early
    best = int(np.argmin(losses))
    assert len(curve) - 1 - best >= cfg.patience - 1
    again = dagger.evaluate_fit(actor, data, np.flatnonzero(data["val"]),
                                dagger.class_weights(data["label"][~data["val"]], cfg.balance), cfg)
    assert again["val_loss"] == pytest.approx(min(losses), rel=1e-5)


def test_train_is_deterministic_and_aggregates_rounds():
    cfg = dagger.DaggerConfig(episodes_per_mode=1, steps=10, rounds=1, max_epochs=1, patience=1, batch_size=16)
    a, rec = dagger.train(SMOKE, cfg, n_jobs=2, progress=False)
    b, _ = dagger.train(SMOKE, cfg, n_jobs=1, progress=False)
    assert torch.equal(_flat(a), _flat(b))
    assert [r["round"] for r in rec["rounds"]] == [0, 1]
    assert rec["rounds"][1]["samples"] > rec["rounds"][0]["samples"]
    assert {e["mode"] for e in rec["rounds"][0]["episodes"]} == {"cloudy", "rainy", "dynamic"}


def _plain(record: dict) -> list:
    """A record's rounds as JSON data, without their wall seconds."""
    return [{k: v for k, v in r.items() if k != "seconds"}
            for r in json.loads(json.dumps(record["rounds"], default=results._jsonable))]


def test_train_killed_after_a_round_resumes_to_the_bits_of_an_uninterrupted_run(tmp_path):
    cfg = dagger.DaggerConfig(episodes_per_mode=1, steps=10, rounds=2, max_epochs=2, patience=1, batch_size=16,
                              weathers=("cloudy", "rainy"))
    ref, ref_rec = dagger.train(SMOKE, cfg, n_jobs=1, progress=False)
    ckpt = tmp_path / "student.ckpt"
    part, part_rec = dagger.train(SMOKE, cfg, n_jobs=1, progress=False, checkpoint=ckpt, stop_after_rounds=1)
    assert [r["round"] for r in part_rec["rounds"]] == [0]
    assert sorted(p.name for p in ckpt.iterdir()) == ["round_0.npz", "state.pt", "student_0.pt"]
    torch.manual_seed(123)  # the resumed run restores torch's generator from the checkpoint
    again, rec = dagger.train(SMOKE, cfg, n_jobs=1, progress=False, checkpoint=ckpt)
    assert torch.equal(_flat(again), _flat(ref))
    assert _plain(rec) == _plain(ref_rec) and "rerecorded" not in rec
    assert [r["round"] for r in rec["rounds"]] == [0, 1, 2] and all(r["seconds"] > 0 for r in rec["rounds"])
    done, _ = dagger.train(SMOKE, cfg, n_jobs=1, progress=False, checkpoint=ckpt)  # every round on disk: no work
    assert torch.equal(_flat(done), _flat(ref))


def test_a_resume_without_the_frames_records_the_rounds_again_to_the_same_bits(tmp_path):
    """What a park carries to a new machine (``tools/cold_figures.py``): each round's student and the state, not its
    frames. The resume records rounds 0 and 1 again (with the teacher, then the student after round 0) and, on this
    machine, ends with the bits of an uninterrupted run."""
    cfg = dagger.DaggerConfig(episodes_per_mode=1, steps=10, rounds=2, max_epochs=2, patience=1, batch_size=16,
                              weathers=("cloudy", "rainy"))
    ref, ref_rec = dagger.train(SMOKE, cfg, n_jobs=1, progress=False)
    ckpt = tmp_path / "student.ckpt"
    dagger.train(SMOKE, cfg, n_jobs=1, progress=False, checkpoint=ckpt, stop_after_rounds=2)
    saved = {r: dagger_rounds.load_data(ckpt, r) for r in (0, 1)}
    for r in (0, 1):
        (ckpt / f"round_{r}.npz").unlink()
    again, rec = dagger.train(SMOKE, cfg, n_jobs=1, progress=False, checkpoint=ckpt)
    assert torch.equal(_flat(again), _flat(ref))
    assert _plain(rec) == _plain(ref_rec)
    assert rec["rerecorded"] == [{"round": 0, "same_episodes": True}, {"round": 1, "same_episodes": True}]
    for r in (0, 1):  # recorded again and saved: the same arrays
        back = dagger_rounds.load_data(ckpt, r)
        assert np.array_equal(back["obs"].frames, saved[r]["obs"].frames)
        assert all(np.array_equal(back[k], saved[r][k]) for k in dagger_rounds.ARRAYS)


def test_a_rerecorded_round_whose_episodes_differ_is_named(tmp_path):
    """On another machine's floats a round's episodes may differ from the record's: ``load`` says so."""
    cfg = dagger.DaggerConfig(episodes_per_mode=1, steps=10, rounds=1, max_epochs=1, patience=1, batch_size=16,
                              weathers=("cloudy",))
    ckpt = tmp_path / "student.ckpt"
    dagger.train(SMOKE, cfg, n_jobs=1, progress=False, checkpoint=ckpt, stop_after_rounds=1)
    (ckpt / "round_0.npz").unlink()

    def shifted(r, executing):
        new = dagger.record_round(SMOKE, cfg, r, executing, 1)
        return {**new, "episodes": [{**e, "return": e["return"] + 1.0} for e in new["episodes"]]}

    last, _, record, parts, _ = dagger_rounds.load(ckpt, shifted)
    assert last == 0 and record["rerecorded"] == [{"round": 0, "same_episodes": False}]
    assert len(parts) == 1 and len(parts[0]["label"]) == record["rounds"][0]["samples"]


def test_gate_applies_its_rule_on_paired_seeds():
    from colalib.report.competence import warm_start_gate

    torch.manual_seed(2)
    eps, rows = warm_start_gate(SMOKE, Actor(), [1, 2], n_jobs=2)
    assert set(eps["agent"]) == {"teacher", "student", "student (greedy)"} and len(rows) == 2
    for r in rows.itertuples():
        ok_return = r.student_return >= 0.9 * r.teacher_return if r.teacher_return > 0 else \
            r.student_return >= r.teacher_return
        assert r.passed == (r.student_crash_rate <= r.teacher_crash_rate + 0.05 and ok_return)
        assert r.difference == pytest.approx(r.student_return - r.teacher_return)


def test_gate_episodes_are_kept_read_back_exactly_and_driven_again_for_another_student(tmp_path, monkeypatch):
    """With a cache folder the gate's episodes are written once; the same call reads them back (the same frames to
    the bit, no episode driven); a changed student weight or other seeds drive them again."""
    import pandas as pd

    from colalib.report import competence
    from colalib.sim import rollout

    torch.manual_seed(2)
    student = Actor()
    first = competence.warm_start_gate(SMOKE, student, [1, 2], n_jobs=1, cache_dir=tmp_path)
    assert len(list((tmp_path / "evaluations").glob("gate.*.json"))) == 1
    uncached = competence.warm_start_gate(SMOKE, student, [1, 2], n_jobs=1)

    def drive(*args, **kwargs):
        raise AssertionError("drove again")

    monkeypatch.setattr(rollout, "evaluate", drive)
    again = competence.warm_start_gate(SMOKE, student, [1, 2], n_jobs=1, cache_dir=tmp_path)
    for a, b, c in zip(first, again, uncached):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
        pd.testing.assert_frame_equal(a, c, check_exact=True)
    with pytest.raises(AssertionError, match="drove again"):
        competence.warm_start_gate(SMOKE, student, [1, 3], n_jobs=1, cache_dir=tmp_path)
    with torch.no_grad():
        student.head.bias[0] += 1.0
    with pytest.raises(AssertionError, match="drove again"):
        competence.warm_start_gate(SMOKE, student, [1, 2], n_jobs=1, cache_dir=tmp_path)


def test_hazard_agent_meets_a_standing_car_and_standing_car_table_pairs_seeds():
    """HazardAgent acts as the agent it wraps (same actions on the same observations) while a car stands ahead in
    every episode: the teacher meets it (it waits behind it) without a crash; the table's rows are the paired
    per-seed means."""
    from colalib.report.competence import standing_car_table
    from colalib.sim.env import make_env
    from colalib.sim.hazards import HazardAgent
    from colalib.sim.rollout import run_episode

    teacher = dagger.teacher(dagger.DaggerConfig())
    agent = HazardAgent(teacher, 300, hold=40)
    summary, _, _ = run_episode(make_env(get_preset("default"), "rainy", horizon=300), agent, 4)
    assert agent.hazard.since is not None and not summary["collided"]
    env = make_env(SMOKE, "cloudy", horizon=30)
    obs, info = env.reset(seed=3)
    agent = HazardAgent(teacher, 30)
    agent.reset(3, env)
    assert agent.act(obs, info) == teacher.act(obs, info)
    torch.manual_seed(2)
    eps, rows = standing_car_table(SMOKE, Actor(), [1, 2], steps=30, n_jobs=2)
    assert set(eps["agent"]) == {"teacher", "student"} and len(rows) == 2 and set(eps["steps"]) <= set(range(31))
    for r in rows.itertuples():
        e = eps[eps["mode"] == r.mode]
        assert r.student_crash_rate == e[e["agent"] == "student"]["collided"].mean()
        assert r.difference == pytest.approx(r.student_return - r.teacher_return)


def test_competence_table_applies_each_bar_by_hand():
    """Synthetic paired episodes: theta_c passes (no crash, 0.95x its own mode's expert; the rain expert, whose
    synthetic cloudy return is higher, is not its reference), theta_r fails on crashes (2 of 4 > 10 %), theta_meta
    passes in cloudy (above random and Forward on every seed) and fails in rain (its paired difference to random
    straddles 0); a bar with a policy not evaluated is left out."""
    import pandas as pd

    from colalib.report.competence import competence_table

    seeds = [1, 2, 3, 4]
    rows = []

    def add(policy, mode, rewards, crashes=(0, 0, 0, 0)):
        rows.extend({"policy": policy, "mode": mode, "seed": s, "reward": float(r), "collided": bool(c),
                     "mean_speed": 0.5} for s, r, c in zip(seeds, rewards, crashes))

    for mode in ("cloudy", "rainy"):
        add("expert_cloudy", mode, [100, 100, 100, 100] if mode == "cloudy" else [10, 10, 10, 10])
        add("expert_rainy", mode, [80, 80, 80, 80] if mode == "rainy" else [150, 150, 150, 150])
        add("random", mode, [-50, -40, -30, -20])
        add("forward", mode, [-200, -200, -200, -200])
    add("theta_c", "cloudy", [95, 95, 95, 95])
    add("theta_r", "rainy", [90, 90, 90, 90], crashes=(1, 1, 0, 0))
    add("theta_meta", "cloudy", [0, 0, 0, 0])
    add("theta_meta", "rainy", [-60, -30, -40, 0])
    table = competence_table(pd.DataFrame(rows), seeds).set_index(["policy", "mode"])
    assert sorted(table.index) == [("theta_c", "cloudy"), ("theta_meta", "cloudy"), ("theta_meta", "rainy"),
                                   ("theta_r", "rainy")]
    c = table.loc[("theta_c", "cloudy")]
    assert c["passed"] and c["reference"] == "expert_cloudy" and c["ratio"] == pytest.approx(0.95)
    r = table.loc[("theta_r", "rainy")]
    assert not r["passed"] and r["crash_rate"] == 0.5 and r["reference"] == "expert_rainy"
    assert r["ratio"] == pytest.approx(90 / 80)
    assert table.loc[("theta_meta", "cloudy"), "passed"]
    m = table.loc[("theta_meta", "rainy")]
    assert not m["passed"] and m["reference"] == "random" and m["difference_ci_lo"] <= 0 < m["difference_ci_hi"]


def test_sharpen_divides_the_logits_by_the_temperature():
    torch.manual_seed(0)
    actor = Actor().eval()
    obs = torch.randint(0, 255, (3, 6, 84, 84), dtype=torch.uint8)
    before = _flat(actor).clone()
    with torch.no_grad():
        logits = actor(obs).double()
        for t in (1.0, 0.5, 2.0):
            probs = torch.softmax(temperature.sharpen(actor, t)(obs).double(), 1)
            ref = torch.exp(logits / t) / torch.exp(logits / t).sum(1, keepdim=True)
            torch.testing.assert_close(probs, ref, rtol=1e-5, atol=1e-7)
    assert torch.equal(_flat(actor), before)  # a copy: the fitted actor is unchanged
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="temperature must be a positive number"):
            temperature.sharpen(actor, bad)


def test_pick_temperature_takes_the_best_mean_over_weathers_and_the_larger_on_ties():
    rows = [{"temperature": 1.0, "mode": "cloudy", "mean_reward": 80.0},
            {"temperature": 1.0, "mode": "rainy", "mean_reward": 90.0},
            {"temperature": 0.5, "mode": "cloudy", "mean_reward": 110.0},
            {"temperature": 0.5, "mode": "rainy", "mean_reward": 40.0},  # mean 75: a crash in rain costs it
            {"temperature": 0.7, "mode": "cloudy", "mean_reward": 95.0},
            {"temperature": 0.7, "mode": "rainy", "mean_reward": 95.0}]
    assert temperature.pick_temperature(rows) == 0.7
    tie = [{"temperature": t, "mode": "cloudy", "mean_reward": 1.0} for t in (0.4, 0.8, 0.6)]
    assert temperature.pick_temperature(tie) == 0.8
    with pytest.raises(ValueError, match="at least one row"):
        temperature.pick_temperature([])


def test_frame_pairs_give_back_the_stacked_observations_with_each_frame_once():
    """A recorded episode's observations from ``FramePairs`` (single index, fancy index, after concatenating two
    episodes) equal the observations the env gave, with about half the frame bytes; a frame repeated inside an
    observation (the reset's) is stored once."""
    from colalib.sim.env import make_env

    env = make_env(SMOKE, "rainy", horizon=30)
    teacher = dagger.teacher(dagger.DaggerConfig())
    episodes = []
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        teacher.reset(seed, env)
        xs, done = [], False
        while not done:
            xs.append(obs)
            obs, _, done, _, _ = env.step(teacher.action(env))
        episodes.append(xs)
    parts = [dagger.FramePairs.from_obs(xs) for xs in episodes]
    both = dagger.FramePairs.concatenate(parts)
    stacked = np.stack(episodes[0] + episodes[1])
    assert len(both) == len(stacked) and both.frames.shape[1:] == (3, 84, 84)
    np.testing.assert_array_equal(both[np.arange(len(stacked))], stacked)
    np.testing.assert_array_equal(both[5], stacked[5])
    idx = np.array([len(stacked) - 1, 0, 7, 7])
    np.testing.assert_array_equal(both[idx], stacked[idx])
    assert both.frames.nbytes <= 0.55 * stacked.nbytes
    same = np.concatenate([stacked[0, 3:], stacked[0, 3:]])
    assert len(dagger.FramePairs.from_obs([same]).frames) == 1
