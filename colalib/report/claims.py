"""The paper's claims, each tested on our result files: the paper's number, ours with a 95 % CI, and a verdict.

Every test is a paired bootstrap over episodes (all methods of a stage share the episode seeds). The verdicts:
- ``reproduced``: every part holds with its 95 % CI on the claimed side (e.g. a paired difference's CI above 0);
- ``not reproduced``: some part holds the other way round with its CI on the far side;
- ``inconclusive``: otherwise (some CI straddles the boundary);
- ``untested (policies below bar: ...)``: the claim rests on trained policies (``RESTS_ON``) that miss their
  competence bars in stage 01's ``competence.csv`` (``colalib.report.competence``): its CI is reported, not judged;
- ``untested (no headroom)``: the claim needs adaptation to matter (``NEEDS_HEADROOM``) and stage 01's
  ``headroom.csv`` (``colalib.report.headroom``) does not show the switch arm above theta_meta in dynamic weather
  (CI above 0): there a perfect mode estimate buys nothing measurable over not adapting.

Nothing here is written by hand: ``claims(preset)`` reads ``results/<preset>/<stage>/``; ``PAPER`` says where each
claim is in the paper.

``claims([p0, p1, ...])`` pools runs (the training-seed study, ``colalib.report.seed_study``): the episodes of every
run are concatenated, each run's episode seeds kept apart (``RUN_SEED_OFFSET``), so every paired bootstrap resamples
the pooled episodes; the regret rule and the classifier's accuracy are recomputed from the pooled per-step and
per-frame files, and a claim is untested when its policies miss a bar in any run.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from colalib.adapt import belief
from colalib.pipeline import results
from colalib.report import stats

PAPER = {
    "transfer": "Fig. exp (a): a policy trained in one mode does poorly in the other",
    "cola_beats": "Fig. exp (b): COLA above base, MAML and Q-mix",
    "cola_oracle": "Fig. exp (b): COLA close to the oracle",
    "qmix_worst": "Fig. exp (b): Q-mix the worst of all",
    "regret": "Fig. exp (c): only COLA's Reg(T) grows sub-linearly",
    "transient": "Fig. exp (d): filter above the classifier for most t",
    "episodic_acc": "Table episodic: filter 91.18 % vs classifier 90.41 %",
    "episodic_reward": "Table episodic: filter 152.37 ± 49.58 vs classifier 122.44 ± 54.80",
    "speed": "Fig. rain-/cloudy-speed: g_c faster, g_r slower than the meta policy, in any mode",
    "k_best": "Table K: K = 10 best in dynamic weather (159.89 vs 109.72 at K = 5, 124.03 at K = 20)",
    "k_variance": "Table K: K = 5 the largest std in every weather (47.80 / 60.83 / 57.45)",
    "classifier": "Appendix: classifier test accuracy 91.7 %",
    "cola_meta": "(implied by Sec. 3: adapting theta_meta online should help it; not a figure of the paper)",
    "oracle_bound": "(Fig. exp (c) measures regret against the oracle: it should be the best of the methods)",
}
RESTS_ON = {
    "transfer": ("theta_c", "theta_r"),
    "cola_beats": ("theta_meta", "theta_base", "theta_maml", "theta_c", "theta_r"),  # Q-mix: Q_c, Q_r
    "cola_oracle": ("theta_meta",),
    "qmix_worst": ("theta_meta", "theta_base", "theta_maml", "theta_c", "theta_r"),
    "regret": ("theta_meta", "theta_base", "theta_maml", "theta_c", "theta_r"),
    "cola_meta": ("theta_meta",), "oracle_bound": ("theta_meta",),
    "transient": ("theta_meta",), "episodic_acc": ("theta_meta",), "episodic_reward": ("theta_meta",),
    "speed": ("theta_meta",), "k_best": ("theta_meta",), "k_variance": ("theta_meta",),
    "classifier": (),
}
"""The trained policies each claim's episodes are driven by (the classifier's test set is scripted)."""
NEEDS_HEADROOM = ("cola_beats", "cola_oracle", "cola_meta", "regret", "speed", "k_best", "k_variance",
                  "episodic_reward")
"""The claims about what adaptation achieves: untested where the run has no headroom (module docstring)."""
FILTER_CLAIMS = ("transient", "episodic_acc", "episodic_reward")
"""Judged with the classifier at the paper's accuracy; ``<key>_full`` is the same claim with the full classifier."""
for _key in FILTER_CLAIMS:
    PAPER[f"{_key}_full"], RESTS_ON[f"{_key}_full"] = PAPER[_key], RESTS_ON[_key]
