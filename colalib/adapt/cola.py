"""COLA: conjectural online lookahead adaptation (paper Sec. 3, Algorithm 2, Appendix "Off-policy Approximation").

At every online step t the agent updates its belief b_t over Z_hat = {z_c, z_r} and adapts the meta policy theta:

    g_hat(b_t; theta) = sum_z b_t(z) g_hat_{z,t},
    g_hat_{z,t} = mean over the stored trajectories of mode z of  sum_h grad log pi(a_h | s_h; theta) R^h,

where the sum runs over the time-aligned K-step segment tau_hat_t^K = (s_t, a_t, ..., s_{t+K}) of each trajectory in
D_z and R^h = sum_{k >= h} r_k is the reward-to-go within the segment (rewards clipped to [-1, 1] as in training).
A_hat_t is the KL Hessian (Fisher) of pi(.|s; theta) over the states of all segments at t (shared by the modes),
and theta_{t+1} solves eq. (opa) at theta:

    theta_{t+1} = theta + step * A_hat_t^-1 g_hat,  step = sqrt(2 delta / (g_hat^T A_hat_t^-1 g_hat))  or a fixed alpha.

End of stored trajectories: a trajectory that ended before t (a collision) has no segment at t and is skipped; one
that ends within [t, t + K) contributes its shorter segment. When no trajectory of a mode is still running at t,
that mode's gradient is zero; when none of any mode is, theta_{t+1} = theta. Nothing is resampled.

Two ways to compute the same step:

- exact path (``ExactCOLA``): the CG solve online at every step, as the paper states it;
- fast path (``FastCOLA``): theta and D_z are fixed, so ``precompute`` stores d_{z,t} = A_t^-1 g_{z,t} and
  G_t[z, z'] = g_{z,t}^T d_{z',t} offline; online theta_{t+1} = theta + step(b_t) sum_z b_t(z) d_{z,t} with
  step(b) = sqrt(2 delta / (b^T G_t b)). With converged CG the two are equal (A^-1 is linear), which a test checks.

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
from colalib.learn.nets import Actor, preprocess, sample_action
from colalib.sim.weather import MODES  # belief index 0 = z_c, 1 = z_r


@dataclass
class COLAConfig:
    K: int = 10
    """Lookahead horizon (paper: 10 in the main results; 5 and 20 in Table K)."""
    max_kl: float = 0.01
    """delta of eq. (opa)."""
    fixed_step: float | None = None
    """alpha: theta' = theta + alpha A^-1 g (the paper found a fixed step works); None: the trust-region step."""
    damping: float = 0.1
    cg_iters: int = 10
    params: str = "head"
    """``head`` or ``all``."""
    reward_clip: bool = True

    def __post_init__(self):
        if int(self.K) != self.K or self.K < 1:
            raise ValueError(f"K must be an integer >= 1, got {self.K!r}")
        if self.params not in ("head", "all"):
            raise ValueError(f"params must be 'head' or 'all', got {self.params!r}")
        if self.max_kl <= 0:
            raise ValueError(f"max_kl must be > 0, got {self.max_kl!r}")


