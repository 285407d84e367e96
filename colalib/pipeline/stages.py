"""The stage graph: which notebook is which stage, what it depends on, and when its results can be trusted.

A stage's results are valid when

1. its record ``results/<P>/<stage>/stage.json`` holds the stage's current *input key*: a sha256 over the
   notebook's code cells, the source of every ``colalib`` module it imports (``colalib.pipeline.fingerprint``:
   read from the imports, transitively), the preset's fields, ``environment.lock`` and the keys of its upstream
   stages; and
2. its ``manifest.json`` lists outputs that all exist with the recorded sha256 (a truncated, edited or deleted
   result is detected and the stage reruns), and the executed notebook exists.

A stage that must run needs its upstream stages' *artifacts* (model weights, D_z: not shipped in git); when
they are missing the upstream stage runs again too, even if its own results are valid, and then so does every
stage downstream of a stage that reran (their results would otherwise come from other models).

Running the stages is ``colalib.pipeline.runner`` (``python -m colalib.pipeline run``); a notebook asks
``colalib.pipeline.notebook.shipped`` whether to load its stage's results instead of computing them.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from colalib.pipeline import fingerprint, results
from colalib.pipeline.config import get_preset


@dataclass(frozen=True)
class Stage:
    name: str
    upstream: tuple[str, ...] = ()
    artifacts: tuple[str, ...] = ()
    """Files under ``results/<preset>/`` that downstream stages read: git ships them for the default preset
    (``.gitignore``), so a clone that edits a downstream notebook reruns that stage, never the one that trained
    them. What downstream stages can rebuild from these (D_z from theta_meta, ``colalib.learn.dz.store``) is not
    one."""
    seed_runs: str | None = None
    """A stage of every training-seed run of the study (``STUDY_SEEDS``) that this stage also reads: its key holds
    their keys, it is invalid while they are, and the runner brings those runs up to date first (stage 08)."""
    one_run_at_a_time: bool = False
    """The runner never runs this stage of two runs at once (stage 01: its DAgger data set held 9.3 GB in one
    kernel at default, so two on a 24 GB machine would risk running out of memory); other stages fill the slot."""


STUDY_SEEDS: dict[str, tuple[int, ...]] = {"default": (1, 2), "paper": (1, 2)}
"""The training-seed study: root seeds run besides a preset's own (0), each as the preset ``<preset>-seed<N>`` in
``results/<preset>-seed<N>/``; stage 08 (``colalib.report.seed_study``) pools them. None for smoke (CI): its stage
08 pools its one run."""

SHIPPED_MODELS = ("theta_meta", "theta_base", "theta_maml", "theta_aware", "Q_c", "Q_r")
"""The stage-01 models that stages 03-07 load (theta_c and theta_r are evaluated in stage 01 only)."""
_MODELS = tuple(f"models/{m}.pt" for m in SHIPPED_MODELS)
STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("00_environment"),
    Stage("01_meta_training", artifacts=_MODELS, one_run_at_a_time=True),
    Stage("02_classifier", artifacts=("models/classifier.pt", "models/classifier_weak.pt")),
    Stage("03_cola_vs_baselines", ("01_meta_training", "02_classifier")),
    Stage("04_filter_ablation", ("01_meta_training", "02_classifier", "03_cola_vs_baselines")),
    Stage("05_k_tradeoff", ("01_meta_training", "02_classifier", "03_cola_vs_baselines")),
    # 06 waits for 03 only because 03 writes the K = 10 fast-path precompute it reads (not for 03's results).
    Stage("06_knowledge_transfer", ("01_meta_training", "02_classifier", "03_cola_vs_baselines")),
    Stage("07_report", ("00_environment", "01_meta_training", "02_classifier", "03_cola_vs_baselines",
                        "04_filter_ablation", "05_k_tradeoff", "06_knowledge_transfer")),
    Stage("08_seed_study", ("07_report",), seed_runs="07_report"),
)}


def _code_cells(notebook: Path) -> list[str]:
    nb = json.loads(notebook.read_text())
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


NOT_INPUTS = ("colalib.pipeline.stages", "colalib.pipeline.runner", "colalib.pipeline.__main__",
              "colalib.report.cost", "colalib.report.plan")
"""Modules a notebook reaches that are not inputs of its results: the stage graph, the runner and the cost table decide
whether a stage runs (and a notebook asks them whether to load shipped results), never what a stage computes."""


_CLOSURES: dict[tuple, list[str]] = {}
_DIGESTS: dict[tuple[str, str], str] = {}
"""Content-addressed caches of the two slow parts of a key (parsing every module, twice): keyed by the sha256 of
the raw bytes they read, so an edited file is never served from the cache. Without them one ``problems`` of stage
08 parses the package once per stage of each of the three runs (about 25 s of `make status`)."""


def _package_digest(package: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(package.rglob("*.py")):
        h.update(str(f.relative_to(package)).encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def modules_used(notebook: Path, package: Path | None = None) -> list[str]:
    """Every ``colalib`` module the notebook's code reaches through imports (``fingerprint.closure``), sorted."""
    package = package or results.ROOT / "colalib"
    cells = _code_cells(notebook)
    cache_key = (str(package), _package_digest(package), tuple(cells))
    if cache_key not in _CLOSURES:
        _CLOSURES[cache_key] = fingerprint.closure([], package, sources=cells, exclude=NOT_INPUTS)
    return list(_CLOSURES[cache_key])


