"""The weather classifier f(z; s) (paper Sec. "Belief Calibration", Appendix "Image Classifier").

A residual network with two residual blocks and one linear output layer. Input: the current camera frame
(the last three channels of the observation, ``uint8 (B, 3, 84, 84)``), scaled to [-1, 1] like the policy's
input. Output: two logits, ``[cloudy, rainy]``; ``predict_proba`` gives ``[f(z_c; s), f(z_r; s)]``.
Trained with cross-entropy, Adam and OneCycleLR (max lr 1e-3, the paper's schedule scaled to the preset's
iterations). Inference always runs in eval mode, so BatchNorm uses its running statistics (the authors' code
never called ``.eval()``).

The dataset (``build_dataset``) is camera frames of env episodes under cloudy, rainy and dynamic weather,
driven by the scripted lane follower, each paired with its z and ``weather.label(z)``; splits are by episode
seed, so no episode leaks across train / validation / test.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from colalib.pipeline import results


class ResidualBlock(nn.Module):
    """conv3x3-BN-ReLU-conv3x3-BN plus the identity, then ReLU. (B, C, H, W) -> (B, C, H, W)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(x + self.bn2(self.conv2(y)))


class WeatherClassifier(nn.Module):
    """ResNet: stem, residual block, downsampling conv, residual block, one linear layer.

    (B, 3, 84, 84) uint8 or float in [0, 255] -> (B, 2) logits [cloudy, rainy].
    """

    def __init__(self, width: int = 16):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, width, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(width), nn.ReLU(),
            nn.MaxPool2d(2),
        )  # -> 21x21
        self.res1 = ResidualBlock(width)
        self.down = nn.Sequential(
            nn.Conv2d(width, 2 * width, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(2 * width), nn.ReLU()
        )  # -> 11x11
        self.res2 = ResidualBlock(2 * width)
        self.pool = nn.AdaptiveAvgPool2d(2)  # keeps coarse layout: sky / road, left / right
        self.fc = nn.Linear(2 * width * 4, 2)

    def forward(self, x):
        x = x.float() / 127.5 - 1.0
        x = self.res2(self.down(self.res1(self.stem(x))))
        return self.fc(torch.flatten(self.pool(x), 1))

    @torch.no_grad()
    def predict_proba(self, frames) -> np.ndarray:
        """frames (B, 3, 84, 84) or one (3, 84, 84) uint8 -> (B, 2) or (2,) float64 [f(z_c), f(z_r)]."""
        was_training = self.training
        self.eval()
        x = torch.as_tensor(np.asarray(frames))
        single = x.ndim == 3
        p = torch.softmax(self(x[None] if single else x), dim=1).double().numpy()
        self.train(was_training)
        return p[0] if single else p


def current_frame(obs: np.ndarray) -> np.ndarray:
    """The current RGB frame of an observation: (..., 6, 84, 84) -> (..., 3, 84, 84)."""
    return obs[..., 3:, :, :]


# ----------------------------------------------------------------------------------------------------------
# Dataset
# ----------------------------------------------------------------------------------------------------------

SPLITS = ("train", "val", "test")


def episode_plan(preset) -> list[dict]:
    """The dataset's episodes: mode, seed, split. Seeds from the classifier's own sub-stream (id 2)."""
    from colalib.pipeline.seeding import spawn_seeds

    plan = []
    counts = {"cloudy": preset.cls_episodes_stationary, "rainy": preset.cls_episodes_stationary,
              "dynamic": preset.cls_episodes_dynamic}
    for m, (mode, n) in enumerate(counts.items()):
        seeds = spawn_seeds(preset.seed, n, 2, m)
        n_val = max(1, round(0.15 * n))
        n_test = max(1, round(0.15 * n))
        for i, seed in enumerate(seeds):
            split = "test" if i < n_test else "val" if i < n_test + n_val else "train"
            plan.append({"mode": mode, "seed": seed, "split": split})
    return plan


def _record(preset, mode: str, seed: int, steps: int, every: int) -> dict:
    from colalib.sim.drivers import LaneFollower
    from colalib.sim.env import make_env

    env = make_env(preset, mode, horizon=steps)
    rng = np.random.default_rng(seed)
    driver = LaneFollower(target_speed=float(rng.uniform(7.0, 11.0)))
    obs, info = env.reset(seed=seed)
    frames, zs, ts = [current_frame(obs)], [info["z"]], [0]
    for t in range(1, steps + 1):
        obs, _, terminated, _, info = env.step(driver.action(env))
        if t % every == 0:
            frames.append(current_frame(obs))
            zs.append(info["z"])
            ts.append(t)
        if terminated:
            break
    return {"frames": np.stack(frames), "z": np.stack(zs), "t": np.array(ts)}


def build_dataset(preset, n_jobs: int = 2) -> dict:
    """Record the dataset. Returns arrays frames (N, 3, 84, 84) uint8, z (N, 3), label (N,), t (N,), and per
    frame the episode's seed, mode and split (N,)."""
    from joblib import Parallel, delayed

    from colalib.sim import weather

    plan = episode_plan(preset)
    eps = Parallel(n_jobs=n_jobs)(
        delayed(_record)(preset, e["mode"], e["seed"], preset.cls_steps, preset.cls_frame_every) for e in plan
    )
    cols = {k: [] for k in ("frames", "z", "t", "seed", "mode", "split")}
    for e, rec in zip(plan, eps):
        n = len(rec["t"])
        for k in ("frames", "z", "t"):
            cols[k].append(rec[k])
        for k in ("seed", "mode", "split"):
            cols[k].append(np.full(n, e[k]))
    data = {k: np.concatenate(v) for k, v in cols.items()}
    data["label"] = weather.label(data["z"])
    return data


def save_dataset(data: dict, path: Path) -> Path:
    with results.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **data)
    return path