def reward_to_go(rewards: np.ndarray) -> np.ndarray:
    """R^h = sum_{k >= h} r_k within a segment. (k,) -> (k,)."""
    return np.cumsum(np.asarray(rewards, dtype=np.float64)[::-1])[::-1].copy()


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
    """Shared machinery: the adapted module, its parameter view, and the per-t gradients and Fisher."""

    def __init__(self, actor: Actor, store, cfg: COLAConfig):
        self.cfg, self.store = cfg, store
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
                if self.cfg.params == "all":
                    self.store.segment(mode, episode, 0, 1)  # loads the episode's frames into the store's cache
                else:
                    self._episode(mode, episode)

    # -- inputs of the adapted module for stored observations ------------------------------------------
    def _episode(self, mode: str, episode: int) -> dict:
        """What the head path needs of one stored episode, read from D_z once: trunk features (T, 512),
        actions (T,), rewards (T,). (Reading segments from the store at every t would decompress every
        episode file about K times per step.)"""
        key = (mode, episode)
        if key not in self._feature_cache:
            T = self.store.lengths(mode)[episode]
            seg = self.store.segment(mode, episode, 0, T)
            with torch.no_grad():
                feats = torch.cat([self.meta.trunk(preprocess(seg["obs"][i:i + 256])) for i in range(0, T, 256)])
            self._feature_cache[key] = {"features": feats, "actions": seg["actions"], "rewards": seg["rewards"]}
        return self._feature_cache[key]

    def _segment(self, mode: str, episode: int, t: int) -> tuple[torch.Tensor, np.ndarray, np.ndarray] | None:
        """(inputs, actions, rewards) of tau_hat_t^K of one episode, or None when it had ended before t."""
        if self.cfg.params == "all":
            seg = self.store.segment(mode, episode, t, self.cfg.K)
            return None if seg is None else (preprocess(seg["obs"]), seg["actions"], seg["rewards"])
        T = self.store.lengths(mode)[episode]
        if t >= T:
            return None
        ep = self._episode(mode, episode)
        k = min(self.cfg.K, T - t)
        return ep["features"][t:t + k], ep["actions"][t:t + k], ep["rewards"][t:t + k]

    def batch_at(self, t: int) -> SegmentBatch:
        inputs, actions, weights, counts = {}, {}, {}, {}
        for mode in MODES:
            xs, acts, ws, n = [], [], [], 0
            for ep in range(len(self.store.by_mode.get(mode, []))):
                seg = self._segment(mode, ep, t)
                if seg is None:
                    continue
                x, a, r = seg
                r = np.clip(r, -1.0, 1.0) if self.cfg.reward_clip else r
                xs.append(x)
                acts.append(torch.as_tensor(a))
                ws.append(torch.as_tensor(reward_to_go(r), dtype=torch.float32))
                n += 1
            inputs[mode] = torch.cat(xs) if xs else torch.zeros(0)
            actions[mode] = torch.cat(acts) if acts else torch.zeros(0, dtype=torch.long)
            weights[mode] = torch.cat(ws) if ws else torch.zeros(0)
            counts[mode] = n
        return SegmentBatch(inputs, actions, weights, counts)

    def gradient(self, batch: SegmentBatch, mode: str) -> torch.Tensor:
        """g_hat_{z,t}: mean over segments of sum_h grad log pi(a_h|s_h) R^h (zero without segments)."""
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

    def _step_scale(self, gAg: float) -> float:
        if self.cfg.fixed_step is not None:
            return float(self.cfg.fixed_step)
        return float(np.sqrt(2.0 * self.cfg.max_kl / gAg)) if gAg > 0 else 0.0

    def _apply(self, delta: torch.Tensor | None) -> None:
        trpo.set_flat(self.adapt, self.theta if delta is None else self.theta + delta)

    def act(self, obs, generator: torch.Generator | None = None) -> int:
        """a ~ pi(.|s_t; theta_t)."""
        return sample_action(self.actor, obs, generator)


class ExactCOLA(COLABase):
    """Algorithm 2 with the CG solve online at every step."""

    def step(self, t: int, belief: np.ndarray) -> dict:
        """Adapt theta_{t+1} from b_t. Returns diagnostics (step scale, |delta|)."""
        batch = self.batch_at(t)
        if batch.all_inputs is None:
            self._apply(None)
            return {"scale": 0.0, "norm": 0.0}
        g = sum(float(belief[i]) * self.gradient(batch, m) for i, m in enumerate(MODES))
        x = trpo.conjugate_gradient(self.fvp(batch), g, self.cfg.cg_iters)
        scale = self._step_scale(float(g @ x))
        delta = scale * x
        self._apply(delta)
        return {"scale": scale, "norm": float(delta.norm())}


class FastCOLA(COLABase):
    """Algorithm 2 from a precomputed store of d_{z,t} and G_t (``precompute``)."""

    def warm_up(self) -> None:
        """Nothing to read: the online steps use only the precomputed d_{z,t}, G_t."""

    def cache_key(self, horizon: int) -> str:
        """What the stored d_{z,t}, G_t depend on: the code (``fingerprint.code_hash``), theta (the whole actor: the
        trunk makes the head's inputs), D_z, K, the CG settings, reward clipping and the horizon; not delta or the
        fixed step (applied online)."""
        import hashlib

        from colalib.pipeline.fingerprint import code_hash

        h = hashlib.sha256(code_hash(__name__).encode())
        for name, tensor in sorted(self.meta.state_dict().items()):
            h.update(name.encode())
            h.update(tensor.detach().contiguous().numpy().tobytes())
        h.update((self.store.root / "index.json").read_bytes())
        key_file = self.store.root / "key.json"
        if key_file.exists():
            h.update(key_file.read_bytes())
        cfg = {k: v for k, v in vars(self.cfg).items() if k not in ("max_kl", "fixed_step")}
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

    def step(self, t: int, belief: np.ndarray) -> dict:
        if t >= len(self.valid) or not self.valid[t]:
            self._apply(None)
            return {"scale": 0.0, "norm": 0.0}
        b = np.asarray(belief, dtype=np.float64)
        direction = torch.from_numpy(b.astype(np.float32) @ self.d[t])
        scale = self._step_scale(float(b @ self.G[t] @ b))
        delta = scale * direction
        self._apply(delta)
        return {"scale": scale, "norm": float(delta.norm())}
