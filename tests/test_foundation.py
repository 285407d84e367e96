"""Presets, seeding, atomic result files and provenance."""

import dataclasses
import json

import numpy as np
import pytest

from colalib.pipeline import results
from colalib.pipeline.config import PRESETS, get_preset
from colalib.pipeline.seeding import seed_everything, spawn_seeds
from colalib.report import stats


def test_figures_of_a_seed_run_stay_in_its_results_folder(tmp_path, monkeypatch):
    """paper_figures/ holds the default (and paper) preset's figures; smoke's and a training-seed run's go to their
    own results folder, so running default-seed1 never overwrites the shipped figures."""
    from colalib.pipeline import results

    monkeypatch.setattr(results, "ROOT", tmp_path)
    monkeypatch.setattr(results, "PAPER_FIGURES", tmp_path / "paper_figures")
    assert results.figure_dir("default") == results.figure_dir("paper") == tmp_path / "paper_figures"
    for name in ("smoke", "default-seed1", "paper-seed2"):
        assert results.figure_dir(name) == tmp_path / "results" / name / "figures"


def test_presets():
    assert set(PRESETS) == {"smoke", "default", "paper"}
    assert get_preset("paper").horizon == 1200
    with pytest.raises(ValueError, match=r"unknown preset 'fast'.*smoke.*-seed<N>"):
        get_preset("fast")
    one = get_preset("default-seed1")
    assert one.seed == 1 and one.name == "default-seed1"
    assert dataclasses.replace(one, name="default", seed=0) == get_preset("default")  # only name and seed differ
    assert spawn_seeds(one.seed, 3, 7) != spawn_seeds(get_preset("default").seed, 3, 7)
    for bad in ("default-seed", "fast-seed1", "default-seed-1"):
        with pytest.raises(ValueError, match="unknown preset"):
            get_preset(bad)
    for bad in ((), (1.0, 0.0)):
        with pytest.raises(ValueError, match=r"warm_temperatures must be positive.*\(1\.0,\)"):
            dataclasses.replace(get_preset("smoke"), warm_temperatures=bad)


def test_spawn_seeds_deterministic_and_distinct():
    a, b = spawn_seeds(0, 50), spawn_seeds(0, 50)
    assert a == b and len(set(a)) == 50
    assert spawn_seeds(0, 5, 1) != spawn_seeds(0, 5, 2)  # sub-streams differ
    assert spawn_seeds(0, 3) == spawn_seeds(0, 10)[:3]  # a longer stream extends a shorter one
    with pytest.raises(ValueError, match="at least one seed"):
        spawn_seeds(0, 0)


def test_seed_everything():
    r1 = seed_everything(3).random(4)
    r2 = seed_everything(3).random(4)
    np.testing.assert_array_equal(r1, r2)
    with pytest.raises(ValueError, match="non-negative integer"):
        seed_everything(-1)


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    results.write_json(target, {"a": 1})
    with pytest.raises(RuntimeError):
        with results.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_provenance_fields(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("a\n1\n")
    rec = results.provenance(get_preset("smoke"), {"k": 1}, [1, 2], 1.234, [f])
    for key in ("preset", "params", "seeds", "git_commit", "packages", "wall_time_s", "outputs"):
        assert key in rec
    assert rec["outputs"][str(f)] == results.sha256(f)
    assert rec["packages"]["torch"] is not None
    # every package the lock pins, at its installed version (torch's local "+cpu" tag aside), and the lock's digest
    pins = results.locked_packages()
    assert len(pins) > 100 and set(pins) <= set(rec["packages"])
    assert all(rec["packages"][n].split("+")[0] == v for n, v in pins.items()), "the venv differs from the lock"
    assert rec["packages"]["environment.lock sha256"] == results.sha256(results.LOCK)


def test_locked_packages_reads_pins_and_skips_comments(tmp_path):
    lock = tmp_path / "environment.lock"
    lock.write_text("# generated\nnumpy==2.4.6\n\nPyYAML==6.0.4\n")
    assert results.locked_packages(lock) == {"numpy": "2.4.6", "PyYAML": "6.0.4"}
    versions = results.package_versions(lock)
    assert versions["numpy"] is not None and versions["environment.lock sha256"] == results.sha256(lock)


def test_stats():
    m, s = stats.mean_std([1.0, 2.0, 3.0])
    assert m == 2.0 and s == pytest.approx(1.0)
    lo, hi = stats.bootstrap_ci(np.arange(100.0), seed=1)
    assert lo < 49.5 < hi and hi - lo < 20
    assert stats.bootstrap_ci(np.arange(100.0), seed=1) == (lo, hi)
    d = stats.paired_difference([3.0, 4.0, 5.0], [1.0, 2.0, 3.0])
    assert d["mean"] == 2.0 and d["ci_lo"] == d["ci_hi"] == 2.0
    with pytest.raises(ValueError):
        stats.mean_std([])


def test_regret_and_the_slope_change_rule():
    import pandas as pd

    steps = pd.DataFrame({"seed": [1, 1, 1, 2, 2], "t": [0, 1, 2, 0, 1], "reward": [1.0, 1.0, 1.0, 2.0, -1.0]})
    cum = stats.cumulative_rewards(steps, [1, 2], horizon=4)
    np.testing.assert_allclose(cum, [[1, 2, 3, 3], [2, 1, 1, 1]])  # held after the episode ended
    reg, lo, hi = stats.regret(cum, np.zeros_like(cum))
    np.testing.assert_allclose(reg, [1.5, 1.5, 2.0, 2.0])
    assert np.all(lo <= reg) and np.all(reg <= hi)
    # slope change by hand: H = 4, Reg = [0, 1, 3, 7]: first-half slope 1, second-half slope 4 -> +3
    assert stats.slope_change(np.array([0.0, 1.0, 3.0, 7.0])) == pytest.approx(3.0)
    T = np.arange(1, 1001, dtype=float)
    assert stats.slope_change(0.2 * T) == pytest.approx(0.0, abs=1e-12)  # linear, of any sign
    assert stats.slope_change(-0.2 * T + 5) == pytest.approx(0.0, abs=1e-12)
    assert stats.slope_change(3.0 * T ** 0.5) < 0 < stats.slope_change(T ** 1.5)
    assert stats.slope_change(-(T ** 0.5)) > 0  # a negative, ever more negative regret is defined too
    # the rule over paired episodes: sub-linear regret in every episode gives a CI below 0
    rng = np.random.default_rng(0)
    cum_m = np.cumsum(rng.normal(0, 0.1, (12, 200)), 1)
    cum_o = cum_m + 2.0 * np.sqrt(np.arange(1, 201)) * rng.uniform(0.5, 1.5, (12, 1))
    out = stats.regret_slope_change(cum_o, cum_m, n_boot=2000)
    assert out["ci_hi"] < 0 and out["ci_lo"] <= out["mean"] <= out["ci_hi"]
    with pytest.raises(ValueError, match="at least 4"):
        stats.slope_change(np.zeros(3))


def test_write_benchmark(tmp_path, monkeypatch, capsys):
    import argparse

    monkeypatch.setattr(results, "ROOT", tmp_path)
    path = results.write_benchmark("unit", {"ratio": 2.0}, argparse.Namespace(reps=3))
    rec = json.loads(path.read_text())
    assert rec["ratio"] == 2.0 and rec["provenance"]["params"] == {"reps": 3}
    assert '"ratio": 2.0' in capsys.readouterr().out
