"""The stage runner and its command line: ``python -m colalib.pipeline run|status|plan|reproduce|progress``.

``run --preset P [--jobs N]`` (what ``make figures`` calls, with N = 2) executes the planned stages
(``colalib.pipeline.stages.Pipeline.plan``) with papermill, up to N at a time, each once its upstream stages are
done, and skips a stage whose results are still valid. Executed copies go to ``results/<P>/notebooks/``. A planned
stage that reads the training-seed runs (stage 08) runs after each of those runs has been brought up to date the
same way (whole pipelines of hours each when their results are not valid). The stages of all runs share the N
slots: a free slot takes the first ready stage in ``schedule`` order (this preset's own stages first, then each
seed run's), so a seed run's stages that wait for nothing of this preset's fill the core that one of its stages
leaves idle (stage 01's behaviour-cloning epochs and Q fits) instead of waiting for this preset's last stage.
``plan`` prints that order (``schedule``) as ``<run>/<stage>`` lines, each with its predicted time, and their total,
without running anything; ``status`` says why each stage of the preset is valid or not; ``progress`` shows where
each executing stage of the preset and of its training-seed runs is (``progress``: papermill keeps a notebook's
cell outputs to itself until the stage ends).

``run`` and ``reproduce`` first predict the plan's wall time (``predicted``: each stage's last record, or, through
``python -m colalib.report.plan``, which `make` calls, its cold cost from the cost table where this machine has one)
and stop, printing the plan, when it is over ``CONFIRM_MINUTES`` or holds a stage with no prediction, unless
``--confirm``
(`make figures CONFIRM=1`): after a code change that makes the shipped results stale, a newcomer's `make figures`
would otherwise start hours of training unawares.

Before a stage runs, its record and manifest are removed, so a stage killed half-way (SIGTERM, Ctrl-C) leaves no
manifest: a later stage's ``results.require`` refuses its outputs and the next ``run`` repeats it. The runner
forwards SIGTERM to papermill's process group, so no kernel keeps writing after it is gone.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from colalib.pipeline import results
from colalib.pipeline.stages import Pipeline

# papermill's command line, started without the IRI-syntax checker that jsonschema imports on papermill's way to
# nbformat: rfc3987_syntax compiles a Lark grammar at import, 1.7 s of papermill's 2.4 s import (python -X
# importtime), so a one-cell notebook took 3.5 s through `python -m papermill` and 1.8 s through this. nbformat's
# notebook schema uses no IRI format, so validation is unchanged; a name bound to None in sys.modules is Python's
# documented way to make its import fail (jsonschema then leaves that one format unchecked).
PAPERMILL = [sys.executable, "-c", "import sys; sys.modules['rfc3987_syntax'] = None; "
             "from papermill.cli import papermill; papermill(prog_name='papermill')"]


CONFIRM_MINUTES = 30.0
"""The predicted wall time above which ``run`` asks for ``--confirm``."""


def predicted(batches: list[tuple[Pipeline, list[str]]], cold: Callable | None = None
              ) -> tuple[dict[str, tuple[float | None, str]], float]:
    """Each scheduled stage's predicted wall seconds and where they come from, as ``<run>/<stage>``: with ``cold`` (a
    preset -> {stage: seconds} of its cold cost, the cost table's, ``colalib.report.plan.cold_cost``) that; else its
    last recorded time (the ``seconds`` of its ``stage.json``, which stays until the stage runs again); else None.
    And their sum, as if one ran after the other. An estimate: two stages at a time overlap, a stage whose models are
    cached costs less than cold, and a stage resumed across sessions records its last call only."""
    costs, out = {}, {}
    for p, names in batches:
        if cold is not None and p.preset.name not in costs:
            costs[p.preset.name] = cold(p.preset)
        for n in names:
            if n in costs.get(p.preset.name, {}):
                out[f"{p.preset.name}/{n}"] = (costs[p.preset.name][n], "cost table")
                continue
            record = p.stage_dir(n) / "stage.json"
            secs = json.loads(record.read_text()).get("seconds") if record.exists() else None
            out[f"{p.preset.name}/{n}"] = (secs, "last record" if secs is not None else "never timed here")
    return out, sum(v for v, _ in out.values() if v is not None)


def _line(name: str, secs: float | None, source: str) -> str:
    return f"{name}  ({'never timed here' if secs is None else f'{secs / 60:.1f} min, {source}'})"


def _predicted_total(stages: dict[str, tuple[float | None, str]], total: float) -> str:
    """``predicted``'s total as ``plan`` and the confirmation print it."""
    unknown = sum(v is None for v, _ in stages.values())
    plural = {"cost table": "cost table", "last record": "last records"}
    sources = sorted({plural[src] for v, src in stages.values() if v is not None}) or ["last records"]
    return f"predicted {total / 3600:.1f} h from the {' and '.join(sources)}" + (
        f" (+ {unknown} stages never timed here)" if unknown else "")