NEEDS_HEADROOM += tuple(f"{k}_full" for k in FILTER_CLAIMS if k in NEEDS_HEADROOM)
PAPER_METHODS = ("COLA", "base", "MAML", "Q-mix", "oracle")
"""Stage 03's methods of the paper; its other arms (meta, the switch arms, aware) are references, in no claim of the
paper."""
N_BOOT = 10_000
"""Bootstrap resamples of every CI the claims compute."""
RUN_SEED_OFFSET = 2**33
"""Run i's episode seeds are shifted by i x this when runs are pooled (seeds are below 2^32), so episodes of
different runs never pair."""


def _verdict(parts: list[str]) -> str:
    if parts and all(p == "yes" for p in parts):
        return "reproduced"
    if any(p == "no" for p in parts):
        return "not reproduced"
    return "inconclusive"


def _side(lo: float, hi: float, threshold: float = 0.0) -> str:
    """'yes' when the CI is above ``threshold``, 'no' when below, '?' when it straddles it."""
    return "yes" if lo > threshold else "no" if hi < threshold else "?"


def _diff(a, b) -> dict:
    return stats.paired_difference(np.asarray(a, float), np.asarray(b, float))


def _fmt(d: dict, unit: str = "") -> str:
    return f"{d['mean']:+.1f}{unit} [{d['ci_lo']:+.1f}, {d['ci_hi']:+.1f}]"


def _paired(frame: pd.DataFrame, key: str, value: str = "reward") -> dict:
    """{group: values ordered by seed} for groups that share the same seeds, in the order the seeds first appear in
    ``frame`` (the stage's own episode order), so that a bootstrap here resamples the same pairs as the stage's own
    paired-difference table and gives the same CI: one computation per number."""
    common = set.intersection(*(set(g["seed"]) for _, g in frame.groupby(key)))
    seeds = [s for s in dict.fromkeys(frame["seed"]) if s in common]
    return {k: g.set_index("seed").loc[seeds, value].to_numpy() for k, g in frame.groupby(key)}


def _pair(episodes: pd.DataFrame, a: str, b: str, key: str = "method") -> tuple:
    """(a's rewards, b's) over the seeds both ran (stage 03's oracle and MAML run the first of its seeds)."""
    return tuple(_paired(episodes[episodes[key].isin([a, b])], key)[m] for m in (a, b))


def _row(claim: str, key: str, ours: str, test: str, parts: list[str]) -> dict:
    return {"claim": claim, "key": key, "paper": PAPER[key], "ours (95 % CI)": ours, "test": test,
            "verdict": _verdict(parts)}


def below_bar(competence: pd.DataFrame | None) -> set[str]:
    """The policies with a failed bar in a competence table (none when there is no table: an older run)."""
    return set() if competence is None or competence.empty else \
        set(competence.loc[~competence["passed"].astype(bool), "policy"])


def judge(rows: pd.DataFrame, failing: set[str], headroom: bool = True) -> pd.DataFrame:
    """Replace the verdict of every claim that rests on a policy in ``failing`` by ``untested (policies below bar:
    ...)``, and, without ``headroom``, that of every other claim of ``NEEDS_HEADROOM`` by ``untested (no
    headroom)``."""
    rows = rows.copy()
    for i, key in rows["key"].items():
        bad = sorted(set(RESTS_ON[key]) & failing)
        if bad:
            rows.loc[i, "verdict"] = f"untested (policies below bar: {', '.join(bad)})"
        elif not headroom and key in NEEDS_HEADROOM:
            rows.loc[i, "verdict"] = "untested (no headroom)"
    return rows.drop(columns="key")