def load_dataset(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# ----------------------------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------------------------


@dataclass
class TrainConfig:
    """Classifier training (paper: Adam, cross-entropy, OneCycleLR with max lr 1e-3)."""

    epochs: int = 4
    batch_size: int = 64
    max_lr: float = 1e-3
    weight_decay: float = 1e-4
    width: int = 16
    seed: int = 0


def evaluate(model: WeatherClassifier, frames: np.ndarray, labels: np.ndarray, batch: int = 256) -> dict:
    """Accuracy and mean cross-entropy on a split (eval mode). Returns also the rainy probabilities."""
    probs = np.concatenate([model.predict_proba(frames[i:i + batch]) for i in range(0, len(frames), batch)])
    p_true = probs[np.arange(len(labels)), labels]
    return {"accuracy": float(np.mean((probs[:, 1] > 0.5) == labels)),
            "loss": float(-np.mean(np.log(np.clip(p_true, 1e-12, 1.0)))), "p_rainy": probs[:, 1]}


def run_key(data: dict, cfg: TrainConfig) -> str:
    """Fingerprint of (code, config, dataset): a checkpoint is resumed only when its key matches."""
    import dataclasses
    import hashlib

    from colalib.pipeline.fingerprint import code_hash

    h = hashlib.sha256(code_hash(__name__).encode())
    h.update(repr(sorted(dataclasses.asdict(cfg).items())).encode())
    for k in ("seed", "label", "t"):
        h.update(np.ascontiguousarray(data[k]).tobytes())
    h.update(np.ascontiguousarray(data["frames"][:: max(1, len(data["frames"]) // 64)]).tobytes())
    return h.hexdigest()


def train(data: dict, cfg: TrainConfig, checkpoint: Path | None = None, progress: bool = True,
          epochs_this_run: int | None = None):
    """Train on the ``train`` split, validate each epoch on ``val``.

    Returns (model, curve) with curve a list of per-epoch dicts. With ``checkpoint``, the state after every
    epoch is saved there (atomically) and a restarted run resumes from it; training is deterministic on one
    thread, so a resumed run ends with the same weights as an uninterrupted one. ``epochs_this_run`` stops
    early (a time slice); the next call with the same checkpoint continues.
    """
    from tqdm import tqdm

    torch.manual_seed(cfg.seed)
    tr = data["split"] == "train"
    va = data["split"] == "val"
    x_tr, y_tr = data["frames"][tr], data["label"][tr]
    if len(x_tr) == 0 or va.sum() == 0:
        raise ValueError("the dataset needs train and val frames; increase cls_episodes_* in the preset")
    model = WeatherClassifier(cfg.width)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.max_lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = int(np.ceil(len(x_tr) / cfg.batch_size))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.max_lr, total_steps=cfg.epochs * steps_per_epoch)
    start, curve = 0, []
    key = run_key(data, cfg) if checkpoint is not None else None
    state = torch.load(checkpoint, weights_only=True) if key and Path(checkpoint).exists() else None
    if state is not None and state.get("key") == key:  # a stale checkpoint (other code or data) is ignored
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        start, curve = state["epoch"], state["curve"]
    stop = cfg.epochs if epochs_this_run is None else min(cfg.epochs, start + epochs_this_run)
    for epoch in range(start, stop):
        rng = np.random.default_rng([cfg.seed, epoch])
        order = rng.permutation(len(x_tr))
        model.train()
        t0, losses = time.perf_counter(), []
        bar = tqdm(range(steps_per_epoch), desc=f"classifier epoch {epoch + 1}/{cfg.epochs}", disable=not progress,
                   leave=False)
        for b in bar:
            idx = np.sort(order[b * cfg.batch_size:(b + 1) * cfg.batch_size])
            logits = model(torch.from_numpy(x_tr[idx]))
            loss = F.cross_entropy(logits, torch.from_numpy(y_tr[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            losses.append(loss.item())
        val = evaluate(model, data["frames"][va], data["label"][va])
        curve.append({"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "val_loss": val["loss"],
                      "val_accuracy": val["accuracy"], "lr_end": sched.get_last_lr()[0],
                      "seconds": time.perf_counter() - t0})
        if checkpoint is not None:
            with results.atomic_path(checkpoint) as tmp:
                torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                            "epoch": epoch + 1, "curve": curve, "key": key}, tmp)
    model.eval()
    return model, curve


def save_model(model: WeatherClassifier, path: Path) -> Path:
    with results.atomic_path(path) as tmp:
        torch.save({"width": model.res1.conv1.in_channels, "state": model.state_dict()}, tmp)
    return path


def load_model(path: Path) -> WeatherClassifier:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no classifier at {path}; run `make figures` (stage 02_classifier) first")
    state = torch.load(path, weights_only=True)
    model = WeatherClassifier(state["width"])
    model.load_state_dict(state["state"])
    return model.eval()


# ----------------------------------------------------------------------------------------------------------
# Analysis helpers used by notebook 02
# ----------------------------------------------------------------------------------------------------------


def boundary_margin(z: np.ndarray) -> np.ndarray:
    """||z - z_c|| - ||z - z_r||: positive on the rainy side of the label rule, 0 on its boundary. (N, 3) -> (N,)."""
    from colalib.sim.weather import Z_CLOUDY, Z_RAINY

    z = np.asarray(z, dtype=np.float64)
    return np.linalg.norm(z - Z_CLOUDY, axis=-1) - np.linalg.norm(z - Z_RAINY, axis=-1)


def accuracy_by_margin(z: np.ndarray, labels: np.ndarray, p_rainy: np.ndarray, edges=None):
    """Test accuracy in bins of |boundary margin| (distance from the label rule's boundary).

    Returns a DataFrame: bin, n, accuracy.
    """
    import pandas as pd

    edges = np.array([0, 5, 10, 20, 40, 80, 200]) if edges is None else np.asarray(edges)
    m = np.abs(boundary_margin(z))
    correct = (p_rainy > 0.5) == labels
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (m >= lo) & (m < hi)
        rows.append({"margin_lo": lo, "margin_hi": hi, "n": int(sel.sum()),
                     "accuracy": float(correct[sel].mean()) if sel.any() else float("nan")})
    return pd.DataFrame(rows)


def record_belief_episodes(preset, model: WeatherClassifier, seeds: list[int], driver_speed: float = 8.0,
                           n_jobs: int = 2):
    """Run dynamic-weather episodes (horizon H) with the scripted lane follower and classify every frame.

    Episodes run in ``n_jobs`` processes (one torch thread each). Returns a DataFrame with one row per step:
    episode (index into ``seeds``), seed, t, label, p_rainy, clouds, rain, puddles.
    """
    import pandas as pd
    from joblib import Parallel, delayed

    chunks = [list(enumerate(seeds))[i::n_jobs] for i in range(n_jobs)]
    parts = Parallel(n_jobs=n_jobs)(
        delayed(_belief_chunk)(preset, model, chunk, driver_speed) for chunk in chunks if chunk)
    return pd.DataFrame([r for part in parts for r in part]).sort_values(["episode", "t"], ignore_index=True)


def _belief_chunk(preset, model: WeatherClassifier, chunk: list, driver_speed: float) -> list[dict]:
    from colalib.sim.drivers import LaneFollower
    from colalib.sim.env import make_env

    torch.set_num_threads(1)
    env = make_env(preset, "dynamic")
    rows = []
    for n, seed in chunk:
        obs, info = env.reset(seed=seed)
        driver = LaneFollower(driver_speed)
        t, terminated = 0, False
        while True:
            p = model.predict_proba(current_frame(obs))
            rows.append({"episode": n, "seed": seed, "t": t, "label": info["label"], "p_rainy": p[1],
                         "clouds": info["z"][0], "rain": info["z"][1], "puddles": info["z"][2]})
            if terminated or t == env.horizon:
                break
            obs, _, terminated, _, info = env.step(driver.action(env))
            t += 1
    return rows


PAPER_ACCURACY = 0.917
"""The paper's classifier test accuracy (91.7 %)."""


def subset_train(data: dict, subset: str, seed: int) -> dict:
    """``data`` with only the training episodes of ``subset`` kept in the ``train`` split (the others' frames are
    marked ``unused``); validation and test are unchanged. ``subset``: ``"stationary"`` (the cloudy and rainy
    episodes, no dynamic weather: the classifier never sees a transition) or ``"episodes=N"`` (N episodes drawn per
    mode). Whole episodes, not a share of frames: at default a share of the frames of every episode was all or
    nothing (436 frames: validation accuracy 71.7 %, 523 frames: 97.2 %, 874: 97.2 %), where the paper's classifier
    errs 8.3 % of the time; stationary episodes only gave 89.8 % and one episode per mode 89.2 %."""
    split = data["split"].astype("U16")  # wide enough for "unused" (a "<U5" copy would store "unuse")
    train = data["split"] == "train"
    rng = np.random.default_rng(seed)
    if subset == "stationary":
        keep = train & (data["mode"] != "dynamic")
    elif subset.startswith("episodes=") and subset[9:].isdigit() and int(subset[9:]) >= 1:
        chosen = [rng.choice(eps, size=min(int(subset[9:]), len(eps)), replace=False)
                  for eps in (np.unique(data["seed"][train & (data["mode"] == m)]) for m in np.unique(data["mode"]))
                  if len(eps)]
        keep = train & np.isin(data["seed"], np.concatenate(chosen))
    else:
        raise ValueError(f"unknown training subset {subset!r}; use 'stationary' or 'episodes=N' (N >= 1 per mode)")
    split[train & ~keep] = "unused"
    return {**data, "split": split}


def train_weak(data: dict, cfg: TrainConfig, subsets, target: float = PAPER_ACCURACY, progress: bool = True):
    """Classifiers trained on each training ``subsets`` (``subset_train``, the same ``cfg``); keeps the one whose
    *validation* accuracy is nearest ``target`` (the paper's 91.7 %: a classifier that errs as often as the
    paper's, for the filter ablation). Returns (model, table with one row per subset)."""
    import pandas as pd

    va = data["split"] == "val"
    rows, fitted = [], []
    for i, subset in enumerate(subsets):
        sub = subset_train(data, subset, cfg.seed + 1 + i)
        model, _ = train(sub, cfg, progress=progress)
        acc = evaluate(model, data["frames"][va], data["label"][va])["accuracy"]
        rows.append({"subset": subset, "train_frames": int((sub["split"] == "train").sum()), "val_accuracy": acc})
        fitted.append(model)
    table = pd.DataFrame(rows)
    best = int(np.abs(table["val_accuracy"].to_numpy() - target).argmin())
    table["chosen"] = table.index == best
    return fitted[best], table
