"""Stage 03's arms in lockstep vs one episode at a time: env steps per second of ``colalib.sim.rollout.evaluate``
with each arm's batched ``act_batch`` (``colalib.sim.agent.LockstepAgent``) and with ``lockstep=0``, in one run on
this machine's 2 worker processes.

The arms: COLA (fast path, head-only adaptation at a fixed step that moves the policy, the Bayesian filter on the
classifier), Q-mix (Q_c, Q_r, the behaviours' support, the filter) and the switch arm by belief, each on untrained
seeded networks (a forward's cost does not depend on the weights) and COLA on a synthetic D_z of theta's size per
step (the fast path's online step reads only its precomputed d_{z,t}, G_t). Each arm runs the same seeds in dynamic
weather both ways, in alternating rounds in the same process; the ratio of the median rates is the measurement, and
every round checks that both give the same episodes. Writes results/benchmarks/eval_arms_lockstep.json.

    .venv/bin/python benchmarks/eval_arms_lockstep.py [--episodes 32] [--horizon 400] [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import torch

from colalib.adapt.baselines import COLAAgent, QMixAgent, SwitchAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import COLAConfig, FastCOLA
from colalib.learn.classifier import WeatherClassifier
from colalib.learn.nets import Actor, Critic, QNetwork
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_seeds
from colalib.sim.rollout import LOCKSTEP_BATCH, evaluate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cost_table import synthetic_store  # noqa: E402  (a D_z of theta's size per step, random frames)


def arms(horizon: int, root: Path) -> dict:
    store = synthetic_store(root, horizon)
    torch.manual_seed(0)
    meta, critic, pi_c, pi_r = Actor().eval(), Critic().eval(), Actor().eval(), Actor().eval()
    classifier = WeatherClassifier().eval()
    fast = FastCOLA(meta, store, COLAConfig(K=10, step_rule="fixed", step_size=10.0), critic)
    fast.precompute(horizon, progress=False)
    return {"COLA": COLAAgent(fast, classifier, BayesFilter()),
            "Q-mix": QMixAgent(QNetwork(), QNetwork(), classifier, BayesFilter(), behaviours=(pi_c, pi_r),
                               threshold=0.3),
            "switch (belief)": SwitchAgent(pi_c, pi_r, by="belief", classifier=classifier, belief=BayesFilter())}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--horizon", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    preset = get_preset("default")
    seeds = cola_seeds(preset, args.episodes)
    kw = dict(horizon=args.horizon, keep_steps=True, progress=False)
    out = {"episodes": args.episodes, "horizon": args.horizon, "batch": LOCKSTEP_BATCH, "workers": 2, "arms": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, agent in arms(args.horizon, Path(tmp)).items():
            rates = {"one_at_a_time": [], "lockstep": []}
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                ref, ref_st = evaluate(preset, "dynamic", agent, seeds, lockstep=0, **kw)
                rates["one_at_a_time"].append(ref["steps"].sum() / (time.perf_counter() - t0))
                t0 = time.perf_counter()
                got, got_st = evaluate(preset, "dynamic", agent, seeds, **kw)
                rates["lockstep"].append(got["steps"].sum() / (time.perf_counter() - t0))
                pd.testing.assert_frame_equal(got, ref)
                pd.testing.assert_series_equal(got_st["action"], ref_st["action"])
            med = {k: statistics.median(v) for k, v in rates.items()}
            out["arms"][name] = {"one_at_a_time_steps_per_s": round(med["one_at_a_time"], 1),
                                 "lockstep_steps_per_s": round(med["lockstep"], 1),
                                 "ratio": round(med["lockstep"] / med["one_at_a_time"], 2), "same_episodes": True,
                                 "env_steps": int(ref["steps"].sum())}
            print(name, out["arms"][name], flush=True)
    results.write_benchmark("eval_arms_lockstep", out, args)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
