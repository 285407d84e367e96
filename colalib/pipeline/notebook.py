"""What every stage notebook does first and last, in one place.

    stage = open_stage(PRESET, "03_cola_vs_baselines", RECOMPUTE)   # first code cell, after `parameters`
    preset, out = stage.preset, stage.out
    ...
    %%compute
    stage.finish(params, seeds, outputs)                            # last computing cell: the manifest

``open_stage`` resolves the preset (a bad name raises with the choices), seeds python, numpy and torch from the
preset's root seed with one torch thread, creates ``results/<preset>/<stage>/``, asks the runner whether the
stage's shipped results are valid (``shipped``: then they are loaded, the ``%%compute`` cells are skipped and
nothing is written) and starts the stage's wall-time clock. ``finish`` writes ``manifest.json`` (provenance and
the sha256 of every output, ``colalib.pipeline.results.provenance``) and prints the wall time. ``save_figure`` and
``save_png`` save a figure and show it inline, so an executed notebook carries every figure its stage saves.
"""

from __future__ import annotations

import ast
import json
import time
from dataclasses import dataclass, field

from colalib.pipeline import results
from colalib.pipeline.config import Preset, get_preset
from colalib.pipeline.seeding import seed_everything


@dataclass
class StageRun:
    """One execution of a stage notebook."""

    name: str
    preset: Preset
    out: object
    """``results/<preset>/<stage>/`` (a ``pathlib.Path``)."""
    reuse: bool
    """True: the stage's valid results are loaded, nothing is computed or written."""
    started: float = field(default_factory=time.perf_counter)

    @property
    def wall(self) -> float:
        """Seconds since ``open_stage``."""
        return time.perf_counter() - self.started

    def save_figure(self, fig, stem: str) -> list:
        """A paper figure: ``results.save_figure`` (PDF and PNG) and shown in the notebook (the same PNG bytes)."""
        paths = results.save_figure(fig, stem, self.preset.name)
        show(fig, dpi=150)
        return paths

    def save_png(self, fig, path, dpi: int = 130):
        """A stage's diagnostic figure: ``results.save_png`` and shown in the notebook (the same PNG bytes)."""
        saved = results.save_png(fig, path, dpi=dpi)
        show(fig, dpi=dpi)
        return saved

    def reuse_upstream(self, stage: str, seeds, **cola) -> dict:
        """Check that ``stage``'s results were made on ``seeds`` (the first of its own: stage 03's main arms run more
        episodes than the stages after it) and the same COLA settings (``cola``: e.g. ``K``, ``max_kl``, compared with
        its manifest's ``params["cola"]``), so this stage can read them instead of running the same episodes again;
        returns that manifest. A mismatch names the fix."""
        manifest = json.loads(results.require(self.preset.name, stage).read_text())
        recorded = manifest["params"].get("cola", {})
        if manifest["seeds"][:len(seeds)] != list(seeds) or any(recorded.get(k) != v for k, v in cola.items()):
            raise ValueError(f"{stage}'s results are from other seeds or another COLA configuration; rerun "
                             f"`make figures PRESET={self.preset.name}` so that {stage} is brought up to date first")
        return manifest

    def finish(self, params: dict, seeds, outputs, timings=()) -> dict:
        """Write the stage's ``manifest.json`` (written last: a manifest means the stage finished). ``outputs``
        reproduce to the bit; ``timings`` are files of measured wall times (``results.provenance``)."""
        wall = self.wall
        manifest = results.provenance(self.preset, params, seeds, wall, outputs, timings)
        results.write_json(self.out / "manifest.json", manifest)
        print(f"stage {self.name[:2]} wall time {wall:.1f} s")
        return manifest


def show(fig, dpi: int = 130) -> None:
    """Display ``fig`` as the PNG the stage saves (whatever matplotlib backend the kernel runs: papermill's Agg or
    JupyterLab's inline), then close it so the inline backend does not show it a second time."""
    import matplotlib.pyplot as plt
    from IPython.display import Image, display

    display(Image(data=results.png_bytes(fig, dpi)))
    plt.close(fig)


def open_stage(preset: str, stage: str, recompute: bool | None = None) -> StageRun:
    """Start a stage notebook: preset, seeding, output folder, shipped-results check, timer (module docstring)."""
    p = get_preset(preset)
    seed_everything(p.seed)
    out = results.results_dir(p.name, stage)
    reuse = shipped(p.name, stage, recompute)
    return StageRun(stage, p, out, reuse)


def shipped(preset: str, stage: str, recompute: bool | None = None) -> bool:
    """Whether a notebook should load its stage's results instead of computing them.

    ``recompute``: ``True`` computes (what the runner passes), ``False`` insists on loading (an error names the
    fix when the results are not valid), ``None`` loads when they are valid and computes otherwise. When loading,
    the ``%%compute`` cells are skipped and ``colalib.pipeline.results`` writes nothing (the shipped files stay as
    they are). Prints which it is and why.
    """
    from colalib.pipeline.stages import Pipeline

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
