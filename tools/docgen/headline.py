"""Blocks of ``README.md``: the first screen (every claim's verdict pooled and per training seed, with the
competence bars beside it, and a warning above it while shipped stages are stale for the code).
"""

from __future__ import annotations

import sys

from docgen.common import ROOT, SEED_RUNS, _commit, _load, _ratio, _run_claims, _run_status, _seed_table
from docgen.policies import _seed_competence, _stale_policies_note


def _short(verdict: str) -> str:
    return verdict.split(" (")[0]


PARKED_RUN = "results/benchmarks/cold_run.json"


def _stale_default_stages() -> list[str]:
    """The shipped default stages whose results are not valid for this checkout's code (``make status``)."""
    return [row["stage"] for row in _run_status("default")[1] if row["problems"]]


def _headline_preface(stale: list[str], n_stages: int, run: dict | None) -> str | None:
    """The warning above the first screen while shipped stages are stale for the code (``stale`` of ``n_stages``),
    and the state of the parked run (``run``, ``PARKED_RUN``) that will replace them, with the note left after its
    last segment (``tools/cold_figures.py --note``); None when all are valid."""
    if not stale:
        return None
    text = (f"**Not yet the results of this code**: {len(stale)} of {n_stages} shipped default stages "
            f"{'is' if len(stale) == 1 else 'are'} stale "
            f"({', '.join(stale)}; the status block under *Shipped results and this code*). The verdicts and bars "
            "below are the shipped run's, made at the commits that block names.")
    if run is not None:
        hours, n = sum(s["seconds"] for s in run["segments"]) / 3600, len(run["segments"])
        last = [note for note in run.get("notes", []) if note.get("after_segment") == n]
        halted = bool(last) and bool(last[-1].get("halted"))  # ``--note TEXT --halted``: stopped on purpose
        state = (f"was started and is halted after segment {n}" if halted else "is under way")
        text += (f" A full default run of this code {state}, carried between sessions in the repository "
                 f"(`{PARKED_RUN}`): {n} segment{'s' * (n != 1)}, {hours:.1f} h of run time so far, parked last "
                 f"at `{_commit(run['parks'][-1]['commit'])}`; the stages it has finished are the valid rows of that "
                 "block.")
        if last:  # what the stopped segment's records cannot say, e.g. why the run stopped (``--note``)
            text += f" {'Why it halted' if halted else f'Its note after segment {n}'}: {last[-1]['text']}"
    return text


def block_headline() -> str:
    """The first screen: what reproduced and what did not (stage 08's ``claims_by_seed.csv``: the verdict pooled over
    the training seeds, how many seeds agree, each seed's verdict) and how many competence bars each seed's policies
    pass (``competence.csv``): the claims are only tested where they do. While shipped stages are stale, a warning
    comes first (``_headline_preface``)."""
    sys.path.insert(0, str(ROOT))
    from colalib.pipeline.stages import STAGES

    preface = _headline_preface(_stale_default_stages(), len(STAGES), _load(PARKED_RUN))
    body = _headline_body()
    return body if preface is None else f"{preface}\n\n{body}"


def _headline_body() -> str:
    """The first screen's tables (``block_headline``)."""
    import pandas as pd

    path = ROOT / "results/default/08_seed_study/claims_by_seed.csv"
    if not path.exists():
        return _headline_before_study()
    table = pd.read_csv(path)
    seeds = [c for c in table.columns if c.startswith("seed ")]
    lines = ["What reproduced (`results/default/08_seed_study/claims_by_seed.csv`; `paper_figures/claims.md` has the "
             "CIs):", "", "| claim | pooled over the seeds | seeds agreeing | " + " | ".join(seeds) + " |",
             "|---|---|---|" + "---|" * len(seeds)]
    for _, r in table.iterrows():
        lines.append(f"| {r['claim']} | {r['pooled verdict']} | {r['agree']} | "
                     + " | ".join(_short(str(r[c]).split(": ")[0]) for c in seeds) + " |")
    return "\n".join(lines + ["", _competence_line()])


