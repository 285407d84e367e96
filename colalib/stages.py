"""The pipeline: which notebook is which stage, what it depends on, and when its results can be trusted.

``python -m colalib.stages run --preset P [--jobs N]`` (what ``make figures`` calls, with N = 2) runs the stages
with papermill, up to N at a time, each once its upstream stages are done, and skips a stage whose results are
still valid. A stage's results are valid when

1. its record ``results/<P>/<stage>/stage.json`` holds the stage's current *input key*: a sha256 over the
   notebook's code cells, the source of every ``colalib`` module it imports (found by reading the imports,
   transitively), the preset's fields, ``environment.lock`` and the keys of its upstream stages; and
2. its ``manifest.json`` lists outputs that all exist with the recorded sha256 (a truncated, edited or deleted
   result is detected and the stage reruns), and the executed notebook exists.

A stage that must run needs its upstream stages' *artifacts* (model weights, D_z: not shipped in git); when
they are missing the upstream stage runs again too, even if its own results are valid, and then so does every
stage downstream of a stage that reran (their results would otherwise come from other models).

Opened in JupyterLab, a stage notebook calls ``shipped(PRESET, stage, RECOMPUTE)`` first: when the stage's
results are valid it loads them instead of recomputing (its heavy cells start with ``%%compute`` and are skipped;
results are read-only meanwhile), so a reader sees the figures in seconds. The runner executes notebooks with
``RECOMPUTE=True``.

Before a stage runs, its record and manifest are removed, so a stage killed half-way (SIGTERM, Ctrl-C) leaves no
manifest: a later stage's ``results.require`` refuses its outputs and the next ``run`` repeats it. The runner
forwards SIGTERM to papermill's process group, so no kernel keeps writing after it is gone.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from colalib import results
from colalib.config import get_preset


@dataclass(frozen=True)
class Stage:
    name: str
    upstream: tuple[str, ...] = ()
    artifacts: tuple[str, ...] = ()
    """Files under ``results/<preset>/`` that downstream stages read but git does not ship."""


_MODELS = tuple(f"models/{m}.pt" for m in ("theta_meta", "theta_c", "theta_r", "theta_base", "theta_maml",
                                           "Q_c", "Q_r")) + ("models/D_z/index.json",)
STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("00_environment"),
    Stage("01_meta_training", artifacts=_MODELS),
    Stage("02_classifier", artifacts=("models/classifier.pt",)),
    Stage("03_cola_vs_baselines", ("01_meta_training", "02_classifier")),
    Stage("04_filter_ablation", ("01_meta_training", "02_classifier", "03_cola_vs_baselines")),
    Stage("05_k_tradeoff", ("01_meta_training", "02_classifier", "03_cola_vs_baselines")),
    # 06 waits for 03 only because 03 writes the K = 10 fast-path precompute it reads (not for 03's results).
    Stage("06_knowledge_transfer", ("01_meta_training", "02_classifier", "03_cola_vs_baselines")),
    Stage("07_report", ("00_environment", "01_meta_training", "02_classifier", "03_cola_vs_baselines",
                        "04_filter_ablation", "05_k_tradeoff", "06_knowledge_transfer")),
)}


def _code_cells(notebook: Path) -> list[str]:
    nb = json.loads(notebook.read_text())
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def _colalib_imports(source: str, package: Path) -> set[str]:
    """Names of ``colalib`` modules that ``source`` imports (any form, at any depth of the code)."""
    # Notebook cells may hold IPython magics; they never import colalib, so drop them before parsing.
    source = "\n".join(line for line in source.splitlines() if not line.lstrip().startswith(("%", "!")))
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("colalib.")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "colalib":
            if node.module == "colalib":
                found |= {a.name for a in node.names if (package / f"{a.name}.py").exists()}
            else:
                found.add(node.module.split(".")[1])
    return found


NOT_INPUTS = {"stages"}
"""Modules a notebook imports that are not inputs of its results: the runner decides whether a stage runs (and a
notebook asks it whether to load shipped results), never what a stage computes."""


def modules_used(notebook: Path, package: Path | None = None) -> list[str]:
    """Every ``colalib`` module the notebook's code reaches through imports, sorted."""
    package = package or results.ROOT / "colalib"
    todo = set().union(*(_colalib_imports(c, package) for c in _code_cells(notebook))) | {"__init__"}
    seen: set[str] = set()
    while todo:
        mod = todo.pop()
        if mod in seen or not (package / f"{mod}.py").exists():
            continue
        seen.add(mod)
        todo |= _colalib_imports((package / f"{mod}.py").read_text(), package) - seen
    seen -= NOT_INPUTS
    if "models" in seen:  # models.py hashes its TRAIN_CODE files at run time to key its cached weights
        tree = ast.parse((package / "models.py").read_text())
        train_code = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                          and any(getattr(t, "id", None) == "TRAIN_CODE" for t in n.targets))
        seen |= {name[:-3] for name in train_code}
    return sorted(seen)


