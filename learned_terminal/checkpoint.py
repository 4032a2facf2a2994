"""Versioned checkpoint files of the ∂PVP loop, loadable with ``torch.load(..., weights_only=True)``.

Each file is a dict of tensors, numbers, strings, lists and dicts only (no pickled objects) with a
header ``{"format": FORMAT, "version": VERSION, "task": ..., "nx": ..., "nu": ..., "horizon": ...,
"fingerprint": {...}}`` checked on load: the fingerprint records the whole task definition (digests
of the models' serialised Functions, dt, seed, sample counts, network sizes, training and solver
options), so resuming with anything changed is refused with the list of what differs. Writes are atomic (temporary file, then rename), so an interrupted run never leaves a
half-written checkpoint behind.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch

FORMAT = "crocas.learned_terminal.dpvp"
VERSION = 1


class CheckpointMismatch(ValueError):
    """A readable checkpoint of another task definition (or format version) than the loop's."""


class DamagedCheckpoint(ValueError):
    """A checkpoint file that cannot be read (truncated, overwritten, not a crocas checkpoint)."""


def header(task: str, nx: int, nu: int, horizon: int, fingerprint: dict[str, str] | None = None) -> dict:
    """The header every checkpoint starts with. ``fingerprint`` maps each part of the task definition
    (models, dt, seed, sample counts, network sizes, solver, …) to a string or digest."""
    return {"format": FORMAT, "version": VERSION, "task": task, "nx": nx, "nu": nu, "horizon": horizon,
            "fingerprint": dict(fingerprint or {})}


def save(obj: dict, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + f".{os.getpid()}.part")
    torch.save(obj, tmp)
    tmp.replace(path)


def load(path: Path, expected: dict) -> dict:
    """Load ``path`` (weights only) and check its header against ``expected`` (see :func:`header`).

    Raises :class:`DamagedCheckpoint` when the file cannot be read and :class:`CheckpointMismatch`
    (naming every part that differs) when it belongs to another task definition."""
    try:
        obj = torch.load(Path(path), weights_only=True)
    except Exception as exc:  # truncated zip, garbage bytes, a pickle that weights_only refuses
        raise DamagedCheckpoint(f"checkpoint {path}: cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from exc
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise DamagedCheckpoint(f"checkpoint {path}: expected a {FORMAT} file, got format {obj.get('format') if isinstance(obj, dict) else type(obj).__name__!r}")
    if obj.get("version") != VERSION:
        raise CheckpointMismatch(f"checkpoint {path}: expected format version {VERSION}, got version {obj.get('version')!r}")
    differ = [f"{key} = {obj.get(key)!r} (this loop: {expected[key]!r})" for key in ("task", "nx", "nu", "horizon")
              if obj.get(key) != expected[key]]
    theirs, ours = obj.get("fingerprint") or {}, expected.get("fingerprint") or {}
    differ += [f"{key}: {theirs.get(key, '(absent)')} (this loop: {ours.get(key, '(absent)')})"
               for key in sorted(set(theirs) | set(ours)) if theirs.get(key) != ours.get(key)]
    if differ:
        raise CheckpointMismatch(
            f"checkpoint {path}: made by another task definition; use another checkpoint_dir or task_name. "
            f"It differs in: {'; '.join(differ)}"
        )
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
