SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.stamp
# Blender 4.5 LTS: the manifest claims Blender >= 4.2; `make test-lts` runs the bpy tests on 4.5.
VENV_LTS := .venv-lts
PY_LTS := $(VENV_LTS)/bin/python
STAMP_LTS := $(VENV_LTS)/.stamp
LTS_TESTS := tests/test_node.py tests/test_osl.py tests/test_bake_operator.py tests/test_panel.py \
	tests/test_register.py tests/test_extension_build.py tests/test_gpu_preview.py tests/test_cli_backends.py \
	tests/test_bake_convention.py tests/test_gpu_evaluator.py tests/test_osl_evaluator.py tests/test_fit_operator.py \
	tests/test_fallback.py tests/test_preview_travel.py \
	tests/test_node_outputs.py tests/test_node_tileable.py tests/test_tooltips.py
# Blender's extension tool, shipped inside the bpy wheel (resolved when a recipe runs).
BLENDER_EXT = $(firstword $(wildcard $(VENV)/lib/python3.11/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py))

# Debian packages the tests need: glslang (GLSL validation), EGL + Mesa llvmpipe
# (offscreen OpenGL), Xvfb, and the X11/GL libraries that bpy links against.
SYSTEM_PACKAGES := glslang-tools libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libopengl0 libglx0 xvfb \
	libx11-6 libxext6 libxi6 libxxf86vm1 libxfixes3 libxrender1 libxkbcommon0 libxt6 libsm6 libice6

DEMO_PRESETS = cells bricks hexagons

.PHONY: help venv venv-lts system-deps test test-fast fuzz test-lts demo gallery bench build validate clean distclean

help:
	@echo "make demo       bake a few presets (mask + raw PPTBF, 512 px PNG) into ./out"
	@echo "make test       full test suite (installs .venv and Debian packages when missing)"
	@echo "make test-fast  tests not marked slow"
	@echo "make fuzz       property-based tests, random seeds, long profile (PPTBF_FUZZ=long)"
	@echo "make test-lts   node, OSL, bake, panel and register tests with Blender 4.5 LTS (.venv-lts)"
	@echo "make bench      benchmarks"
	@echo "make build      extension zip into ./dist"
	@echo "make validate   validate blender_manifest.toml with Blender's extension tool"
	@echo "make clean      remove build outputs (keeps .venv); distclean also removes .venv"

venv: $(STAMP)

$(STAMP): requirements.txt
	@if [ ! -x $(PY) ]; then $(PYTHON) -m venv $(VENV); fi
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	@touch $@

venv-lts: $(STAMP_LTS)

# bpy from requirements-lts.txt, every other package pinned as in requirements.txt.
$(STAMP_LTS): requirements.txt requirements-lts.txt
	@if [ ! -x $(PY_LTS) ]; then $(PYTHON) -m venv $(VENV_LTS); fi
	grep -v -E '^[[:space:]]*bpy[=<>!~ ]' requirements.txt > $(VENV_LTS)/requirements-others.txt
	$(PY_LTS) -m pip install --disable-pip-version-check -q -r requirements-lts.txt \
		-r $(VENV_LTS)/requirements-others.txt
	@touch $@

system-deps:
	@missing=""; \
	for p in $(SYSTEM_PACKAGES); do \
		dpkg-query -W -f='$${Status}' "$$p" 2>/dev/null | grep -q "ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages:$$missing"; \
		sudo=""; [ "$$(id -u)" -eq 0 ] || sudo="sudo"; \
		$$sudo apt-get update -q; \
		DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -q --no-install-recommends $$missing; \
	fi

# pytest exits 5 when it collects no test; NO_TESTS_OK=1 (set by .ci/run) turns that into success.
NO_TESTS_OK ?= 0

test: venv system-deps
	@rc=0; $(PY) -m pytest -q tests || rc=$$?; \
	if [ $$rc -eq 5 ] && [ "$(NO_TESTS_OK)" = 1 ]; then echo "pytest collected no test (exit 5)"; rc=0; fi; \
	exit $$rc

test-fast: venv system-deps
	$(PY) -m pytest -q -m "not slow" tests

# property-based tests with random seeds and many more examples (CI runs them derandomized)
fuzz: venv system-deps
	PPTBF_FUZZ=long $(PY) -m pytest -q tests/test_fuzz.py

test-lts: venv-lts system-deps
	$(PY_LTS) -c "import bpy; print('Blender', bpy.app.version_string)"
	$(PY_LTS) -m pytest -q $(LTS_TESTS)

demo: venv
	@mkdir -p out
	@for name in $(DEMO_PRESETS); do \
		$(PY) -m addon bake --preset "$$name" --size 512 --outputs mask,pptbf --format png --out out --quiet; \
	done

gallery: venv
	$(PY) docs/gallery.py
	$(PY) docs/cells_figure.py

bench: venv
	$(PY) -m bench

validate: venv
	$(PY) $(BLENDER_EXT) validate .

build: venv
	@mkdir -p dist
	$(PY) $(BLENDER_EXT) build --source-dir . --output-dir dist

clean:
	rm -rf out build dist .pytest_cache bench/out
	find . \( -path ./$(VENV) -o -path ./$(VENV_LTS) \) -prune -o -name __pycache__ -type d -prune \
		-exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(VENV_LTS)
