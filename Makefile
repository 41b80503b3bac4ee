# Two commands do everything: `make stimuli` (the main job) and `make test`.
# Both run `make setup` first, which is idempotent: it installs only what is missing.

PY      := .venv/bin/python
PIP     := .venv/bin/pip
APT_PKGS := libllvm19
CONFIG  ?= config/default.toml

.PHONY: setup stimuli test bench pilot clean

setup: .venv/.installed

# Re-run the install whenever the package metadata changes.
.venv/.installed: pyproject.toml
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "setup: installing Debian packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@[ -x $(PY) ] || python3 -m venv .venv
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -e '.[test]'
	@touch $@

stimuli: setup
	$(PY) -m stimuli.cli make --config $(CONFIG)

test: setup
	$(PY) -m pytest -q

# The analysis chain on simulated observers (analysis/pilot.py); prints where the report is.
pilot: setup
	$(PY) -m analysis.pilot --config $(CONFIG)

# Each benchmark prints time, peak memory and error beside a baseline run in the same process.
BENCHES := stats similarity substitution interp envlights fit compress

bench: setup
	@[ -d bench/.psignifit/psignifit ] || $(PIP) install -q --target bench/.psignifit --no-deps psignifit==4.3 \
	  || echo "bench: psignifit 4.3 not installed; bench/fit.py skips the comparison"
	@for b in $(BENCHES); do echo "== bench/$$b.py"; $(PY) bench/$$b.py || exit 1; done

clean:
	rm -rf out cache .pytest_cache
