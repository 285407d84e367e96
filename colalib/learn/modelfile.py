"""Model files and model keys: what stage 01 writes under ``results/<preset>/models/`` and when it reuses a file.

A model file holds float16 weights and a plain-data record (``save``), read back with ``weights_only=True`` (no
pickle). A file is reused only when its key matches (``model_key``): the code the model runs (the closure of its
modules' imports, ``fingerprint.code_hash``), the preset's fields a model can depend on (``Preset.model_fields``),
its configuration and its parents' keys.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from colalib.pipeline import results
from colalib.pipeline.fingerprint import code_hash, digest


def make_key(*parts) -> str:
    """A model's cache key (``fingerprint.digest``)."""
    return digest(*parts)


MODEL_CODE_EXCLUDE = ("colalib.pipeline.config",)
"""Left out of a model key's code hash: the preset module (its sizes enter through ``Preset.model_fields``)."""


def model_key(preset, name: str, code: tuple[str, ...], *parts, fields: tuple[str, ...] | None = None) -> str:
    """A model's cache key: its ``name``, the code of the modules ``code`` and everything they import (without the
    preset module, ``MODEL_CODE_EXCLUDE``), the preset's ``model_fields`` (or only ``fields``, for a model that
    reads no others) and ``parts`` (its configuration, its parents' keys, its seeds)."""
    values = preset.model_fields() if fields is None else {f: getattr(preset, f) for f in fields}
    return make_key(name, code_hash(*code, exclude=MODEL_CODE_EXCLUDE), values, *parts)


def half(state: dict) -> dict:
    """A state dict with its floating tensors in float16 (what a model file stores)."""
    return {k: v.half() if v.is_floating_point() else v for k, v in state.items()}


def rounded(state: dict) -> dict:
    """A state dict rounded to float16 and back: the weights a model file gives back."""
    return {k: v.half().float() if v.is_floating_point() else v for k, v in state.items()}


def save(path: Path, key: str, info: dict, **nets) -> Path:
    """Weights (float16) and a plain-data record (numbers, strings, lists, dicts: ``info`` goes through JSON), so
    that ``load`` reads the file with ``weights_only=True``, never unpickling code."""
    plain = json.loads(json.dumps(info, default=results._jsonable))
    with results.atomic_path(path) as tmp:
        torch.save({"key": key, "info": plain, **{k: half(v if isinstance(v, dict) else v.state_dict())
                                                  for k, v in nets.items()}}, tmp)
    return path


def load(path: Path, key: str | None = None) -> dict | None:
    """The saved payload, or None if missing or (with ``key``) stale."""
    path = Path(path)
    if not path.exists():
        return None
    state = torch.load(path, weights_only=True)
    if key is not None and state.get("key") != key:
        return None
    return state
