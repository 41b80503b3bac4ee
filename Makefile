# Two commands do everything: `make stimuli` (the main job) and `make test`.
# Both run `make setup` first, which is idempotent: it installs only what is missing.

PY      := .venv/bin/python
PIP     := .venv/bin/pip
# libllvm19: Mitsuba's LLVM back-end. The rest is the PsychoPy session runner's: xvfb (the window
# tests' virtual display), libjack-jackd2-0 (ptb keyboard backend), libxcb-* (Qt start dialog),
# Mesa GL (pyglet's OpenGL without a GPU).
APT_PKGS := libllvm19 xvfb libjack-jackd2-0 libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libgl1-mesa-dri libglu1-mesa
CONFIG  ?= config/default.toml

.PHONY: setup stimuli test bench pilot clean session simulate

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

# One observer session (Section 6): `make session P=P01 S=1` (RESUME=1 continues an interrupted one).
# Without P and S the start dialog asks. EXP_CONFIG defaults to config/experiment.toml.
EXP_CONFIG ?= config/experiment.toml
session: setup
	$(PY) -m experiment.cli run --config $(EXP_CONFIG) $(if $(P),--participant $(P)) \
	  $(if $(S),--session $(S)) $(if $(RESUME),--resume)

# Simulated observers into results/simulated/: `make simulate N=11`.
simulate: setup
	$(PY) -m experiment.cli simulate --config $(EXP_CONFIG) $(if $(N),--participants $(N))

# The whole chain on the default stimuli (made or brought up to date first) with simulated
# observers: `make pilot` (psychometric functions from config/experiment.toml) or
# `make pilot MODEL=image` (observers that look at the renders, config/observer.toml).
pilot: stimuli
	$(PY) -m analysis.pilot --config $(CONFIG) $(if $(MODEL),--model $(MODEL))

# Each benchmark prints time, peak memory and error beside a baseline run in the same process.
BENCHES := stats similarity substitution interp envlights render fit design_catch design compress observer cachecheck scale cluster analyze

bench: setup
	@[ -d bench/.psignifit/psignifit ] || $(PIP) install -q --target bench/.psignifit --no-deps psignifit==4.3 \
	  || echo "bench: psignifit 4.3 not installed; bench/fit.py skips the comparison"
	@for b in $(BENCHES); do echo "== bench/$$b.py"; $(PY) bench/$$b.py || exit 1; done

clean:
	rm -rf out cache .pytest_cache
