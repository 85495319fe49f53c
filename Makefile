# mower-ctl: make sim | make test | make bench | make lint
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: sim test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,plot]'
	touch $(STAMP)

sim: $(STAMP)
	mkdir -p out
	$(VENV)/bin/mower-ctl --sim --plot out/sim.png --summary-json out/sim.json
	$(VENV)/bin/mower-ctl plan --paper --plot-dir out/plots > out/plan.txt && echo "planner tables: out/plan.txt, figures: out/plots/"

lint: $(STAMP)
	$(VENV)/bin/ruff check mower_base mower_ctl drivers sim_hw tests bench
	$(VENV)/bin/lint-imports

# the lockstep and pure tests on both cores, then the wall-clock ones alone (tests/conftest.py).
# Bytecode (and pytest's rewritten test modules) is cached under the venv even where the
# environment sets PYTHONDONTWRITEBYTECODE: without it every pytest worker and every
# `python -m mower_ctl.cli` a test starts compiles everything again (collection: 9 s, not 3 s).
# loadgroup: tests that share one simulation (pytest.mark.xdist_group) run on one worker.
TEST_ENV := PYTHONDONTWRITEBYTECODE= PYTHONPYCACHEPREFIX=$(abspath $(VENV))/pycache
test: lint
	$(TEST_ENV) $(PY) -m pytest -q -n 2 --dist loadgroup -m 'not hil and not realtime'
	$(TEST_ENV) $(PY) -m pytest -q -m 'realtime and not hil'

$(VENV)/.bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[bench]'
	touch $@

bench: $(VENV)/.bench
	for f in bench/bench_*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache

# ---- deployment on the vehicle (docs/deploy.md); the work is in systemd/install.sh ----
# make install [PREFIX=/opt/mower-ctl] [DESTDIR=/path/to/staging] [INSTALL_PYTHON=/usr/bin/python3]
PREFIX ?= /opt/mower-ctl
DESTDIR ?=
INSTALL_PYTHON ?= $(shell test -x /usr/bin/python3 && echo /usr/bin/python3 || command -v python3)

.PHONY: install uninstall deploy-test-deps

install:
	PREFIX='$(PREFIX)' DESTDIR='$(DESTDIR)' PYTHON='$(INSTALL_PYTHON)' sh systemd/install.sh install

uninstall:
	PREFIX='$(PREFIX)' DESTDIR='$(DESTDIR)' sh systemd/install.sh uninstall

# Debian packages that let the deployment tests run fully (without them those parts skip):
# systemd-nspawn boots the installed unit under systemd in a container; shellcheck lints install.sh.
deploy-test-deps:
	apt-get install -y --no-install-recommends systemd-container shellcheck

# Hardware-in-loop: mower-sim + mower-ctl on vcan0 (tests/hil). Directly where the kernel has
# vcan (root); else in a throwaway qemu VM (virtme-ng, no KVM needed). See README.
HIL_APT := qemu-system-x86 linux-image-amd64 can-utils busybox-static kmod
.PHONY: hil
hil: $(STAMP)
	@if [ -e /sys/class/net/vcan0 ] || modprobe vcan 2>/dev/null; then \
		command -v candump >/dev/null || apt-get install -y can-utils; \
		sh hil/run_suite.sh; \
	else \
		echo "make hil: no vcan in this kernel: running the suite in a VM"; \
		dpkg -s $(HIL_APT) >/dev/null 2>&1 || \
			(apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y $(HIL_APT)); \
		test -x $(VENV)/bin/vng || $(PY) -m pip install --quiet virtme-ng; \
		sh hil/run_in_vm.sh; \
	fi
