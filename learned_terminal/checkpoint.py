"""Versioned checkpoint files of the ∂PVP loop, loadable with ``torch.load(..., weights_only=True)``.

Each file is a dict of tensors, numbers, strings, lists and dicts only (no pickled objects) with a
header ``{"format": FORMAT, "version": VERSION, "task": ..., "nx": ..., "nu": ..., "horizon": ...}``
checked on load. Writes are atomic (temporary file, then rename), so an interrupted run never leaves a
half-written checkpoint behind.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch

FORMAT = "crocas.learned_terminal.dpvp"
VERSION = 1


def header(task: str, nx: int, nu: int, horizon: int) -> dict:
    return {"format": FORMAT, "version": VERSION, "task": task, "nx": nx, "nu": nu, "horizon": horizon}


def save(obj: dict, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + f".{os.getpid()}.part")
    torch.save(obj, tmp)
    tmp.replace(path)


def load(path: Path, expected: dict) -> dict:
    """Load ``path`` (weights only) and check its header against ``expected`` (see :func:`header`)."""
    obj = torch.load(Path(path), weights_only=True)
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise ValueError(f"checkpoint {path}: expected a {FORMAT} file, got format {obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r}")
    if obj.get("version") != VERSION:
        raise ValueError(f"checkpoint {path}: expected format version {VERSION}, got version {obj.get('version')!r}")
    for key in ("task", "nx", "nu", "horizon"):
        if obj.get(key) != expected[key]:
            raise ValueError(f"checkpoint {path}: expected {key} = {expected[key]!r} (this loop), got {obj.get(key)!r}")
    return obj


def iteration_files(folder: Path, prefix: str) -> dict[int, Path]:
    """``{n: path}`` of the files ``{prefix}_{n:03d}.pt`` in ``folder``."""
    pattern = re.compile(rf"^{re.escape(prefix)}_(\d+)\.pt$")
    out = {}
    if Path(folder).is_dir():
        for p in Path(folder).iterdir():
            m = pattern.match(p.name)
            if m:
                out[int(m.group(1))] = p
    return out