class _Runs:
    """The result files of one run or of several pooled ones (module docstring)."""

    def __init__(self, presets: list[str]):
        if not presets:
            raise ValueError("claims need at least one preset, e.g. claims('default')")
        self.presets = presets

    def read(self, stage: str, name: str) -> pd.DataFrame:
        reader = pd.read_parquet if name.endswith(".parquet") else pd.read_csv
        frames = []
        for i, p in enumerate(self.presets):
            f = reader(results.require(p, stage, name))
            frames.append(f.assign(seed=f["seed"] + i * RUN_SEED_OFFSET) if i and "seed" in f else f)
        return pd.concat(frames, ignore_index=True)

    def field(self, stage: str, name: str) -> int:
        """A preset field recorded in the stage's manifest, the same in every run."""
        values = {int(json.loads(results.require(p, stage).read_text())["preset_fields"][name]) for p in self.presets}
        if len(values) != 1:
            raise ValueError(f"the pooled runs {self.presets} differ in {name} ({sorted(values)}): pool runs of "
                             "one preset at different root seeds")
        return values.pop()

    def _tables(self, name: str) -> list[pd.DataFrame]:
        """Each run's stage-01 table ``name`` (a run from before the table has none: it is not gated by it)."""
        paths = [results.ROOT / "results" / p / "01_meta_training" / name for p in self.presets]
        return [pd.read_csv(path) for path in paths if path.exists()]

    def failing(self) -> set[str]:
        return set().union(*(below_bar(t) for t in self._tables("competence.csv")))

    def headroom(self) -> bool:
        """False when any run's headroom table lacks headroom (``headroom.has_headroom``)."""
        from colalib.report.headroom import has_headroom

        return all(has_headroom(t) is not False for t in self._tables("headroom.csv"))


