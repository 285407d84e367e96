"""The cost table's rates: seconds per unit of every kind of work the stages do (``colalib.report.cost.UNITS``), on
this machine, at the default preset's settings (its nets, traffic and trainers; short horizons).

Each unit runs the stages' own code at two sizes in this process (evaluation and recording on the stages' 2 worker
processes); the rate is the slope, (t_2 - t_1) / (n_2 - n_1), so a call's fixed cost (worker start, env creation)
drops out of it and is measured apart as ``call``: the mean intercept of the evaluation units. ``stage`` is the wall
time of a notebook that imports what a stage imports and writes nothing (papermill, a kernel). Env steps are counted
as driven (an episode ends at a crash), on the shipped default models where they are there (any competent driver:
untrained networks crash at once), else on seeded untrained ones. Run it on an otherwise idle machine: the rates are
what ``make plan`` predicts with. Writes results/benchmarks/cost_table.json.

    .venv/bin/python benchmarks/cost_table.py [--resume]
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent, QMixAgent, SwitchAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA
from colalib.learn import a2c, classifier, dagger, models
from colalib.learn.classifier import WeatherClassifier
from colalib.learn.lockstep import evaluate_policy
from colalib.learn.modelfile import load
from colalib.learn.nets import Actor, Critic, QNetwork
from colalib.learn.qlearning import QConfig, fit_q
from colalib.learn.trajectories import DzStore, write_episode, write_index
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_seeds
from colalib.report import cost
from colalib.sim.experts import driver, family
from colalib.sim.rollout import evaluate

PRESET = get_preset("default")
OUT = results.ROOT / "results" / "benchmarks" / "cost_table.json"
PARTIAL = OUT.with_suffix(".partial.json")
"""Rates measured so far (``--resume`` measures only the others: a stopped run keeps what it measured)."""
H = 300
"""Horizon of the evaluation units' episodes (the rate is per driven step)."""


def timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def slope(run, sizes) -> tuple[float, float]:
    """(seconds per unit, intercept) from ``run(size) -> units done`` at two sizes."""
    (t1, n1), (t2, n2) = [timed(lambda s=s: run(s)) for s in sizes]
    n1, n2 = float(n1), float(n2)
    rate = (t2 - t1) / (n2 - n1)
    return rate, t1 - rate * n1


def shipped_actor(name: str) -> tuple[Actor, Critic, dict]:
    state = load(models.model_dir(PRESET) / f"{name}.pt")
    actor, critic = Actor(), Critic()
    if state is not None:
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
    return actor.eval(), critic.eval(), (state or {}).get("info", {})


def shipped_q(name: str) -> QNetwork:
    q, state = QNetwork(), load(models.model_dir(PRESET) / f"{name}.pt")
    if state is not None:
        q.load_state_dict(state["q"])
    return q.eval()


def shipped_classifier() -> WeatherClassifier:
    path = models.model_dir(PRESET) / "classifier.pt"
    return classifier.load_model(path) if path.exists() else WeatherClassifier().eval()


def synthetic_store(root: Path, horizon: int) -> DzStore:
    rng = np.random.default_rng(0)
    for mode in ("cloudy", "rainy"):
        for i in range(4):
            T = horizon + 20
            write_episode(root, mode, i, rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8),
                          rng.integers(0, 18, T), rng.normal(0.3, 0.5, T), rng.uniform(0, 80, (T + 1, 3)),
                          rng.normal(0.01, 0.02, T))
    write_index(root)
    return DzStore(root)


