# Two commands do everything on a fresh Debian/Ubuntu machine: `make demo` (the main job on built-in demo scenes)
# and `make test` (the test suite). Both first install what is missing; a second run skips what is done.
# `make demo` installs only what the demo uses (the package, no extras; no browser); `make test` adds $(EXTRAS) and
# the test's system packages to the same environment. `make setup EXTRAS=web,export` installs chosen extras.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
EXTRAS ?= web,ray,owlv2,export,dev
# import open3d needs libgomp, libGL/EGL and libusb; the filament renderer's headless Vulkan (llvmpipe) and the
# browser tests' chromium are for the tests and `--backend filament` only.
APT_BASE := libusb-1.0-0 libgl1 libegl1 libgomp1
APT_FULL := $(APT_BASE) libvulkan1 mesa-vulkan-drivers chromium
VENV_STAMP := $(VENV)/.venv-created
BASE_STAMP := $(VENV)/.ltrrie-base
FULL_STAMP := $(VENV)/.ltrrie-extras
DEMO_OUT ?= demo-build
PYTEST_ARGS ?=
# torch's CPU wheels for the owlv2 extra where the default index serves the CUDA build (see README)
PIP_ARGS ?=

.PHONY: setup setup-base demo test schemas clean

define apt_install
	@missing=""; for p in $(1); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
endef

setup: $(FULL_STAMP)
setup-base: $(BASE_STAMP)

$(VENV_STAMP):
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@touch $@

$(BASE_STAMP): $(VENV_STAMP) pyproject.toml
	$(call apt_install,$(APT_BASE))
	$(BIN)/python -m pip install -q --no-compile $(PIP_ARGS) -e .
	@touch $@

$(FULL_STAMP): $(BASE_STAMP) pyproject.toml
	$(call apt_install,$(APT_FULL))
	$(BIN)/python -m pip install -q --no-compile $(PIP_ARGS) -e ".[$(EXTRAS)]"
	@echo "$(EXTRAS)" > $@

demo: setup-base
	$(BIN)/ltrrie build pipelines/demo.yaml --out $(DEMO_OUT)

test: setup
	$(BIN)/python -m pytest -n 2 --dist loadfile --durations=25 $(PYTEST_ARGS)

schemas: setup-base
	$(BIN)/ltrrie schemas --write

clean:
	rm -rf $(DEMO_OUT) .pytest_cache
