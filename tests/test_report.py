"""Stage 07's pieces: the claims' verdict logic, the traced network table, the episode video frames."""

import sys

import numpy as np
import pandas as pd
import pytest

from colalib.learn.nets import Actor, Critic, n_params
from colalib.report import claims, video
from colalib.report.diagrams import layer_table


def test_verdicts_follow_the_confidence_intervals():
    assert claims._side(0.1, 2.0) == "yes" and claims._side(-2.0, -0.1) == "no" and claims._side(-1, 1) == "?"
    assert claims._side(92.0, 99.0, 91.7) == "yes"
    assert claims._verdict(["yes", "yes"]) == "reproduced"
    assert claims._verdict(["yes", "?"]) == "inconclusive"
    assert claims._verdict(["yes", "no", "?"]) == "not reproduced"
    assert claims._verdict([]) == "inconclusive"


def test_std_difference_sees_the_wider_sample():
    rng = np.random.default_rng(0)
    wide, narrow = rng.normal(0, 5, 200), rng.normal(0, 1, 200)
    d = claims._std_difference(wide, narrow)
    assert d["ci_lo"] > 0 and abs(d["mean"] - (wide.std(ddof=1) - narrow.std(ddof=1))) < 1e-12


def test_transient_share_counts_only_steps_where_the_beliefs_differ():
    rows = []
    for seed in range(4):
        for t in range(10):
            rows.append({"filter": "Bayesian filter", "seed": seed, "t": t, "correct": 1.0})
            # the classifier is wrong at t = 0..2 in every episode, equal afterwards
            rows.append({"filter": "vanilla classifier", "seed": seed, "t": t, "correct": float(t > 2)})
    frac = claims._transient_fraction(pd.DataFrame(rows), 10)
    assert frac["mean"] == 1.0 and frac["ci_lo"] == 1.0 and abs(frac["ties"] - 0.7) < 1e-12


def test_episodic_difference_is_the_pooled_accuracy_difference():
    """Pooled over steps (belief.episodic_accuracy), not a mean of per-episode accuracies: a long episode weighs
    more. Filter: 9/10 and 1/2 correct -> 10/12; classifier: 5/10 and 2/2 -> 7/12; difference 25 pp."""
    rows = []
    for seed, T, f_hits, c_hits in ((0, 10, 9, 5), (1, 2, 1, 2)):
        for t in range(T):
            rows.append({"filter": "Bayesian filter", "seed": seed, "t": t, "correct": float(t < f_hits)})
            rows.append({"filter": "vanilla classifier", "seed": seed, "t": t, "correct": float(t < c_hits)})
    d = claims._episodic_difference(pd.DataFrame(rows))
    assert abs(d["mean"] - 25.0) < 1e-9 and d["ci_lo"] <= d["mean"] <= d["ci_hi"]


def test_regret_parts_follow_the_slope_change_rule():
    rule = pd.DataFrame({"method": ["COLA", "meta", "base", "MAML", "Q-mix"], "mean": [-1.0, -1.0, 0.5, -0.5, 0.0],
                         "ci_lo": [-2.0, -2.0, 0.1, -0.9, -0.3], "ci_hi": [-0.5, -0.1, 0.9, -0.1, 0.3]})
    assert claims.regret_parts(rule.set_index("method")) == ["yes", "yes", "no", "?"]  # meta is not judged
    rule.loc[0, ["ci_lo", "ci_hi"]] = [-0.5, 0.5]
    assert claims.regret_parts(rule.set_index("method"))[0] == "?"


def test_network_table_is_traced_from_the_real_modules():
    for net, out in ((Actor(), "18"), (Critic(), "1")):
        table = layer_table(net)
        assert table["params"].sum() == n_params(net)
        assert table["output"].iloc[0] == "32x20x20" and table["output"].iloc[-1] == out


def test_video_frames_have_the_camera_and_the_panels():
    T = 9
    frames = np.random.default_rng(0).integers(0, 255, (T + 1, 3, 84, 84), dtype=np.uint8)
    steps = pd.DataFrame({"belief": np.linspace(0, 1, T), "step_scale": np.linspace(0.1, 0.2, T),
                          "speed": np.ones(T), "label": np.arange(T) > 4, "rain": np.zeros(T)})
    images = video.render_frames(frames, steps, every=2)
    assert len(images) == 5 and images[0].shape == (84 * video.SCALE, 84 * video.SCALE + video.PANEL_W, 3)
    # the left part is the camera frame, scaled up without interpolation
    assert np.array_equal(images[1][0, 0], frames[2][:, 0, 0])


