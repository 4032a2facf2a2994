# Set-up lives here: `make demo` and `make test` each create .venv and install into it.
# A stamp file keyed on the dependency files keeps a second run fast (no re-install).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade "pip>=23" "setuptools>=64" wheel
	$(PY) -m pip install -c constraints.txt -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(PY) examples/cartpole_swingup.py --out out/cartpole

test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -q tests

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/small_problems.py

clean:
	rm -rf $(VENV) out