def evaluation_units(tmp: Path) -> tuple[dict, list[float]]:
    rates, intercepts = {}, []
    meta, critic, _ = shipped_actor("theta_meta")
    pi_c, pi_r = shipped_actor("theta_c")[0], shipped_actor("theta_r")[0]
    maml, maml_critic, maml_info = shipped_actor("theta_maml")
    clf = shipped_classifier()
    seeds = cola_seeds(PRESET, 48)  # the largest size below
    expert = driver(family("cloudy", PRESET.world)[0])

    def steps(out):  # evaluate's (episodes, trajectories) or evaluate_policy's episodes
        return int((out[0] if isinstance(out, tuple) else out)["steps"].sum())

    def unit(name, run, sizes):
        rates[name], b = slope(run, sizes)
        intercepts.append(b)
        print(f"{name}: {rates[name] * 1e3:.2f} ms per unit (intercept {b:.1f} s)", flush=True)

    evaluate(PRESET, "cloudy", expert, seeds[:2], horizon=10, observe=False, progress=False)  # start the workers
    unit("script_step", lambda n: steps(evaluate(PRESET, "cloudy", expert, seeds[:n], horizon=2 * H, observe=False,
                                                 progress=False)), (12, 48))
    unit("camera_step", lambda n: steps(evaluate_policy(PRESET, "dynamic", meta, seeds[:n], horizon=H,
                                                        progress=False)), (16, 48))
    store = synthetic_store(tmp / "dz", H)
    fast = FastCOLA(meta, store, COLAConfig(K=PRESET.cola_K, step_rule="fixed", step_size=1.0), critic)
    fast.precompute(20, progress=False)  # the store's first reads and the trunk's first forward
    rates["precompute_step"], _ = slope(lambda n: (fast.precompute(n, progress=False), n)[1], (100, 300))
    print(f"precompute_step: {rates['precompute_step'] * 1e3:.1f} ms", flush=True)
    agents = {
        "cola_step": COLAAgent(fast, clf, BayesFilter()),
        "qmix_step": QMixAgent(shipped_q("Q_c"), shipped_q("Q_r"), clf, BayesFilter(), behaviours=(pi_c, pi_r),
                               threshold=0.3),
        "switch_step": SwitchAgent(pi_c, pi_r, by="belief", classifier=clf, belief=BayesFilter()),
    }
    for name, agent in agents.items():
        unit(name, lambda n, a=agent: steps(evaluate(PRESET, "dynamic", a, seeds[:n], horizon=H, progress=False)),
             (16, 48))
    maml_agent = (MAMLAgent.from_info(maml, maml_critic, maml_info, K=PRESET.cola_K) if maml_info
                  else MAMLAgent(maml, maml_critic, K=PRESET.cola_K))
    unit("maml_step", lambda n: steps(evaluate(PRESET, "dynamic", maml_agent, seeds[:n], horizon=150,
                                               progress=False)), (2, 6))
    oracle = OracleAgent(ExactCOLA(meta, None, COLAConfig(K=PRESET.cola_K), critic), rollouts=PRESET.oracle_rollouts,
                         replan=PRESET.oracle_replan)
    unit("oracle_step", lambda n: steps(evaluate(PRESET, "dynamic", oracle, seeds[:n], horizon=100,
                                                 progress=False)), (2, 6))
    exact_all = COLAAgent(ExactCOLA(meta, store, COLAConfig(K=PRESET.cola_K, params="all"), critic), clf,
                          BayesFilter())
    rates["exact_step"], _ = slope(lambda n: steps(evaluate(PRESET, "dynamic", exact_all, seeds[:2], horizon=n,
                                                            progress=False)), (2, 5))
    print(f"exact_step: {rates['exact_step']:.2f} s", flush=True)
    belief_preset = dataclasses.replace(PRESET, horizon=H)
    unit("belief_step", lambda n: len(classifier.record_belief_episodes(belief_preset, clf, seeds[:n])), (4, 12))
    def dataset(k):  # 3k episodes of H steps (k per weather) on the 2 workers
        small = dataclasses.replace(PRESET, cls_episodes_stationary=k, cls_episodes_dynamic=k, cls_steps=H)
        classifier.build_dataset(small)
        return 3 * k * H

    unit("cls_step", dataset, (2, 6))
    return rates, intercepts


def training_units() -> dict:
    rates = {}
    kinds = {"a2c_step": "theta_c", "meta_step": "theta_meta", "maml_train_step": "theta_maml"}
    for unit, name in kinds.items():
        base = models.a2c_config(PRESET, name)

        def run(n, base=base, name=name):
            cfg = dataclasses.replace(base, max_steps=n, critic_warmup_steps=0, kl_anneal_steps=0, snapshots=1)
            a2c.train(cfg, init=shipped_actor(name)[:2], progress=False)  # a driver that does not crash at once
            return n

        rates[unit], b = slope(run, (2048, 6144))
        print(f"{unit}: {rates[unit] * 1e3:.2f} ms per env step (intercept {b:.1f} s)", flush=True)
    # The default preset's DAgger settings, in one weather, with the first teacher (a teacher's settings do not
    # change the cost; the experts' choice would take minutes of driving).
    cfg = dagger.DaggerConfig(episodes_per_mode=PRESET.dagger_episodes, steps=H, rounds=PRESET.dagger_rounds,
                              max_epochs=PRESET.dagger_max_epochs, seed=PRESET.seed, weathers=("cloudy",))
    student = shipped_actor("theta_c")[0]
    rates["dagger_state"], _ = slope(
        lambda n: len(dagger.record_round(PRESET, dataclasses.replace(cfg, episodes_per_mode=n), 1,
                                          student)["label"]), (2, 6))
    print(f"dagger_state: {rates['dagger_state'] * 1e3:.2f} ms", flush=True)
    data = dagger.record_round(PRESET, dataclasses.replace(cfg, episodes_per_mode=4), 1, student)
    n_train = int((~data["val"]).sum())
    fit_cfg = dataclasses.replace(cfg, patience=99)
    rates["fit_sample_epoch"], _ = slope(
        lambda e: (dagger.fit(Actor(), data, dataclasses.replace(fit_cfg, max_epochs=e), 0, progress=False),
                   e * n_train)[1], (1, 2))
    print(f"fit_sample_epoch: {rates['fit_sample_epoch'] * 1e3:.3f} ms", flush=True)
    frames = np.random.default_rng(0).integers(0, 256, (3000, 3, 84, 84), dtype=np.uint8)
    split = np.array(["train"] * 2400 + ["val"] * 600)
    cls_data = {"frames": frames, "label": np.arange(3000) % 2, "split": split}
    rates["cls_fit_sample_epoch"], _ = slope(
        lambda e: (classifier.train(cls_data, classifier.TrainConfig(epochs=e), progress=False), e * 2400)[1], (1, 2))
    print(f"cls_fit_sample_epoch: {rates['cls_fit_sample_epoch'] * 1e3:.3f} ms", flush=True)
    return rates


