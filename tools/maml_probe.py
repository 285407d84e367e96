"""How far does MAML's inner step move theta_MAML, in training and online? A probe on validation seeds.

    python tools/maml_probe.py [--preset default] [--episodes 3] [--updates 3]

Stage 03's MAML baseline (``colalib.adapt.baselines.MAMLAgent``) adapts theta_MAML at every step by its meta-training
inner step (``colalib.learn.maml.adapt``: the same loss, parameters, alpha, entropy term and advantage normalisation)
on the past K (``preset.cola_K``) transitions of its episode, and crashes in about half of the evaluation episodes
where unadapted theta_MAML crashes in none (stage 05's ``sensitivity.csv``). This probe measures the size of that
one step in both uses, as KL(pi_adapted || pi_MAML) in nats per state:

- **training**: ``--updates`` updates of the synchronous trainer in mode ``maml`` from the shipped theta_MAML with its
  own training config (``models.a2c_config``; episode seeds of a probe stream, 12345), every inner step recorded on
  its support batch (the first half of the rollout: 8 steps x 8 envs per mode);
- **online**: ``--episodes`` dynamic-weather episodes of the MAML agent on stage 03's validation seeds
  (``seeding.cola_validation_seeds``, disjoint from the evaluation seeds), at every step the KL at the current state
  and how likely the adapted and the unadapted policy are to repeat the previous action.

Writes ``results/probes/maml_step_<preset>.json`` (per record, with provenance). No evaluation seed is read.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TRAIN_SEED = 12345
"""Seed of the probe's training updates (their episodes): not a stage's stream."""


def kl_and_prob(adapted, base, x, actions):
    """KL(adapted || base) per state of x and both policies' probabilities of ``actions`` (B,)."""
    import torch

    with torch.no_grad():
        lp, lq = torch.log_softmax(adapted(x), 1), torch.log_softmax(base(x), 1)
    kl = (lp.exp() * (lp - lq)).sum(1)
    return kl, lp.exp().gather(1, actions[:, None])[:, 0], lq.exp().gather(1, actions[:, None])[:, 0]


def training_steps(preset, actor, critic, updates: int) -> list[dict]:
    """Every inner step of ``updates`` MAML training updates from (actor, critic), on its support batch."""
    from colalib.learn import a2c, maml, models

    records, inner = [], maml.adapt

    def recorded(actor_, x, actions, adv, alpha, entropy_coef, normalize=True):
        out = inner(actor_, x, actions, adv, alpha, entropy_coef, normalize)
        kl, p_adapted, p_base = kl_and_prob(out, actor_, x, actions)
        records.append({"batch": len(x), "kl_median": float(kl.median()), "kl_mean": float(kl.mean()),
                        "p_taken_adapted": float(p_adapted.mean()), "p_taken_base": float(p_base.mean())})
        return out

    cfg = models.a2c_config(preset, "theta_maml")
    cfg = dataclasses.replace(cfg, max_steps=updates * cfg.n_step * cfg.n_envs, snapshots=0, critic_warmup_steps=0,
                              seed=TRAIN_SEED)
    maml.adapt = recorded  # the trainer calls maml.adapt through the module (colalib.learn.a2c_maml)
    try:
        a2c.train(cfg, init=(actor, critic), progress=False)
    finally:
        maml.adapt = inner
    return records


def online_episodes(preset, actor, critic, info, seeds: list[int]) -> list[dict]:
    """The MAML agent's episodes on ``seeds``: per episode its return, crash, and the medians / means over its steps
    of the online step's KL at the current state and of the probability of repeating the previous action."""
    import numpy as np
    import torch

    from colalib.adapt.baselines import MAMLAgent
    from colalib.learn.nets import preprocess
    from colalib.sim.env import make_env

    out = []
    for seed in seeds:
        env, agent = make_env(preset, "dynamic"), MAMLAgent.from_info(actor, critic, info, K=preset.cola_K)
        obs, step_info = env.reset(seed=seed)
        agent.reset(seed, env)
        kls, rep_adapted, rep_base, repeats, prev, total, done = [], [], [], [], None, 0.0, False
        while not done:
            a = agent.act(obs, step_info)
            if prev is not None:
                kl, p_a, p_b = kl_and_prob(agent.actor, actor, preprocess(obs), torch.as_tensor([prev]))
                kls.append(float(kl[0]))
                rep_adapted.append(float(p_a[0]))
                rep_base.append(float(p_b[0]))
                repeats.append(a == prev)
            prev = a
            obs, r, done, _, step_info = env.step(a)
            agent.observe(r)
            total += r
        env.close()
        out.append({"seed": int(seed), "return": float(total), "steps": int(step_info["t"]),
                    "collided": bool(step_info["collided"]), "kl_median": float(np.median(kls)),
                    "kl_mean": float(np.mean(kls)), "repeat_rate": float(np.mean(repeats)),
                    "p_repeat_adapted": float(np.mean(rep_adapted)), "p_repeat_base": float(np.mean(rep_base))})
        print(out[-1], flush=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--out", type=Path, default=ROOT / "results" / "probes")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.updates < 1:
        raise SystemExit(f"--episodes and --updates must be >= 1, got {args.episodes} and {args.updates}")

    import torch

    from colalib.learn import models
    from colalib.pipeline import results
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.seeding import cola_validation_seeds

    torch.set_num_threads(1)
    preset = get_preset(args.preset)
    actor, critic, info = models.load_actor_critic(preset, "theta_maml")
    t0 = time.perf_counter()
    train = training_steps(preset, actor, critic, args.updates)
    seeds = cola_validation_seeds(preset, args.episodes)
    online = online_episodes(preset, actor, critic, info, seeds)
    summary = {"alpha": info["config"]["maml_alpha"], "K": preset.cola_K, "training": train, "online": online}
    params = {**vars(args), "out": str(args.out)}
    results.write_json(args.out / f"maml_step_{preset.name}.json",
                       {**summary, "provenance": results.provenance(preset, params, seeds, time.perf_counter() - t0)})
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
