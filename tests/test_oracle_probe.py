"""tools/oracle_probe.py: the oracle settings probe on validation seeds (smoke models)."""

import json

import pandas as pd
import pytest

from colalib.pipeline import results


def test_variants_parse_and_bad_ones_name_the_fix(tool):
    mod = tool("oracle_probe")
    assert mod.parse_variant("meta") is None
    assert mod.parse_variant("16/5") == (16, 5, None, None)
    assert mod.parse_variant("4/1/tr=0.05") == (4, 1, "trust_region", 0.05)
    assert mod.parse_variant("4/1/fixed=0.5") == (4, 1, "fixed", 0.5)
    for bad in ("16", "a/5", "4/5/lr=1", "0/5", "4/5/tr=0.1/x"):
        with pytest.raises(SystemExit, match="variant"):
            mod.parse_variant(bad)


def test_probe_pairs_each_variant_with_meta_on_validation_seeds_and_resumes(tool, tmp_path, monkeypatch, smoke_run):
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.seeding import cola_seeds, cola_validation_seeds

    mod = tool("oracle_probe")
    assert mod.main(["--preset", "smoke", "--seeds", "2", "--variants", "2/10", "2/10/tr=0.05",
                     "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "oracle_smoke.json").read_text())
    preset = get_preset("smoke")
    seeds = cola_validation_seeds(preset, 2)
    assert summary["validation_seeds"] == seeds and not set(seeds) & set(cola_seeds(preset))
    assert [r["variant"] for r in summary["variants"]] == ["meta", "2/10", "2/10/tr=0.05"]
    assert summary["provenance"]["preset"] == "smoke"
    eps = pd.read_csv(tmp_path / "oracle_smoke_episodes.csv")
    by = {v: g.set_index("seed").loc[seeds, "reward"].to_numpy() for v, g in eps.groupby("variant")}
    for row in summary["variants"][1:]:
        assert row["minus_meta"] == pytest.approx((by[row["variant"]] - by["meta"]).mean(), abs=1e-9)
        assert row["minus_meta_ci_lo"] <= row["minus_meta"] <= row["minus_meta_ci_hi"]
    # a rerun with the same variants evaluates nothing and writes the same summary
    monkeypatch.setattr("colalib.sim.rollout.evaluate", lambda *a, **k: pytest.fail("evaluated again"))
    assert mod.main(["--preset", "smoke", "--seeds", "2", "--variants", "2/10", "--out", str(tmp_path)]) == 0
    again = json.loads((tmp_path / "oracle_smoke.json").read_text())
    assert again["variants"] == summary["variants"][:2]


def test_summary_only_covers_the_finished_variants_and_names_the_rest(tool, tmp_path, monkeypatch, smoke_run):
    """A probe stopped part-way: ``--summary-only`` evaluates nothing, summarises the variants with every validation
    seed, lists the others as not run, and needs meta's episodes to pair with."""
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.seeding import cola_validation_seeds

    mod = tool("oracle_probe")
    monkeypatch.setattr("colalib.sim.rollout.evaluate", lambda *a, **k: pytest.fail("evaluated"))
    with pytest.raises(SystemExit, match="no episodes yet"):
        mod.main(["--preset", "smoke", "--seeds", "2", "--summary-only", "--out", str(tmp_path)])
    seeds = cola_validation_seeds(get_preset("smoke"), 2)
    rows = [{"variant": v, "seed": s, "reward": r, "steps": 10, "mean_speed": 0.5, "collided": False, "n_out": 0,
             "seconds_per_episode": 2.0, "cpu_seconds_per_episode": 1.5}
            for v, rs in (("meta", (1.0, 3.0)), ("4/5", (2.0, 6.0)), ("16/5", (9.0,))) for s, r in zip(seeds, rs)]
    results.write_csv(tmp_path / "oracle_smoke_episodes.csv", pd.DataFrame(rows[2:]))  # no meta yet
    with pytest.raises(SystemExit, match="theta_meta has not run"):
        mod.main(["--preset", "smoke", "--seeds", "2", "--summary-only", "--out", str(tmp_path)])
    results.write_csv(tmp_path / "oracle_smoke_episodes.csv", pd.DataFrame(rows))
    assert mod.main(["--preset", "smoke", "--seeds", "2", "--summary-only", "--variants", "4/5", "16/5", "4/1",
                     "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "oracle_smoke.json").read_text())
    assert [r["variant"] for r in summary["variants"]] == ["meta", "4/5"]
    assert summary["not_run"] == ["16/5", "4/1"]
    four = summary["variants"][1]
    assert four["minus_meta"] == pytest.approx(2.0) and four["cpu_seconds_per_episode"] == 1.5
