"""The Pinocchio–CasADi bridge: Pinocchio's algorithms instantiated on ``casadi::SX``.

A small C++ program (sources beside this file) is compiled once against the headers of the
installed ``pin`` and ``casadi`` wheels and linked only to ``libcasadi`` (no Pinocchio library, no
Pinocchio serialisation). It reads a plain-text description of a kinematic tree, rebuilds the
``pinocchio::Model``, runs the templated algorithms on SX symbols and saves the resulting
``casadi.Function``s, which Python loads with ``casadi.Function.load``.

Two disk caches (``$CROCAS_CACHE`` or ``~/.cache/crocas``):

- ``bridge/<key>/crocas_bridge``: the program, keyed by (casadi version, pin version, source hash).
  Building it takes a few minutes and ~4 GB of RAM per compiler job, once per version pair.
- ``robots/<key>/*.casadi``: the Functions of one model, keyed by the description and the program.

The ``pinocchio.casadi`` Python module of conda builds is not used: the PyPI wheels do not ship it
and there is no conda environment here to test such a backend against.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import subprocess
import sysconfig
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from ....ocp.cache import cache_root, record_digest, verified, writable_folder

log = logging.getLogger(__name__)

SOURCES = ("main.cpp", "dynamics.cpp", "derivatives.cpp", "kinematics.cpp")
#: The order they are compiled in, the longest first (two jobs: ~240 + 80 s and ~225 + 30 s at -O0, not 240 + 80 after 30).
BUILD_ORDER = ("dynamics.cpp", "derivatives.cpp", "kinematics.cpp", "main.cpp")
HEADERS = ("bridge.hpp",)
#: The Functions loaded from the program's output. It also writes ``integrate``/``difference``, which are
#: not used: Pinocchio's SX Lie-group branches give wrong derivatives (see ``models/liegroups.py``).
FUNCTIONS = (
    "aba", "rnea", "crba", "minverse", "gravity", "aba_derivatives", "rnea_derivatives", "joint_kinematics",
    "joint_acceleration",
)
DEFINES = (
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
)
# The program only builds expression graphs once per robot: no optimisation needed.
CXXFLAGS = ("-std=c++17", "-O0", "-w")

JOINT_CODES = {
    "JointModelRX": "RX", "JointModelRY": "RY", "JointModelRZ": "RZ", "JointModelRevoluteUnaligned": "RUA",
    "JointModelRUBX": "RUBX", "JointModelRUBY": "RUBY", "JointModelRUBZ": "RUBZ",
    "JointModelRevoluteUnboundedUnaligned": "RUBUA", "JointModelPX": "PX", "JointModelPY": "PY", "JointModelPZ": "PZ",
    "JointModelPrismaticUnaligned": "PUA", "JointModelFreeFlyer": "FF", "JointModelSpherical": "SPH",
    "JointModelPlanar": "PLANAR",
}


def _pin_version() -> str:
    import pinocchio

    return pinocchio.__version__


def _source_dir() -> Path:
    return Path(__file__).resolve().parent


def _source_hash() -> str:
    h = hashlib.sha256()
    for name in SOURCES + HEADERS:
        h.update((_source_dir() / name).read_bytes())
    return h.hexdigest()[:16]


def _include_dirs() -> list[Path]:
    casadi_dir = Path(ca.__file__).resolve().parent
    purelib = Path(sysconfig.get_paths()["purelib"])
    cmeel = purelib / "cmeel.prefix"
    return [cmeel / "include", casadi_dir / "include", casadi_dir / "include" / "eigen3"]


def executable_path() -> Path:
    key = hashlib.sha256(f"{ca.__version__}|{_pin_version()}|{_source_hash()}".encode()).hexdigest()[:16]
    return cache_root() / "bridge" / f"casadi{ca.__version__}-pin{_pin_version()}-{key}" / "crocas_bridge"


def build_executable(jobs: int = 2) -> Path:
    """Compile the bridge program if it is not cached yet; return its path.

    Safe against concurrent callers (a file lock serialises builds of the same key).
    """
    exe = executable_path()
    if exe.exists() and verified(exe, "bridge program"):
        return exe
    writable_folder(exe.parent, "CROCAS_CACHE")
    with open(exe.parent / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if verified(exe, "bridge program"):
            return exe
        casadi_dir = Path(ca.__file__).resolve().parent
        missing = [str(d) for d in _include_dirs() if not d.is_dir()]
        if missing:
            raise RuntimeError(f"bridge build: header folders not found: {missing} (are casadi and pin installed?)")
        log.warning(
            "crocas: building the Pinocchio-CasADi bridge for casadi %s / pin %s (once, a few minutes) into %s",
            ca.__version__, _pin_version(), exe.parent,
        )
        t0 = time.perf_counter()
        incs = [f"-I{d}" for d in _include_dirs()]
        with tempfile.TemporaryDirectory(dir=exe.parent) as tmp:
            def compile_one(src: str) -> Path:
                obj = Path(tmp) / (src + ".o")
                cmd = ["g++", *CXXFLAGS, "-fPIC", *DEFINES, *incs, "-c", str(_source_dir() / src), "-o", str(obj)]
                res = subprocess.run(cmd, capture_output=True, text=True)
                if res.returncode != 0:
                    raise RuntimeError(f"bridge build: compiling {src} failed:\n{res.stderr[-4000:]}")
                return obj

            with ThreadPoolExecutor(max_workers=jobs) as pool, tqdm(total=len(SOURCES), desc="crocas bridge", unit="file") as bar:
                futures = {pool.submit(compile_one, src): src for src in sorted(SOURCES, key=BUILD_ORDER.index)}
                for fut in as_completed(futures):
                    bar.set_postfix_str(futures[fut])
                    bar.update()
                objs = [fut.result() for fut in futures]
            soname = sorted(p.name for p in casadi_dir.glob("libcasadi.so.*"))[0]
            part = Path(tmp) / "crocas_bridge"
            cmd = ["g++", *map(str, objs), "-o", str(part), f"-L{casadi_dir}", f"-l:{soname}", f"-Wl,-rpath,{casadi_dir}"]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"bridge build: linking failed:\n{res.stderr[-4000:]}")
            record_digest(part)
            Path(str(part) + ".sha256").replace(Path(str(exe) + ".sha256"))
            part.replace(exe)
        seconds = time.perf_counter() - t0
        (exe.parent / "build.json").write_text(json.dumps({"seconds": seconds, "jobs": jobs, "cxxflags": CXXFLAGS}))
        log.warning("crocas: bridge built in %.0f s", seconds)
    return exe


def describe(model) -> str:
    """The plain-text description of a ``pinocchio.Model`` read by the bridge program."""
    lines = ["crocas-model 1", "gravity " + " ".join(repr(float(g)) for g in model.gravity.linear), f"joints {model.njoints - 1}"]
    for i in range(1, model.njoints):
        joint = model.joints[i]
        short = joint.shortname()
        if short not in JOINT_CODES:
            raise ValueError(
                f"model: joint {model.names[i]!r} has type {short}, expected one of {sorted(JOINT_CODES)}"
            )
        axis = np.zeros(3)
        if short in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned", "JointModelRevoluteUnboundedUnaligned"):
            axis = np.asarray(joint.extract().axis, dtype=float)
        M, Y = model.jointPlacements[i], model.inertias[i]
        nums = [*axis, *M.rotation.reshape(-1), *M.translation, Y.mass, *Y.lever, *Y.inertia.reshape(-1)]
        lines.append(f"{JOINT_CODES[short]} {model.parents[i]} " + " ".join(repr(float(v)) for v in nums))
    lines.append("armature " + " ".join(repr(float(a)) for a in model.armature))
    return "\n".join(lines) + "\n"


def functions(model) -> dict[str, ca.Function]:
    """The bridge's Functions for ``model`` (see :data:`FUNCTIONS`), from the cache when possible."""
    text = describe(model)
    exe = build_executable()
    key = hashlib.sha256((text + str(exe)).encode()).hexdigest()[:24]
    folder = cache_root() / "robots" / key
    # every file is checked against the digest recorded when it was written (a damaged or
    # truncated one is removed with a warning by verified()) and the set is rebuilt if any fails
    present = [n for n in FUNCTIONS if (folder / f"{n}.casadi").exists()]
    checks = {n: verified(folder / f"{n}.casadi", "robot expression", warn=False) for n in FUNCTIONS}
    if not all(checks.values()):
        damaged = [n for n in present if not checks[n]]
        if damaged:
            log.warning("crocas: cached robot expressions %s in %s are damaged or incomplete; rebuilding them", damaged, folder)
        writable_folder(folder, "CROCAS_CACHE")
        with tempfile.TemporaryDirectory(dir=folder.parent) as tmp:
            (Path(tmp) / "model.txt").write_text(text)
            res = subprocess.run([str(exe), str(Path(tmp) / "model.txt"), tmp], capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"bridge: building the expressions failed: {res.stderr.strip()}")
            for n in FUNCTIONS:
                record_digest(Path(tmp) / f"{n}.casadi")
                Path(tmp, f"{n}.casadi.sha256").replace(folder / f"{n}.casadi.sha256")
                (Path(tmp) / f"{n}.casadi").replace(folder / f"{n}.casadi")
    return {n: ca.Function.load(str(folder / f"{n}.casadi")) for n in FUNCTIONS}