def claims(preset) -> pd.DataFrame:
    """One row per claim of the paper, from the result files of ``preset`` (stages 01 to 06), or of a list of
    presets pooled (module docstring)."""
    runs = _Runs([preset] if isinstance(preset, str) else list(preset))
    pooled = len(runs.presets) > 1  # else one run: its stages' own numbers
    rows = []

    ev = runs.read("01_meta_training", "evaluation_episodes.csv")
    by = _paired(ev.assign(cell=ev["policy"] + "@" + ev["mode"]), "cell")
    dc = _diff(by["theta_c@cloudy"], by["theta_r@cloudy"])
    dr = _diff(by["theta_r@rainy"], by["theta_c@rainy"])
    rows.append(_row("Specialists do not transfer", "transfer",
                     f"cloudy: theta_c - theta_r {_fmt(dc)}; rainy: theta_r - theta_c {_fmt(dr)}",
                     "each mode's specialist beats the other's (paired reward difference > 0); each starts from a rule "
                     "made for its mode (warm_start_choice.csv), so this tests whether the rules' difference survives "
                     "distillation from pixels and RL",
                     [_side(dc["ci_lo"], dc["ci_hi"]), _side(dr["ci_lo"], dr["ci_hi"])]))

    ep3 = runs.read("03_cola_vs_baselines", "episodes.csv")
    ds = {m: _diff(*_pair(ep3, "COLA", m)) for m in ("base", "MAML", "Q-mix")}
    rows.append(_row("COLA beats base, MAML and Q-mix", "cola_beats",
                     "; ".join(f"COLA - {m} {_fmt(d)}" for m, d in ds.items()),
                     "paired reward difference COLA - baseline > 0 for each",
                     [_side(d["ci_lo"], d["ci_hi"]) for d in ds.values()]))
    do = _diff(*_pair(ep3, "COLA", "oracle"))
    margin = 0.1 * abs(float(np.mean(_pair(ep3, "COLA", "oracle")[1])))
    within = "yes" if do["ci_lo"] > -margin and do["ci_hi"] < margin else \
        "no" if do["ci_hi"] < -margin or do["ci_lo"] > margin else "?"
    rows.append(_row("COLA close to the oracle", "cola_oracle", f"COLA - oracle {_fmt(do)} (margin ±{margin:.1f})",
                     "CI of COLA - oracle inside ±10 % of |oracle mean reward|", [within]))
    dq = {m: _diff(*_pair(ep3, m, "Q-mix")) for m in PAPER_METHODS if m != "Q-mix"}
    rows.append(_row("Q-mix is the worst", "qmix_worst", "; ".join(f"{m} - Q-mix {_fmt(d)}" for m, d in dq.items()),
                     "paired reward difference method - Q-mix > 0 for every other method",
                     [_side(d["ci_lo"], d["ci_hi"]) for d in dq.values()]))

    dm = _diff(*_pair(ep3, "COLA", "meta"))
    rows.append(_row("COLA improves on the policy it adapts (not a claim of the paper)", "cola_meta",
                     f"COLA - meta {_fmt(dm)}", "paired reward difference COLA - unadapted theta_meta > 0",
                     [_side(dm["ci_lo"], dm["ci_hi"])]))
    dom = _diff(*_pair(ep3, "oracle", "meta"))
    rows.append(_row("The oracle is an upper bound (a check of this artifact)", "oracle_bound",
                     f"oracle - meta {_fmt(dom)}", "paired reward difference oracle - unadapted theta_meta > 0",
                     [_side(dom["ci_lo"], dom["ci_hi"])]))

    H = runs.field("03_cola_vs_baselines", "horizon")
    if pooled:
        rule = pooled_regret_rule(runs.read("03_cola_vs_baselines", "steps.parquet"),
                                  sorted(set(ep3.loc[ep3["method"] == "oracle", "seed"])), H)
    else:
        rule = pd.read_csv(results.require(runs.presets[0], "03_cola_vs_baselines", "regret_rule.csv"))
        rule = rule.set_index("method")
    parts = regret_parts(rule)
    rows.append(_row("Only COLA's regret is sub-linear", "regret",
                     "; ".join(f"{m} {r['mean']:+.4f} [{r['ci_lo']:+.4f}, {r['ci_hi']:+.4f}]"
                               for m, r in rule.iterrows()),
                     "slope change of Reg(T) (second-half least-squares slope minus first-half, every T; "
                     "stats.regret_slope_change): COLA's CI below 0, every baseline's not below 0", parts))

    st4_all = runs.read("04_filter_ablation", "steps.parquet")
    st4_all = st4_all.assign(correct=((st4_all["belief"] > 0.5).astype(int) == st4_all["label"]).astype(float))
    ep4_all = runs.read("04_filter_ablation", "episodes.csv")
    # The weak classifier errs about as often as the paper's 91.7 % (stage 02): the paper's setting; the full one
    # is reported beside it.
    for cls_name, suffix, note in (("weak", "", " (classifier at the paper's accuracy)"),
                                   ("full", "_full", " (this artifact's more accurate classifier)")):
        st4 = st4_all[st4_all["classifier"] == cls_name]
        ep4 = ep4_all[ep4_all["classifier"] == cls_name]
        frac = _transient_fraction(st4, H)
        rows.append(_row("Filter above the classifier in transient accuracy" + note, "transient" + suffix,
                         f"filter higher at {frac['mean']:.2f} [{frac['ci_lo']:.2f}, {frac['ci_hi']:.2f}] of the "
                         f"steps where they differ (equal at {frac['ties']:.2f} of all steps)",
                         "among steps where the two transient accuracies differ, the share where the filter's is "
                         "higher: CI above 0.5", [_side(frac["ci_lo"], frac["ci_hi"], 0.5)]))
        da = _episodic_difference(st4)
        rows.append(_row("Filter above the classifier in episodic accuracy" + note, "episodic_acc" + suffix,
                         f"filter - classifier {_fmt(da, ' pp')}",
                         "paired difference of the episodic accuracy (pooled over the steps of the episodes, "
                         "belief.episodic_accuracy; episodes resampled) > 0", [_side(da["ci_lo"], da["ci_hi"])]))
        by4 = _paired(ep4, "filter")
        dw = _diff(by4["Bayesian filter"], by4["vanilla classifier"])
        rows.append(_row("Filter above the classifier in reward" + note, "episodic_reward" + suffix,
                         f"filter - classifier {_fmt(dw)}", "paired reward difference > 0",
                         [_side(dw["ci_lo"], dw["ci_hi"])]))

    ep6 = runs.read("06_knowledge_transfer", "episodes.csv")
    parts, text = [], []
    for mode, g in ep6.groupby("mode", sort=False):
        v = _paired(g, "variant", "mean_speed")
        up, down = _diff(v["g_c only"], v["none (meta)"]), _diff(v["none (meta)"], v["g_r only"])
        parts += [_side(up["ci_lo"], up["ci_hi"]), _side(down["ci_lo"], down["ci_hi"])]
        text.append(f"{mode}: g_c - meta {up['mean']:+.3f} [{up['ci_lo']:+.3f}, {up['ci_hi']:+.3f}], "
                    f"meta - g_r {down['mean']:+.3f} [{down['ci_lo']:+.3f}, {down['ci_hi']:+.3f}]")
    rows.append(_row("g_c aggressive, g_r conservative in any mode", "speed", "; ".join(text),
                     "paired mean-speed differences g_c - meta > 0 and meta - g_r > 0 in every mode", parts))

    ep5 = runs.read("05_k_tradeoff", "episodes.csv")
    K0 = runs.field("05_k_tradeoff", "cola_K")
    dyn = _paired(ep5[ep5["mode"] == "dynamic"], "K")
    dk = {K: _diff(dyn[K0], dyn[K]) for K in dyn if K != K0}
    rows.append(_row(f"K = {K0} best in dynamic weather", "k_best",
                     "; ".join(f"K={K0} - K={K} {_fmt(d)}" for K, d in dk.items()),
                     f"paired reward difference K={K0} - K > 0 for every other K",
                     [_side(d["ci_lo"], d["ci_hi"]) for d in dk.values()]))
    Kmin = min(dyn)
    parts, text = [], []
    for mode, g in ep5.groupby("mode", sort=False):
        v = _paired(g, "K")
        for K in v:
            if K == Kmin:
                continue
            d = _std_difference(v[Kmin], v[K])
            parts.append(_side(d["ci_lo"], d["ci_hi"]))
            text.append(f"{mode} std(K={Kmin}) - std(K={K}) {_fmt(d)}")
    rows.append(_row(f"K = {Kmin} has the largest variance", "k_variance", "; ".join(text),
                     "paired bootstrap of the std difference > 0, every mode and K", parts))

    if pooled:
        acc = pooled_accuracy(runs.read("02_classifier", "test_predictions.csv"))
        a, lo, hi = (100 * acc[k] for k in ("mean", "ci_lo", "ci_hi"))
    else:
        m2 = json.loads(results.require(runs.presets[0], "02_classifier").read_text())["params"]
        a, (lo, hi) = 100 * m2["test_accuracy"], (100 * x for x in m2["test_accuracy_ci_episodes"])
    rows.append(_row("Classifier accuracy >= 91.7 %", "classifier", f"{a:.2f} % [{lo:.2f}, {hi:.2f}]",
                     "test accuracy CI (over test episodes) above 91.7 %", [_side(lo, hi, 91.7)]))
    return judge(pd.DataFrame(rows), runs.failing(), runs.headroom())


