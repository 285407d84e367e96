"""The DAgger warm start: teacher labels, class weights, the stopping rule, determinism and the gate's rule."""

import numpy as np
import pytest
import torch

from colalib.learn import dagger
from colalib.learn.nets import Actor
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


def test_teacher_round_labels_every_state_with_the_teachers_action():
    """With beta = 1 and no noise the episode is the teacher's own drive; with a student driving (beta = 0) the
    executed actions are the student's but every label is still the teacher's choice in the visited state."""
    from colalib.sim.drivers import LaneFollower, run_episode
    from colalib.sim.env import make_env

    ep = dagger._episode(SMOKE, "rainy", 5, 40, None, 1.0, 0.0, 10.0)
    ref = run_episode(make_env(SMOKE, "rainy", horizon=40), LaneFollower(10.0), 5)
    assert ep["return"] == ref["reward"] and ep["length"] == ref["steps"]
    torch.manual_seed(0)
    student = Actor()
    ep = dagger._episode(SMOKE, "cloudy", 6, 25, student, 0.0, 0.0, 10.0)
    env = make_env(SMOKE, "cloudy", horizon=25)
    teacher = LaneFollower(10.0)
    obs, _ = env.reset(seed=6)
    gen = torch.Generator().manual_seed(6)
    for t in range(ep["length"]):
        np.testing.assert_array_equal(obs, ep["obs"][t])
        assert ep["label"][t] == teacher.action(env)
        with torch.no_grad():
            a = int(torch.multinomial(torch.softmax(student(torch.as_tensor(obs[None]).float() / 127.5 - 1)[0], 0),
                                      1, generator=gen))
        obs, *_ = env.step(a)


def test_fit_stops_on_the_held_out_loss_and_keeps_the_best_epoch():
    rng = np.random.default_rng(0)
    n = 64
    data = {"obs": rng.integers(0, 255, (n, 6, 84, 84), dtype=np.uint8), "label": rng.integers(0, 3, n),
            "val": np.arange(n) % 4 == 0}  # random labels: the held-out loss soon stops improving
    cfg = dagger.DaggerConfig(max_epochs=8, patience=2, batch_size=32, lr=1e-3)
    actor, curve = dagger.fit(Actor(), data, cfg, seed=0, progress=False)
    losses = [c["val_loss"] for c in curve]
    assert len(curve) < cfg.max_epochs  # stopped early
    best = int(np.argmin(losses))
    assert len(curve) - 1 - best >= cfg.patience - 1
    again = dagger.evaluate_fit(actor, data, np.flatnonzero(data["val"]), dagger.class_weights(data["label"][
        ~data["val"]]))
    assert again["val_loss"] == pytest.approx(min(losses), rel=1e-5)


def test_train_is_deterministic_and_aggregates_rounds():
    cfg = dagger.DaggerConfig(episodes_per_mode=1, steps=10, rounds=1, max_epochs=1, patience=1, batch_size=16)
    a, rec = dagger.train(SMOKE, cfg, n_jobs=2, progress=False)
    b, _ = dagger.train(SMOKE, cfg, n_jobs=1, progress=False)
    assert torch.equal(_flat(a), _flat(b))
    assert [r["round"] for r in rec["rounds"]] == [0, 1]
    assert rec["rounds"][1]["samples"] > rec["rounds"][0]["samples"]
    assert {e["mode"] for e in rec["rounds"][0]["episodes"]} == {"cloudy", "rainy", "dynamic"}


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