def confirmation_needed(batches, max_minutes: float = CONFIRM_MINUTES, cold: Callable | None = None) -> str | None:
    """Why the plan needs ``--confirm`` (its predicted time is over ``max_minutes``, or a stage has no prediction),
    with the plan and each stage's prediction (``predicted``); None when it may run."""
    stages, total = predicted(batches, cold)
    if all(v is not None for v, _ in stages.values()) and total <= max_minutes * 60:
        return None
    lines = ["  " + _line(k, v, src) for k, (v, src) in stages.items()]
    return (f"[stages] the plan ({len(stages)} stages) would take long: {_predicted_total(stages, total)}, over the "
            f"{max_minutes:g} min that run without asking:\n" + "\n".join(lines) + "\nNothing ran. Run it with "
            "`make figures CONFIRM=1` (`python -m colalib.pipeline run --confirm`), or see `make status` for why the "
            "stages are stale.")


def _part(pipe: Pipeline, name: str) -> Path:
    """The partial notebook papermill writes while stage ``name`` runs (renamed to ``executed`` when it succeeds)."""
    out = pipe.executed(name)
    return out.with_name(f".{out.name}.part.ipynb")


def _last_line(cell: dict) -> str:
    """The last non-blank line a cell printed (a tqdm bar's latest state: its redraws are split at carriage
    returns), or ''."""
    text = "".join("".join(o["text"]) if isinstance(o.get("text"), list) else o.get("text", "")
                   for o in cell.get("outputs", []) if o.get("output_type") == "stream")
    lines = [line.strip() for line in text.replace("\r", "\n").splitlines() if line.strip()]
    return lines[-1] if lines else ""


def _status(cell: dict) -> str | None:
    """papermill's state of a code cell: pending, running or completed."""
    return cell.get("metadata", {}).get("papermill", {}).get("status")


def progress(pipe: Pipeline, now: float | None = None) -> list[str]:
    """One line per stage of this run and of its training-seed runs (``study_pipelines``) with a partial notebook:
    the code cell papermill is on (of how many) under the heading of the text cell above it, when the partial
    notebook was last written (papermill rewrites it as cells print, every 30 s at most; a stage killed half-way
    leaves one behind, whose age then only grows) and the last line the cell printed. Reads the partial notebooks
    only."""
    now = time.time() if now is None else now
    lines = []
    for run_pipe in [pipe, *pipe.study_pipelines()]:
        for name in run_pipe.stages:
            part = _part(run_pipe, name)
            try:
                cells = json.loads(part.read_text())["cells"]
                age = now - part.stat().st_mtime
            except (FileNotFoundError, json.JSONDecodeError, KeyError):  # none, or caught mid-write
                continue
            code = [c for c in cells if c["cell_type"] == "code"]
            running = next((c for c in code if _status(c) == "running"), None)
            if running is None:
                done = sum(_status(c) == "completed" for c in code)
                where, last = f"between cells, {done} of {len(code)} done", ""
            else:
                above = [c for c in cells[:cells.index(running)] if c["cell_type"] == "markdown"]
                heading = next((x.strip("# ").strip() for x in "".join(above[-1]["source"]).splitlines()
                                if x.strip()), "") if above else ""
                where = f"cell {code.index(running) + 1} of {len(code)}" + (f" ({heading[:60]})" if heading else "")
                last = _last_line(running)
            lines.append(f"{run_pipe.preset.name}/{name}: {where}, written {age:.0f} s ago"
                         + (f": {last}" if last else ""))
    return lines