def q_unit() -> float:
    """Seconds of one fitted-Q iteration of one specialist (the two fit side by side, one core each) on a replay of
    ``eval_episodes`` x H transitions, from a replay of 2,400 (the cost is linear in the transitions)."""
    rng = np.random.default_rng(0)
    trajs = [{"frames": rng.integers(0, 256, (1201, 3, 84, 84), dtype=np.uint8),
              "actions": rng.integers(0, 18, 1200), "rewards": rng.normal(0.2, 0.1, 1200),
              "out_of_lane": np.zeros(1200, bool),
              "terminal": {"f_smr": 0.2, "f_cp": 0.0, "f_dts": 0.0, "collided": False, "out_of_lane": False}}
             for _ in range(2)]
    pi, critic = Actor().eval(), Critic().eval()
    rate, _ = slope(lambda i: (fit_q(trajs, critic, QConfig(iterations=i), False, actor=pi), i)[1], (1, 2))
    per_transition = rate / 2400
    print(f"q_iteration: {per_transition * 1e6:.1f} us per transition", flush=True)
    return per_transition * PRESET.eval_episodes * PRESET.horizon


def stage_unit() -> float:
    """A notebook that imports colalib's stage modules and loads a model, run by papermill (the kernel's start)."""
    import nbformat

    with tempfile.TemporaryDirectory() as tmp:
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(
            "import colalib.adapt.baselines, colalib.report.plots, colalib.learn.models, colalib.sim.rollout\n"
            "import matplotlib.pyplot as plt\nplt.figure(); plt.savefig('f.png')")])
        path = Path(tmp) / "probe.ipynb"
        nbformat.write(nb, path)
        t, _ = timed(lambda: subprocess.run([sys.executable, "-m", "papermill", str(path), str(path), "--cwd", tmp,
                                             "-k", "python3"], check=True, capture_output=True))
    return t


class Ledger(dict):
    """The rates measured so far, written to ``PARTIAL`` after each (with the evaluation units' intercepts)."""

    def __init__(self, resume: bool):
        super().__init__(json.loads(PARTIAL.read_text()) if resume and PARTIAL.exists() else {"rates": {}})

    def want(self, *units: str) -> bool:
        return not all(u in self["rates"] for u in units)

    def add(self, rates: dict, intercepts=()) -> None:
        self["rates"].update({k: float(v) for k, v in rates.items()})
        self.setdefault("intercepts", []).extend(float(b) for b in intercepts)
        results.write_json(PARTIAL, dict(self))


def main(argv=None) -> dict:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resume", action="store_true", help="keep the rates of a stopped run (cost_table.partial.json)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    ledger = Ledger(args.resume)
    evaluation = ("script_step", "camera_step", "precompute_step", "cola_step", "qmix_step", "switch_step",
                  "maml_step", "oracle_step", "exact_step", "belief_step", "cls_step")
    if ledger.want(*evaluation):
        with tempfile.TemporaryDirectory() as tmp:
            ledger.add(*evaluation_units(Path(tmp)))
    if ledger.want("a2c_step", "meta_step", "maml_train_step", "dagger_state", "fit_sample_epoch",
                   "cls_fit_sample_epoch"):
        ledger.add(training_units())
    if ledger.want("q_iteration"):
        ledger.add({"q_iteration": q_unit()})
    rates = dict(ledger["rates"])
    rates["call"] = float(np.mean([max(b, 0.0) for b in ledger["intercepts"]]))
    rates["stage"] = stage_unit()
    missing = sorted(set(cost.UNITS) - set(rates))
    if missing:
        raise RuntimeError(f"no measurement for {missing}")
    out = {"rates": {k: round(float(rates[k]), 7) for k in cost.UNITS}, "horizon": H, "units": cost.UNITS}
    sys.path.insert(0, str(results.ROOT / "tools"))
    from coldrun import _speed_probe  # noqa: E402  (the rate of a fixed single-thread workload: the machine's speed)

    out["machine_probe"] = _speed_probe(Path(sys.executable), results.ROOT)
    out["provenance"] = results.provenance(get_preset("default"), {"horizon": H, "resumed": args.resume}, [0],
                                           time.perf_counter() - t0)
    out["provenance"]["preset"] = "bench"
    results.write_json(OUT, out)
    PARTIAL.unlink(missing_ok=True)
    print(json.dumps(out["rates"], indent=1))
    return out


if __name__ == "__main__":
    main()
