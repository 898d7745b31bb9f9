# compliance-kit: `make demo` and `make test` set everything up from a fresh clone.
# Debian packages are installed when missing and we are root (CI is); a
# non-root machine without them gets a clear message from the tests that need them.

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Toolchains for the 8-bit cross-target checks, sanitizers, libFuzzer and static
# analysis; Chromium for the bench panel's end-to-end test (Playwright drives
# /usr/bin/chromium; it never downloads a browser of its own).
DEB_PACKAGES := gcc-avr avr-libc simavr libsimavr-dev sdcc sdcc-ucsim clang \
                libclang-rt-14-dev cppcheck chromium

.PHONY: demo test setup debs clean bench

# verify.precompile fills numba's cache once, one process per core, before the run: on a fresh clone the
# two pytest workers would otherwise compile the same kernels at the same time (14 min cold, 6 min warm).
# Its failure is reported and does not stop the run (`-`): the run then compiles what it left.
demo: setup
	-$(PY) -m verify.precompile
	$(VENV)/bin/compliance report --out report/

test: setup
	-$(PY) -m verify.precompile
	$(PY) -m pytest -n 2 --dist loadgroup -q

bench: setup
	$(VENV)/bin/compliance bench --json

setup: debs $(STAMP)

debs:
	@missing=""; for p in $(DEB_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "warning: missing Debian packages:$$missing (run as root to install them)"; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) report build golden/build .pytest_cache