def pooled_regret_rule(steps: pd.DataFrame, seeds: list[int], horizon: int) -> pd.DataFrame:
    """Stage 03's regret rule (``stats.regret_slope_change`` of every method against the oracle) on the pooled
    per-step rewards (``steps``: method, seed, t, reward) of ``seeds``, indexed by method."""
    cum = {m: stats.cumulative_rewards(g, seeds, horizon) for m, g in steps.groupby("method")}
    return pd.DataFrame([{"method": m, **stats.regret_slope_change(cum["oracle"], c)} for m, c in cum.items()
                         if m != "oracle"]).set_index("method")


def pooled_accuracy(pred: pd.DataFrame, seed: int = 0) -> dict:
    """The classifier's test accuracy over the pooled test frames (``pred``: mode, seed, label, p_rainy; rainy when
    p_rainy > 0.5) with the CI of stage 02: a bootstrap over whole test episodes (N_BOOT resamples)."""
    correct = ((pred["p_rainy"].to_numpy() > 0.5).astype(int) == pred["label"].to_numpy()).astype(float)
    ep = pd.factorize(pred["mode"] + pred["seed"].astype(str))[0]
    per_ep = pd.DataFrame({"ep": ep, "c": correct}).groupby("ep")["c"].agg(["sum", "count"]).to_numpy()
    boot = np.random.default_rng(seed).integers(0, len(per_ep), (N_BOOT, len(per_ep)))
    lo, hi = np.quantile(per_ep[boot, 0].sum(1) / per_ep[boot, 1].sum(1), [0.025, 0.975])
    return {"mean": float(correct.mean()), "ci_lo": float(lo), "ci_hi": float(hi)}


def regret_parts(rule: pd.DataFrame) -> list[str]:
    """The regret claim's parts from stage 03's ``regret_rule.csv`` (indexed by method): COLA's slope change CI
    below 0 ('yes'), and for each of the paper's baselines (not the reference arms) a CI not below 0 ('yes':
    not sub-linear; 'no' when its CI is below 0; '?' when it straddles 0)."""
    parts = [_side(-rule.loc["COLA", "ci_hi"], -rule.loc["COLA", "ci_lo"])]
    parts += ["yes" if r.ci_lo >= 0 else "no" if r.ci_hi < 0 else "?" for m, r in rule.iterrows()
              if m in PAPER_METHODS and m != "COLA"]
    return parts


