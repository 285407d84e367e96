"""One fingerprint scheme for everything that is cached: stage keys, model keys, the classifier's run key and
COLA's fast-path store.

What a computation depends on is the code it runs. Here that is read off the imports: ``closure(names)`` is every
``colalib`` module that the modules ``names`` import, at any depth of their code (a function-level import counts),
transitively, together with the ``__init__`` of every package on the way (Python runs them). ``code_hash(names)``
is a sha256 over the relative path and the code of each of those files: its syntax tree without docstrings
(``code_text``), so an edit of a comment, a docstring or the layout changes no key, and any other edit does. A cached
result whose key holds its ``code_hash`` can therefore not outlive a change of what any module it imports computes,
and no list of files is kept by hand (a docstring that records a measurement can be written after the run).

Imports inside ``colalib`` are absolute (``ruff``'s TID252 bans relative ones), so a module name is its file:
``colalib.sim.env`` is ``colalib/sim/env.py``, ``colalib.sim`` is ``colalib/sim/__init__.py``.
"""

from __future__ import annotations

import ast
import hashlib
import json
from collections.abc import Iterable
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
"""The ``colalib`` package folder of this checkout."""


def module_file(name: str, package: Path = PACKAGE) -> Path | None:
    """The file of module ``name`` (``colalib.a.b``) under ``package``, or None when there is no such module."""
    parts = name.split(".")
    if parts[0] != "colalib":
        return None
    base = package.joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _with_parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def imported_modules(source: str, package: Path = PACKAGE) -> set[str]:
    """The ``colalib`` modules that ``source`` imports (any form, at any depth of the code), with their parents."""
    # Notebook cells may hold IPython magics and shell escapes; they never import colalib.
    source = "\n".join(line for line in source.splitlines() if not line.lstrip().startswith(("%", "!")))
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level:
            raise ValueError(f"relative import (line {node.lineno}): colalib uses absolute imports only")
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.split(".")[0] == "colalib"]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "colalib":
            # ``from colalib.x import y``: y is a submodule or a name defined in colalib.x.
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names
                                     if module_file(f"{node.module}.{a.name}", package) is not None]
        else:
            continue
        for name in names:
            found.update(m for m in _with_parents(name) if module_file(m, package) is not None)
    return found


def closure(names: Iterable[str], package: Path = PACKAGE, sources: Iterable[str] = (),
            exclude: Iterable[str] = ()) -> list[str]:
    """Every ``colalib`` module reached from the modules ``names`` (and from code ``sources``, e.g. notebook cells)
    through imports, sorted. Modules in ``exclude`` are left out and not followed."""
    exclude = set(exclude)
    todo = {m for name in names for m in _with_parents(name)}
    for source in sources:
        todo |= imported_modules(source, package)
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen or name in exclude:
            continue
        path = module_file(name, package)
        if path is None:
            raise ValueError(f"no module {name!r} under {package}")
        seen.add(name)
        todo |= imported_modules(path.read_text(), package) - seen
    return sorted(seen)


def files(names: Iterable[str], package: Path = PACKAGE, sources: Iterable[str] = (),
          exclude: Iterable[str] = ()) -> list[Path]:
    """The files of ``closure(names, ...)``."""
    return [module_file(m, package) for m in closure(names, package, sources, exclude)]


def code_text(source: str) -> str:
    """What a module computes, as text: its syntax tree (``ast.dump``, no line numbers) without the statements that
    are a bare string (the docstrings of the module, its classes and functions, and the attribute docstrings under
    constants and dataclass fields, which record measurements), so comments, docstrings and formatting do not enter
    it; a string that is a value (``X = "a"``) does."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody"):
            body = getattr(node, field, None)
            if not isinstance(body, list) or not body or not isinstance(body[0], ast.stmt):
                continue
            kept = [s for s in body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant)
                                            and isinstance(s.value.value, str))]
            setattr(node, field, kept or [ast.Pass()])
    return ast.dump(tree)


def code_hash(*names: str, package: Path = PACKAGE, exclude: Iterable[str] = ()) -> str:
    """sha256 (16 hex digits) over the path and code (``code_text``) of every module in ``closure(names)``, without
    the modules in ``exclude`` (left out and not followed)."""
    if not names:
        raise ValueError("code_hash needs at least one module name, e.g. code_hash('colalib.learn.a3c')")
    h = hashlib.sha256()
    for path in files(names, package, exclude=exclude):
        h.update(str(path.relative_to(package)).encode() + b"\0")
        h.update(code_text(path.read_text()).encode() + b"\0")
    return h.hexdigest()[:16]


def digest(*parts, length: int = 16) -> str:
    """sha256 (``length`` hex digits) of ``parts`` as sorted-key JSON (other objects by ``str``): a cache key made
    of plain data (code hashes, configs as dicts, seeds, parents' keys)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:length]


def update_with_net(h, net, prefix: str = "") -> None:
    """Feed a network's parameter and buffer names (each after ``prefix``) and bytes, in name order, into the
    sha256 ``h``: what the network computes, for a cache key."""
    for name, tensor in sorted(net.state_dict().items()):
        h.update(f"{prefix}{name}".encode())
        h.update(tensor.detach().contiguous().numpy().tobytes())


def net_digest(net) -> str:
    """sha256 (all 64 hex digits) over a network's parameter names and bytes (``update_with_net``)."""
    h = hashlib.sha256()
    update_with_net(h, net)
    return h.hexdigest()
