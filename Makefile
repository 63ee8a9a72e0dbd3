# gaitsync — set-up, build, tests, demo. Every target works on a fresh clone.
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup build test demo bench clean codec test-socketcan-vm fuzz wheel test-hil-vm

setup: $(STAMP)

$(STAMP): pyproject.toml setup.py
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip "setuptools>=77" wheel
	$(VPY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Rebuild the C extension in place after editing csrc/ (setup does it once).
build: setup
	$(VPY) setup.py --quiet build_ext --inplace

# The wheel a controller PC installs (README: "Install on a controller PC"), in dist/.
wheel: setup
	rm -f dist/gaitsync-*.whl
	$(VPY) -m pip wheel --quiet --no-deps --no-build-isolation -w dist .

# Regenerate the C codec from the DBC (the one command; tests/bus/test_codec.py
# checks that the committed files are what it produces).
codec: setup
	$(VENV)/bin/cantools generate_c_source --database-name gs_orthosis -o csrc config/orthosis.dbc

# Foxglove's own MCAP and ROS 2 CDR readers (npm, pinned by package-lock.json) for
# tests/foxglove; a machine without Node.js or the registry skips that test, by name.
FOXGLOVE_MODULES := tests/foxglove/node_modules/.package-lock.json
$(FOXGLOVE_MODULES): tests/foxglove/package-lock.json
	-command -v npm >/dev/null && npm ci --prefix tests/foxglove --no-audit --no-fund --silent

test: build $(FOXGLOVE_MODULES)
	$(VPY) -m pytest -q

# The SocketCAN test classes (C checks and the Python cross-process class) run on
# bookworm's kernel in QEMU, over a read-only 9p share of this machine (slow under
# TCG: ~2 min 10 s). `make test` already runs the C checks in the VM.
test-socketcan-vm: build
	bash tests/vm/prepare-can-vm.sh
	bash tests/vm/run-can-vm.sh --host-root --timeout 900 $(VPY) -m pytest -q -p no:cacheprovider \
	    tests/bus/test_socketcan_vm.py::TestFramePathNative \
	    tests/bus/test_socketcan_vm.py::TestFramePathSocketCAN

# The daemon as users run it (tests/vm/README.md, "The HIL guest"): a Debian bookworm
# controller PC built from Debian's packages (cached in .cache/hil-vm), booted with
# systemd on bookworm's kernel under QEMU TCG (two vCPUs, ~3 min here with the image
# cached, +1.5 min to build it), gaitsync
# installed by the README's commands from `make wheel`, the tests in tests/vm/hil and
# the integration classes on vcan0. Ends with pytest's summary line; skips (exit 0,
# one line why) only where QEMU or the Debian packages cannot be installed.
test-hil-vm: wheel
	@bash tests/vm/prepare-hil-vm.sh $(VPY); rc=$$?; \
	if [ $$rc -eq 3 ]; then echo "make test-hil-vm: skipped: QEMU or the Debian packages cannot be installed here (prepare-hil-vm.sh said why above)"; exit 0; fi; \
	[ $$rc -eq 0 ] || exit $$rc; \
	bash tests/vm/run-hil-vm.sh --timeout 1800

# Fuzz longer than the suite does: each libFuzzer harness of csrc/fuzz for FUZZ_SECONDS
# (corpora kept in .cache/fuzz/TARGET), then the Python harnesses of tests/fuzz with
# FUZZ_EXAMPLES examples each (the hub's member input, the control socket, the config
# loader and config check, the log tools' MCAP input; hypothesis keeps what it finds in
# .hypothesis/). Prints how long each ran.
FUZZ_SECONDS ?= 300
FUZZ_EXAMPLES ?= 20000
FUZZ_TARGETS := protocol_decode hub_datagram mcap_scan
fuzz: build
	@for t in $(FUZZ_TARGETS); do \
	    $(VPY) csrc/fuzz/make_seeds.py .cache/fuzz/seeds-$$t $$t || exit 1; \
	    bash csrc/fuzz/run-fuzz.sh --target $$t --seconds $(FUZZ_SECONDS) --out .cache/fuzz/$$t \
	        .cache/fuzz/seeds-$$t > .cache/fuzz/$$t.log 2>&1; rc=$$?; \
	    grep -E "^(run-fuzz:|Done )" .cache/fuzz/$$t.log; \
	    if [ $$rc -ne 0 ]; then tail -30 .cache/fuzz/$$t.log; \
	        echo "make fuzz: $$t found a problem (.cache/fuzz/$$t/crash-*)"; exit 1; fi; \
	done
	GS_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(VPY) -m pytest -q -p no:cacheprovider --durations=0 \
	    -o timeout=0 tests/fuzz/test_fuzz_hub.py tests/fuzz/test_fuzz_ctl.py \
	    tests/fuzz/test_fuzz_config.py tests/fuzz/test_fuzz_mcap.py

demo: build
	$(VENV)/bin/gaitsync demo --out demo-out

bench: build
	$(VENV)/bin/gaitsync bench estimator
	$(VENV)/bin/gaitsync bench accuracy

clean:
	rm -rf build $(VENV) daemon/_core*.so daemon/_core.c daemon/_core.o *.egg-info