def test_video_panel_without_any_step_size_draws_without_warnings():
    """An episode where COLA never took a step (step_scale all NaN) still renders: the strip gets limits [0, 1]."""
    import warnings

    T = 4
    frames = np.zeros((T + 1, 3, 84, 84), np.uint8)
    steps = pd.DataFrame({"belief": np.full(T, 0.5), "step_scale": np.full(T, np.nan), "speed": np.zeros(T),
                          "label": np.zeros(T, bool), "rain": np.zeros(T)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        images = video.render_frames(frames, steps, every=1)
    assert len(images) == T
    assert video._top(np.array([np.nan, 2.0])) == 2.2 and video._top(np.zeros(3)) == 1.0


def test_figures_and_tables_are_byte_identical_when_redrawn(tmp_path, monkeypatch):
    """Deterministic metadata: no creation date or software version in the PDF/PNG, so an unchanged figure does
    not change its sha256 (the stage manifests and the runner rely on that)."""
    from colalib.pipeline import results
    from colalib.report import tables
    from colalib.report.diagrams import fig_network

    monkeypatch.setattr(results, "PAPER_FIGURES", tmp_path)
    digests = []
    for _ in range(2):
        paths = results.save_figure(fig_network(), "fig_network", "default")
        paths += tables.save_table(pd.DataFrame({"K": [5], "Cloudy": ["1.0 ± 0.1"]}), "tab", "default")
        digests.append([results.sha256(p) for p in paths])
    assert digests[0] == digests[1]
    pdf = (tmp_path / "fig_network.pdf").read_bytes()
    assert b"CreationDate" not in pdf and b"Matplotlib v" not in pdf


@pytest.mark.spread  # the claims of four runs (~40 s): a unit of its own for the pytest-xdist workers
def test_shipped_claims_are_generated_from_the_shipped_results():
    """paper_figures/claims.md is exactly what colalib.report.seed_study makes of results/default and its
    training-seed runs: never edited by hand. Checked while stage 08's shipped results are valid for this code; a
    stale stage is listed in the README's status block instead (tests/test_stages.py checks that block)."""
    from colalib.pipeline import results
    from colalib.pipeline.stages import Pipeline
    from colalib.report import seed_study

    shipped = results.PAPER_FIGURES / "claims.md"
    if not (results.ROOT / "results/default/08_seed_study/manifest.json").exists():
        pytest.skip("no shipped default seed study")
    problems = Pipeline("default").problems("08_seed_study")
    if problems:
        pytest.skip(f"shipped 08_seed_study is stale ({'; '.join(problems)}): see the README status block")
    presets = seed_study.study_presets("default")
    assert seed_study.to_markdown(seed_study.claims_by_seed(presets), presets) == shipped.read_text()


def test_pooled_recomputations_equal_the_stages_own_numbers(smoke_run):
    """On one run, the pooled code paths give stage 03's regret rule and stage 02's test accuracy and CI (the same
    numbers computed again from the per-step and per-frame files)."""
    import json

    from colalib.pipeline import results

    steps = pd.read_parquet(results.require("smoke", "03_cola_vs_baselines", "steps.parquet"))
    episodes = pd.read_csv(results.require("smoke", "03_cola_vs_baselines", "episodes.csv"))
    seeds = sorted(set(episodes.loc[episodes["method"] == "oracle", "seed"]))  # regret pairs with the oracle's
    H = json.loads(results.require("smoke", "03_cola_vs_baselines").read_text())["preset_fields"]["horizon"]
    rule = pd.read_csv(results.require("smoke", "03_cola_vs_baselines", "regret_rule.csv")).set_index("method")
    again = claims.pooled_regret_rule(steps, seeds, H)
    assert sorted(again.index) == sorted(rule.index)
    # (the CSV keeps 6 significant digits)
    np.testing.assert_allclose(again.loc[rule.index].to_numpy(), rule[["mean", "ci_lo", "ci_hi"]].to_numpy(),
                               rtol=1e-5, atol=1e-6)
    m2 = json.loads(results.require("smoke", "02_classifier").read_text())["params"]
    acc = claims.pooled_accuracy(pd.read_csv(results.require("smoke", "02_classifier", "test_predictions.csv")))
    np.testing.assert_allclose([acc["mean"], acc["ci_lo"], acc["ci_hi"]],
                               [m2["test_accuracy"], *m2["test_accuracy_ci_episodes"]], rtol=1e-9, atol=1e-12)


def test_claims_quote_the_stages_own_paired_differences(smoke_run):
    """One computation per number: the claims' CIs of stage 03's comparisons are the ones in its
    paired_differences.csv (the same pairs resampled in the same order), on the smoke run and on the shipped
    default run (whose seeds' order differs from the sorted one) while every stage the claims read is valid (a
    rerun can leave stage 03 valid and a later one not yet run)."""
    from colalib.pipeline import results
    from colalib.pipeline.stages import Pipeline

    default = Pipeline("default")
    read = default.stage("07_report").upstream
    presets = ["smoke"] + (["default"] if not any(default.problems(s) for s in read) else [])
    for preset in presets:
        paired = pd.read_csv(results.require(preset, "03_cola_vs_baselines", "paired_differences.csv"))
        table = claims.claims(preset).set_index("claim")["ours (95 % CI)"]
        for claim, comparison in (("COLA improves on the policy it adapts (not a claim of the paper)", "COLA - meta"),
                                  ("The oracle is an upper bound (a check of this artifact)", "oracle - meta")):
            d = paired.set_index("comparison").loc[comparison]
            assert table[claim] == f"{comparison} {d['mean']:+.1f} [{d['ci_lo']:+.1f}, {d['ci_hi']:+.1f}]", preset


def test_pooled_runs_keep_their_episodes_apart_and_one_run_is_its_own_table(smoke_run):
    """Pooling a run with itself doubles its episodes under shifted seeds (none pair across runs); the seed study
    of one run shows that run's own verdicts and CIs, pooled and per seed, all agreeing; the seed tables' spread
    is the sample sd over runs."""
    from colalib.pipeline import results
    from colalib.report import seed_study

    one = claims._Runs(["smoke"]).read("03_cola_vs_baselines", "episodes.csv")
    two = claims._Runs(["smoke", "smoke"]).read("03_cola_vs_baselines", "episodes.csv")
    assert len(two) == 2 * len(one) and set(two["seed"]) == set(one["seed"]) | {
        s + claims.RUN_SEED_OFFSET for s in one["seed"]}
    assert list(claims.claims(["smoke", "smoke"])["claim"]) == list(claims.claims("smoke")["claim"])
    own = pd.read_csv(results.require("smoke", "07_report", "claims.csv"))
    table = seed_study.claims_by_seed(["smoke"])
    assert list(table["seed 0"]) == [f"{r['verdict']}: {r['ours (95 % CI)']}" for _, r in own.iterrows()]
    assert list(table["pooled (95 % CI)"]) == list(own["ours (95 % CI)"])
    assert list(table["pooled verdict"]) == list(own["verdict"]) and set(table["agree"]) == {"1 of 1"}
    tabs = seed_study.seed_tables(["smoke"])
    k = pd.read_csv(results.require("smoke", "05_k_tradeoff", "summary.csv")).set_index(["K", "mode"])
    first = tabs["tab_k_tradeoff"].iloc[0]
    assert list(tabs["tab_k_tradeoff"].columns) == ["K", "Cloudy", "Rainy", "Dynamic"]
    for mode in ("cloudy", "rainy", "dynamic"):
        assert first[mode.capitalize()] == f"{k.loc[(first['K'], mode), 'mean']:.1f} (1 run)"
    assert list(tabs["tab_speed"].columns) == ["Algorithm", "Cloudy", "Rainy", "Dynamic"]
    assert seed_study._spread([1.0, 2.0, 3.0], "{:.1f}") == "2.0 ± 1.0"
    with pytest.raises(ValueError, match="at least one preset"):
        claims._Runs([])


class _Docgen:
    """tools/update_readme.py and its tools/docgen modules as one namespace: a name reads from whichever module
    defines it, and setting one (``monkeypatch.setattr``) sets it in every module that holds it, since a module
    calls a helper of another by its own global name. Its ``__dict__`` is the modules' names, which is where
    ``monkeypatch`` reads the value it restores."""

    __slots__ = ("_modules",)

    def __init__(self, modules):
        object.__setattr__(self, "_modules", modules)

    @property
    def __dict__(self):
        import collections

        return collections.ChainMap(*(vars(m) for m in self._modules))

    def __getattr__(self, name):
        for m in self._modules:
            if name in vars(m):
                return vars(m)[name]
        raise AttributeError(name)

    def __setattr__(self, name, value):
        holders = [m for m in self._modules if name in vars(m)]
        if not holders:
            raise AttributeError(f"no docgen module has {name!r}")
        for m in holders:
            setattr(m, name, value)


def _update_readme():
    """tools/update_readme.py with the modules that make its blocks (it is a script, not part of colalib)."""
    import importlib.util

    from colalib.pipeline import results

    spec = importlib.util.spec_from_file_location("update_readme", results.ROOT / "tools" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    docgen = [m for name, m in sorted(sys.modules.items()) if name.startswith("docgen.")]
    return _Docgen([mod, *docgen])


def _update_readme_at(root, monkeypatch):
    """tools/update_readme.py with its ``ROOT`` pointed at ``root`` for the test."""
    mod = _update_readme()
    monkeypatch.setattr(mod, "ROOT", root)
    return mod


def test_readme_and_docs_blocks_are_up_to_date_with_the_result_files():
    """Every generated block of README.md and docs/ equals what tools/update_readme.py makes of the result files now
    (but those that quote the last `make test` wall time, rewritten at the end of every `make test`: VOLATILE)."""
    mod = _update_readme()
    assert {"README.md", "docs/pipeline.md"} <= set(mod.DOCUMENTS)
    for doc, blocks in mod.DOCUMENTS.items():
        text = (mod.ROOT / doc).read_text()
        for name, fn in blocks.items():
            body = fn()
            if body is None or name in mod.VOLATILE:
                continue
            found = mod.block_body(text, name)
            assert found is not None, f"{doc} has no block {name!r}"
            assert found == body, f"{doc}: block {name!r} is stale: run tools/update_readme.py"


def test_update_readme_replaces_each_document_and_rewrites_only_its_blocks(tmp_path, monkeypatch):
    """main() writes a new file in each document's place (a hard link to the old one keeps the old text, so a copy of
    a clone made with hard links is never written through) and changes the text between the markers only."""
    mod = _update_readme_at(tmp_path, monkeypatch)
    readme, doc = tmp_path / "README.md", tmp_path / "docs" / "x.md"
    old = ("intro\n<!-- BEGIN bench -->\nold table\n<!-- END bench -->\noutro\n"
           "<!-- BEGIN nothing -->\nkept\n<!-- END nothing -->\n")
    readme.write_text(old)
    doc.parent.mkdir()
    doc.write_text("<!-- BEGIN status -->\n<!-- END status -->\n")
    (tmp_path / "link.md").hardlink_to(readme)
    monkeypatch.setattr(mod, "DOCUMENTS", {"README.md": {"bench": lambda: "new table", "nothing": lambda: None},
                                           "docs/x.md": {"status": lambda: "all valid", "absent": lambda: "x"}})
    assert mod.main() == 0
    assert readme.read_text() == old.replace("old table", "new table")
    assert doc.read_text() == "<!-- BEGIN status -->\nall valid\n<!-- END status -->\n"
    assert (tmp_path / "link.md").read_text() == old
    assert not list(tmp_path.glob(".README.md.*")) and not list(doc.parent.glob(".x.md.*"))  # no temporary file


def test_a_ratio_next_to_the_bar_gets_the_digit_that_says_which_side_it_is_on():
    """0.898 misses the 0.9x bar; printed to 2 decimals it would read as the bar itself."""
    mod = _update_readme()
    assert [mod._ratio(x) for x in (0.89832, 0.9049, 0.9051, 0.8949, 1.07539)] == \
        ["0.898x", "0.905x", "0.91x", "0.89x", "1.08x"]


def test_seed_competence_block_puts_each_seeds_bars_side_by_side(tmp_path, monkeypatch):
    """The training-seed block reads each seed's competence.csv, shows every (policy, weather) row per seed, and
    names the command for a seed not run yet."""
    import pandas as pd

    mod = _update_readme_at(tmp_path, monkeypatch)
    monkeypatch.setattr(mod, "_stale_default_stages", lambda: [])  # no stage of the code in tmp_path
    monkeypatch.setattr(mod, "_stale_policies", lambda: {})
    assert mod.block_seed_competence() is None
    for name, reward, passed in (("default", 120.0, True), ("default-seed2", 90.5, False)):
        out = tmp_path / "results" / name / "01_meta_training"
        out.mkdir(parents=True)
        pd.DataFrame([{"policy": "theta_c", "mode": "cloudy", "mean_reward": reward, "crash_rate": 0.05,
                       "rule": "driver", "reference": "driver_14", "ratio": reward / 130.0, "passed": passed},
                      {"policy": "theta_base", "mode": "dynamic", "mean_reward": reward, "crash_rate": 0.0,
                       "rule": "references", "reference": "random", "ratio": float("nan"), "passed": True}]
                     ).to_csv(out / "competence.csv", index=False)
    body = mod.block_seed_competence()
    assert ("| theta_c | cloudy | 120.0 (0.92x driver_14), crashes 0.05: pass | not run yet | "
            "90.5 (0.70x driver_14), crashes 0.05: below bar |") in body
    assert "| theta_base | dynamic | 120.0, crashes 0.00: pass | not run yet | 90.5, crashes 0.00: pass |" in body
    assert "--preset default-seed1`" in body and "--preset default-seed2`" not in body
    assert "warm start's gate" not in body  # no gate file yet
    pd.DataFrame([{"mode": "rainy", "episodes": 30, "teacher_crash_rate": 0.0, "student_crash_rate": 1 / 30,
                   "return_ratio": 0.7824, "passed": False}]).to_csv(
        tmp_path / "results" / "default-seed2" / "01_meta_training" / "warm_start_gate.csv", index=False)
    assert ("| rainy | not run yet | not run yet | 0.78x, crashes 0.03 vs 0.00 (30 seeds): below bar |"
            in mod.block_seed_competence())
    # the first screen: each claim's pooled verdict, agreement and per-seed verdicts, and the bars per seed
    assert "No default run is shipped yet" in mod.block_headline()
    seed0 = tmp_path / "results" / "default" / "07_report"
    seed0.mkdir(parents=True)
    pd.DataFrame([{"claim": "COLA beats base", "paper": "p", "ours (95 % CI)": "+1 [+0.5, +2]", "test": "t",
                   "verdict": "reproduced"}]).to_csv(seed0 / "claims.csv", index=False)
    one = mod.block_headline()
    assert "| claim | seed 0 |" in one and "| COLA beats base | reproduced |" in one
    assert "seed 0: 2 of 2 bars pass; seed 1: not run; seed 2: 1 of 2 bars pass." in one
    assert "Seed 0 only" in mod.block_claims()
    # a second seed run's claims add its column; a claim it lacks says so
    seed2 = tmp_path / "results" / "default-seed2" / "07_report"
    seed2.mkdir(parents=True)
    pd.DataFrame([{"claim": "COLA beats base", "paper": "p", "ours (95 % CI)": "-1 [-2, +0.5]", "test": "t",
                   "verdict": "untested (policies below bar: theta_c)"},
                  {"claim": "K = 10 best", "paper": "p", "ours (95 % CI)": "+1 [-1, +2]", "test": "t",
                   "verdict": "inconclusive"}]).to_csv(seed2 / "claims.csv", index=False)
    two = mod.block_headline()
    assert "| claim | seed 0 | seed 2 |" in two and "| COLA beats base | reproduced | untested |" in two
    assert "| K = 10 best | not in this run | inconclusive |" in two
    study = tmp_path / "results" / "default" / "08_seed_study"
    study.mkdir(parents=True)
    pd.DataFrame([{"claim": "COLA beats base", "paper": "p", "seed 0": "reproduced: +1 [+0.5, +2]",
                   "seed 1": "untested (policies below bar: theta_meta): +3 [-1, +4]", "seed 2": "inconclusive: x",
                   "pooled (95 % CI)": "+2 [+1, +3]", "pooled verdict": "reproduced", "agree": "1 of 3"}]
                 ).to_csv(study / "claims_by_seed.csv", index=False)
    head = mod.block_headline()
    assert "| COLA beats base | reproduced | 1 of 3 | reproduced | untested | inconclusive |" in head
    assert "seed 0: 2 of 2 bars pass; seed 1: not run; seed 2: 1 of 2 bars pass." in head
    # beside the claims, which bar each seed misses
    assert ("| theta_c | cloudy | pass (0.92x driver_14, crashes 0.05) | not run | "
            "**below bar** (0.70x driver_14, crashes 0.05) |") in head
    assert "| theta_base | dynamic | pass | not run | pass |" in head
    assert "Stale for this code" not in head
    # a seed whose stage 01 is stale for the code is named under both competence tables; a seed not shown is not
    monkeypatch.setattr(mod, "_stale_policies", lambda: {1: "x", 2: f"made at `{'d' * 12}`"})
    note = (f"Stale for this code: seed 2 (made at `{'d' * 12}`). That column shows the policies of an earlier "
            "code, not this code's; `make figures` retrains it (`make status PRESET=default-seed<N>`).")
    assert note in mod.block_headline() and note in mod.block_seed_competence()
    assert "seed 1 (made at" not in mod.block_headline()


def test_the_first_screen_warns_while_shipped_stages_are_stale_and_names_the_parked_run(tmp_path, monkeypatch):
    """Stale shipped stages put a warning above the headline tables, with the state of the run parked in the
    repository (tools/cold_figures.py --park); valid ones put none."""
    mod = _update_readme_at(tmp_path, monkeypatch)
    assert mod._headline_preface([], 9, None) is None
    warn = mod._headline_preface(["01_meta_training", "08_seed_study"], 9, None)
    assert warn.startswith("**Not yet the results of this code**: 2 of 9 shipped default stages are stale "
                           "(01_meta_training, 08_seed_study;")
    assert "under way" not in warn and "carried between sessions" not in warn
    run = {"segments": [{"seconds": 5400.0}, {"seconds": 1800.0}],
           "parks": [{"commit": "a" * 40}, {"commit": "b" * 40}]}
    assert (f"under way, carried between sessions in the repository (`{mod.PARKED_RUN}`): 2 segments, 2.0 h of run "
            f"time so far, parked last at `{'b' * 12}`;") in mod._headline_preface(["08_seed_study"], 9, run)
    one = {"segments": [{"seconds": 900.0}], "parks": [{"commit": "c" * 40}]}
    assert ": 1 segment, 0.2 h of run time" in mod._headline_preface(["08_seed_study"], 9, one)
    assert "Its note" not in mod._headline_preface(["08_seed_study"], 9, one)
    noted = {**run, "notes": [{"after_segment": 1, "text": "old."}, {"after_segment": 2, "text": "Stopped at a bar."}]}
    assert mod._headline_preface(["08_seed_study"], 9, noted).endswith(
        "the valid rows of that block. Its note after segment 2: Stopped at a bar.")
    assert "Its note" not in mod._headline_preface(["08_seed_study"], 9, {**run, "notes": noted["notes"][:1]})
    halted = {**run, "notes": [{"after_segment": 2, "text": "Bar X not met.", "halted": True}]}
    warn = mod._headline_preface(["08_seed_study"], 9, halted)
    assert "was started and is halted after segment 2, carried between sessions" in warn and "under way" not in warn
    assert warn.endswith("the valid rows of that block. Why it halted: Bar X not met.")
    monkeypatch.setattr(mod, "_stale_default_stages", lambda: ["08_seed_study"])
    head = mod.block_headline()
    assert head.startswith("**Not yet the results of this code**: 1 of 9 shipped default stages is stale ")
    assert "No default run is shipped" in head
    monkeypatch.setattr(mod, "_stale_default_stages", lambda: [])
    assert mod.block_headline() == "No default run is shipped yet (`make figures` makes one)."


def test_claims_on_policies_below_their_bars_are_untested():
    import pandas as pd

    rows = pd.DataFrame([{"claim": "t", "key": "transfer", "verdict": "reproduced"},
                         {"claim": "c", "key": "cola_oracle", "verdict": "not reproduced"},
                         {"claim": "k", "key": "classifier", "verdict": "inconclusive"}])
    competence = pd.DataFrame({"policy": ["theta_c", "theta_r", "theta_meta"], "passed": [False, True, True]})
    judged = claims.judge(rows, claims.below_bar(competence))
    assert judged["verdict"].tolist() == ["untested (policies below bar: theta_c)", "not reproduced", "inconclusive"]
    assert "key" not in judged
    assert claims.judge(rows, claims.below_bar(None))["verdict"].tolist() == rows["verdict"].tolist()
    assert set(claims.RESTS_ON) == set(claims.PAPER)


def test_oracle_probe_block_renders_each_setting_and_what_did_not_run(tmp_path, monkeypatch):
    import json

    mod = _update_readme_at(tmp_path, monkeypatch)
    assert mod.block_oracle_probe() is None
    (tmp_path / "results" / "probes").mkdir(parents=True)
    row = {"episodes": 8, "mean_return": 100.0, "crash_rate": 0.0, "mean_speed": 0.8, "seconds_per_episode": 40.0}
    summary = {"stage03_setting": "4/5", "step": "fixed alpha=1", "validation_seeds": list(range(8)),
               "variants": [{"variant": "meta", **row, "cpu_seconds_per_episode": 3.0},
                            {"variant": "4/5/tr=0.05", **row, "mean_return": 103.5, "cpu_seconds_per_episode": 151.2,
                             "minus_meta": 3.5, "minus_meta_ci_lo": -1.25, "minus_meta_ci_hi": 8.0},
                            {"variant": "4/1", **row, "cpu_seconds_per_episode": float("nan"),
                             "minus_meta": 0.0, "minus_meta_ci_lo": -1.0, "minus_meta_ci_hi": 1.0}],
               "not_run": ["16/5"], "provenance": {"git_commit": "0123456789abcdef"}}
    (tmp_path / "results" / "probes" / "oracle_default.json").write_text(json.dumps(summary))
    body = mod.block_oracle_probe()
    assert "probed on 8 of stage 03's validation seeds" in body and "summarised at commit 0123456789ab" in body
    assert "stage 03 runs 4 futures, re-solved every 5 steps" in body
    assert "| unadapted theta_meta | 8 | 100.0 | 0.00 | 3 |  |" in body
    assert ("| 4 futures, re-solved every 5 steps, step trust region, KL 0.05 | 8 | 103.5 | 0.00 | 151 | "
            "+3.5 [-1.2, +8.0] |") in body
    assert ("| 4 futures, re-solved every 1 steps, step stage 03's (fixed alpha=1) | 8 | 100.0 | 0.00 | "
            "(40 wall) |") in body
    assert "Not run yet (the probe resumes from its episodes file): 16 futures, re-solved every 5 steps" in body


def _probe_block(tmp_path, monkeypatch, block: str, file: str, summary: dict) -> str:
    """update_readme's ``block`` rendered from a probe summary ``results/probes/<file>`` (absent first: None)."""
    import json

    mod = _update_readme_at(tmp_path, monkeypatch)
    assert getattr(mod, block)() is None
    (tmp_path / "results" / "probes").mkdir(parents=True, exist_ok=True)
    (tmp_path / "results" / "probes" / file).write_text(json.dumps(summary))
    return getattr(mod, block)()


def test_temperature_probe_block_gives_each_cell_with_its_paired_difference(tmp_path, monkeypatch):
    cell = {"run": "default-seed1", "model": "theta_c", "episodes": 60, "crashes": 0, "crash_rate": 0.0,
            "mean_speed": 0.9651}
    summary = {"cells": [{**cell, "temperature": 1.0, "mean_return": 141.42},
                         {**cell, "temperature": 0.5, "mean_return": 122.46, "crashes": 2, "minus_t1": -18.96,
                          "minus_t1_ci_lo": -40.04, "minus_t1_ci_hi": -1.5}],
               "seeds_per_cell": 60, "provenance": {"git_commit": "0123456789abcdef"}}
    body = _probe_block(tmp_path, monkeypatch, "block_temperature_probe", "temperature.json", summary)
    assert "summarised at commit 0123456789ab" in body and "60 episodes per cell" in body
    assert "| 1 | theta_c | 1 | 141.4 | 0 of 60 | 0.965 |  |" in body
    assert "| 1 | theta_c | 0.5 | 122.5 | 2 of 60 | 0.965 | -19.0 [-40.0, -1.5] |" in body


def test_maml_probe_block_sets_the_training_step_beside_each_online_episode(tmp_path, monkeypatch):
    step = {"batch": 64, "kl_mean": 0.05, "p_taken_adapted": 0.8, "p_taken_base": 0.8}
    summary = {"alpha": 0.01, "K": 10,
               "training": [{**step, "kl_median": 0.0022}, {**step, "kl_median": 0.0269}],
               "online": [{"seed": 17, "return": 11.37, "steps": 1200, "collided": False, "kl_median": 7.424,
                           "kl_mean": 8.7, "repeat_rate": 0.77, "p_repeat_adapted": 0.7764, "p_repeat_base": 0.2242}],
               "provenance": {"git_commit": "0123456789abcdef"}}
    body = _probe_block(tmp_path, monkeypatch, "block_maml_probe", "maml_step_default.json", summary)
    assert "2 inner steps" in body and "support batch of 64 states" in body
    assert "0.0022 to 0.0269 nats per state" in body and "last K = 10 steps" in body
    assert "| 17 | 11.4 | no | 7.42 | 8.70 | 0.78 | 0.22 |" in body
    assert "online, the median KL per state is 7.4 to 7.4 nats (training: 0.0022 to 0.027)" in body
    assert "is 174x to 174x the training step's (0.05 to 0.05 nats" in body  # 8.7 / 0.05
    assert "crashed in 0 of 1 episodes" in body and "more often than theta_MAML in 1 of 1 episodes." in body


def test_a_probe_block_stops_calling_the_models_shipped_once_stage_01_retrains_after_it(tmp_path, monkeypatch):
    """A probe that finished after the shipped stage 01 of each run it probed measured the shipped models; once a
    run's stage 01 is made again after it, the block says the probe measured the models they replaced."""
    import json

    cell = {"run": "default-seed1", "model": "theta_c", "episodes": 60, "crashes": 0, "mean_speed": 0.96,
            "temperature": 1.0, "mean_return": 141.42}
    summary = {"cells": [cell, {**cell, "run": "default"}], "seeds_per_cell": 60,
               "provenance": {"git_commit": "0123456789abcdef", "finished_utc": "2026-12-20T15:13:21Z"}}

    def made(run: str, when: str) -> None:
        stage = tmp_path / "results" / run / "01_meta_training"
        stage.mkdir(parents=True, exist_ok=True)
        (stage / "stage.json").write_text(json.dumps({"finished_utc": when}))

    made("default", "2026-12-18T11:22:29Z")
    made("default-seed1", "2026-12-19T09:00:00Z")
    body = _probe_block(tmp_path, monkeypatch, "block_temperature_probe", "temperature.json", summary)
    assert body.startswith("The shipped RL models with their logits") and "replaced" not in body
    mod = _update_readme_at(tmp_path, monkeypatch)  # the blocks read the files at each call
    made("default-seed1", "2026-12-22T08:30:00Z")
    body = mod.block_temperature_probe()
    assert body.startswith("An earlier run's RL models with their logits")
    assert ("This probe finished on 2026-12-20, before the shipped stage 01 results of default-seed1 (2026-12-22) "
            "were made: it measured the models they replaced, not the shipped ones.") in body
    (tmp_path / "results" / "probes" / "maml_step_default.json").write_text(json.dumps(
        {"alpha": 0.01, "K": 10, "training": [{"batch": 64, "kl_median": 0.002}], "online": [],
         "provenance": summary["provenance"]}))
    assert "from the shipped theta_MAML" in mod.block_maml_probe()
    made("default", "2026-12-21T01:00:00Z")
    maml = mod.block_maml_probe()
    assert "from an earlier run's theta_MAML" in maml and "results of default (2026-12-21) were made" in maml
    assert maml.endswith("not the shipped ones.") and "seeds):\n\n|" in maml  # the note follows the table


def test_stage01_compute_groups_the_model_files_by_the_manifests_roles(tmp_path, monkeypatch):
    """Stage 01's summed training times: the kept files (a specialist's may be its clip candidate), the candidates
    the choice did not keep, the ablation's other runs, each its model file's ``info.seconds`` as the manifest
    holds it (the files themselves need not be there: the intermediate ones are not shipped)."""
    import json

    mod = _update_readme_at(tmp_path, monkeypatch)
    assert mod._stage01_compute("default") is None
    stage = tmp_path / "results" / "default" / "01_meta_training"
    stage.mkdir(parents=True)
    seconds = {"warmstart": 1.0, "theta_meta": 10.0, "theta_c_clip": 20.0, "theta_c": 40.0, "theta_c_sign": 80.0,
               "Q_c": 160.0, "Q_r": 320.0}
    kept = {"theta_meta": "theta_meta", "theta_c": "theta_c_clip"}
    manifest = {"params": {"warmstart": {"seconds": seconds["warmstart"]},
                           "models": {n: {"file": f, "seconds": seconds[f]} for n, f in kept.items()},
                           "objective_choice": {"candidate_models": {f: {"seconds": seconds[f]}
                                                                     for f in ("theta_c", "theta_c_clip")}},
                           "objective_ablation": {f: {"seconds": seconds[f]}
                                                  for f in ("theta_c", "theta_c_clip", "theta_c_sign")},
                           "q": {q: {"seconds": seconds[q]} for q in ("Q_c", "Q_r")}}}
    del manifest["params"]["q"]["Q_r"]["seconds"]
    (stage / "manifest.json").write_text(json.dumps(manifest))
    assert mod._stage01_compute("default") is None  # Q_r's time is missing
    manifest["params"]["q"]["Q_r"]["seconds"] = seconds["Q_r"]
    (stage / "manifest.json").write_text(json.dumps(manifest))
    assert mod._stage01_compute("default") == ("warm start 1 s, RL models 30 s, candidates not kept 40 s, "
                                               "objective ablation 80 s, Q_c, Q_r 480 s")
    assert mod._other_rl_files(manifest["params"]) == {"theta_c": ({"seconds": 40.0}, "candidate"),
                                                       "theta_c_sign": ({"seconds": 80.0}, "ablation")}
    assert [mod._objective_of(f) for f in ("theta_c", "theta_c_clip", "theta_r_sign")] == ["aligned", "clip", "sign"]


def test_policy_readings_follow_the_tables_by_their_rules():
    """The policies block's readings: the bars below and exactly at their crash limit, each run's kept snapshot as
    an ordinal of its snapshots' steps, and only the ablation runs whose paired CI excludes 0."""
    mod = _update_readme()
    comp = pd.DataFrame({"policy": ["theta_c", "theta_r", "theta_meta"], "mode": ["cloudy", "rainy", "rainy"],
                         "passed": [False, True, True], "crash_rate": [0.0, 0.1, 0.05],
                         "crash_limit": [0.1, 0.1, 0.15]})
    abl = pd.DataFrame({"policy": ["theta_c", "theta_c", "theta_r"], "objective": ["aligned", "clip", "sign"],
                        "minus_aligned_mean": [0.0, -9.8, 44.7], "minus_aligned_ci_lo": [0.0, -49.5, 2.25],
                        "minus_aligned_ci_hi": [0.0, 17.5, 117.0]})
    snaps = pd.DataFrame({"model": ["theta_c"] * 3 + ["theta_r"] * 2, "steps": [300, 100, 200, 50, 50]})
    text = mod._policy_readings(comp, abl, snaps, {"theta_c": {"snapshot_steps": 200},
                                                   "theta_r": {"snapshot_steps": 50}})
    assert text.startswith("Readings (generated from these tables): at seed 0, 2 of 3 competence bars pass; "
                           "below bar: theta_c in cloudy; exactly at its crash limit: theta_r in rainy.")
    assert "Snapshot kept by each RL run (by env steps): theta_c 2nd of 3, theta_r 1st of 1." in text
    assert text.endswith("excludes 0: theta_r with sign (+44.7 [+2.2, +117.0]).")
    abl.loc[2, "minus_aligned_ci_lo"] = -0.1
    assert mod._policy_readings(comp, abl, None, {}).endswith("differs from its aligned run by a CI that excludes 0.")
    assert [mod._ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22)] == [
        "1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd"]


def test_cola_readings_sort_the_paired_differences_by_their_cis():
    mod = _update_readme()
    paired = pd.DataFrame({"comparison": ["COLA - meta", "COLA - MAML", "oracle - meta"],
                           "mean": [-36.1, 410.5, -5.1], "ci_lo": [-105.8, 177.6, -10.4], "ci_hi": [0.1, 645.4, -0.6]})
    summary = pd.DataFrame({"method": ["COLA", "meta", "MAML"], "crash_rate": [0.05, 0.0, 0.45]})
    top = pd.DataFrame({"share": [0.34]}, index=["Q-mix"])
    text = mod._cola_readings(summary, paired, top)
    assert text == ("Readings (generated from these tables): paired differences above 0: COLA - MAML +410.5 "
                    "[+177.6, +645.4]; below 0: oracle - meta -5.1 [-10.4, -0.6]; CI containing 0: COLA - meta. "
                    "The oracle bar (oracle - meta > 0) is not met. Crash rates above 0: COLA 0.05, MAML 0.45. "
                    "Q-mix's most frequent action takes 34 % of its steps (below the 60 % bar).")
    paired.loc[2, ["mean", "ci_lo", "ci_hi"]] = [3.0, 0.5, 6.0]
    text = mod._cola_readings(summary.assign(crash_rate=0.0), paired, pd.DataFrame())
    assert "below 0: none" in text and "oracle bar (oracle - meta > 0) is met" in text
    assert "Crash rates above 0: none." in text and "Q-mix" not in text


def test_throughput_lines_show_the_cpu_budget_and_its_ceilings_only_when_measured():
    mod = _update_readme()
    old = {"ratio": 1.29}
    assert mod._cpu_budget_lines(old) == []
    t = {**old, "cpu_ms_per_env_step": {"env_ms": 1.7, "rollout_forward_ms": 0.35, "update_ms": 2.6,
                                        "actor_only_update_ms": 1.3},
         "ceiling_steps_per_s": 430.1, "ceiling_ratio": 1.6, "ceiling_shared_trunk_steps_per_s": 597.0,
         "ceiling_shared_trunk_ratio": 2.22}
    lines = mod._cpu_budget_lines(t)
    assert "| 1.7 | 0.35 | 2.6 | 1.3 |" in lines
    assert any("430.1 steps/s = **1.6x** the A3C rate" in s and "597.0 steps/s = 2.22x" in s for s in lines)


def test_stage_times_block_has_a_column_per_seed_run_and_says_when_the_cold_run_is_older(tmp_path, monkeypatch):
    import json

    mod = _update_readme_at(tmp_path, monkeypatch)
    assert mod.block_stage_times() is None
    for preset, stage, secs, commit in (("default", "01_meta_training", 100.4, "a" * 40),
                                        ("default", "03_cola_vs_baselines", 50.0, "b" * 40 + "+dirty"),
                                        ("default-seed2", "01_meta_training", 200.0, "c" * 40)):
        out = tmp_path / "results" / preset / stage
        out.mkdir(parents=True)
        (out / "manifest.json").write_text(json.dumps({"git_commit": commit, "wall_time_s": secs - 5}))
        (out / "stage.json").write_text(json.dumps({"seconds": secs}))
    body = mod.block_stage_times()
    assert "| stage | seed 0 | seed 1 | seed 2 |" in body
    assert f"| 01_meta_training | 100 s (`{'a' * 12}`) | not run | 200 s (`{'c' * 12}`) |" in body
    assert f"| 03_cola_vs_baselines | 50 s (`{'b' * 12}+dirty`) | not run | not run |" in body
    assert "Stage 01 was resumed" not in body  # no model files to read
    bench = tmp_path / "results" / "benchmarks"
    bench.mkdir(parents=True)
    cold = {"preset": "default", "commit": "d" * 40, "cpus": 2, "total_seconds": 600.0, "setup_seconds": 30.0}
    (bench / "make_figures_cold.json").write_text(json.dumps(cold))
    assert "not produced by one cold run; the last timed cold run, of earlier code" in mod.block_stage_times()
    (bench / "make_figures_cold.json").write_text(json.dumps({**cold, "commit": "b" * 40}))
    assert f"Cold `make figures PRESET=default` on a fresh clone of `{'b' * 12}`" in mod.block_stage_times()
    moved = {**cold, "commit": "b" * 40, "commits": [{"commit": "e" * 40, "from_segment": 0},
                                                      {"commit": "b" * 40, "from_segment": 7}]}
    (bench / "make_figures_cold.json").write_text(json.dumps(moved))
    assert (f"Cold `make figures PRESET=default` on a fresh clone of `{'e' * 12}`, moved on to `{'b' * 12}` before "
            "its segment 8 (`tools/cold_figures.py --advance`, 2 CPUs)") in mod.block_stage_times()
    assert "the stage runs a move made obsolete" in mod.block_stage_times()
    segments = [{"seconds": 100.0, "load_avg_1min_mean": None}, {"seconds": 300.0, "load_avg_1min_mean": 2.0},
                {"seconds": 100.0, "load_avg_1min_mean": 3.0}]
    (bench / "make_figures_cold.json").write_text(json.dumps({**cold, "segments": segments}))
    assert ("Mean 1-minute load average while it ran: 2.25 on 2 CPUs (over 2 of its 3 segments; the others have no "
            "load record).") in mod.block_stage_times()
    parked = {**cold, "segments": [{"seconds": 100.0, "finished": False}, {"seconds": 50.0, "finished": True}],
              "parks": [{"commit": "f" * 40}], "resume_setup_seconds": [40.2, 11.0],
              "notes": [{"after_segment": 1, "text": "In segment 1 a second runner ran 00 and 02 at seeds 1 and 2."}]}
    (bench / "make_figures_cold.json").write_text(json.dumps(parked))
    assert (" It ran in 2 segments, of which 1 ended unfinished (a session's stop: the RL run or DAgger phase then in "
            "progress was redone in the next segment, and the total counts both); it was parked in the repository "
            "1 time (`tools/cold_figures.py --park`) and went on from there in a fresh clone, whose setup on a new "
            "machine (51 s in all) the total leaves out. The run's notes (`tools/cold_figures.py --note`): In segment "
            "1 a second runner ran 00 and 02 at seeds 1 and 2.") in mod.block_stage_times()
    (bench / "make_figures_cold.json").write_text(json.dumps({**parked, "segments": parked["segments"][:1],
                                                              "notes": []}))
    assert "It ran in" not in mod.block_stage_times() and "run's notes" not in mod.block_stage_times()
    noop = {**cold, "total_seconds": 91.5, "setup_seconds": 77.6, "stages_run_last_segment": []}
    (bench / "make_figures_noop.json").write_text(json.dumps(noop))
    assert ("valid (`tools/cold_figures.py --record make_figures_noop.json`): **92 s** including setup (78 s), "
            "running no stage.") in mod.block_stage_times()
    ran = ["default-seed1/05_k_tradeoff", "default/05_k_tradeoff", "default/07_report"]
    edit = {**cold, "total_seconds": 1800.0, "edit": "05_k_tradeoff", "stages_run": ran,
            "planned": ["default/05_k_tradeoff", "default/07_report", "default-seed1/05_k_tradeoff"]}
    (bench / "make_figures_edit_05_k_tradeoff.json").write_text(json.dumps(edit))
    line = ("After an edit of `notebooks/05_k_tradeoff.ipynb` (`tools/cold_figures.py --edit 05_k_tradeoff`: one more "
            f"code cell, computing nothing), `make figures PRESET=default` on a fresh clone of `{'d' * 12}` ran "
            f"{', '.join(ran)} (**30.0 min** including setup); `make plan` had listed ")
    assert line + "the same." in mod.block_stage_times()
    (bench / "make_figures_edit_05_k_tradeoff.json").write_text(json.dumps({**edit, "planned": ran[:1]}))
    assert line + "default-seed1/05_k_tradeoff." in mod.block_stage_times()
    assert "It ran in" not in mod.block_stage_times().split("After an edit")[1]
    (bench / "make_figures_edit_05_k_tradeoff.json").write_text(json.dumps({**edit, "segments": [
        {"seconds": 900.0, "finished": False}, {"seconds": 870.0, "finished": True}]}))
    assert (line + "the same. It ran in 2 segments, of which 1 ended unfinished (a session's stop: the stages then "
            "running reran from their start in the next segment, and the total counts both).") \
        in mod.block_stage_times()
    (bench / "make_test.json").write_text(json.dumps({"make_test_seconds": 525}))
    assert ("`make test` (smoke stages + unit tests + nbval, after setup), last recorded run of a commit it did not "
            "record (earlier than this code): 525 s.") in mod.block_stage_times()
    (bench / "make_test.json").write_text(json.dumps({"make_test_seconds": 790, "commit": "e" * 12, "cpus": 2}))
    assert (f"last recorded run of `{'e' * 12}` on 2 CPUs: 790 s.") in mod.block_stage_times()
