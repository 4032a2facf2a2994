"""Test-session settings: the suite checks what users run.

Solvers compile their kernels by default (``SolverOptions.codegen=None``), and so does the suite: nothing
here turns code generation off, so every test that builds a solver without saying otherwise runs the
compiled backend. The Crocoddyl and closed-form oracle tests take the ``codegen`` fixture and run on
both backends (compiled, then interpreted). Compiled libraries go to the one cache of the session —
crocas' own on-disk cache (``$CROCAS_CACHE`` or ``~/.cache/crocas``), keyed by each kernel's graph — so
a kernel is compiled once per machine, whichever test needs it first; the tests of the cache itself
use folders of their own.
"""

import os

import pytest

# Two pytest workers share the two cores: a torch training in one of them on two intra-op threads
# oversubscribes the machine (3x slower than on one thread here). One thread per worker (read by torch
# when it is first imported; crocas' own OpenMP kernels take their thread count explicitly).
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(params=[True, False], ids=["compiled", "interpreted"])
def codegen(request) -> bool:
    """The solver backend of a test: ``True`` the compiled kernels (the default), ``False`` the interpreted ones."""
    return request.param


#: The longest test files (minutes from an empty kernel cache), scheduled first: ``--dist loadfile`` hands
#: files to the two workers in collection order, and a long file started last keeps one worker busy
#: while the other idles.
LONGEST_FIRST = ("test_tutorials.py", "test_gaits.py", "conformance/test_crocoddyl_examples.py", "test_learned_terminal.py",
                 "test_examples.py", "conformance/test_random_starts.py", "test_constraints.py", "test_contacts.py")


def pytest_collection_modifyitems(items):
    def rank(item):
        path = item.nodeid.split("::")[0].removeprefix("tests/")
        return LONGEST_FIRST.index(path) if path in LONGEST_FIRST else len(LONGEST_FIRST)
    items.sort(key=rank)   # stable: the order within a file, and of the other files, is kept
