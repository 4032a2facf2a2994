"""Code generation of CasADi Functions to C, compiled with gcc and cached on disk.

The cache key is the SHA-256 of the serialised Function plus the compiler flags and the CasADi
version, so a library is rebuilt only when the expression graph (or toolchain) changes. Every cached
file carries the SHA-256 of its bytes (``<file>.sha256``), checked before it is loaded. The
libraries live in ``$CROCAS_CODEGEN_CACHE`` if set, else in ``codegen/`` under :func:`cache_root`
(``$CROCAS_CACHE`` or ``~/.cache/crocas``), which other crocas caches share.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import logging
import os
import re
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Sequence

import casadi as ca

from ...cache import cache_root, folder_from_env, record_digest, remove_stale_parts, verified, writable_folder, writer_tag

log = logging.getLogger(__name__)

#: gcc flags for CasADi-generated code (straight-line SX code of tens of thousands of statements): -O1
#: plus the four -O2 options that matter for its run time. Full -O2 runs the kernels slightly faster but
#: spends far longer compiling them (register allocation over one huge basic block); -O1 alone runs them
#: noticeably slower than -O2.
CFLAGS = ("-O1", "-fexpensive-optimizations", "-fstrict-aliasing", "-fpeephole2", "-fcaller-saves",
          "-march=native", "-fPIC", "-shared")
#: gcc flags for the kernels of models at a few nodes only (``compiled.RARE_NODES``): plain -O1, which compiles
#: a few times faster than :data:`CFLAGS` for kernels that run slower but at a few nodes of the horizon.
CFLAGS_LIGHT = ("-O1", "-march=native", "-fPIC", "-shared")
#: gcc flags for the hand-written C kernels (short loops that -O3 unrolls and vectorises).
CFLAGS_LOOPS = ("-O3", "-march=native", "-fPIC", "-shared")


_CHECKED: set[str] = set()   # cache folders checked (and swept of stale partial files) by this process


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand, checked writable; on its first use by a
    process, partial files left by writers that no longer run are removed: :func:`remove_stale_parts`)."""
    folder = folder_from_env("CROCAS_CODEGEN_CACHE", cache_root() / "codegen")
    if str(folder) not in _CHECKED:
        writable_folder(folder, "CROCAS_CODEGEN_CACHE" if "CROCAS_CODEGEN_CACHE" in os.environ else "CROCAS_CACHE")
        remove_stale_parts(folder)
        _CHECKED.add(str(folder))
    return folder


def common_subexpressions(fn: ca.Function) -> ca.Function:
    """``fn`` with its common subexpressions merged (CasADi's ``cse``), when it is an SX Function: the
    same values, bit for bit, from fewer instructions — expressions built term by term repeat
    themselves (the lower triangle of a symmetric Hessian scaled and summed like the upper one).
    Done when a kernel is generated; a cached one skips it."""
    if not fn.is_a("SXFunction"):
        return fn
    ins = fn.sx_in()
    return ca.Function(fn.name(), ins, fn.call(ins), fn.name_in(), fn.name_out(), {"cse": True})


def compile_function(fn: ca.Function, flags: tuple[str, ...] = CFLAGS) -> ca.Function:
    """Return ``fn`` as an external Function backed by generated, compiled C (cached).

    The library is verified against the SHA-256 recorded when it was written before it is loaded
    (a truncated ``.so`` would otherwise kill the process with SIGBUS); a damaged one is rebuilt.
    """
    name = fn.name()
    return ca.external(name, str(compiled_library(name, fn.serialize(), _generated(fn), flags)))


def _generated(fn: ca.Function, prefix: str | None = None):
    """``write(folder) -> source path`` of ``fn``'s generated C (common subexpressions merged);
    ``prefix`` names its helper symbols (CasADi's default ``f_`` otherwise)."""
    options = {"with_header": False} if prefix is None else {"with_header": False, "prefix": prefix}

    def write(folder: str) -> Path:
        cgen = ca.CodeGenerator(f"{fn.name()}.c", options)
        cgen.add(common_subexpressions(fn))
        return Path(cgen.generate(folder + os.sep))

    return write