def _start(pipe: Pipeline, name: str, log=print) -> tuple[subprocess.Popen, Path, float]:
    """Launch one notebook with papermill in its own process group; its old record goes first."""
    for stale in (pipe.stage_dir(name) / "stage.json", pipe.stage_dir(name) / "manifest.json"):
        stale.unlink(missing_ok=True)
    part = _part(pipe, name)
    part.parent.mkdir(parents=True, exist_ok=True)
    cmd = [*PAPERMILL, "--no-progress-bar", str(pipe.notebook(name)), str(part),
           "-p", "PRESET", pipe.preset.name, "-p", "RECOMPUTE", "True", "-k", "python3", "--cwd", str(pipe.root)]
    log(f"[stages] {pipe.preset.name}/{name}: running")
    return subprocess.Popen(cmd, cwd=pipe.root, start_new_session=True), part, time.perf_counter()


def _finish(pipe: Pipeline, name: str, rc: int, part: Path, start: float, log=print) -> float:
    """Write the stage's record, only when papermill succeeded."""
    seconds = time.perf_counter() - start
    if rc != 0:
        raise RuntimeError(f"stage {name} failed (papermill exit {rc}); its partial notebook is {part}")
    os.replace(part, pipe.executed(name))
    results.write_json(pipe.stage_dir(name) / "stage.json", {
        "stage": name, "key": pipe.key(name), "preset": pipe.preset.name, "inputs": pipe.inputs(name),
        "upstream": {u: pipe.key(u) for u in pipe.stage(name).upstream}, "seconds": seconds,
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    log(f"[stages] {pipe.preset.name}/{name}: done in {seconds:.0f} s")
    return seconds


def schedule(pipe: Pipeline, targets: list[str] | None = None,
             force: bool = False) -> list[tuple[Pipeline, list[str]]]:
    """What ``run`` runs, in its order, as (pipeline, stages) batches: this preset's own planned stages first; then,
    for a stage that reads the training-seed runs (stage 08), the plan of each of those runs for the stage it reads,
    one run after the other; then that stage. Empty when everything is valid (``plan`` prints it)."""
    todo = pipe.plan(targets, force)
    over_seeds = [n for n in todo if pipe.seed_pipelines(n)]
    batches = [(pipe, [n for n in todo if n not in over_seeds])]
    for name in over_seeds:
        for seed_pipe in pipe.seed_pipelines(name):
            batches += schedule(seed_pipe, [pipe.stage(name).seed_runs], force)
    batches.append((pipe, over_seeds))
    return [(p, names) for p, names in batches if names]


def planned(pipe: Pipeline, targets: list[str] | None = None) -> list[str]:
    """``schedule`` as ``<run>/<stage>`` names, in its order: what ``plan`` prints (empty: nothing to run)."""
    return [f"{p.preset.name}/{n}" for p, names in schedule(pipe, targets) for n in names]


def run(pipe: Pipeline, targets: list[str] | None = None, force: bool = False, log=print,
        jobs: int = 1, batches: list[tuple[Pipeline, list[str]]] | None = None) -> dict[str, float]:
    """Run the ``schedule``d stages of every run, up to ``jobs`` at a time, each once the scheduled stages it waits
    for (``waits``) are done and, for a stage ``one_run_at_a_time`` (stage 01), no other run's is running.

    A free slot takes the first ready stage in ``schedule`` order. Two at a time fills the core that one stage
    leaves idle in its single-process phases (fitting Q, training the classifier, COLA's precompute), with another
    stage of the same run or of a training-seed run. A failed stage lets the running ones finish and then raises;
    SIGTERM takes every running stage down. Returns wall seconds per stage (a training-seed run's as
    ``<its preset>/<stage>``; with jobs > 1 they overlap, so their sum exceeds the total). ``batches``: the
    ``schedule`` of ``targets`` and ``force`` when the caller has computed it already.
    """
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs!r} (e.g. `make figures JOBS=2`)")
    batches = schedule(pipe, targets, force) if batches is None else batches
    if not batches:
        for name in targets or pipe.stages:
            log(f"[stages] {pipe.preset.name}/{name}: up to date")
    times = _run_stages(waits(batches), jobs, log)
    return {(name if run_name == pipe.preset.name else f"{run_name}/{name}"): secs
            for (run_name, name), secs in times.items()}


RunStage = tuple[str, str]
"""A scheduled stage as (run, stage) names: ``("default-seed1", "01_meta_training")``."""


def waits(batches: list[tuple[Pipeline, list[str]]]) -> list[tuple[Pipeline, str, set[RunStage]]]:
    """Each scheduled stage, in ``schedule`` order, with the scheduled stages it waits for, as (run, stage) names:
    its upstream stages in the same run, and for a stage that reads the training-seed runs (stage 08) every
    scheduled stage of those runs. An upstream stage that is not scheduled is valid: nothing to wait for."""
    planned_ = [(p, n) for p, names in batches for n in names]
    ids = {(p.preset.name, n) for p, n in planned_}
    out = []
    for p, n in planned_:
        seed_runs = {sp.preset.name for sp in p.seed_pipelines(n)}
        wait = {(p.preset.name, u) for u in p.stage(n).upstream} | {i for i in ids if i[0] in seed_runs}
        out.append((p, n, wait & ids))
    return out


def _run_stages(todo: list[tuple[Pipeline, str, set[RunStage]]], jobs: int, log) -> dict[RunStage, float]:
    """The scheduling loop of ``run`` over ``todo`` (``waits``); seconds per (run, stage) name."""
    pending, running, times, failure = list(todo), {}, {}, None

    def kill_all():
        for _, proc, _, _ in running.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for _, proc, _, _ in running.values():
            proc.wait()

    def forward(signum, frame):  # the except clause below takes papermill and its kernel down with us
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, forward)
    try:
        while pending or running:
            for item in list(pending):
                if failure is not None or len(running) >= int(jobs):
                    break
                p, name, wait = item
                busy = p.stage(name).one_run_at_a_time and any(key[1] == name for key in running)
                if wait <= times.keys() and not busy:
                    pending.remove(item)
                    running[(p.preset.name, name)] = (p, *_start(p, name, log))
            if not running:  # a failure left stages that can no longer start
                break
            time.sleep(0.2)
            for key, (p, proc, part, start) in list(running.items()):
                rc = proc.poll()
                if rc is None:
                    continue
                del running[key]
                try:
                    times[key] = _finish(p, key[1], rc, part, start, log)
                except RuntimeError as exc:
                    failure = failure or exc
                    log(f"[stages] {exc}")
    except BaseException:
        kill_all()
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
    if failure is not None:
        raise failure
    return times


