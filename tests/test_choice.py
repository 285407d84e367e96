"""Stage 01's choice of the specialists' objective (``colalib.learn.choice``) and the learning-curve blocks
(``colalib.report.plots.binned_curve``), against hand-computed values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from colalib.learn import choice
from colalib.learn.objective import OBJECTIVES
from colalib.pipeline import fingerprint
from colalib.pipeline.config import MODEL_INDEPENDENT_FIELDS, get_preset
from colalib.report import plots


def _info(snapshot: int, means: list[list[float]], crashes: float = 0.0) -> dict:
    """A model info with ``means[i][m]``: snapshot i's mean return in its m-th mode."""
    rows = [{"model": "x", "snapshot": i, "steps": 100 * (i + 1), "mode": f"m{m}", "episodes": 30,
             "mean_reward": v, "crash_rate": crashes, "mean_speed": 0.9 + 0.01 * i}
            for i, per_mode in enumerate(means) for m, v in enumerate(per_mode)]
    return {"key": "k", "snapshot": snapshot, "snapshot_steps": 100 * (snapshot + 1), "validation": rows}


def test_the_score_is_the_chosen_snapshots_mean_over_modes():
    assert choice.validation_score(_info(1, [[500.0, 500.0], [10.0, 30.0]])) == pytest.approx(20.0)


def test_the_best_validation_score_wins_and_a_tie_goes_to_the_first():
    cands = {"aligned": _info(0, [[123.6]]), "clip": _info(2, [[1.0], [2.0], [128.3]])}
    best, rows = choice.choose_objective("theta_c", cands)
    assert best == "clip"
    assert [(r["objective"], r["snapshot"], r["snapshot_steps"], r["chosen"]) for r in rows] == [
        ("aligned", 0, 100, False), ("clip", 2, 300, True)]
    assert rows[1]["validation_mean_reward"] == pytest.approx(128.3) and rows[1]["validation_episodes"] == 30
    assert rows[1]["validation_mean_speed"] == pytest.approx(0.92)
    tie = {"aligned": _info(0, [[5.0]]), "clip": _info(0, [[5.0]])}
    assert choice.choose_objective("theta_r", tie)[0] == "aligned"
    assert choice.choose_objective("theta_r", dict(reversed(list(tie.items()))))[0] == "clip"


def test_a_model_without_validation_rows_or_candidates_names_the_fix():
    with pytest.raises(ValueError, match="specialist_objectives=\\('aligned',\\)"):
        choice.validation_score({"key": "a3c-model", "snapshot": None, "validation": []})
    with pytest.raises(ValueError, match="set preset.specialist_objectives"):
        choice.choose_objective("theta_c", {})


def test_the_preset_checks_its_candidate_objectives():
    preset = get_preset("default")
    assert preset.specialist_objectives == ("aligned",)  # one candidate: the second measured nothing (config.py)
    assert "specialist_objectives" in MODEL_INDEPENDENT_FIELDS  # no model's key holds which one is kept
    with pytest.raises(ValueError, match="distinct names from \\('aligned', 'clip', 'sign'\\), got \\('raw',\\)"):
        dataclasses.replace(preset, specialist_objectives=("raw",))
    with pytest.raises(ValueError, match="distinct names"):
        dataclasses.replace(preset, specialist_objectives=("clip", "clip"))
    with pytest.raises(ValueError, match="need trainer 'a2c'"):
        dataclasses.replace(preset, trainer="a3c", specialist_objectives=("aligned", "clip"))
    assert dataclasses.replace(preset, trainer="a3c").trainer == "a3c"
    with pytest.raises(ValueError, match="unknown teachers 'mine'"):
        dataclasses.replace(preset, teachers="mine")
    with pytest.raises(ValueError, match=r"cola_main_episodes \(5\) must be >= cola_episodes \(20\)"):
        dataclasses.replace(preset, cola_main_episodes=5)


def test_the_presets_objective_names_are_the_trainers():
    from colalib.pipeline import config

    assert config.OBJECTIVE_NAMES == OBJECTIVES
    assert config.PRESETS["smoke"].specialist_objectives == ("aligned", "clip")


def test_the_choice_module_is_in_no_models_key():
    """Keeping a candidate retrains nothing: no module a model key hashes imports ``colalib.learn.choice``."""
    from colalib.learn import models

    for name in ("colalib.learn.models", "colalib.learn.qmodels", "colalib.learn.dz", "colalib.learn.classifier"):
        assert "colalib.learn.choice" not in fingerprint.closure([name], exclude=models.MODEL_CODE_EXCLUDE)


def test_curve_blocks_are_consecutive_episodes_with_a_short_last_block_joined():
    g = pd.DataFrame({"steps": [10, 5, 5, 5, 9, 10, 10, 12], "reward": [5.0, 1, 2, 3, 4, 6, 7, 8],
                      "speed": np.arange(8.0)})
    b = plots.binned_curve(g)  # 3 episodes ended at step 5 (and at 10): blocks of 3, the last one short
    assert list(b.index) == pytest.approx([5.0, (9 + 10 + 10 + 10 + 12) / 5])
    assert list(b["reward"]) == pytest.approx([2.0, 6.0])
    assert list(plots.binned_curve(g, per_point=4)["reward"]) == pytest.approx([2.5, 6.5])
    assert len(plots.binned_curve(g.iloc[:2], per_point=4)) == 1  # fewer episodes than a block: one point