def compile_object(fn: ca.Function, flags: tuple[str, ...] = CFLAGS, or_flags: Sequence[tuple[str, ...]] = ()) -> Path:
    """The generated code of ``fn`` compiled (cached) to an object file exporting ``fn.name()`` (CasADi's
    calling convention), for :func:`compile_source`'s ``objects``: a library made of several models'
    code then compiles one object per model, concurrently, and reuses each in other libraries."""
    name = fn.name()
    write = _generated(fn, prefix=f"{name}_")   # helper symbols prefixed by its name: objects link side by side
    as_object = lambda fl: tuple(f for f in fl if f != "-shared") + ("-c",)  # noqa: E731
    return compiled_library(name, fn.serialize(), write, as_object(flags), or_flags=[as_object(o) for o in or_flags])


def compile_source(source: str, name: str, flags: tuple[str, ...] = CFLAGS_LOOPS,
                   shape: Sequence[int] | None = None, objects: Sequence[Path] = ()) -> ca.Function:
    """A hand-written C source implementing CasADi's external-function API for ``name`` (e.g.
    :mod:`crocas.ocp.solvers.riccati_c`), compiled and cached like :func:`compile_function`.

    ``shape``: for a source whose input and output sizes are only known when it is loaded (a
    horizon length, say), the integers passed to its ``void <name>_set_shape(const long long *v,
    int n)`` right before CasADi loads it and reads the sizes (CasADi keeps its own copy of them,
    so one library serves Functions of different sizes). ``objects``: object files of
    :func:`compile_object` linked into the library (functions the source declares and calls)."""

    return load_library(source_library(source, name, flags, objects), name, shape)


def source_library(source: str, name: str, flags: tuple[str, ...] = CFLAGS_LOOPS, objects: Sequence[Path] = ()) -> Path:
    """The cached library compiled from the C ``source`` of ``name`` (compiled now if missing or damaged)."""

    def write(folder: str) -> Path:
        path = Path(folder) / f"{name}.c"
        path.write_text(source)
        return path

    return compiled_library(name, "source:" + source, write, flags, objects)


def load_library(lib: Path, name: str, shape: Sequence[int] | None = None) -> ca.Function:
    """The external Function ``name`` of the library ``lib``, its load-time sizes set to ``shape``
    (see :func:`compile_source`)."""
    if shape is None:
        return ca.external(name, str(lib))
    values = [int(v) for v in shape]
    with _LOADING:   # the sizes are process-wide state of the library until CasADi has read them
        handle = ctypes.CDLL(str(lib))
        setter = getattr(handle, f"{name}_set_shape")
        setter.argtypes, setter.restype = [ctypes.POINTER(ctypes.c_longlong), ctypes.c_int], None
        setter((ctypes.c_longlong * len(values))(*values), len(values))
        return ca.external(name, str(lib))


def external_api(name: str, inputs: Sequence[tuple[str, str, str]], outputs: Sequence[tuple[str, str, str]],
                 shape: Sequence[str] = (), sz_w: str = "0", sz_iw: str = "0", sz_arg: str | None = None,
                 sz_res: str | None = None) -> str:
    """CasADi's external-function API (C) for a hand-written ``name``: ``(name, rows, cols)`` of every
    dense input and output, the sizes being C expressions of the load-time ``shape`` variables
    (``casadi_int``; set by ``<name>_set_shape(v, n)`` from :func:`compile_source`'s ``shape``, 1
    until then) and of the source's own macros; ``sz_*`` are the work sizes (C expressions of the
    same). Each Function loaded from the library keeps the sizes it read; the source's evaluation
    must get the same values from its inputs."""
    fill = lambda buf, rows: "\n".join(  # noqa: E731 (dense: {nrow, ncol, 1})
        f"  {buf}[{i}][0] = {r}; {buf}[{i}][1] = {c}; {buf}[{i}][2] = 1;" for i, (_, r, c) in enumerate(rows))
    names = lambda rows: ", ".join(f'"{n}"' for n, _, _ in rows)  # noqa: E731
    ni, no = len(inputs), len(outputs)
    declare = "".join(f"static casadi_int shape_{v} = 1;\n" for v in shape)
    local = "".join(f"  const casadi_int {v} = shape_{v}; (void) {v};\n" for v in shape)
    setter = "".join(f"  if (n > {i} && v[{i}] >= 0) shape_{v} = v[{i}];\n" for i, v in enumerate(shape))
    return f"""
{declare}static casadi_int sp_in[{ni}][3], sp_out[{no}][3];
static const char* names_in[{ni}] = {{{names(inputs)}}};
static const char* names_out[{no}] = {{{names(outputs)}}};
static void fill_sparsity(void) {{
{local}{fill("sp_in", inputs)}
{fill("sp_out", outputs)}
}}
EXPORT void {name}_set_shape(const long long *v, int n) {{
{setter}}}
{_api_stubs(name, ni, no)}
EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{ fill_sparsity(); return (i >= 0 && i < {ni}) ? sp_in[i] : 0; }}
EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{ fill_sparsity(); return (i >= 0 && i < {no}) ? sp_out[i] : 0; }}
EXPORT int {name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {{
{local}  if (sz_arg) *sz_arg = {sz_arg or ni};
  if (sz_res) *sz_res = {sz_res or no};
  if (sz_iw) *sz_iw = {sz_iw};
  if (sz_w) *sz_w = {sz_w};
  return 0;
}}
"""


