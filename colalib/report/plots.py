"""Figures of the paper, drawn from result files (never from live runs)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from colalib.sim.weather import MODES

plt.rcParams.update({"figure.dpi": 110, "font.size": 8, "axes.titlesize": 8, "svg.hashsalt": "cola"})

Z_NAMES = ("clouds", "rain", "puddles")
Z_COLORS = ("0.45", "tab:blue", "tab:brown")


def fig_image_input(frames: list[np.ndarray], z: np.ndarray, times: np.ndarray, labels: np.ndarray,
                    z_all: np.ndarray, t_all: np.ndarray):
    """The paper's Fig. 2: camera frames through one dynamic-weather episode, with z(t) underneath.

    frames: n arrays (80, 80, 3) uint8; z: (n, 3) their modes; times: (n,) seconds; labels: (n,);
    z_all, t_all: the whole episode's z(t) (T, 3) and times (T,).
    """
    n = len(frames)
    fig = plt.figure(figsize=(1.1 * n, 2.6))
    gs = fig.add_gridspec(2, n, height_ratios=[1.0, 0.9], hspace=0.45, wspace=0.06)
    for i, (img, zi, ti, li) in enumerate(zip(frames, z, times, labels)):
        ax = fig.add_subplot(gs[0, i])
        ax.imshow(img, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"t={ti:.0f}s {'rainy' if li else 'cloudy'}", fontsize=6, pad=2)
        ax.set_xlabel(f"z=({zi[0]:.0f},{zi[1]:.0f},{zi[2]:.0f})", fontsize=5.5, labelpad=1)
    ax = fig.add_subplot(gs[1, :])
    for k in range(3):
        ax.plot(t_all, z_all[:, k], color=Z_COLORS[k], label=Z_NAMES[k], lw=1)
    ax.vlines(times, 0, 95, color="k", lw=0.4, ls=":")
    ax.set_xlabel("simulated time t (s)")
    ax.set_ylabel("z(t)")
    ax.set_ylim(-3, 95)
    ax.legend(ncol=3, fontsize=6, loc="upper center", frameon=False, bbox_to_anchor=(0.5, 1.25))
    return fig


def fig_schedule(t: np.ndarray, z_by_w0: dict, labels_by_w0: dict):
    """z(t) and label(t) for a few W(0) values. z_by_w0: {w0: (T, 3)}, labels_by_w0: {w0: (T,)}."""
    fig, axes = plt.subplots(1, len(z_by_w0), figsize=(2.2 * len(z_by_w0), 1.9), sharey=True)
    for ax, (w0, z) in zip(np.atleast_1d(axes), z_by_w0.items()):
        for k in range(3):
            ax.plot(t, z[:, k], color=Z_COLORS[k], label=Z_NAMES[k], lw=1)
        ax.fill_between(t, 0, 95 * labels_by_w0[w0], color="tab:blue", alpha=0.08, lw=0, label="label rainy")
        ax.set_title(f"W(0) = {w0:.0f}")
        ax.set_xlabel("t (s)")
    np.atleast_1d(axes)[0].set_ylabel("z(t)")
    np.atleast_1d(axes)[-1].legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig


def fig_mode_check(summary):
    """Bar chart of mean episode reward with 95 % CIs; ``summary`` has mode, driver, mean, ci_lo, ci_hi."""
    fig, ax = plt.subplots(figsize=(3.2, 2.2))
    modes = list(dict.fromkeys(summary["mode"]))
    drivers = list(dict.fromkeys(summary["driver"]))
    width = 0.8 / len(drivers)
    for j, drv in enumerate(drivers):
        rows = summary[summary["driver"] == drv].set_index("mode").loc[modes]
        x = np.arange(len(modes)) + (j - (len(drivers) - 1) / 2) * width
        err = np.vstack([rows["mean"] - rows["ci_lo"], rows["ci_hi"] - rows["mean"]])
        ax.bar(x, rows["mean"], width, yerr=err, capsize=2, label=drv)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(np.arange(len(modes)), modes)
    ax.set_ylabel("mean episode reward (95 % CI)")
    ax.legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig


def fig_premise(table):
    """The experts in each weather: mean return and mean speed V with 95 % CIs, a group of bars per weather
    (``table``: ``colalib.sim.experts.premise_table``)."""
    fig, axes = plt.subplots(1, 2, figsize=(6.4, 2.4))
    weathers = list(dict.fromkeys(table["weather"]))
    experts = list(dict.fromkeys(table["expert"]))
    width = 0.8 / len(experts)
    for ax, col, label in ((axes[0], "return", "mean return"), (axes[1], "speed", "mean speed V")):
        for j, role in enumerate(experts):
            rows = table[table["expert"] == role].set_index("weather").reindex(weathers)  # the switch: dynamic only
            x = np.arange(len(weathers)) + (j - (len(experts) - 1) / 2) * width
            err = np.vstack([rows[col] - rows[f"{col}_ci_lo"], rows[f"{col}_ci_hi"] - rows[col]])
            ax.bar(x, rows[col], width, yerr=err, capsize=2, label=f"{role} expert" if role != "switch" else
                   "switch of the cloudy / rain experts by label")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xticks(np.arange(len(weathers)), weathers)
        ax.set_ylabel(f"{label} (95 % CI)")
    axes[0].legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig


def binned_curve(g, per_point: int | None = None):
    """One model's training episodes (``steps`` at the episode's end, ``reward``, ``speed``) in the order they
    ended, as consecutive blocks of ``per_point`` episodes (default: the most episodes that ended at one step, the
    trainer's env count; a short last block joins the one before it): each block's mean reward and speed at its mean
    end step. (The trainer's envs end their
    H-step episodes at the same update, so a moving mean over episodes would draw one vertical stroke per update.)"""
    g = g.sort_values("steps", kind="stable").reset_index(drop=True)
    n = per_point or int(g.groupby("steps").size().max())
    block = g.index // n
    if len(g) % n and len(g) > n:  # a short last block joins the one before it
        block = np.minimum(block, len(g) // n - 1)
    return g.groupby(block)[["steps", "reward", "speed"]].mean().set_index("steps")


def fig_learning_curves(curves, per_point: int | None = None):
    """Training-episode reward and speed against env steps for each model (``binned_curve``); ``curves``: model,
    steps, reward, speed, and optionally objective (named in the legend when it is not ``aligned``)."""
    fig, ax = plt.subplots(1, 2, figsize=(7, 2.4))
    for (name, objective), g in curves.assign(objective=curves.get("objective", "aligned")).groupby(
            ["model", "objective"], sort=False):
        b = binned_curve(g, per_point)
        name = name if objective == "aligned" else f"{name} ({objective})"
        ax[0].plot(b.index, b["reward"], label=name, lw=1)
        ax[1].plot(b.index, b["speed"], label=name, lw=1)
    ax[0].set_xlabel("env steps")
    ax[0].set_ylabel("episode reward (block mean)")
    ax[1].set_xlabel("env steps")
    ax[1].set_ylabel("mean speed V")
    ax[1].legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig


def fig_poor(summary):
    """Fig. exp (a): mean reward (95 % CI) of theta_c and theta_r in cloudy and rainy weather."""
    fig, ax = plt.subplots(figsize=(3.2, 2.3))
    modes = list(MODES)
    policies = (("theta_c", "tab:red", "cloudy-trained"), ("theta_r", "tab:blue", "rainy-trained"))
    for j, (pol, color, label) in enumerate(policies):
        rows = summary[summary["policy"] == pol].set_index("mode").loc[modes]
        x = np.arange(2) + (j - 0.5) * 0.38
        err = np.vstack([rows["mean"] - rows["ci_lo"], rows["ci_hi"] - rows["mean"]])
        ax.bar(x, rows["mean"], 0.38, yerr=err, capsize=2, color=color, label=label)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(np.arange(2), ["tested in cloudy", "tested in rainy"])
    ax.set_ylabel("mean episode reward (95 % CI)")
    ax.legend(fontsize=6, frameon=False)
    fig.tight_layout()
    return fig


METHOD_COLORS = {"COLA": "tab:green", "base": "0.5", "MAML": "tab:purple", "Q-mix": "tab:orange", "oracle": "k",
                 "switch": "tab:brown", "switch (belief)": "tab:pink", "aware": "tab:olive"}
REFERENCE_ARMS = ("switch", "switch (belief)", "aware")
"""Stage 03's reference arms (not methods of the paper): hatched in Fig. exp (b)."""


def fig_compare(summary):
    """Fig. exp (b): mean episode reward (95 % CI) per method, the reference arms hatched; ``summary``: method, mean,
    ci_lo, ci_hi."""
    fig, ax = plt.subplots(figsize=(max(3.4, 0.42 * len(summary) + 0.9), 2.5))
    x = np.arange(len(summary))
    err = np.vstack([summary["mean"] - summary["ci_lo"], summary["ci_hi"] - summary["mean"]])
    bars = ax.bar(x, summary["mean"], 0.6, yerr=err, capsize=2,
                  color=[METHOD_COLORS.get(m, "tab:blue") for m in summary["method"]])
    for bar, m in zip(bars, summary["method"]):
        if m in REFERENCE_ARMS:
            bar.set_hatch("///")
            bar.set_edgecolor("white")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(x, summary["method"], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("mean episode reward (95 % CI)")
    fig.tight_layout()
    return fig


def fig_regret(regret, slope_changes: dict):
    """Fig. exp (c): Reg(T) per method with its bootstrap band, and a linear O(T) guide; the legend gives each
    method's slope change (``stats.slope_change``; < 0: sub-linear)."""
    fig, ax = plt.subplots(figsize=(3.6, 2.4))
    top = 0.0
    for m, g in regret.groupby("method", sort=False):
        c = METHOD_COLORS.get(m, None)
        ax.plot(g["T"], g["regret"], color=c, lw=1, label=f"{m} (slope change {slope_changes.get(m, np.nan):+.3g})")
        ax.fill_between(g["T"], g["ci_lo"], g["ci_hi"], color=c, alpha=0.15, lw=0)
        top = max(top, float(g["regret"].max()))
    T = regret["T"].to_numpy()
    ax.plot(T, T / T.max() * max(top, 1e-9), "k:", lw=0.8, label="linear O(T) guide")
    ax.set_xlabel("T (steps)")
    ax.set_ylabel("Reg(T) vs oracle")
    ax.legend(fontsize=5.5, frameon=False)
    fig.tight_layout()
    return fig


SPEED_COLORS = {"g_c only": "tab:red", "g_r only": "tab:blue", "none (meta)": "0.5"}


def fig_speed(curves, mode: str, window: int = 20):
    """Fig. rain-speed / cloudy-speed: per-step mean speed V of the meta policy adapted with g_hat_c only, with
    g_hat_r only, or not at all, in ``mode``. ``curves``: mode, variant, t, speed (mean over the episodes still
    running at t), n (how many). A centred rolling mean over ``window`` steps; dotted: the episodes running."""
    fig, ax = plt.subplots(figsize=(3.6, 2.4))
    g = curves[curves["mode"] == mode]
    for variant, gv in g.groupby("variant", sort=False):
        gv = gv.sort_values("t")
        smooth = gv["speed"].rolling(window, center=True, min_periods=1).mean()
        ax.plot(gv["t"], smooth, color=SPEED_COLORS.get(variant), lw=1, label=variant)
    ax.set_xlabel("t (steps)")
    ax.set_ylabel(f"mean speed V ({window}-step rolling mean)")
    ax.set_title(f"{mode} weather")
    ax2 = ax.twinx()
    for variant, gv in g.groupby("variant", sort=False):
        ax2.plot(gv["t"], gv["n"], color=SPEED_COLORS.get(variant), lw=0.6, ls=":")
    ax2.set_ylabel("episodes still running (dotted)", fontsize=6)
    ax2.set_ylim(0, max(1, g["n"].max()) * 1.05)
    ax.legend(fontsize=6, frameon=False, loc="lower left")
    fig.tight_layout()
    return fig


def fig_off_policy(data: dict):
    """Fig. off-tra: the online episode and the time-aligned D_z segments COLA reads at one step t.

    ``data`` (from ``off_policy.npz``): t, K, online_reward (T,), online_frames (n, 84, 84, 3) at ``frame_t``
    (n,), and per mode m in (cloudy, rainy): dz_<m>_reward (E, H) NaN after an episode ended and
    dz_<m>_frames (E, n, 84, 84, 3) at the same ``frame_t``.
    """
    t, K, frame_t = int(data["t"]), int(data["K"]), data["frame_t"]
    rows = [("online (dynamic)", data["online_frames"])]
    for m in MODES:
        rows += [(f"D_z {m} #{e}", f) for e, f in enumerate(data[f"dz_{m}_frames"])]
    n = len(frame_t)
    fig = plt.figure(figsize=(1.0 * n + 3.6, 0.95 * len(rows) + 0.3))
    gs = fig.add_gridspec(len(rows), n + 1, width_ratios=[1] * n + [3.4], wspace=0.08, hspace=0.25)
    for i, (name, frames) in enumerate(rows):
        for j in range(n):
            ax = fig.add_subplot(gs[i, j])
            ax.imshow(frames[j], interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"$s_{{{int(frame_t[j])}}}$", fontsize=6, pad=2)
            if j == 0:
                ax.set_ylabel(name, fontsize=5.5)
    ax = fig.add_subplot(gs[:, n])
    steps = np.arange(len(data["online_reward"]))
    ax.plot(steps, np.cumsum(data["online_reward"]), color="k", lw=1.2, label="online episode")
    for m, c in (("cloudy", "tab:red"), ("rainy", "tab:blue")):
        for e, r in enumerate(data[f"dz_{m}_reward"]):
            ax.plot(np.arange(len(r)), np.cumsum(r), color=c, lw=0.7, alpha=0.8,
                    label=f"D_z {m}" if e == 0 else None)
    ax.axvspan(t, t + K, color="tab:green", alpha=0.25, lw=0, label=f"[t, t+K], t={t}, K={K}")
    ax.set_xlabel("t (steps)")
    ax.set_ylabel("cumulative reward")
    ax.yaxis.set_label_position("right")
    ax.yaxis.tick_right()
    ax.legend(fontsize=5.5, frameon=False)
    return fig


def fig_step_sweep(sweep):
    """Stage 05's step sweep (``colalib.report.sweep.sweep_table``, COLA's rows): per step setting the mean per-step
    KL(adapted || meta), the paired mean-speed difference to theta_meta (step 0) and the paired return difference,
    with their 95 % CIs."""
    fig, axes = plt.subplots(1, 3, figsize=(8.4, 2.6))
    x = np.arange(len(sweep))
    labels = [s.replace(" (= theta_meta)", "\n(= meta)").replace(" (main)", "\n(main)") for s in sweep["setting"]]
    axes[0].bar(x, sweep["mean_kl"].fillna(0.0), 0.6, color="tab:green")
    axes[0].set_yscale("symlog", linthresh=1e-4)
    axes[0].set_ylabel("mean KL(adapted || meta)")
    for ax, col, lo, hi, name in ((axes[1], "speed_minus_unadapted", "speed_diff_ci_lo", "speed_diff_ci_hi",
                                   "speed V - meta's"),
                                  (axes[2], "return_minus_unadapted", "return_diff_ci_lo", "return_diff_ci_hi",
                                   "return - meta's")):
        err = np.vstack([sweep[col] - sweep[lo], sweep[hi] - sweep[col]])
        ax.errorbar(x, sweep[col], yerr=err, fmt="o", ms=3, color="tab:green", capsize=2)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} (95 % CI)")
    for ax in axes:
        ax.set_xticks(x, labels, rotation=40, ha="right", fontsize=6)
    fig.tight_layout()
    return fig