def file_digest(f: Path) -> str:
    """sha256 of what an input file contributes to a key: a notebook by its code cells only (opening it in
    JupyterLab must not invalidate a stage), a module by its code without docstrings (``fingerprint.code_text``,
    as every model key), any other file by its bytes."""
    raw = f.read_bytes()
    cache_key = (f.suffix, hashlib.sha256(raw).hexdigest())
    if cache_key not in _DIGESTS:
        if f.suffix == ".ipynb":
            data = "\n".join(_code_cells(f)).encode()
        elif f.suffix == ".py":
            data = fingerprint.code_text(f.read_text()).encode()
        else:
            data = raw
        _DIGESTS[cache_key] = hashlib.sha256(data).hexdigest()
    return _DIGESTS[cache_key]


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

    def study_pipelines(self) -> list[Pipeline]:
        """The preset's training-seed runs (``STUDY_SEEDS``; none for smoke), as pipelines on the same root."""
        return [Pipeline(f"{self.preset.name}-seed{k}", self.root, self.stages)
                for k in STUDY_SEEDS.get(self.preset.name, ())]

    def seed_pipelines(self, name: str) -> list[Pipeline]:
        """The training-seed runs whose ``seed_runs`` stage stage ``name`` reads (``study_pipelines``; none for a
        stage without ``seed_runs``)."""
        return [] if self.stage(name).seed_runs is None else self.study_pipelines()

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
        package = self.root / "colalib"
        files = [self.notebook(name)] + [fingerprint.module_file(m, package)
                                         for m in modules_used(self.notebook(name), package)]
        files.append(self.root / "environment.lock")
        self._inputs[name] = {str(f.relative_to(self.root)): file_digest(f) for f in files if f.exists()}
        return self._inputs[name]

    def key(self, name: str) -> str:
        if name not in self._keys:
            parts = {"stage": name, "inputs": self.inputs(name), "preset": self.preset.to_dict(),
                     "upstream": {u: self.key(u) for u in self.stage(name).upstream}}
            seed_runs = {p.preset.name: p.key(self.stage(name).seed_runs) for p in self.seed_pipelines(name)}
            if seed_runs:
                parts["seed_runs"] = seed_runs
            self._keys[name] = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:20]
        return self._keys[name]

    def problems(self, name: str) -> list[str]:
        """Why the stage's results cannot be trusted (empty: valid)."""
        record = self.stage_dir(name) / "stage.json"
        if not record.exists():
            return ["never run (no stage.json)"]
        if json.loads(record.read_text()).get("key") != self.key(name):
            return ["inputs changed (notebook, colalib code, preset, environment.lock or an upstream stage)"]
        seeds = []
        for p in self.seed_pipelines(name):
            bad = p.problems(self.stage(name).seed_runs)
            if bad:
                seeds.append(f"training-seed run {p.preset.name} {self.stage(name).seed_runs}: {bad[0]}")
        return seeds + self.output_problems(name)

    def output_problems(self, name: str) -> list[str]:
        """Outputs listed in the stage's manifest that are missing or differ from their recorded sha256."""
        manifest = self.stage_dir(name) / "manifest.json"
        if not manifest.exists():
            return ["no manifest.json"]
        out = [] if self.executed(name).exists() else ["executed notebook missing"]
        record = json.loads(manifest.read_text())
        for rel, digest in {**record["outputs"], **record.get("timings", {})}.items():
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

    def status(self) -> list[dict]:
        return [{"stage": n, "key": self.key(n), "problems": self.problems(n),
                 "missing_artifacts": self.missing_artifacts(n)} for n in self.stages]
