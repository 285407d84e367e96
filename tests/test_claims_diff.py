"""tools/claims_diff.py: what a new run changed against the shipped one, copied cell by cell from both files."""

from __future__ import annotations

UNTESTED = "untested (policies below bar: theta_c)"  # a verdict whose reason holds a colon of its own


def _pooled(name, verdict, agree, ci):
    return {"claim": name, "paper": "p", "pooled (95 % CI)": ci, "pooled verdict": verdict, "agree": agree}


def _run(**verdicts):
    return [{"claim": name, "verdict": v} for name, v in verdicts.items()]


def test_claims_table_marks_changes_additions_and_removals(tool):
    diff = tool("claims_diff")
    pooled = ([_pooled("A", UNTESTED, "1 of 2", "+1.5 [-0.5, +3.5]"), _pooled("Gone", "reproduced", "2 of 2", "+1")],
              [_pooled("A", "reproduced", "2 of 2", "+2 [+1, +3]"),
               _pooled("New", "inconclusive", "1 of 2", "+0.5 [-0.3, +1.3]")])
    runs = {"default": (_run(A="inconclusive", Gone="reproduced"), _run(A="reproduced", New="inconclusive")),
            "default-seed1": (_run(A=UNTESTED, Gone="reproduced"), _run(A="reproduced", New="reproduced"))}
    rows = diff.claims_table(pooled, runs).splitlines()
    assert rows[0] == "| claim | pooled verdict | agree | default | default-seed1 | pooled CI |"
    assert rows[2] == (f"| A | {UNTESTED} → reproduced | 1 of 2 → 2 of 2 | inconclusive → reproduced | {UNTESTED} → "
                       "reproduced | +1.5 [-0.5, +3.5] → +2 [+1, +3] |")
    assert rows[3] == ("| New (added) | - → inconclusive | - → 1 of 2 | - → inconclusive | - → reproduced | - → "
                       "+0.5 [-0.3, +1.3] |")
    assert rows[4].startswith("| Gone (removed) | reproduced → - | 2 of 2 → - | reproduced → - |")
    # An unchanged claim shows each cell once.
    same = diff.claims_table((pooled[1][:1], pooled[1][:1]), {"default": (runs["default"][1],) * 2}).splitlines()[2]
    assert same == "| A | reproduced | 2 of 2 | reproduced | +2 [+1, +3] |"


def test_report_reads_the_pooled_and_every_runs_files(tool, monkeypatch):
    diff = tool("claims_diff")
    # The shipped run against itself (the tree read at HEAD too, whatever the checkout holds): no cell changed.
    monkeypatch.setattr(diff, "in_tree", lambda rel: diff.at_commit("HEAD", rel))
    title, *body = diff.report("HEAD", "default").splitlines()
    assert title.startswith("## Claims: `HEAD`") and not any("→" in line for line in body)
    text = "\n".join(body)
    assert "| claim | pooled verdict | agree | default | default-seed1 | default-seed2 | pooled CI |" in text
    assert "| default-seed1 | theta_c | cloudy |" in text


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
