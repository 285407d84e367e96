"""The architecture holds: layers import downward only, modules stay small, one mode set, one agent protocol,
one fingerprint scheme, and thin notebooks whose jupytext pairs match them."""

import ast
import dataclasses
import importlib
import importlib.util
import shutil
from pathlib import Path

import pytest

from colalib.pipeline import fingerprint, results

PACKAGE = results.ROOT / "colalib"
LAYERS = ("pipeline", "sim", "learn", "adapt", "report")
"""Bottom to top: a module may import its own layer and the ones before it."""


def _modules() -> list[str]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        out.append(".".join(("colalib", *(parts[:-1] if parts[-1] == "__init__" else parts))))
    return out


def _layer(module: str) -> int:
    parts = module.split(".")
    return -1 if len(parts) == 1 else LAYERS.index(parts[1])


def test_every_module_lives_in_a_layer_subpackage():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert top == ["__init__.py"], f"modules outside the layer subpackages: {top}"
    assert sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__") == sorted(LAYERS)


@pytest.mark.parametrize("module", _modules())
def test_layers_import_only_themselves_and_lower_layers(module):
    source = fingerprint.module_file(module).read_text()
    upward = sorted(m for m in fingerprint.imported_modules(source) if _layer(m) > _layer(module))
    assert not upward, f"{module} (layer {LAYERS[_layer(module)] if _layer(module) >= 0 else 'root'}) imports {upward}"


@pytest.mark.parametrize("folder", ["colalib", "tools"])
def test_no_module_is_over_400_lines(folder):
    root = results.ROOT / folder
    long = {str(p.relative_to(root)): n for p in root.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 400}
    assert not long, long


MODEL_BYTES_LIMIT = 120e6
"""The model files git may track at HEAD, over every shipped run (docs/pipeline.md, "What a clone holds"): so a
full retrain adds no more than this to the history."""


