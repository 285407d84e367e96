"""COLA as an agent, and the paper's four baselines, behind one interface.

Every agent implements ``colalib.sim.agent.Agent``: ``reset(seed, env)`` at the start of an episode,
``act(obs, info) -> action`` at each step (it acts with its current parameters theta_t, then adapts for the next
step, as in Algorithm 2), and ``observe(reward)`` after the env's step. ``trace`` holds per-step diagnostics
(belief, step size) that ``diagnostics(t)`` reports.

- ``PolicyAgent`` (``colalib.learn.agents``): a fixed policy (theta_base for the base baseline), sampling from
  pi(.|s; theta).
- ``COLAAgent``: classifier -> belief -> ``colalib.adapt.cola`` step -> act.
- ``MAMLAgent``: theta_MAML adapted at every step by its meta-training inner step (``colalib.learn.maml.adapt``) on
  the PAST K transitions it experienced, with critic advantages.
- ``QMixAgent``: a_t = argmax_a sum_z b_t(z) Q_z(s_t, a), over the actions the specialists support (BCQ).
- ``SwitchAgent`` (a reference arm beyond the paper): the specialist of the current mode, pi_c while it is cloudy and
  pi_r while rainy, by the true label (what perfect mode knowledge buys with these specialists) or by the filter's
  most likely mode.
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
from colalib.adapt.cola import COLABase, SegmentBatch
from colalib.learn import maml
from colalib.learn.actor_critic import n_step_returns
from colalib.learn.agents import PolicyAgent
from colalib.learn.nets import Actor, preprocess, sample_action, sample_actions
from colalib.learn.objective import training_reward
from colalib.learn.qlearning import supported
from colalib.sim.actions import N_ACTIONS


def episode_belief(belief):
    """A fresh copy of ``belief`` for one lockstep episode (``LockstepAgent.episode``); None stays None."""
    if belief is None:
        return None
    belief = copy.deepcopy(belief)
    belief.reset()
    return belief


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
        kl = self.cola.last_kl  # KL(pi(.|s_t; theta_t) || pi(.|s_t; theta))
        b = self.belief.update(self.classifier.predict_proba(obs[3:]))
        diag = self.cola.step(self.t, b)  # theta_{t+1}
        self.trace.append({"belief": float(b[1]), "kl": kl, **diag})
        self.t += 1
        return a

    @property
    def LOCKSTEP(self) -> bool:  # noqa: N802 (colalib.sim.agent.can_lockstep's flag)
        """Head-only adaptation runs in lockstep: the trunk is theta's in every episode, so one batched trunk forward
        serves the batch and each episode applies its own adapted head."""
        return self.cola.cfg.params == "head"

    def episode(self, seed: int, env=None) -> dict:
        return {"gen": torch.Generator().manual_seed(int(seed)), "belief": episode_belief(self.belief), "t": 0,
                "head": None, "trace": []}

    @torch.no_grad()
    def act_batch(self, states: list[dict], obs, infos=None) -> list[int]:
        """``act`` for a batch of episodes: one trunk forward and one classifier forward for all of them; each
        episode's head theta_t (its last step's ``COLABase.delta`` from theta), its draw, its belief and its next
        step, as ``act`` computes them."""
        cola = self.cola
        features = cola.meta.trunk(preprocess(np.stack(obs)))
        meta_logits = cola.meta.head(features)
        probs = self.classifier.predict_proba(np.stack([o[3:] for o in obs]))
        actions = []
        for row, s in enumerate(states):
            head = s["head"] or {"weight": cola.meta.head.weight, "bias": cola.meta.head.bias}
            logits = torch.nn.functional.linear(features[row:row + 1], head["weight"], head["bias"])[0]
            kl = float(trpo.categorical_kl(logits.double(), meta_logits[row].double()))
            actions.append(int(torch.multinomial(torch.softmax(logits, 0), 1, generator=s["gen"])))
            b = s["belief"].update(probs[row])
            delta, diag = cola.delta(s["t"], b)
            s["head"] = None if delta is None else trpo.unflatten(cola.adapt, cola.theta + delta)
            s["trace"].append({"belief": float(b[1]), "kl": kl, **diag})
            s["t"] += 1
        return actions


class SwitchAgent(PolicyAgent):
    """a_t ~ pi_z(.|s_t) with z the mode at t: ``by = "label"`` reads the true label of the current state
    (``info["label"]``, privileged), ``by = "belief"`` the Bayesian filter's most likely mode (``classifier`` ->
    ``belief``, as COLA reads it; rainy when b_t(z_r) > 0.5). One generator, seeded with the episode seed, draws
    every action, whichever specialist acts."""

    BY = ("label", "belief")

    def __init__(self, pi_c: Actor, pi_r: Actor, by: str = "label", classifier=None, belief=None):
        if by not in self.BY:
            raise ValueError(f"by={by!r}: use one of {self.BY}")
        if by == "belief" and (classifier is None or belief is None):
            raise ValueError("by='belief' needs the classifier and a belief (e.g. BayesFilter())")
        self.actors = (copy.deepcopy(pi_c).eval(), copy.deepcopy(pi_r).eval())
        self.by, self.classifier, self.belief = by, classifier, belief

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        if self.belief is not None:
            self.belief.reset()

    def act(self, obs, info=None) -> int:
        """``act_batch`` on this episode alone (``reset``'s generator, belief and trace)."""
        return self.act_batch([{"gen": self.gen, "belief": self.belief, "trace": self.trace}], [obs], [info])[0]

    def episode(self, seed: int, env=None) -> dict:
        return {"gen": torch.Generator().manual_seed(int(seed)), "belief": episode_belief(self.belief), "trace": []}

    @torch.no_grad()
    def act_batch(self, states: list[dict], obs, infos) -> list[int]:
        """``act`` for a batch of episodes: each specialist's forward on the rows of the episodes in its mode."""
        modes, records = [], []
        if self.by == "belief":
            probs = self.classifier.predict_proba(np.stack([o[3:] for o in obs]))
            for s, p in zip(states, probs):
                b = s["belief"].update(p)
                modes.append(int(b[1] > 0.5))
                records.append({"belief": float(b[1])})
        else:
            if any(i is None or "label" not in i for i in infos):
                raise ValueError("SwitchAgent(by='label') needs the env's info with the state's 'label'")
            modes, records = [int(i["label"]) for i in infos], [{} for _ in infos]
        x = preprocess(np.stack(obs))
        probs = torch.empty(len(obs), N_ACTIONS)
        for z in set(modes):
            rows = [i for i, m in enumerate(modes) if m == z]
            probs[rows] = torch.softmax(self.actors[z](x[rows]), 1)
        actions = []
        for s, p, z, rec in zip(states, probs, modes, records):
            s["trace"].append({**rec, "mode": z})
            actions.append(int(torch.multinomial(p, 1, generator=s["gen"])))
        return actions


class QMixAgent(PolicyAgent):
    """a_t = argmax_a sum_z b_t(z) Q_z(s_t, a) over the actions the specialists support: with ``behaviours``
    (pi_c, pi_r, the specialists whose replays Q_c and Q_r were fitted on) the argmax runs over
    ``qlearning.supported(sum_z b_t(z) pi_z(.|s_t), threshold)``, the belief-weighted behaviour policy, the batch
    constraint of Q_z's targets (``colalib.learn.qlearning``, BCQ). ``threshold = 0``: the argmax over every action
    (the unconstrained mixture)."""

    def __init__(self, q_c, q_r, classifier, belief, behaviours=None, threshold: float = 0.0):
        if not 0.0 <= threshold < 1.0:
            raise ValueError(f"threshold={threshold!r}: use a share in [0, 1) (0 = argmax over every action)")
        if threshold > 0 and behaviours is None:
            raise ValueError(f"threshold={threshold}: pass behaviours=(pi_c, pi_r) (qmodels.load_q gives them), "
                             "or use threshold=0")
        self.q = (q_c.eval(), q_r.eval())
        self.behaviours = (None if threshold <= 0 else tuple(copy.deepcopy(a).eval() for a in behaviours))
        self.classifier, self.belief, self.threshold = classifier, belief, float(threshold)

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.belief.reset()

    def act(self, obs, info=None) -> int:
        """``act_batch`` on this episode alone (``reset``'s belief and trace)."""
        return self.act_batch([{"belief": self.belief, "trace": self.trace}], [obs], [info])[0]

    def episode(self, seed: int, env=None) -> dict:
        return {"belief": episode_belief(self.belief), "trace": []}

    @torch.no_grad()
    def act_batch(self, states: list[dict], obs, infos=None) -> list[int]:
        """``act`` for a batch of episodes: one forward of Q_c, Q_r, the behaviours and the classifier for all of
        them, each episode's belief, mixture and support from its own row."""
        x = preprocess(np.stack(obs))
        q = [net(x) for net in self.q]
        pi = None if self.behaviours is None else [torch.softmax(a(x), 1) for a in self.behaviours]
        probs = self.classifier.predict_proba(np.stack([o[3:] for o in obs]))
        actions = []
        for row, s in enumerate(states):
            b = s["belief"].update(probs[row])
            values = float(b[0]) * q[0][row] + float(b[1]) * q[1][row]
            mask = torch.ones(N_ACTIONS, dtype=torch.bool) if pi is None else \
                supported(sum(float(w) * p[row] for w, p in zip(b, pi)), self.threshold)
            s["trace"].append({"belief": float(b[1]), "supported": int(mask.sum())})
            actions.append(int(values.masked_fill(~mask, -torch.inf).argmax()))
        return actions


class MAMLAgent(PolicyAgent):
    """theta_MAML adapted at every step by its meta-training inner step (``colalib.learn.maml.adapt``: the same
    loss, all parameters, the same alpha, entropy term and advantage normalisation) on the past K transitions it
    experienced: the advantages are the n-step returns of the window's training rewards (``objective``),
    bootstrapped with theta_MAML's critic at the current state, minus V(s_h), as the trainer's support half computes
    them. ``from_info`` reads these settings from the model's training config."""

    LOCKSTEP = False  # each step adapts all parameters of its own copy: one episode at a time

    def __init__(self, actor: Actor, critic, K: int = 10, alpha: float = 0.01, entropy_coef: float = 0.01,
                 normalize: bool = True, gamma: float = 0.99, objective: str = "aligned"):
        if K < 1:
            raise ValueError(f"K must be >= 1, got {K}")
        if alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}")
        super().__init__(actor)
        self.meta, self.critic = copy.deepcopy(actor).eval(), copy.deepcopy(critic).eval()
        self.K, self.alpha, self.entropy_coef, self.normalize = K, alpha, entropy_coef, normalize
        self.gamma, self.objective = gamma, objective

    @classmethod
    def from_info(cls, actor: Actor, critic, info: dict, K: int = 10) -> MAMLAgent:
        """The agent with the inner step theta_MAML was trained with (its model info's ``config``: the synchronous
        trainer's ``entropy_coef`` and ``normalize_advantages``, or the asynchronous one's ``entropy_beta``, which
        does not normalise)."""
        cfg = info["config"]
        return cls(actor, critic, K=K, alpha=cfg["maml_alpha"],
                   entropy_coef=cfg.get("entropy_coef", cfg.get("entropy_beta", 0.01)),
                   normalize=cfg.get("normalize_advantages", False), gamma=cfg.get("gamma", 0.99),
                   objective=cfg.get("objective", "aligned"))

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.past: list = []  # [obs, action, env reward, training reward] of the steps already taken
        self.actor = self.meta

    def window(self, obs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x, actions, advantages) of the past K transitions, bootstrapped from V(obs), the current state."""
        window = self.past[-self.K:]
        x = preprocess(np.stack([o for o, _, _, _ in window]))
        with torch.no_grad():
            values = self.critic(x).numpy()
            bootstrap = float(self.critic(preprocess(obs))[0])
        returns = n_step_returns([w for _, _, _, w in window], bootstrap, self.gamma)
        return x, torch.as_tensor([a for _, a, _, _ in window]), torch.as_tensor(returns - values, dtype=torch.float32)

    def act(self, obs, info=None) -> int:
        if self.past:
            o, a, r, _ = self.past[-1]  # info is the step's that earned r: its training reward
            self.past[-1] = (o, a, r, training_reward(self.objective, r, info or {"f_smr": r, "out_of_lane": False}))
        if self.past and self.alpha != 0:  # alpha = 0 leaves theta_MAML as it is: no gradient to pay for
            self.actor = maml.adapt(self.meta, *self.window(obs), self.alpha, self.entropy_coef, self.normalize)
        a = sample_action(self.actor, obs, self.gen)
        self.past.append((obs, a, None, None))
        return a

    def observe(self, reward: float) -> None:
        o, a, _, _ = self.past[-1]
        self.past[-1] = (o, a, float(reward), None)
        self.past = self.past[-self.K:]


class OracleAgent(PolicyAgent):
    LOCKSTEP = False  # it clones the live env at its replanning steps: one episode at a time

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
        observations (k_i, 6, 84, 84), actions (k_i,) and COLA's weights W (k_i,) (``COLABase.weights``: critic
        advantages of the training rewards bootstrapped at the rollout's last state, or the clipped reward-to-go),
        one per rollout i (k_i <= K: a rollout ends where its clone's episode ended). The clones step in lockstep,
        so the actions of all running rollouts come from one batched forward pass."""
        cfg = self.cola.cfg
        sims = [self.env.clone() for _ in range(self.rollouts)]
        obs = [live_obs] * self.rollouts
        xs, acts, rs, trs = ([[] for _ in sims] for _ in range(4))
        ended = [False] * self.rollouts
        running = list(range(self.rollouts))
        for _ in range(cfg.K):
            actions = sample_actions(self.cola.meta, np.stack([obs[i] for i in running]), self.rng)
            still = []
            for i, a in zip(running, actions):
                xs[i].append(obs[i])
                acts[i].append(a)
                obs[i], r, done, _, info = sims[i].step(a)
                rs[i].append(float(r))
                trs[i].append(training_reward(cfg.objective, r, info))
                if done:
                    ended[i] = True
                else:
                    still.append(i)
            running = still
            if not running:
                break
        if cfg.estimator == "critic":  # V of every visited state and of each rollout's last one, one forward pass
            with torch.no_grad():
                v = self.cola.critic(preprocess(np.stack([s for i in range(self.rollouts) for s in (*xs[i], obs[i])])))
            v = np.split(v.numpy().astype(np.float64), np.cumsum([len(x) + 1 for x in xs])[:-1])
        weights = []
        for i in range(self.rollouts):
            ep = {"rewards": np.array(rs[i]), "train_rewards": np.array(trs[i])}
            if cfg.estimator == "critic":
                ep["values"] = np.append(v[i][:-1], 0.0 if ended[i] else v[i][-1])
            weights.append(self.cola.weights(ep, 0, len(rs[i])))
        return [np.stack(x) for x in xs], [np.array(a) for a in acts], weights

    def solve(self, live_obs) -> dict:
        obs_l, act_l, w_l = self.futures(live_obs)
        x = preprocess(np.concatenate(obs_l))
        inputs = x if self.cola.cfg.params == "all" else self.cola.meta.trunk(x).detach()
        batch = SegmentBatch({"true": inputs}, {"true": torch.as_tensor(np.concatenate(act_l))},
                             {"true": torch.as_tensor(np.concatenate(w_l), dtype=torch.float32)},
                             {"true": len(obs_l)})
        g = self.cola.gradient(batch, "true")
        d = trpo.conjugate_gradient(self.cola.fvp(batch), g, self.cola.cfg.cg_iters)
        step, diag = self.cola.step_from(d, float(g @ d), lambda: batch, {"true": 1.0})
        self.cola._apply(step)
        return {**diag, "norm": float(step.norm())}

    def act(self, obs, info=None) -> int:
        if self.t % self.replan == 0:
            self.trace.append(self.solve(obs))
        self.t += 1
        return self.cola.act(obs, self.gen)