def _api_stubs(name: str, ni: int, no: int) -> str:
    """The memory, reference-count, count and name entries of CasADi's external-function API for a
    source with ``ni`` inputs and ``no`` outputs named by its ``names_in`` / ``names_out`` arrays."""
    return f"""EXPORT int {name}_checkout(void) {{ return 0; }}
EXPORT void {name}_release(int mem) {{}}
EXPORT void {name}_incref(void) {{}}
EXPORT void {name}_decref(void) {{}}
EXPORT casadi_int {name}_n_in(void) {{ return {ni}; }}
EXPORT casadi_int {name}_n_out(void) {{ return {no}; }}
EXPORT casadi_real {name}_default_in(casadi_int i) {{ return 0; }}
EXPORT const char* {name}_name_in(casadi_int i) {{ return (i >= 0 && i < {ni}) ? names_in[i] : 0; }}
EXPORT const char* {name}_name_out(casadi_int i) {{ return (i >= 0 && i < {no}) ? names_out[i] : 0; }}"""


def with_fixed_inputs(fn: ca.Function, fixed: dict, name: str | None = None) -> ca.Function:
    """``fn`` with the inputs named in ``fixed`` set to those values: a Function of its other inputs,
    with all of its outputs (names kept; e.g. a size-generic library's ``T``)."""
    names = [fn.name_in(i) for i in range(fn.n_in()) if fn.name_in(i) not in fixed]
    ins = {n: ca.MX.sym(n, fn.sparsity_in(n)) for n in names}
    out = fn.call({**ins, **fixed})
    outs = fn.name_out()
    return ca.Function(name or fn.name(), [ins[n] for n in names], [out[n] for n in outs], names, outs)


#: How crocas generates code from a Function (part of every cache key: a change here rebuilds the libraries).
_GENERATION = "cse"

#: Serialises the loads of size-generic libraries (:func:`compile_source` with ``shape``).
_LOADING = threading.Lock()


def _library_path(name: str, identity: str, flags: tuple[str, ...]) -> Path:
    key = hashlib.sha256(identity.encode() + " ".join(flags).encode() + ca.__version__.encode()
                         + _GENERATION.encode()).hexdigest()[:24]
    return cache_dir() / f"{name}_{key}{'.o' if '-c' in flags else '.so'}"


def compiled_library(name: str, identity: str, write, flags: tuple[str, ...], objects: Sequence[Path] = (),
                     or_flags: Sequence[tuple[str, ...]] = ()) -> Path:
    """The cached library of ``name`` keyed by ``identity`` (what determines its code), written by
    ``write(folder) -> source path`` and compiled with gcc (linked with the cached ``objects``, whose
    names carry their own keys) when missing or damaged; returns its path. With ``-c`` in ``flags``
    the result is an object file (``.o``) for a later link instead. ``or_flags``: other flags whose
    cached library serves as well (used rather than compiling anew)."""
    objects = [Path(o) for o in objects]
    identity += "".join(f" object:{o.name}" for o in objects)
    lib = _library_path(name, identity, flags)
    suffix = lib.suffix
    if not lib.exists():
        for other in (_library_path(name, identity, fl) for fl in or_flags):
            if verified(other, "kernel"):
                return other
    if not verified(lib, "kernel"):
        # one line while the first compilation of this kernel runs (later uses load it from the cache)
        sys.stderr.write(f"crocas: compiling {name} to C once (cached in {lib.parent}; codegen=False skips it)\n")
        sys.stderr.flush()
        part = lib.with_suffix(f"{suffix}.{writer_tag()}.part")
        try:
            with tempfile.TemporaryDirectory() as tmp:
                src = write(tmp)
                cmd = ["gcc", *flags, str(src), *map(str, objects), "-o", str(part)] + ([] if suffix == ".o" else ["-lm"])
                res = subprocess.run(cmd, capture_output=True, text=True)
                if res.returncode != 0:
                    if "No space left on device" in res.stderr:
                        raise OSError(errno.ENOSPC, "No space left on device", str(lib.parent))
                    raise RuntimeError(f"gcc failed compiling {name}: {res.stderr[-2000:]}")
                record_digest(part)
                Path(str(part) + ".sha256").replace(Path(str(lib) + ".sha256"))
                part.replace(lib)  # atomic: concurrent processes never load a half-written library
        except OSError as exc:
            if exc.errno not in (errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EDQUOT):
                raise
            raise ValueError(
                f"codegen: compiling {name} into {str(lib.parent)!r} failed: "
                f"{'the disk is full' if exc.errno in (errno.ENOSPC, errno.EDQUOT) else exc.strerror}; free some space or set "
                "CROCAS_CACHE to another directory, or solve with codegen=False (nothing is compiled then)"
            ) from exc
        finally:
            for leftover in (part, Path(str(part) + ".sha256")):
                leftover.unlink(missing_ok=True)
    return lib


