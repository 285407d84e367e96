"""COLA as an agent, and the paper's four baselines, behind one interface.

Every agent implements ``colalib.sim.agent.Agent``: ``reset(seed, env)`` at the start of an episode,
``act(obs, info) -> action`` at each step (it acts with its current parameters theta_t, then adapts for the next
step, as in Algorithm 2), and ``observe(reward)`` after the env's step. ``trace`` holds per-step diagnostics
(belief, step size) that ``diagnostics(t)`` reports.

- ``PolicyAgent`` (``colalib.learn.agents``): a fixed policy (theta_base for the base baseline), sampling from
  pi(.|s; theta).
- ``COLAAgent``: classifier -> belief -> ``colalib.adapt.cola`` step -> act.
- ``MAMLAgent``: theta_MAML adapted at every step by one policy-gradient step on the PAST K transitions it
  experienced (reward-to-go within the window, rewards clipped to [-1, 1]): theta_t = theta_MAML + alpha g.
- ``QMixAgent``: a_t = argmax_a sum_z b_t(z) Q_z(s_t, a).
- ``OracleAgent``: eq. (CLO) solved with K-step futures rolled out from clones of the live env (true weather,
  true traffic) with the meta policy; the same linear/quadratic solve as COLA, on real instead of stored
  segments. Sample size ``rollouts`` futures per solve; to save cost it re-solves every ``replan`` steps and
  keeps theta_t in between (both stated in the results). The live env is never stepped by the rollouts.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from colalib.adapt import trpo
from colalib.adapt.cola import COLABase, SegmentBatch, reward_to_go
from colalib.learn.agents import PolicyAgent
from colalib.learn.nets import Actor, preprocess, sample_action, sample_actions


class COLAAgent(PolicyAgent):
    def __init__(self, cola: COLABase, classifier, belief):
        self.cola, self.classifier, self.belief = cola, classifier, belief

    def warm_up(self) -> None:
        self.cola.warm_up()

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.belief.reset()
        self.cola._apply(None)  # theta_1 = theta
        self.t = 0

    def act(self, obs, info=None) -> int:
        a = self.cola.act(obs, self.gen)  # pi(.|s_t; theta_t)
        b = self.belief.update(self.classifier.predict_proba(obs[3:]))
        diag = self.cola.step(self.t, b)  # theta_{t+1}
        self.trace.append({"belief": float(b[1]), **diag})
        self.t += 1
        return a


class QMixAgent(PolicyAgent):
    def __init__(self, q_c, q_r, classifier, belief):
        self.q = (q_c.eval(), q_r.eval())
        self.classifier, self.belief = classifier, belief

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.belief.reset()

    def mixture(self, obs, b) -> torch.Tensor:
        x = preprocess(obs)
        with torch.no_grad():
            return float(b[0]) * self.q[0](x)[0] + float(b[1]) * self.q[1](x)[0]

    def act(self, obs, info=None) -> int:
        b = self.belief.update(self.classifier.predict_proba(obs[3:]))
        self.trace.append({"belief": float(b[1])})
        return int(self.mixture(obs, b).argmax())


class MAMLAgent(PolicyAgent):
    def __init__(self, actor: Actor, K: int = 10, alpha: float = 0.01, params: str = "head"):
        if K < 1:
            raise ValueError(f"K must be >= 1, got {K}")
        super().__init__(actor)
        self.meta = copy.deepcopy(actor).eval()
        self.K, self.alpha = K, alpha
        self.params = trpo.select(self.actor, params if params == "head" else "all")
        self.meta_params = trpo.select(self.meta, params if params == "head" else "all")
        self.theta = trpo.get_flat(self.meta_params)

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.past: list = []  # (obs, action, reward) of the steps already taken
        trpo.set_flat(self.params, self.theta)

    def gradient(self) -> torch.Tensor:
        """Policy gradient at theta_MAML on the past K transitions only."""
        window = self.past[-self.K:]
        obs = preprocess(np.stack([o for o, _, _ in window]))
        acts = torch.as_tensor([a for _, a, _ in window])
        w = torch.as_tensor(reward_to_go(np.clip([r for _, _, r in window], -1, 1)), dtype=torch.float32)
        logp = torch.log_softmax(self.meta(obs), -1).gather(1, acts[:, None])[:, 0]
        grads = torch.autograd.grad((logp * w).sum(), list(self.meta_params.values()))
        return torch.cat([g.reshape(-1) for g in grads])

    def act(self, obs, info=None) -> int:
        if self.past and self.alpha != 0:  # alpha = 0 leaves theta_MAML as it is: no gradient to pay for
            trpo.set_flat(self.params, self.theta + self.alpha * self.gradient())
        a = sample_action(self.actor, obs, self.gen)
        self.past.append((obs, a, None))
        return a

    def observe(self, reward: float) -> None:
        o, a, _ = self.past[-1]
        self.past[-1] = (o, a, float(reward))
        self.past = self.past[-self.K:]


class OracleAgent(PolicyAgent):
    def __init__(self, cola: COLABase, rollouts: int = 4, replan: int = 5):
        if rollouts < 1 or replan < 1:
            raise ValueError(f"rollouts and replan must be >= 1, got {rollouts}, {replan}")
        self.cola, self.rollouts, self.replan = cola, rollouts, replan

    def reset(self, seed: int, env=None) -> None:
        if env is None:
            raise ValueError("the oracle needs the live env: reset(seed, env)")
        super().reset(seed, env)
        self.env = env.unwrapped
        self.cola._apply(None)
        self.t = 0
        self.rng = torch.Generator().manual_seed(int(seed) + 1)

    def futures(self, live_obs) -> tuple[list, list, list]:
        """K-step futures from clones of the live env under the meta policy theta (true weather): lists of
        observations (k_i, 6, 84, 84), actions (k_i,) and reward-to-go (k_i,), one per rollout i (k_i <= K: a
        rollout ends where its clone's episode ended). The clones step in lockstep, so the actions of all running
        rollouts come from one batched forward pass."""
        sims = [self.env.clone() for _ in range(self.rollouts)]
        obs = [live_obs] * self.rollouts
        xs, acts, rs = ([[] for _ in sims] for _ in range(3))
        running = list(range(self.rollouts))
        for _ in range(self.cola.cfg.K):
            actions = sample_actions(self.cola.meta, np.stack([obs[i] for i in running]), self.rng)
            still = []
            for i, a in zip(running, actions):
                xs[i].append(obs[i])
                acts[i].append(a)
                obs[i], r, done, _, _ = sims[i].step(a)
                rs[i].append(float(np.clip(r, -1, 1)))
                if not done:
                    still.append(i)
            running = still
            if not running:
                break
        return [np.stack(x) for x in xs], [np.array(a) for a in acts], [reward_to_go(r) for r in rs]

    def solve(self, live_obs) -> dict:
        obs_l, act_l, w_l = self.futures(live_obs)
        x = preprocess(np.concatenate(obs_l))
        inputs = x if self.cola.cfg.params == "all" else self.cola.meta.trunk(x).detach()
        batch = SegmentBatch({"true": inputs}, {"true": torch.as_tensor(np.concatenate(act_l))},
                             {"true": torch.as_tensor(np.concatenate(w_l), dtype=torch.float32)},
                             {"true": len(obs_l)})
        g = self.cola.gradient(batch, "true")
        d = trpo.conjugate_gradient(self.cola.fvp(batch), g, self.cola.cfg.cg_iters)
        scale = self.cola._step_scale(float(g @ d))
        self.cola._apply(scale * d)
        return {"scale": scale, "norm": float((scale * d).norm())}

    def act(self, obs, info=None) -> int:
        if self.t % self.replan == 0:
            self.trace.append(self.solve(obs))
        self.t += 1
        return self.cola.act(obs, self.gen)
