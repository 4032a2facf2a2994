"""crocas' on-disk caches: where they live, and how a cached file is written and trusted.

Every cached file (the bridge program, robot expression graphs, generated kernels) is written atomically
(a ``.part`` file renamed into place) with the SHA-256 of its bytes beside it (``<file>.sha256``), and is
checked against it before it is loaded: a damaged file, or one without its digest, is removed and rebuilt,
never loaded. The root is ``$CROCAS_CACHE`` or ``~/.cache/crocas``. A leaf module (standard library
only), shared by the code generator and the Pinocchio bridge.
"""

from __future__ import annotations

import errno
import hashlib
import logging
import os
import re
import threading
from pathlib import Path

log = logging.getLogger(__name__)


def folder_from_env(variable: str, default: Path) -> Path:
    """The folder named by the environment ``variable`` (``default`` when it is unset), refused with a
    ValueError naming the variable when it is set but empty (caches would land in the current
    directory) or names a file."""
    value = os.environ.get(variable)
    if value is None:
        return Path(default)
    if not value.strip():
        raise ValueError(f"{variable}: expected the path of a cache directory, got an empty string "
                         f"(unset it for the default {default})")
    folder = Path(value).expanduser()
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{variable}: expected a directory for crocas' caches, got {str(folder)!r}, which is a file")
    return folder


def cache_root() -> Path:
    """Root of crocas' on-disk caches: ``$CROCAS_CACHE`` or ``~/.cache/crocas``."""
    return folder_from_env("CROCAS_CACHE", Path.home() / ".cache" / "crocas")


def writable_folder(folder: Path, what: str) -> Path:
    """``folder`` created if needed and checked writable; a ValueError that says what to do otherwise
    (a read-only home, a full disk) instead of an OSError from deep inside gcc or a rename."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test.{writer_tag()}"
        probe.write_bytes(b"ok")
        probe.unlink()
    except OSError as exc:
        reason = "the disk is full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        raise ValueError(
            f"{what}: expected a writable directory, got {str(folder)!r} ({reason}); set CROCAS_CACHE to a "
            "writable directory, or solve with codegen=False (nothing is compiled then)"
        ) from exc
    return folder


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # another user's live process
        return True
    return True


_PART = re.compile(r"\.(\d+)-\d+\.part$")


def remove_stale_parts(folder: Path) -> int:
    """Remove the partial files (``*.<pid>-<thread>.part``) in ``folder`` whose writer process is no longer
    running (a compilation killed with SIGKILL, a full disk): another live process's are left alone.
    Logs one line saying how many were removed; returns that number."""
    removed = 0
    for path in folder.glob("*.part"):
        m = _PART.search(path.name)
        if m is None or _alive(int(m.group(1))):
            continue
        try:
            path.unlink()
            removed += 1
        except OSError:
            pass
    if removed:
        log.warning("crocas: removed %d partial file(s) left in %s by interrupted compilations", removed, folder)
    return removed


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def writer_tag() -> str:
    """Process and thread of this writer, for temporary file names (threads compile concurrently)."""
    return f"{os.getpid()}-{threading.get_ident()}"


def record_digest(path: Path) -> None:
    """Write ``path``'s digest beside it (``<path>.sha256``), atomically."""
    side = Path(str(path) + ".sha256")
    part = side.with_suffix(f".sha256.{writer_tag()}.part")
    part.write_text(file_digest(path))
    part.replace(side)


def verified(path: Path, what: str, warn: bool = True) -> bool:
    """True when ``path`` exists and matches the digest recorded at write time. A file that is
    missing its record or does not match it (truncated, overwritten, damaged — or written by an older
    crocas) is removed with a one-line warning, so that the caller rebuilds it instead of loading it:
    a file is never vouched for after the fact (a damaged one may still load and compute wrong values)."""
    path = Path(path)
    side = Path(str(path) + ".sha256")
    if not path.exists():
        return False
    try:
        ok = side.read_text().strip() == file_digest(path)
    except OSError:
        ok = False
    if not ok:
        if warn:
            why = ("does not match the digest recorded when it was written (damaged or incomplete)" if side.exists()
                   else "has no recorded digest (written by an older crocas, or interrupted)")
            log.warning("crocas: cached %s %s %s; rebuilding it", what, path, why)
        for p in (path, side):
            p.unlink(missing_ok=True)
    return ok
