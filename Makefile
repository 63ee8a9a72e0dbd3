# gaitsync — set-up, build, tests, demo. Every target works on a fresh clone.
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup build test demo bench clean codec

setup: $(STAMP)

$(STAMP): pyproject.toml setup.py
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip "setuptools>=77" wheel
	$(VPY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Rebuild the C extension in place after editing csrc/ (setup does it once).
build: setup
	$(VPY) setup.py --quiet build_ext --inplace

# Regenerate the C codec from the DBC (the one command; tests/bus/test_codegen.py
# checks that the committed files are what it produces).
codec: setup
	$(VENV)/bin/cantools generate_c_source --database-name gs_orthosis -o csrc config/orthosis.dbc

test: build
	$(VPY) -m pytest -q

demo: build
	$(VENV)/bin/gaitsync demo --out demo-out

bench: build
	$(VENV)/bin/gaitsync bench estimator
	$(VENV)/bin/gaitsync bench accuracy

clean:
	rm -rf build $(VENV) daemon/_core*.so daemon/_core.c daemon/_core.o *.egg-info