def test_tracked_model_files_are_those_downstream_stages_load_and_fit_the_limit():
    """Only the models a later stage loads are tracked (``SHIPPED_MODELS`` and stage 02's classifiers), and together
    they stay under ``MODEL_BYTES_LIMIT`` (``benchmarks/clone_cost.py`` measures the same bytes)."""
    import importlib.util as iu
    import subprocess

    from colalib.pipeline.stages import STAGES

    if shutil.which("git") is None or not (results.ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    spec = iu.spec_from_file_location("clone_cost", results.ROOT / "benchmarks" / "clone_cost.py")
    clone_cost = iu.module_from_spec(spec)
    spec.loader.exec_module(clone_cost)
    assert clone_cost.tracked_bytes(results.ROOT)["models"] <= MODEL_BYTES_LIMIT
    # ":(glob)": a * stays inside one folder, so a parked run's carried files (results/parked/<run>/models/, which
    # tools/cold_figures.py --park commits while a stage 01 is in progress and the run's end removes) are not these.
    tracked = subprocess.run(["git", "ls-files", ":(glob)results/*/models/*.pt"], cwd=results.ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    loaded = {a for s in STAGES.values() for a in s.artifacts}
    assert tracked and {t.split("/", 2)[2] for t in tracked} <= loaded, sorted(tracked)


def test_the_mode_set_is_defined_once():
    """("cloudy", "rainy") is written only in colalib.sim.weather (MODES, WEATHERS); everything else reads it."""
    found = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                values = {e.value for e in node.elts if isinstance(e, ast.Constant)}
                if {"cloudy", "rainy"} <= values:
                    found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert found == [f"sim/weather.py:{_line_of('MODES = (')}"], found


def _line_of(prefix: str) -> int:
    lines = (PACKAGE / "sim" / "weather.py").read_text().splitlines()
    return next(i for i, line in enumerate(lines, 1) if line.startswith(prefix))


def test_the_action_table_is_defined_once():
    from colalib.learn.nets import Actor
    from colalib.sim import actions, env

    assert env.ACTIONS is actions.ACTIONS and Actor().head.out_features == actions.N_ACTIONS == len(actions.ACTIONS)
    def has_18(path):
        return any(isinstance(n, ast.Constant) and n.value == 18 for n in ast.walk(ast.parse(path.read_text())))

    # where actions are used (the video's pixel offsets in colalib.report are not action counts)
    literal_18 = [str(p.relative_to(PACKAGE)) for layer in ("sim", "learn", "adapt")
                  for p in (PACKAGE / layer).rglob("*.py") if p.name != "actions.py" and has_18(p)]
    assert literal_18 == [], f"the action count written as a literal in {literal_18}"


def test_every_agent_implements_the_protocol_and_evaluation_has_no_probes():
    from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent, QMixAgent
    from colalib.learn.agents import GreedyAgent, PolicyAgent
    from colalib.sim.agent import Agent, ConstantAgent, RandomAgent
    from colalib.sim.drivers import LaneFollower

    for cls in (PolicyAgent, GreedyAgent, COLAAgent, MAMLAgent, QMixAgent, OracleAgent, LaneFollower, RandomAgent,
                ConstantAgent):
        assert issubclass(cls, Agent), cls
    tree = ast.parse((PACKAGE / "sim" / "rollout.py").read_text())
    probes = [n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
              and n.func.id in ("hasattr", "getattr")]
    assert probes == [], "the episode runner asks the agent protocol, it does not probe attributes"


def test_closure_follows_every_import_form_and_package_inits(tmp_path):
    pkg = tmp_path / "colalib"
    for rel, text in {
        "__init__.py": "",
        "a/__init__.py": "from colalib.a.x import X\n",
        "a/x.py": "X = 1\n",
        "a/y.py": "def f():\n    from colalib.b import z\n    import colalib.b.w\n",
        "b/__init__.py": "",
        "b/z.py": "from colalib.a import x\n",
        "b/w.py": "",
        "b/unused.py": "",
    }.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    assert fingerprint.closure(["colalib.a.y"], pkg) == [
        "colalib", "colalib.a", "colalib.a.x", "colalib.a.y", "colalib.b", "colalib.b.w", "colalib.b.z"]
    assert fingerprint.closure([], pkg, sources=["%%time\nfrom colalib.b import w"]) == ["colalib", "colalib.b",
                                                                                          "colalib.b.w"]
    assert "colalib.b.z" not in fingerprint.closure(["colalib.a.y"], pkg, exclude=["colalib.b.z"])
    before = fingerprint.code_hash("colalib.a.y", package=pkg)
    (pkg / "b" / "unused.py").write_text("# edited\n")
    assert fingerprint.code_hash("colalib.a.y", package=pkg) == before  # not imported: not an input
    (pkg / "b" / "z.py").write_text('"""Docstring."""\nfrom colalib.a import x  # edited\n\n')
    assert fingerprint.code_hash("colalib.a.y", package=pkg) == before  # docstring, comment, layout: same code
    (pkg / "b" / "z.py").write_text("from colalib.a import x\nY = 2\n")
    assert fingerprint.code_hash("colalib.a.y", package=pkg) != before  # imported inside a function: an input
    (pkg / "b" / "w.py").write_text("from . import z\n")
    with pytest.raises(ValueError, match="absolute imports only"):
        fingerprint.closure(["colalib.b.w"], pkg)
    with pytest.raises(ValueError, match="no module 'colalib.nope'"):
        fingerprint.closure(["colalib.nope"], pkg)
    with pytest.raises(ValueError, match="at least one module"):
        fingerprint.code_hash()


def test_model_keys_follow_the_trainers_imports(tmp_path, monkeypatch):
    """The model cache keys hash the closure of the module that trains: editing the env retrains the policies,
    editing a report module does not."""
    copy = tmp_path / "colalib"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = {m: fingerprint.code_hash(m, package=copy) for m in ("colalib.learn.a2c", "colalib.learn.dagger")}
    (copy / "report" / "plots.py").write_text((copy / "report" / "plots.py").read_text() + "\nEDITED = 1\n")
    assert {m: fingerprint.code_hash(m, package=copy) for m in before} == before
    (copy / "sim" / "env.py").write_text((copy / "sim" / "env.py").read_text() + "\nEDITED = 1\n")
    assert all(fingerprint.code_hash(m, package=copy) != h for m, h in before.items())


def test_notebooks_are_thin_and_their_jupytext_pairs_match():
    spec = importlib.util.spec_from_file_location("check_pairs", results.ROOT / "tools" / "check_pairs.py")
    check_pairs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(check_pairs)
    assert check_pairs.mismatches() == []
    for pair in sorted((results.ROOT / "notebooks").glob("[0-9][0-9]_*.py")):
        text = pair.read_text()
        assert f'notebook.open_stage(PRESET, "{pair.stem}", RECOMPUTE)' in text, pair.name
        assert text.count("stage.finish(") == 1 and "results.provenance(" not in text, pair.name


def test_a_drifted_pair_is_reported(tmp_path):
    spec = importlib.util.spec_from_file_location("check_pairs", results.ROOT / "tools" / "check_pairs.py")
    check_pairs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(check_pairs)
    (tmp_path / "notebooks").mkdir()
    for f in ("00_environment.ipynb", "00_environment.py"):
        shutil.copy(results.ROOT / "notebooks" / f, tmp_path / "notebooks" / f)
    assert check_pairs.mismatches(tmp_path) == []
    py = tmp_path / "notebooks" / "00_environment.py"
    py.write_text(py.read_text().replace("import json", "import json  # drifted", 1))
    assert check_pairs.mismatches(tmp_path) == ["notebooks/00_environment.py differs from 00_environment.ipynb "
                                                "from cell 2 on"]


def test_subpackages_re_export_their_entry_points():
    for name in ("colalib.sim", "colalib.learn", "colalib.adapt"):
        mod = importlib.import_module(name)
        assert mod.__all__ and all(hasattr(mod, n) for n in mod.__all__), name
    assert Path(fingerprint.__file__).parent.name == "pipeline"


def test_code_text_ignores_docstrings_comments_and_layout_only():
    a = '"""Module."""\nimport os\n\n\nclass C:\n    """Class."""\n\n    def f(self, x):  # note\n' \
        '        """Doc."""\n        return x + 1\n'
    b = "import os\nclass C:\n    def f(self, x):\n        return (x +\n                1)\n"
    assert fingerprint.code_text(a) == fingerprint.code_text(b)
    assert fingerprint.code_text(b) != fingerprint.code_text(b.replace("x + ", "x - ").replace("(x +", "(x -"))
    only_doc = 'def f():\n    """Only a docstring."""\n'
    assert fingerprint.code_text(only_doc) == fingerprint.code_text("def f():\n    pass\n")
    assert fingerprint.code_text('X = "a string, not a docstring"\n') != fingerprint.code_text('X = "other"\n')
    attr = 'X = 1\n"""X measured: 3.2."""\n\n\nclass D:\n    a: int = 2\n    """Field doc."""\n'
    assert fingerprint.code_text(attr) == fingerprint.code_text("X = 1\nclass D:\n    a: int = 2\n")
    assert fingerprint.code_text(attr) != fingerprint.code_text(attr.replace("a: int = 2", "a: int = 3"))


def test_code_text_memo_is_the_plain_function():
    """The test process's memoized code_text (tests/conftest.py) gives the plain function's text for every module of
    the package, serves a repeated text from its memo, and a changed text afresh."""
    memo = fingerprint.code_text
    assert memo.plain is not memo
    for f in sorted(fingerprint.PACKAGE.rglob("*.py")):
        source = f.read_text()
        assert memo(source) == memo.plain(source), f
        assert memo(source) is memo(source)
    assert memo("X = 1\n") != memo("X = 2\n") == memo.plain("X = 2\n")


def test_make_tests_units_of_work_are_files_and_notebooks_but_spread_cases(request):
    """What tests/conftest.py gives ``--dist loadgroup`` on this very session's collection: every item of a file
    (a notebook's cells included) in the one group named by its file, and a case of a ``spread`` test in none (its
    own unit); the slow cases that were queueing on one worker are among the spread ones. Every test that reads the
    smoke results (through ``smoke_run``) and every notebook cell waits for the smoke stages (``after_smoke``)."""
    spread = set()
    for item in request.session.items:
        groups = [m.args[0] for m in item.iter_markers("xdist_group")]
        if item.get_closest_marker("spread") is not None:
            assert groups == [], item.nodeid
            spread.add(item.nodeid.split("[")[0])
        else:
            assert groups == [item.nodeid.split("::")[0]], item.nodeid
        needs = "smoke_run" in getattr(item, "fixturenames", ()) or item.nodeid.split("::")[0].endswith(".ipynb")
        assert not needs or item.get_closest_marker("after_smoke") is not None, item.nodeid
    if len(request.session.items) > 200:  # a whole-suite run (make test, make unit), not a -k or one-file run
        assert {"tests/test_reuse.py::test_shipped_notebooks_load_valid_results_instead_of_recomputing",
                "tests/test_a2c.py::test_a2c_is_deterministic_across_worker_counts_and_resumes_to_the_same_bits",
                } <= spread


def test_one_digest_for_plain_keys_and_one_for_networks():
    """``fingerprint.digest`` is sha256 of the parts' sorted-key JSON (a hand-built reference); ``net_digest``
    changes with any weight and with a parameter's name, and is ``update_with_net`` over a fresh sha256."""
    import hashlib
    import json

    import torch

    parts = ("theta_c", {"b": 1, "a": [1.5, "x"]}, [3, 4])
    assert fingerprint.digest(*parts) == hashlib.sha256(
        b'["theta_c", {"a": [1.5, "x"], "b": 1}, [3, 4]]').hexdigest()[:16]
    assert fingerprint.digest(*parts, length=20) == hashlib.sha256(json.dumps(parts, sort_keys=True).encode()
                                                                   ).hexdigest()[:20]
    assert fingerprint.digest({"p": Path("a")}) == fingerprint.digest({"p": "a"})  # other objects by str
    torch.manual_seed(0)
    net = torch.nn.Linear(3, 2)
    before = fingerprint.net_digest(net)
    h = hashlib.sha256()
    for name in ("bias", "weight"):
        h.update(name.encode())
        h.update(net.state_dict()[name].numpy().tobytes())
    assert before == h.hexdigest()
    with torch.no_grad():
        net.weight[0, 0] += 1e-6
    assert fingerprint.net_digest(net) != before
    h1, h2 = hashlib.sha256(), hashlib.sha256()
    fingerprint.update_with_net(h1, net, prefix="actor.")
    fingerprint.update_with_net(h2, net, prefix="critic.")
    assert h1.hexdigest() != h2.hexdigest()


def test_no_model_reads_a_model_independent_field():
    """``config.MODEL_INDEPENDENT_FIELDS`` are left out of model keys, so no module that a model key hashes (the
    closure of the model-training modules without the preset module) may name one, as an attribute or as a string,
    or read the whole preset."""
    from colalib.learn import models
    from colalib.pipeline import config

    fields = {f.name for f in dataclasses.fields(config.Preset)}
    assert config.MODEL_INDEPENDENT_FIELDS < fields
    found = []
    mods = fingerprint.closure(["colalib.learn.models", "colalib.learn.qmodels", "colalib.learn.dz"],
                               exclude=models.MODEL_CODE_EXCLUDE)
    assert "colalib.learn.a2c" in mods and "colalib.sim.env" in mods and "colalib.pipeline.config" not in mods
    for m in mods:
        for node in ast.walk(ast.parse(fingerprint.module_file(m).read_text())):
            name = node.attr if isinstance(node, ast.Attribute) else (
                node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None)
            if name in config.MODEL_INDEPENDENT_FIELDS:
                found.append((m, name))
            if isinstance(node, ast.Call) and ast.unparse(node.func).endswith(("asdict", "to_dict", "astuple")):
                arg = node.args[0] if node.args else getattr(node.func, "value", None)
                if isinstance(arg, ast.Name) and "preset" in arg.id and m != "colalib.pipeline.results":  # manifest
                    found.append((m, ast.unparse(node)))
    assert found == []
    # The DAgger student's key holds only the env's fields (models.student_key): dagger reads nothing else.
    tree = ast.parse(fingerprint.module_file("colalib.learn.dagger").read_text())
    assert [ast.unparse(n) for n in ast.walk(tree) if isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name) and n.value.id == "preset"] == []