def _competence_line() -> str:
    """How many competence bars each training seed's policies pass, and which (a compact table: pass or below bar,
    the specialists' ratio to their driver, any crash rate), under either headline."""
    found = _seed_competence()
    cells = [f"seed {seed}: " + (f"{int(found[seed]['passed'].sum())} of {len(found[seed])} bars pass"
                                 if seed in found else "not run") for _, seed in SEED_RUNS]
    line = ("Competence of the policies under the claims (`results/default*/01_meta_training/competence.csv`; the "
            "numbers and the bars are under Policies): " + "; ".join(cells) + ".")
    rows = {}
    for seed, comp in found.items():
        for r in comp.itertuples():
            detail = [f"{_ratio(r.ratio)} {r.reference}"] if r.rule != "references" else []
            detail += [f"crashes {r.crash_rate:.2f}"] if r.crash_rate > 0 else []
            rows.setdefault((r.policy, r.mode), {})[seed] = (
                ("pass" if r.passed else "**below bar**") + (f" ({', '.join(detail)})" if detail else ""))
    return "\n".join([line, *(["", *_seed_table(["policy", "weather"], rows, "not run"), *_stale_policies_note(found)]
                               if rows else [])])


def _headline_before_study() -> str:
    """The first screen before the seed study is shipped: each training seed run's own verdicts (its stage 07
    ``claims.csv``), one column per run shipped so far, and the competence bars of every seed."""
    import pandas as pd

    runs = [(name, seed) for name, seed in SEED_RUNS if _run_claims(name).exists()]
    if not runs:
        return "No default run is shipped yet (`make figures` makes one)."
    verdicts = {seed: pd.read_csv(_run_claims(name)).set_index("claim")["verdict"] for name, seed in runs}
    claims = list(dict.fromkeys(c for v in verdicts.values() for c in v.index))
    lines = ["What reproduced in each training seed run shipped so far (`results/default*/07_report/claims.csv`; "
             "seed 0's CIs are in the claims table below; stage 08's three-seed study, with the pooled verdicts, is "
             "not shipped yet):", "", "| claim | " + " | ".join(f"seed {seed}" for _, seed in runs) + " |",
             "|---|" + "---|" * len(runs)]
    lines += [f"| {c} | " + " | ".join(_short(str(v.get(c, "not in this run"))) for v in verdicts.values()) + " |"
              for c in claims]
    return "\n".join(lines + ["", _competence_line()])


def block_costs() -> str | None:
    """What the two commands cost, from their last records: a no-op `make figures` on a fresh clone
    (``make_figures_noop.json``), `make test` (``make_test.json``, rewritten by every `make test`) and the last cold
    default run (``make_figures_cold.json``)."""
    noop, test, cold = (_load(f"results/benchmarks/{n}.json") for n in ("make_figures_noop", "make_test",
                                                                        "make_figures_cold"))
    if noop is None and test is None and cold is None:
        return None
    parts = []
    if noop is not None:
        ran = ", ".join(noop.get("stages_run_last_segment") or [])
        ran = f"ran {ran}" if ran else "ran no stage"
        parts.append(f"On a fresh clone of `{_commit(noop['commit'])}` whose shipped results were valid, "
                     f"`make figures` {ran} in {noop['total_seconds']:.0f} s including setup "
                     f"({noop['setup_seconds']:.0f} s).")
    if test is not None:
        parts.append(f"`make test` took {test['make_test_seconds']} s on {test['cpus']} CPUs (last recorded run, "
                     f"`{test['commit']}`).")
    if cold is not None:
        parts.append(f"The last cold default run (every model of the three training seeds trained again, "
                     f"`{_commit(cold['commit'])}`) took {cold['total_seconds'] / 3600:.1f} h on {cold['cpus']} CPUs: "
                     "[docs/pipeline.md](docs/pipeline.md#stage-times) has each stage's time.")
    return " ".join(parts)