def _episodic_difference(steps: pd.DataFrame, seed: int = 0) -> dict:
    """Bayesian filter - vanilla classifier in episodic accuracy (percentage points), the pooled statistic of
    ``belief.episodic_accuracy`` on each side, with a paired bootstrap over episodes (the same resampled seeds on
    both sides). ``steps``: filter, seed, correct."""
    sums = {f: steps[steps["filter"] == f].groupby("seed")["correct"].agg(["sum", "count"])
            for f in ("Bayesian filter", "vanilla classifier")}
    seeds = sorted(set(sums["Bayesian filter"].index) & set(sums["vanilla classifier"].index))
    h = {f: sums[f].loc[seeds].to_numpy(dtype=np.float64) for f in sums}

    def pooled(a, rows):
        return 100 * a[rows, 0].sum(-1) / a[rows, 1].sum(-1)

    idx = np.random.default_rng(seed).integers(0, len(seeds), (N_BOOT, len(seeds)))
    boots = pooled(h["Bayesian filter"], idx) - pooled(h["vanilla classifier"], idx)
    lo, hi = np.quantile(boots, [0.025, 0.975])
    allr = np.arange(len(seeds))
    return {"mean": float(pooled(h["Bayesian filter"], allr) - pooled(h["vanilla classifier"], allr)),
            "ci_lo": float(lo), "ci_hi": float(hi)}


def _std_difference(a: np.ndarray, b: np.ndarray, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), (N_BOOT, len(a)))
    boots = np.std(a[idx], axis=1, ddof=1) - np.std(b[idx], axis=1, ddof=1)
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return {"mean": float(np.std(a, ddof=1) - np.std(b, ddof=1)), "ci_lo": float(lo), "ci_hi": float(hi)}


def _transient_fraction(steps: pd.DataFrame, horizon: int, seed: int = 0) -> dict:
    """Among the steps t at which the transient accuracies (over the episodes still running at t) differ, the
    share where the filter's is higher (0.5 when they never differ), and the share of ties; bootstrap over
    episodes. ``steps``: filter, seed, t, correct (1 where the belief's label was right)."""
    hits, masks = {}, {}
    for f in ("Bayesian filter", "vanilla classifier"):
        g = steps[(steps["filter"] == f) & (steps["t"] < horizon)]
        row = {s: i for i, s in enumerate(sorted(g["seed"].unique()))}
        i, t = g["seed"].map(row).to_numpy(), g["t"].to_numpy()
        hits[f], masks[f] = np.zeros((len(row), horizon), int), np.zeros((len(row), horizon), bool)
        hits[f][i, t], masks[f][i, t] = g["correct"].to_numpy(), True

    def accuracy(f, rows):  # colalib.adapt.belief's transient accuracy of the resampled episodes
        return belief.transient_accuracy(hits[f][rows], np.ones_like(hits[f][rows]), masks[f][rows])

    def share(rows):
        a, b = accuracy("Bayesian filter", rows), accuracy("vanilla classifier", rows)
        ok = np.isfinite(a) & np.isfinite(b)
        differ = ok & (a != b)
        higher = float(np.mean(a[differ] > b[differ])) if differ.any() else 0.5
        return higher, float(np.mean(a[ok] == b[ok]))

    n = len(hits["Bayesian filter"])
    point, ties = share(np.arange(n))
    rng = np.random.default_rng(seed)
    boots = [share(rng.integers(0, n, n))[0] for _ in range(N_BOOT)]
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return {"mean": point, "ci_lo": float(lo), "ci_hi": float(hi), "ties": ties}


def to_markdown(table: pd.DataFrame) -> str:
    from colalib.report.tables import to_markdown as md

    head = ("# The paper's claims, tested on our runs\n\nGenerated by `colalib.report.claims` from the result files "
            "(never by hand). Verdicts: *reproduced* (every part's 95 % CI on the claimed side), *not reproduced* "
            "(some part's CI on the opposite side), *inconclusive* (otherwise), *untested* (the claim's policies miss "
            "their competence bars in stage 01's competence.csv, or the claim needs adaptation to matter and the run "
            "has no headroom in its headroom.csv; the CI is shown, not judged).\n\n")
    return head + md(table)
