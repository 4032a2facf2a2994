"""Code generation of CasADi Functions to C, compiled with gcc and cached on disk.

The cache key is the SHA-256 of the serialised Function plus the compiler flags and the CasADi
version, so a library is rebuilt only when the expression graph (or toolchain) changes. Every cached
file carries the SHA-256 of its bytes (``<file>.sha256``), checked before it is loaded. The
libraries live in ``$CROCAS_CODEGEN_CACHE`` if set, else in ``codegen/`` under :func:`cache_root`
(``$CROCAS_CACHE`` or ``~/.cache/crocas``), which other crocas caches share.
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

#: gcc flags for CasADi-generated code (straight-line SX code: -O2 runs as fast as -O3 on the Panda's
#: derivative kernel, 2.87 vs 2.96 ms, and compiles in 12.5 s instead of 17 s; -O1 is 34 % slower).
CFLAGS = ("-O2", "-march=native", "-fPIC", "-shared")
#: gcc flags for the hand-written C kernels (loops that -O3 unrolls and vectorises; they compile in ~1 s).
CFLAGS_LOOPS = ("-O3", "-march=native", "-fPIC", "-shared")


def cache_root() -> Path:
    """Root of crocas' on-disk caches: ``$CROCAS_CACHE`` or ``~/.cache/crocas``."""
    return Path(os.environ.get("CROCAS_CACHE", Path.home() / ".cache" / "crocas"))


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand)."""
    folder = Path(os.environ.get("CROCAS_CODEGEN_CACHE", cache_root() / "codegen"))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def record_digest(path: Path) -> None:
    """Write ``path``'s digest beside it (``<path>.sha256``), atomically."""
    side = Path(str(path) + ".sha256")
    part = side.with_suffix(f".sha256.{os.getpid()}.part")
    part.write_text(file_digest(path))
    part.replace(side)


def verified(path: Path, what: str, adopt=None, warn: bool = True) -> bool:
    """True when ``path`` exists and matches the digest recorded at write time. A file that is
    missing its record or does not match it (truncated, overwritten, damaged) is removed with a
    one-line warning, so that the caller rebuilds it instead of loading it. ``adopt(path) -> bool``
    may vouch for a file written before digests were recorded (its digest is then recorded)."""
    path = Path(path)
    side = Path(str(path) + ".sha256")
    if not path.exists():
        return False
    if not side.exists() and adopt is not None and adopt(path):
        record_digest(path)
        return True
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


def compile_function(fn: ca.Function, flags: tuple[str, ...] = CFLAGS) -> ca.Function:
    """Return ``fn`` as an external Function backed by generated, compiled C (cached).

    The library is verified against the SHA-256 recorded when it was written before it is loaded
    (a truncated ``.so`` would otherwise kill the process with SIGBUS); a damaged one is rebuilt.
    """
    name = fn.name()

    def write(folder: str) -> Path:
        cgen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cgen.add(fn)
        return Path(cgen.generate(folder + os.sep))

    return _compiled_library(name, fn.serialize(), write, flags)


def compile_source(source: str, name: str, flags: tuple[str, ...] = CFLAGS_LOOPS) -> ca.Function:
    """A hand-written C source implementing CasADi's external-function API for ``name`` (e.g.
    :mod:`crocas.ocp.solvers.riccati_c`), compiled and cached like :func:`compile_function`."""

    def write(folder: str) -> Path:
        path = Path(folder) / f"{name}.c"
        path.write_text(source)
        return path

    return _compiled_library(name, "source:" + source, write, flags)


def _compiled_library(name: str, identity: str, write, flags: tuple[str, ...]) -> ca.Function:
    """The cached library of ``name`` keyed by ``identity`` (what determines its code), written by
    ``write(folder) -> source path`` and compiled with gcc when missing or damaged."""
    key = hashlib.sha256(identity.encode() + " ".join(flags).encode() + ca.__version__.encode()).hexdigest()[:24]
    lib = cache_dir() / f"{name}_{key}.so"
    if not verified(lib, "kernel"):
        # one line while the first compilation of this kernel runs (later uses load it from the cache)
        sys.stderr.write(f"crocas: compiling {name} to C, once for this OCP structure (cached in {lib.parent})\n")
        sys.stderr.flush()
        with tempfile.TemporaryDirectory() as tmp:
            src = write(tmp)
            part = lib.with_suffix(f".so.{os.getpid()}.part")
            cmd = ["gcc", *flags, str(src), "-o", str(part), "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"gcc failed compiling {name}: {res.stderr[-2000:]}")
            record_digest(part)
            Path(str(part) + ".sha256").replace(Path(str(lib) + ".sha256"))
            part.replace(lib)  # atomic: concurrent processes never load a half-written library
    return ca.external(name, str(lib))
