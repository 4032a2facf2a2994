# Set-up lives here: `make demo` and `make test` each create .venv and install into it.
# Stamp files keyed on the dependency files keep a second run fast (no re-install, no rebuild).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
BRIDGE := $(VENV)/.bridge

.PHONY: demo test conformance docs bench bench-learning browser clean

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade "pip>=23" "setuptools>=64" wheel
	$(PY) -m pip install -c constraints.txt -e ".[test]"
	touch $(STAMP)

# The Pinocchio-CasADi bridge is compiled once per (casadi, pin, source) into ~/.cache/crocas
# (a few minutes the first time); later runs find it cached.
$(BRIDGE): $(STAMP) $(wildcard models/multibody/bridge/*.cpp models/multibody/bridge/*.hpp)
	$(PY) -m crocas.models.multibody.bridge
	touch $(BRIDGE)

# Headless Chromium for the viewer test (Debian packages; needs root or sudo the first time).
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	  { SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); $$SUDO apt-get update -qq && \
	    $$SUDO apt-get install -y -qq chromium chromium-driver; }

demo: $(BRIDGE)
	MPLBACKEND=Agg $(PY) examples/arm_reaching.py --out out/arm --no-viewer

# Two pytest workers (one per core; a test file runs in one worker): compiling kernels and solving overlap.
test: $(BRIDGE) browser
	MPLBACKEND=Agg $(PY) -m pytest -q -n 2 --dist loadfile tests

# The whole conformance sweep against Crocoddyl (make test runs a seeded subset of it): 100 Panda
# starts and 50 for each other arm, every robot of example-robot-data, every gait and humanoid_taichi.py
# on both backends in pytest, then the table of benchmarks/robustness.py (T = 200). About 30 + 20 min on 2 cores.
conformance: $(BRIDGE)
	CROCAS_CONFORMANCE=full MPLBACKEND=Agg $(PY) -m pytest -q tests/conformance tests/test_gaits.py
	MPLBACKEND=Agg $(PY) benchmarks/robustness.py

# The documentation (docs/): the guide, the tutorials and the API reference from the docstrings; warnings are
# errors. Open docs/_build/html/index.html.
docs: $(BRIDGE)
	$(PY) -m sphinx -W --keep-going -b html -q docs docs/_build/html

bench: $(BRIDGE)
	MPLBACKEND=Agg $(PY) benchmarks/small_problems.py
	MPLBACKEND=Agg $(PY) benchmarks/arm_vs_crocoddyl.py
	MPLBACKEND=Agg $(PY) benchmarks/mpc_vs_crocoddyl.py
	MPLBACKEND=Agg $(PY) benchmarks/box_vs_crocoddyl.py

# The learning benchmarks take up to about an hour each on 2 cores (moto_swingup ~30 min, dpvp_horizon
# ~1.5 h); their training checkpoints and resumes.
bench-learning: $(BRIDGE)
	MPLBACKEND=Agg $(PY) benchmarks/dpvp_unicycle.py
	MPLBACKEND=Agg $(PY) benchmarks/dpvp_arm.py --iterations 8
	MPLBACKEND=Agg $(PY) benchmarks/dpvp_horizon.py
	MPLBACKEND=Agg $(PY) benchmarks/dpvp_throughput.py
	MPLBACKEND=Agg $(PY) benchmarks/moto_swingup.py --quad --ablations

clean:
	rm -rf $(VENV) out docs/_build
