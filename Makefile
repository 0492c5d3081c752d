# Two commands do everything on a fresh Debian/Ubuntu machine: `make demo` (the main job on built-in demo scenes)
# and `make test` (the test suite). Both first install what is missing; a second run skips what is done.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
EXTRAS ?= web,ray,owlv2,export,dev
APT_PACKAGES := libusb-1.0-0 libgl1 libegl1 libgomp1 libvulkan1 mesa-vulkan-drivers chromium
SYS_STAMP := $(VENV)/.system-packages
PKG_STAMP := $(VENV)/.ltrrie-installed
DEMO_OUT ?= demo-build
PYTEST_ARGS ?=

.PHONY: setup demo test schemas clean

setup: $(PKG_STAMP)

$(SYS_STAMP):
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	@touch $@

$(PKG_STAMP): $(SYS_STAMP) pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS)]"
	@touch $@

demo: setup
	$(BIN)/ltrrie build pipelines/demo.yaml --out $(DEMO_OUT)

test: setup
	$(BIN)/python -m pytest -n 2 --dist loadfile --durations=25 $(PYTEST_ARGS)

schemas: setup
	$(BIN)/ltrrie schemas --write

clean:
	rm -rf $(DEMO_OUT) .pytest_cache
