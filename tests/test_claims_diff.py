"""tools/claims_diff.py: what a new run changed against the shipped one, copied cell by cell from both files."""

from __future__ import annotations


def _claim(name, pooled, agree, seeds, ci):
    return {"claim": name, "paper": "p", **{f"seed {k}": v for k, v in seeds.items()},
            "pooled (95 % CI)": ci, "pooled verdict": pooled, "agree": agree}


def test_verdict_of_a_seed_cell(tool):
    diff = tool("claims_diff")
    assert diff.verdict("inconclusive: cloudy: a - b +2.1 [-5.0, +8.3]") == "inconclusive"
    assert diff.verdict("not reproduced: COLA - Q-mix -6.2 [-100.9, +75.6]") == "not reproduced"
    # The untested reason holds a colon of its own.
    untested = "untested (policies below bar: theta_c)"
    assert diff.verdict(f"{untested}: x +1 [0, 2]") == untested


def test_claims_table_marks_changes_additions_and_removals(tool):
    diff = tool("claims_diff")
    before = [_claim("A", "untested (policies below bar: theta_c)", "1 of 2",
                     {0: "inconclusive: +1 [-1, +3]", 1: "untested (policies below bar: theta_c): +2 [-1, +5]"},
                     "+1.5 [-0.5, +3.5]"),
              _claim("Gone", "reproduced", "2 of 2", {0: "reproduced: +1 [+0.5, +2]", 1: "reproduced: +1 [+0.1, +2]"},
                     "+1 [+0.4, +1.8]")]
    after = [_claim("A", "reproduced", "2 of 2", {0: "reproduced: +2 [+1, +3]", 1: "reproduced: +2 [+0.5, +4]"},
                    "+2 [+1, +3]"),
             _claim("New", "inconclusive", "1 of 2", {0: "inconclusive: 0 [-1, +1]", 1: "reproduced: +1 [+0.2, +2]"},
                    "+0.5 [-0.3, +1.3]")]
    rows = diff.claims_table(before, after).splitlines()
    assert rows[0] == "| claim | pooled verdict | agree | seed 0 | seed 1 | pooled CI |"
    assert rows[2] == ("| A | untested (policies below bar: theta_c) → reproduced | 1 of 2 → 2 of 2 | inconclusive → "
                       "reproduced | untested (policies below bar: theta_c) → reproduced | +1.5 [-0.5, +3.5] → "
                       "+2 [+1, +3] |")
    assert rows[3] == ("| New (added) | - → inconclusive | - → 1 of 2 | - → inconclusive | - → reproduced | - → "
                       "+0.5 [-0.3, +1.3] |")
    assert rows[4].startswith("| Gone (removed) | reproduced → - | 2 of 2 → - |")
    # An unchanged claim shows each cell once.
    same = diff.claims_table(after[:1], after[:1]).splitlines()[2]
    assert same == "| A | reproduced | 2 of 2 | reproduced | reproduced | +2 [+1, +3] |"


def test_competence_table(tool):
    diff = tool("claims_diff")
    row = {"policy": "theta_c", "mode": "cloudy", "passed": "False", "ratio": "0.733073", "crash_rate": "0.05",
           "reference": "driver_14"}
    ref = {"policy": "theta_meta", "mode": "rainy", "passed": "True", "ratio": "", "crash_rate": "0",
           "reference": "random"}
    table = diff.competence_table({"default-seed1": ([row, ref], [{**row, "passed": "True", "ratio": "0.951",
                                                                  "crash_rate": "0"}, ref])}).splitlines()
    assert table[2] == "| default-seed1 | theta_c | cloudy | False → True | 0.73 → 0.95 | 0.05 → 0 | driver_14 |"
    assert table[3] == "| default-seed1 | theta_meta | rainy | True | - | 0 | random |"
