"""Code generation of CasADi Functions to C, compiled with gcc and cached on disk.

The cache key is the SHA-256 of the serialised Function plus the compiler flags and the CasADi
version, so a library is rebuilt only when the expression graph (or toolchain) changes. The
libraries live in ``$CROCAS_CODEGEN_CACHE`` if set, else in ``codegen/`` under :func:`cache_root`
(``$CROCAS_CACHE`` or ``~/.cache/crocas``), which other crocas caches share.
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

CFLAGS = ("-O3", "-march=native", "-fPIC", "-shared")


def cache_root() -> Path:
    """Root of crocas' on-disk caches: ``$CROCAS_CACHE`` or ``~/.cache/crocas``."""
    return Path(os.environ.get("CROCAS_CACHE", Path.home() / ".cache" / "crocas"))


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand)."""
    folder = Path(os.environ.get("CROCAS_CODEGEN_CACHE", cache_root() / "codegen"))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def compile_function(fn: ca.Function, flags: tuple[str, ...] = CFLAGS) -> ca.Function:
    """Return ``fn`` as an external Function backed by generated, compiled C (cached)."""
    key = hashlib.sha256(fn.serialize().encode() + " ".join(flags).encode() + ca.__version__.encode()).hexdigest()[:24]
    name = fn.name()
    lib = cache_dir() / f"{name}_{key}.so"
    if not lib.exists():
        log.info("compiling %s to C (%s)", name, lib.name)
        with tempfile.TemporaryDirectory() as tmp:
            cgen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            cgen.add(fn)
            src = Path(cgen.generate(tmp + os.sep))
            part = lib.with_suffix(f".so.{os.getpid()}.part")
            cmd = ["gcc", *flags, str(src), "-o", str(part), "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"gcc failed compiling {name}: {res.stderr[-2000:]}")
            part.replace(lib)  # atomic: concurrent processes never load a half-written library
    return ca.external(name, str(lib))


def compiled(fn: ca.Function, enabled: bool) -> ca.Function:
    """``compile_function(fn)`` when ``enabled``, else ``fn`` itself."""
    return compile_function(fn) if enabled else fn
