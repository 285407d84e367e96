"""Stage 07's pieces: the claims' verdict logic, the traced network table, the episode video frames."""

import numpy as np
import pandas as pd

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


def test_shipped_claims_are_generated_from_the_shipped_results():
    """paper_figures/claims.md is exactly what colalib.report.claims makes of results/default: never edited by hand.
    Checked while stage 07's shipped results are valid for this code; a stale stage 07 is listed in the README's
    status block instead (tests/test_stages.py checks that block), and its claims.md is the old code's."""
    import pytest

    from colalib.pipeline import results
    from colalib.pipeline.stages import Pipeline

    shipped = results.PAPER_FIGURES / "claims.md"
    if not (results.ROOT / "results/default/07_report/manifest.json").exists():
        pytest.skip("no shipped default results")
    problems = Pipeline("default").problems("07_report")
    if problems:
        pytest.skip(f"shipped 07_report is stale ({'; '.join(problems)}): see the README status block")
    assert claims.to_markdown(claims.claims("default")) == shipped.read_text()


def test_readme_blocks_are_up_to_date_with_the_result_files():
    """Every generated README block equals what tools/update_readme.py makes of the result files now (but
    stage-times, which quotes the last `make test` wall time, rewritten at the end of every `make test`)."""
    import importlib.util
    import re

    from colalib.pipeline import results

    spec = importlib.util.spec_from_file_location("update_readme", results.ROOT / "tools" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = mod.README.read_text()
    for name, fn in mod.BLOCKS.items():
        body = fn()
        if body is None or name == "stage-times":
            continue
        found = re.search(rf"<!-- BEGIN {name} -->\n(.*?)\n?<!-- END {name} -->", text, re.S)
        assert found is not None, f"README has no block {name!r}"
        assert found.group(1).rstrip("\n") == body, f"README block {name!r} is stale: run tools/update_readme.py"


def test_seed_competence_block_puts_each_seeds_bars_side_by_side(tmp_path, monkeypatch):
    """The training-seed block reads each seed's competence.csv, shows every (policy, weather) row per seed, and
    names the command for a seed not run yet."""
    import importlib.util

    import pandas as pd

    from colalib.pipeline import results

    spec = importlib.util.spec_from_file_location("update_readme", results.ROOT / "tools" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "ROOT", tmp_path)
    assert mod.block_seed_competence() is None
    for name, reward, passed in (("default", 120.0, True), ("default-seed2", 90.5, False)):
        out = tmp_path / "results" / name / "01_meta_training"
        out.mkdir(parents=True)
        pd.DataFrame([{"policy": "theta_c", "mode": "cloudy", "mean_reward": reward, "crash_rate": 0.05,
                       "passed": passed}]).to_csv(out / "competence.csv", index=False)
    body = mod.block_seed_competence()
    assert "| theta_c | cloudy | 120.0, crashes 0.05: pass | not run yet | 90.5, crashes 0.05: below bar |" in body
    assert "--preset default-seed1`" in body and "--preset default-seed2`" not in body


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