def template(name: str) -> str:
    """The C template ``name`` shipped beside this module (``batch.c``, ``rollout.c``, ``riccati.c``, …): real
    C files whose ``@NAME@`` placeholders the caller substitutes (sizes, symbol names)."""
    return (Path(__file__).resolve().parent / name).read_text()


def fill(source: str, values: dict) -> str:
    """``source`` with every ``@KEY@`` replaced by ``values[KEY]``; a placeholder left unfilled is an error."""
    for key, value in values.items():
        source = source.replace(f"@{key}@", str(value))
    left = sorted(set(re.findall(r"@([A-Z_]+)@", source)))
    if left:
        raise ValueError(f"C template: placeholders {left} were not filled")
    return source


_BATCH = template("batch.c")


def dense_outputs(fn: ca.Function) -> ca.Function:
    """``fn`` with every output densified (``fn`` itself if they all are dense)."""
    if all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out())):
        return fn
    ins = fn.sx_in() if fn.is_a("SXFunction") else fn.mx_in()
    return ca.Function(fn.name(), ins, [ca.densify(o) for o in fn.call(ins)], fn.name_in(), fn.name_out())


def compile_batched(fn: ca.Function, flags: tuple[str, ...] = CFLAGS, or_flags: Sequence[tuple[str, ...]] = ()):
    """``fn`` compiled (cached) with a loop over nodes: returns ``batched(n, threads=1, raw=False)``,
    the Function of ``n`` column blocks that ``fn.map(n)`` is (outputs densified), from one library
    for every ``n``. The loop calls the generated code directly (CasADi's ``map`` of an external
    has a fixed cost per node larger than a small model's derivatives), on ``threads`` OpenMP threads if
    asked (a thread pool that persists between calls). ``raw=True``: the library's own Function,
    whose last two inputs ``n`` and ``threads`` the caller sets; ``or_flags`` as for :func:`compiled_library`.
    The library is compiled by this call
    (several calls on a thread pool run one gcc each); ``batched`` only loads it."""
    fn = dense_outputs(fn)
    name = f"{fn.name()}_batch"

    def write(folder: str) -> Path:
        node = common_subexpressions(fn)
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(node)
        values = {"FN": node.name(), "NAME": name, "NIN": node.n_in(), "NOUT": node.n_out(), "NODE_ARG": node.sz_arg(),
                  "NODE_RES": node.sz_res(), "NODE_IW": max(node.sz_iw(), 1), "NODE_W": max(node.sz_w(), 1),
                  "NAMES_IN": ", ".join(f'"{node.name_in(i)}"' for i in range(node.n_in())),
                  "NAMES_OUT": ", ".join(f'"{node.name_out(i)}"' for i in range(node.n_out()))}
        values["STUBS"] = _api_stubs(name, node.n_in() + 2, node.n_out())
        path = Path(folder) / f"{name}.c"
        path.write_text(gen.dump() + fill(_BATCH, values))
        return path

    # compiled here (callers run this in threads); code generated only when it is not cached
    lib = compiled_library(name, "batched:" + _BATCH + fn.serialize(), write, flags + ("-fopenmp",),
                           or_flags=[o + ("-fopenmp",) for o in or_flags])

    def batched(n: int, threads: int = 1, raw: bool = False) -> ca.Function:
        ext = load_library(lib, name, shape=[n, threads])
        return ext if raw else with_fixed_inputs(ext, {"n": n, "threads": threads}, fn.name())

    return batched