def main(argv=None, cold: Callable | None = None) -> int:
    """The command line; ``cold``: ``predicted``'s cold-cost function (``python -m colalib.report.plan`` passes the
    cost table's)."""
    p = argparse.ArgumentParser(prog="python -m colalib.pipeline", description=__doc__.splitlines()[0])
    p.add_argument("command", choices=("run", "status", "plan", "reproduce", "progress"))
    p.add_argument("--preset", default="default")
    p.add_argument("--jobs", type=int, default=1, help="stages run at the same time (each uses its own workers)")
    p.add_argument("stages", nargs="*", help="target stages (default: all)")
    p.add_argument("--confirm", action="store_true", help="run a plan predicted to take long (CONFIRM_MINUTES)")
    p.add_argument("--confirm-minutes", type=float, default=CONFIRM_MINUTES,
                   help="predicted minutes above which run and reproduce need --confirm")
    args = p.parse_intermixed_args(argv)  # stages after the options too, as the usage line shows them
    pipe = Pipeline(args.preset)
    if args.command == "status":
        for row in pipe.status():
            state = "valid" if not row["problems"] else "; ".join(row["problems"])
            extra = f" (not here: {', '.join(row['missing_artifacts'])})" if row["missing_artifacts"] else ""
            print(f"{row['stage']:24s} {state}{extra}")
        return 0
    if args.command == "progress":
        print("\n".join(progress(pipe)) or f"no stage of {args.preset} (or its training-seed runs) is executing")
        return 0
    if args.command == "plan":
        stages, total = predicted(schedule(pipe, args.stages), cold)
        for name, (secs, source) in stages.items():
            print(_line(name, secs, source))
        print(_predicted_total(stages, total) if stages else "nothing to run")
        return 0
    force = args.command == "reproduce"
    batches = schedule(pipe, args.stages, force)  # decided once: the confirmation and the run read the same plan
    if not args.confirm and (stop := confirmation_needed(batches, args.confirm_minutes, cold)):
        print(stop)
        return 3
    if args.command == "reproduce":  # from scratch: trained models too
        shutil.rmtree(pipe.root / "results" / pipe.preset.name / "models", ignore_errors=True)
    start = time.perf_counter()
    times = run(pipe, args.stages, force=force, jobs=args.jobs, batches=batches)
    if times:
        print("[stages] wall seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in times.items())
              + f"; total {time.perf_counter() - start:.0f}")
    return 0