class Pipeline:
    """The stages of one preset under a repository root (``results.ROOT`` unless a test passes another)."""

    def __init__(self, preset: str, root: Path | None = None, stages: dict[str, Stage] | None = None):
        self.preset = get_preset(preset)
        self.root = Path(root or results.ROOT)
        self.stages = stages or STAGES
        self._keys: dict[str, str] = {}
        self._inputs: dict[str, dict[str, str]] = {}

    def stage(self, name: str) -> Stage:
        if name not in self.stages:
            raise ValueError(f"unknown stage {name!r}; choose from {list(self.stages)}")
        return self.stages[name]

    def notebook(self, name: str) -> Path:
        return self.root / "notebooks" / f"{name}.ipynb"

    def executed(self, name: str) -> Path:
        return self.root / "results" / self.preset.name / "notebooks" / f"{name}.ipynb"

    def stage_dir(self, name: str) -> Path:
        return self.root / "results" / self.preset.name / name

    def inputs(self, name: str) -> dict[str, str]:
        """sha256 of every input file of a stage, by path relative to the root (computed once per pipeline)."""
        if name in self._inputs:
            return self._inputs[name]
        files = [self.notebook(name)] + [self.root / "colalib" / f"{m}.py"
                                         for m in modules_used(self.notebook(name), self.root / "colalib")]
        files.append(self.root / "environment.lock")
        out = {}
        for f in files:
            if f.exists():
                rel = str(f.relative_to(self.root))
                # The notebook counts by its code only: opening it in JupyterLab must not invalidate a stage.
                data = "\n".join(_code_cells(f)).encode() if f.suffix == ".ipynb" else f.read_bytes()
                out[rel] = hashlib.sha256(data).hexdigest()
        self._inputs[name] = out
        return out

    def key(self, name: str) -> str:
        if name not in self._keys:
            parts = {"stage": name, "inputs": self.inputs(name), "preset": self.preset.to_dict(),
                     "upstream": {u: self.key(u) for u in self.stage(name).upstream}}
            self._keys[name] = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:20]
        return self._keys[name]

    def problems(self, name: str) -> list[str]:
        """Why the stage's results cannot be trusted (empty: valid)."""
        record = self.stage_dir(name) / "stage.json"
        if not record.exists():
            return ["never run (no stage.json)"]
        if json.loads(record.read_text()).get("key") != self.key(name):
            return ["inputs changed (notebook, colalib code, preset, environment.lock or an upstream stage)"]
        return self.output_problems(name)

    def output_problems(self, name: str) -> list[str]:
        """Outputs listed in the stage's manifest that are missing or differ from their recorded sha256."""
        manifest = self.stage_dir(name) / "manifest.json"
        if not manifest.exists():
            return ["no manifest.json"]
        out = [] if self.executed(name).exists() else ["executed notebook missing"]
        for rel, digest in json.loads(manifest.read_text())["outputs"].items():
            path = self.root / rel
            if not path.exists():
                out.append(f"{rel} missing")
            elif results.sha256(path) != digest:
                out.append(f"{rel} does not match its sha256 (truncated or edited)")
        return out

    def missing_artifacts(self, name: str) -> list[str]:
        base = self.root / "results" / self.preset.name
        return [a for a in self.stage(name).artifacts if not (base / a).exists()]

    def plan(self, targets: list[str] | None = None, force: bool = False) -> list[str]:
        """Stages to run, in order, so that ``targets`` (default: all) end up valid."""
        todo: list[str] = []

        def need(name: str, because_downstream: bool) -> None:
            if name in todo:
                return
            run = force or bool(self.problems(name)) or (because_downstream and self.missing_artifacts(name))
            if run:
                for u in self.stage(name).upstream:
                    need(u, True)
                todo.append(name)

        for name in targets or list(self.stages):
            need(self.stage(name).name, False)
        # A stage that reruns makes new artifacts (retrained models differ run to run with several A3C workers),
        # so every stage downstream of it reruns too, even where its key still matches: no mixed results.
        wanted = set(targets or self.stages)
        for name in self.stages:
            if name in wanted and name not in todo and any(u in todo for u in self.stage(name).upstream):
                todo.append(name)
        order = list(self.stages)
        return sorted(todo, key=order.index)

    def _start(self, name: str, log=print) -> tuple[subprocess.Popen, Path, float]:
        """Launch one notebook with papermill in its own process group; its old record goes first."""
        for stale in (self.stage_dir(name) / "stage.json", self.stage_dir(name) / "manifest.json"):
            stale.unlink(missing_ok=True)
        out = self.executed(name)
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(f".{out.name}.part.ipynb")
        cmd = [sys.executable, "-m", "papermill", "--no-progress-bar", str(self.notebook(name)), str(part),
               "-p", "PRESET", self.preset.name, "-p", "RECOMPUTE", "True", "-k", "python3", "--cwd", str(self.root)]
        log(f"[stages] {self.preset.name}/{name}: running")
        return subprocess.Popen(cmd, cwd=self.root, start_new_session=True), part, time.perf_counter()

    def _finish(self, name: str, rc: int, part: Path, start: float, log=print) -> float:
        """Write the stage's record, only when papermill succeeded."""
        seconds = time.perf_counter() - start
        if rc != 0:
            raise RuntimeError(f"stage {name} failed (papermill exit {rc}); its partial notebook is {part}")
        os.replace(part, self.executed(name))
        results.write_json(self.stage_dir(name) / "stage.json", {
            "stage": name, "key": self.key(name), "preset": self.preset.name, "inputs": self.inputs(name),
            "upstream": {u: self.key(u) for u in self.stage(name).upstream}, "seconds": seconds,
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        log(f"[stages] {self.preset.name}/{name}: done in {seconds:.0f} s")
        return seconds

    def run(self, targets: list[str] | None = None, force: bool = False, log=print,
            jobs: int = 1) -> dict[str, float]:
        """Run the planned stages, up to ``jobs`` at a time, each once all its planned upstream stages are done.

        Stages whose upstreams are done start in pipeline order. Two at a time fills the core that one stage
        leaves idle in its single-process phases (fitting Q, training the classifier, COLA's precompute). A
        failed stage lets the running ones finish and then raises; SIGTERM takes every running stage down.
        Returns wall seconds per stage (with jobs > 1 they overlap, so their sum exceeds the total).
        """
        if int(jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs!r} (e.g. `make figures JOBS=2`)")
        todo = self.plan(targets, force)
        if not todo:
            for name in targets or self.stages:
                log(f"[stages] {self.preset.name}/{name}: up to date")
        pending, running, times, failure = list(todo), {}, {}, None

        def kill_all():
            for proc, _, _ in running.values():
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGTERM)
            for proc, _, _ in running.values():
                proc.wait()

        def forward(signum, frame):  # the except clause below takes papermill and its kernel down with us
            raise SystemExit(128 + signum)

        previous = signal.signal(signal.SIGTERM, forward)
        try:
            while pending or running:
                for name in list(pending):
                    if failure is not None or len(running) >= int(jobs):
                        break
                    if all(u in times or u not in todo for u in self.stage(name).upstream):
                        pending.remove(name)
                        running[name] = self._start(name, log)
                if not running:  # a failure left stages that can no longer start
                    break
                time.sleep(0.2)
                for name, (proc, part, start) in list(running.items()):
                    rc = proc.poll()
                    if rc is None:
                        continue
                    del running[name]
                    try:
                        times[name] = self._finish(name, rc, part, start, log)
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

    def status(self) -> list[dict]:
        return [{"stage": n, "key": self.key(n), "problems": self.problems(n),
                 "missing_artifacts": self.missing_artifacts(n)} for n in self.stages]


def shipped(preset: str, stage: str, recompute: bool | None = None) -> bool:
    """Whether a notebook should load its stage's results instead of computing them.

    ``recompute``: ``True`` computes (what the runner passes), ``False`` insists on loading (an error names the
    fix when the results are not valid), ``None`` loads when they are valid and computes otherwise. When loading,
    the ``%%compute`` cells are skipped and ``colalib.results`` writes nothing (the shipped files stay as they
    are). Prints which it is and why.
    """
    pipe = Pipeline(preset)
    pipe.stage(stage)
    problems = [] if recompute else pipe.problems(stage)
    reuse = not recompute and not problems
    results.set_read_only(reuse)
    _register_compute_magic(reuse, stage)
    if reuse:
        record = json.loads((pipe.stage_dir(stage) / "stage.json").read_text())
        print(f"Loading the results of {preset}/{stage} made {record.get('finished_utc', '?')} "
              f"({record.get('seconds', 0):.0f} s): valid for this code, preset and environment.lock. "
              "%%compute cells are skipped and nothing is written; set RECOMPUTE = True to rerun them.")
    elif recompute is False:
        raise RuntimeError(f"RECOMPUTE = False, but the results of {preset}/{stage} are not valid "
                           f"({'; '.join(problems)}); run `make figures PRESET={preset}` or set RECOMPUTE = None")
    elif problems:
        print(f"Computing {preset}/{stage}: {'; '.join(problems)}.")
    return reuse


def _register_compute_magic(skip: bool, stage: str) -> None:
    """``%%compute``: run the cell, or (when loading shipped results) skip it with a note."""
    try:
        from IPython import get_ipython
    except ImportError:
        return
    shell = get_ipython()
    if shell is None:
        return

    def compute(line, cell):
        if skip:
            print(f"(skipped: the shipped results of {stage} are loaded below)")
            return None
        # Like %%time: run the body in the user namespace, errors propagate (papermill stops), and the value of
        # a final expression is returned so that IPython displays it.
        tree = ast.parse(shell.transform_cell(cell))
        last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
        exec(compile(tree, "<%%compute cell>", "exec"), shell.user_ns)
        if last is not None:
            return eval(compile(ast.Expression(last.value), "<%%compute cell>", "eval"), shell.user_ns)
        return None

    shell.register_magic_function(compute, magic_kind="cell", magic_name="compute")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m colalib.stages", description=__doc__.splitlines()[0])
    p.add_argument("command", choices=("run", "status", "plan", "reproduce"))
    p.add_argument("--preset", default="default")
    p.add_argument("--jobs", type=int, default=1, help="stages run at the same time (each uses its own workers)")
    p.add_argument("stages", nargs="*", help="target stages (default: all)")
    args = p.parse_args(argv)
    pipe = Pipeline(args.preset)
    if args.command == "status":
        for row in pipe.status():
            state = "valid" if not row["problems"] else "; ".join(row["problems"])
            extra = f" (not here: {', '.join(row['missing_artifacts'])})" if row["missing_artifacts"] else ""
            print(f"{row['stage']:24s} {state}{extra}")
        return 0
    if args.command == "plan":
        print("\n".join(pipe.plan(args.stages)) or "nothing to run")
        return 0
    if args.command == "reproduce":  # from scratch: trained models too
        shutil.rmtree(pipe.root / "results" / pipe.preset.name / "models", ignore_errors=True)
    start = time.perf_counter()
    times = pipe.run(args.stages, force=args.command == "reproduce", jobs=args.jobs)
    if times:
        print("[stages] wall seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in times.items())
              + f"; total {time.perf_counter() - start:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
