"""COLA: conjectural online lookahead adaptation (paper Sec. 3, Algorithm 2, Appendix "Off-policy Approximation").

At every online step t the agent updates its belief b_t over Z_hat = {z_c, z_r} and adapts the meta policy theta:

    g_hat(b_t; theta) = sum_z b_t(z) g_hat_{z,t},
    g_hat_{z,t} = mean over the stored trajectories of mode z of  sum_h grad log pi(a_h | s_h; theta) W_h,

where the sum runs over the time-aligned K-step segment tau_hat_t^K = (s_t, a_t, ..., s_{t+K}) of each trajectory in
D_z. The weight W_h (``COLAConfig.estimator``):

- ``critic`` (default; the paper's implementation, Sec. 2: "the cumulative reward R^h(tau) in g(tau; theta) is
  replaced with a Q-value estimator (critic)"): the advantage under theta_meta's critic V and its training
  objective, ``A_h = sum_{j=h}^{t+k-1} gamma^(j-h) r_j + gamma^(t+k-h) V(s_{t+k}) - V(s_h)`` with r the stored
  training rewards of D_z and V(s_{t+k}) = 0 when the episode ended at t + k (``critic_advantages``);
- ``reinforce``: the reward-to-go R^h = sum_{k >= h} r_k within the segment of the env rewards (clipped to [-1, 1]
  with ``reward_clip``), no baseline (this artifact's earlier estimator; with a mean baseline the direction had
  cosine 0.006-0.41 to it on smoke models: it mostly said "make the sampled actions likelier").

A_hat_t is the KL Hessian (Fisher) of pi(.|s; theta) over the states of all segments at t (shared by the modes),
and theta_{t+1} = theta + step, x = A_hat_t^-1 g_hat (CG), with the step rule ``COLAConfig.step_rule``:

- ``fixed``: step = alpha x, the paper's fixed step (its Appendix: a fixed step size works);
- ``trust_region``: step = sqrt(2 delta / g^T x) x, the solution of eq. (opa), then (``line_search``) backtracked
  (``trpo.line_search``) until the mean KL over the segment states is <= delta and the surrogate
  sum_z b(z) mean_segments sum_h pi_theta'(a_h|s_h) / pi_theta(a_h|s_h) W_h improves on theta; no step if none does.

Stage 03 chooses the rule and its size on validation seeds (``colalib.adapt.selection``).

End of stored trajectories: one that ended before t (a collision) has no segment at t; one that ends within [t, t + K)
contributes its shorter segment; a mode with none running at t has gradient zero, and with none of any mode
theta_{t+1} = theta. Nothing is resampled. Two ways to compute the same step: the exact path (``ExactCOLA``) solves
CG online at every step, as the paper states it; the fast path (``FastCOLA``) uses that theta and D_z are fixed:
``precompute`` stores d_{z,t} = A_t^-1 g_{z,t} and G_t[z, z'] = g_{z,t}^T d_{z',t} offline, and online
x = sum_z b_t(z) d_{z,t}, g^T x = b^T G_t b (equal with converged CG, A^-1 being linear; tested). Each step depends on
t, b_t and theta only (``delta``), so a batch of episodes shares one COLA (``COLAAgent.act_batch``).

Which parameters adapt is ``COLAConfig.params``: ``"head"`` (the actor's output layer; the trunk's features of every
stored state are computed once, so the Fisher products are cheap) or ``"all"`` (every actor parameter, as the
authors' code; exact path only, since d_{z,t} for 1.68 M parameters at every t would not fit in memory).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from colalib.adapt import trpo
from colalib.learn.actor_critic import n_step_returns
from colalib.learn.nets import Actor, Critic, preprocess
from colalib.sim.weather import MODES  # belief index 0 = z_c, 1 = z_r

ESTIMATORS = ("critic", "reinforce")
STEP_RULES = ("fixed", "trust_region")
STEP_FIELDS = ("step_rule", "step_size", "max_kl", "line_search")
"""The fields applied online (not part of the fast path's precomputed d_{z,t}, G_t)."""


@dataclass
class COLAConfig:
    K: int = 10
    """Lookahead horizon (paper: 10 in the main results; 5 and 20 in Table K)."""
    estimator: str = "critic"
    """W_h of g_hat: ``critic`` advantages (the paper's implementation) or ``reinforce`` reward-to-go."""
    gamma: float = 0.99
    """Discount of the critic advantages (theta_meta's training discount)."""
    step_rule: str = "fixed"
    """``fixed`` (alpha A^-1 g) or ``trust_region`` (eq. opa with delta = ``max_kl``)."""
    step_size: float = 1.0
    """alpha of the fixed rule (0: no adaptation, theta_t = theta)."""
    max_kl: float = 0.01
    """delta of the trust-region rule."""
    line_search: bool = True
    """Trust-region rule: backtrack on KL and the surrogate (``trpo.line_search``)."""
    damping: float = 0.1
    cg_iters: int = 10
    params: str = "head"
    """``head`` or ``all``."""
    reward_clip: bool = True
    """``reinforce`` estimator: clip the env rewards to [-1, 1]."""
    objective: str = "aligned"
    """theta_meta's training objective (``colalib.learn.objective``): the rewards its critic estimates (D_z stores
    them; the oracle computes them on its futures)."""

    def __post_init__(self):
        if int(self.K) != self.K or self.K < 1:
            raise ValueError(f"K must be an integer >= 1, got {self.K!r}")
        if self.params not in ("head", "all"):
            raise ValueError(f"params must be 'head' or 'all', got {self.params!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.step_rule not in STEP_RULES:
            raise ValueError(f"step_rule must be one of {STEP_RULES}, got {self.step_rule!r}")
        if self.max_kl <= 0:
            raise ValueError(f"max_kl must be > 0, got {self.max_kl!r}")
        if self.step_size < 0:
            raise ValueError(f"step_size (alpha) must be >= 0, got {self.step_size!r}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")

    def label(self) -> str:
        """The step rule and size, e.g. ``fixed alpha=0.5`` or ``trust_region delta=0.01``."""
        return (f"fixed alpha={self.step_size:g}" if self.step_rule == "fixed"
                else f"trust_region delta={self.max_kl:g}")


def reward_to_go(rewards: np.ndarray) -> np.ndarray:
    """R^h = sum_{k >= h} r_k within a segment. (k,) -> (k,)."""
    return np.cumsum(np.asarray(rewards, dtype=np.float64)[::-1])[::-1].copy()


def critic_advantages(rewards: np.ndarray, values: np.ndarray, bootstrap: float, gamma: float) -> np.ndarray:
    """A_h = sum_{j=h}^{k-1} gamma^(j-h) r_j + gamma^(k-h) bootstrap - V(s_h) for h = 0 .. k-1 of one segment:
    rewards (k,), values (k,) = V(s_h), bootstrap = V(s_k) (0 when the episode ended at s_k). (k,) -> (k,)."""
    rewards, values = np.asarray(rewards, np.float64), np.asarray(values, np.float64)
    if rewards.shape != values.shape:
        raise ValueError(f"rewards {rewards.shape} and values {values.shape} must both have one entry per step")
    return n_step_returns(rewards, float(bootstrap), gamma) - values


@torch.no_grad()
def batched(net, obs: np.ndarray, batch: int = 256) -> torch.Tensor:
    """``net`` on uint8 observations (N, 6, 84, 84), ``batch`` at a time (the stored episodes are long)."""
    return torch.cat([net(preprocess(obs[i:i + batch])) for i in range(0, len(obs), batch)])


class SegmentBatch:
    """The segments of every mode at one t, as the inputs the chosen parameter set needs."""

    def __init__(self, inputs: dict[str, torch.Tensor], actions: dict[str, torch.Tensor],
                 weights: dict[str, torch.Tensor], counts: dict[str, int]):
        self.inputs, self.actions, self.weights, self.counts = inputs, actions, weights, counts

    @property
    def all_inputs(self) -> torch.Tensor | None:
        xs = [x for x in self.inputs.values() if len(x)]
        return torch.cat(xs) if xs else None


class COLABase:
    """Shared machinery: the adapted module, its parameter view, and the per-t gradients, Fisher and step rule.

    ``critic``: theta_meta's critic (needed by the ``critic`` estimator; never adapted)."""

    def __init__(self, actor: Actor, store, cfg: COLAConfig, critic: Critic | None = None):
        if cfg.estimator == "critic" and critic is None:
            raise ValueError("the critic estimator needs theta_meta's critic: COLA(actor, store, cfg, critic=...) "
                             "(models.load_actor_critic), or COLAConfig(estimator='reinforce')")
        self.cfg, self.store = cfg, store
        self.critic = None if critic is None else copy.deepcopy(critic).eval()
        self.meta = copy.deepcopy(actor).eval()  # theta, never modified
        self.actor = copy.deepcopy(actor).eval()  # theta_t, what acts
        if cfg.params == "head":
            self.module = self.meta.head
            self.adapt = trpo.select(self.actor.head, "all")
        else:
            self.module = self.meta
            self.adapt = trpo.select(self.actor, "all")
        self.theta = trpo.get_flat(trpo.select(self.module, "all"))
        self._feature_cache: dict = {}

    def warm_up(self) -> None:
        """Read what the online steps need of D_z now (the head path's trunk features, the all-parameter path's
        frames) instead of at the first steps; ``evaluate`` calls it in each worker before the first episode, so a
        timed episode measures steps, not this one-time read. Changes no number."""
        if self.store is None:
            return
        for mode in MODES:
            for episode in range(len(self.store.by_mode.get(mode, []))):
                self._episode(mode, episode)

    # -- what the segments of one stored episode need, read once ---------------------------------------
    @torch.no_grad()
    def _episode(self, mode: str, episode: int) -> dict:
        """One stored episode, read from D_z once: actions (T,), the weights' inputs (env rewards (T,); with the
        critic estimator, training rewards (T,) and V(s_0..s_T) (T + 1,), V(s_T) = 0 since an episode ends in a
        terminal state, a crash or t = H) and, on the head path, trunk features (T, 512). (Reading segments from
        the store at every t would decompress every episode file about K times per step.)"""
        key = (mode, episode)
        if key not in self._feature_cache:
            T = self.store.lengths(mode)[episode]
            seg = self.store.segment(mode, episode, 0, T)
            ep = {"actions": seg["actions"], "rewards": seg["rewards"]}
            if self.cfg.params == "head":
                ep["features"] = batched(self.meta.trunk, seg["obs"])
            if self.cfg.estimator == "critic":
                if "train_rewards" not in seg:
                    raise ValueError(f"D_z at {self.store.root} has no training rewards (recorded by older code); "
                                     "rerun stage 01_meta_training, or use COLAConfig(estimator='reinforce')")
                values = batched(self.critic, seg["obs"])
                ep["train_rewards"] = seg["train_rewards"]
                ep["values"] = np.append(values.numpy().astype(np.float64), 0.0)
            self._feature_cache[key] = ep
        return self._feature_cache[key]

    def weights(self, ep: dict, t: int, k: int) -> np.ndarray:
        """W_h of the segment [t, t + k) of one stored episode (``_episode``'s record)."""
        if self.cfg.estimator == "critic":
            return critic_advantages(ep["train_rewards"][t:t + k], ep["values"][t:t + k], ep["values"][t + k],
                                     self.cfg.gamma)
        r = ep["rewards"][t:t + k]
        return reward_to_go(np.clip(r, -1.0, 1.0) if self.cfg.reward_clip else r)

    def _segment(self, mode: str, episode: int, t: int) -> tuple[torch.Tensor, np.ndarray, np.ndarray] | None:
        """(inputs, actions, W) of tau_hat_t^K of one episode, or None when it had ended before t."""
        T = self.store.lengths(mode)[episode]
        if t >= T:
            return None
        ep = self._episode(mode, episode)
        k = min(self.cfg.K, T - t)
        if self.cfg.params == "all":
            x = preprocess(self.store.segment(mode, episode, t, self.cfg.K)["obs"])
        else:
            x = ep["features"][t:t + k]
        return x, ep["actions"][t:t + k], self.weights(ep, t, k)

    def batch_at(self, t: int) -> SegmentBatch:
        inputs, actions, weights, counts = {}, {}, {}, {}
        for mode in MODES:
            xs, acts, ws, n = [], [], [], 0
            for ep in range(len(self.store.by_mode.get(mode, []))):
                seg = self._segment(mode, ep, t)
                if seg is None:
                    continue
                x, a, w = seg
                xs.append(x)
                acts.append(torch.as_tensor(a))
                ws.append(torch.as_tensor(w, dtype=torch.float32))
                n += 1
            inputs[mode] = torch.cat(xs) if xs else torch.zeros(0)
            actions[mode] = torch.cat(acts) if acts else torch.zeros(0, dtype=torch.long)
            weights[mode] = torch.cat(ws) if ws else torch.zeros(0)
            counts[mode] = n
        return SegmentBatch(inputs, actions, weights, counts)

    def gradient(self, batch: SegmentBatch, mode: str) -> torch.Tensor:
        """g_hat_{z,t}: mean over segments of sum_h grad log pi(a_h|s_h) W_h (zero without segments)."""
        params = trpo.select(self.module, "all")
        if batch.counts[mode] == 0:
            return torch.zeros_like(self.theta)
        logp = torch.log_softmax(self.module(batch.inputs[mode]), -1)
        obj = (logp.gather(1, batch.actions[mode][:, None])[:, 0] * batch.weights[mode]).sum() / batch.counts[mode]
        grads = torch.autograd.grad(obj, list(params.values()))
        return torch.cat([g.reshape(-1) for g in grads]).detach()

    def fvp(self, batch: SegmentBatch):
        x = batch.all_inputs
        params = trpo.select(self.module, "all")
        return lambda v: trpo.fisher_vector_product(self.module, params, x, v, self.cfg.damping)

    def step_from(self, x: torch.Tensor, gAg: float, batch_of=None, belief=None) -> tuple[torch.Tensor, dict]:
        """The step of the configured rule from the natural-gradient direction x = A^-1 g (g^T x = ``gAg``);
        ``batch_of()`` gives the segment batch and ``belief`` the weights of the modes the trust-region line search
        evaluates (called only then). Returns (step, diagnostics)."""
        if self.cfg.step_rule == "fixed":
            scale = float(self.cfg.step_size)
            return scale * x, {"scale": scale, "backtracks": 0}
        scale = float(np.sqrt(2.0 * self.cfg.max_kl / gAg)) if gAg > 0 else 0.0
        step, k = scale * x, 0
        if self.cfg.line_search and scale > 0:
            batch = batch_of()
            step, k = trpo.line_search(step, *self._kl_and_improvement(batch, belief), self.cfg.max_kl)
            scale *= trpo.BACKTRACK ** k if k < trpo.MAX_BACKTRACKS else 0.0
        return step, {"scale": scale, "backtracks": k}

    def _kl_and_improvement(self, batch: SegmentBatch, belief):
        """``trpo.kl_and_surrogate`` over the segment states at t: the surrogate
        sum_z b(z) mean_segments sum_h (ratio_h - 1) W_h, every mode's rows weighted by b(z) / n_z (``belief``: an
        array over ``MODES``, or a dict by the batch's group names)."""
        order = [m for m in batch.inputs if batch.counts.get(m, 0)]  # the row order of all_inputs
        coef = {m: float(belief[m] if isinstance(belief, dict) else belief[MODES.index(m)]) / batch.counts[m]
                for m in order}
        actions = torch.cat([batch.actions[m] for m in order])
        weights = torch.cat([batch.weights[m] * coef[m] for m in order])
        return trpo.kl_and_surrogate(self.module, trpo.select(self.module, "all"), batch.all_inputs, actions, weights)

    def step(self, t: int, belief: np.ndarray) -> dict:
        """Adapt theta_{t+1} from b_t (the subclass's ``delta``); returns the diagnostics (step scale, |delta|)."""
        delta, diag = self.delta(t, belief)
        self._apply(delta)
        return diag

    def _apply(self, delta: torch.Tensor | None) -> None:
        trpo.set_flat(self.adapt, self.theta if delta is None else self.theta + delta)

    @torch.no_grad()
    def act(self, obs, generator: torch.Generator | None = None) -> int:
        """a ~ pi(.|s_t; theta_t) (``sample_action``'s draw); ``last_kl`` = KL(pi(.|s_t; theta_t) || pi(.|s_t; theta)),
        how far adaptation moved the policy here (in float64: from float32 log-probabilities a small KL loses ~1e-4)."""
        x = preprocess(obs)
        if self.cfg.params == "head":
            features = self.actor.trunk(x)
            logits, meta_logits = self.actor.head(features), self.meta.head(features)
        else:
            logits, meta_logits = self.actor(x), self.meta(x)
        self.last_kl = float(trpo.categorical_kl(logits[0].double(), meta_logits[0].double()))
        return int(torch.multinomial(torch.softmax(logits[0], 0), 1, generator=generator))


class ExactCOLA(COLABase):
    """Algorithm 2 with the CG solve online at every step."""

    def delta(self, t: int, belief: np.ndarray) -> tuple[torch.Tensor | None, dict]:
        """theta_{t+1} - theta from b_t (None: no segment at t, theta_{t+1} = theta) and the diagnostics (step
        scale, |delta|). Depends on t, b_t and theta only: a batch of episodes shares one COLA."""
        batch = self.batch_at(t)
        if batch.all_inputs is None:
            return None, {"scale": 0.0, "backtracks": 0, "norm": 0.0}
        g = sum(float(belief[i]) * self.gradient(batch, m) for i, m in enumerate(MODES))
        x = trpo.conjugate_gradient(self.fvp(batch), g, self.cfg.cg_iters)
        delta, diag = self.step_from(x, float(g @ x), lambda: batch, belief)
        return delta, {**diag, "norm": float(delta.norm())}



class FastCOLA(COLABase):
    """Algorithm 2 from a precomputed store of d_{z,t} and G_t (``precompute``)."""

    def warm_up(self) -> None:
        """Nothing to read: the online steps use only the precomputed d_{z,t}, G_t."""

    def cache_key(self, horizon: int) -> str:
        """What the stored d_{z,t}, G_t depend on: the code (``fingerprint.code_hash``), theta (the whole actor: the
        trunk makes the head's inputs), the critic, D_z, K, the estimator, the CG settings and the horizon; not the
        step rule (``STEP_FIELDS``, applied online)."""
        import hashlib

        from colalib.pipeline.fingerprint import code_hash, update_with_net

        h = hashlib.sha256(code_hash(__name__).encode())
        nets = {"actor": self.meta, **({} if self.critic is None else {"critic": self.critic})}
        for net_name, net in nets.items():
            update_with_net(h, net, prefix=f"{net_name}.")
        h.update((self.store.root / "index.json").read_bytes())
        key_file = self.store.root / "key.json"
        if key_file.exists():
            h.update(key_file.read_bytes())
        cfg = {k: v for k, v in vars(self.cfg).items() if k not in STEP_FIELDS}
        h.update(repr((sorted(cfg.items()), int(horizon))).encode())
        return h.hexdigest()[:20]

    def precompute(self, horizon: int, progress: bool = True, cache_dir=None) -> None:
        """d (T, 2, P) float32 and G (T, 2, 2) for t = 0 .. horizon.

        With ``cache_dir`` the arrays are stored there under ``cache_key`` and reused by any later stage that asks
        for the same precompute (stages 03 to 07 share theta, D_z and K); a file that does not load is recomputed.
        """
        from pathlib import Path

        from tqdm import tqdm

        if self.cfg.params != "head":
            raise ValueError("the fast path stores d_{z,t} for every t: use params='head' (or the exact path)")
        path = None if cache_dir is None else Path(cache_dir) / f"fast_{self.cache_key(horizon)}.npz"
        if path is not None and path.exists():
            try:
                with np.load(path) as f:
                    self.d, self.G, self.valid = f["d"], f["G"], f["valid"]
                self.from_cache = True
                return
            except (OSError, ValueError, KeyError):
                pass
        self.from_cache = False
        P = self.theta.numel()
        self.d = np.zeros((horizon + 1, len(MODES), P), np.float32)
        self.G = np.zeros((horizon + 1, len(MODES), len(MODES)))
        self.valid = np.zeros(horizon + 1, bool)
        for t in tqdm(range(horizon + 1), desc="COLA precompute", disable=not progress, leave=False):
            batch = self.batch_at(t)
            if batch.all_inputs is None:
                continue
            Av = self.fvp(batch)
            gs = [self.gradient(batch, m) for m in MODES]
            ds = [trpo.conjugate_gradient(Av, g, self.cfg.cg_iters) for g in gs]
            for i in range(len(MODES)):
                self.d[t, i] = ds[i].numpy()
                for j in range(len(MODES)):
                    self.G[t, i, j] = float(gs[i] @ ds[j])
            self.valid[t] = True
        if path is not None:
            from colalib.pipeline import results

            path.parent.mkdir(parents=True, exist_ok=True)
            with results.atomic_path(path) as tmp, open(tmp, "wb") as f:
                np.savez(f, d=self.d, G=self.G, valid=self.valid)

    def nbytes(self) -> int:
        return int(self.d.nbytes + self.G.nbytes)

    def delta(self, t: int, belief: np.ndarray) -> tuple[torch.Tensor | None, dict]:
        """theta_{t+1} - theta from b_t and the stored d_{z,t}, G_t (None: nothing stored at t), with the
        diagnostics; depends on t, b_t and theta only (``ExactCOLA.delta``)."""
        if t >= len(self.valid) or not self.valid[t]:
            return None, {"scale": 0.0, "backtracks": 0, "norm": 0.0}
        b = np.asarray(belief, dtype=np.float64)
        direction = torch.from_numpy(b.astype(np.float32) @ self.d[t])
        delta, diag = self.step_from(direction, float(b @ self.G[t] @ b), lambda: self.batch_at(t), b)
        return delta, {**diag, "norm": float(delta.norm())}
