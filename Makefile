# phorhum: all set-up on a fresh machine goes through this file.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export PYOPENGL_PLATFORM ?= egl
export ANNY_CACHE_DIR ?= $(HOME)/.cache/anny

.PHONY: venv demo test bench clean-venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first: the pinned CPU build comes from this machine's local wheel, and
	# installing it before anything else stops a dependency from pulling a CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]'
	# mediapipe 0.10.21 (the last release with mediapipe.solutions and its .tflite models)
	# declares numpy<2, jax and opencv-contrib-python. We install it without its
	# dependencies so opencv-contrib does not overwrite opencv-python-headless's cv2/
	# folder, and add the few runtime packages it really imports.
	$(BIN)/pip install -q --no-deps mediapipe==0.10.21
	$(BIN)/pip install -q absl-py attrs flatbuffers 'protobuf<5' sentencepiece matplotlib
	# LiteRT runs MediaPipe's person detector (group photos); ml_dtypes 0.6+ would pull numpy 2.
	$(BIN)/pip install -q --no-deps ai-edge-litert==2.3.0 && $(BIN)/pip install -q backports.strenum 'ml_dtypes<0.6' tqdm
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/phorhum reconstruct examples/pifu_ryota.png --out out/ --texture --overwrite
	@echo "results in out/pifu_ryota/ (meshes, textured mesh, light.json, preview_*.png)"

# System packages for the browser test of `phorhum view` (tests/view/test_browser.py):
# Debian's chromium and chromium-driver (WebGL runs on SwiftShader, no GPU needed).
SYSTEM_STAMP := $(VENV)/.system-packages
$(SYSTEM_STAMP):
	@mkdir -p $(VENV)
	command -v chromium >/dev/null && command -v chromedriver >/dev/null || { \
	  SUDO=$$(test "$$(id -u)" -eq 0 || echo sudo); \
	  $$SUDO apt-get update && \
	  $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium chromium-driver; }
	touch $@

# The Khronos glTF validator (npm: gltf-validator) for tests/cli/test_rig_animate.py, installed
# into the venv folder; Debian's nodejs and npm when the machine has no npm.
GLTF_VALIDATOR_VERSION := 2.0.0-dev.3.10
NODE_STAMP := $(VENV)/node/.gltf-validator-$(GLTF_VALIDATOR_VERSION)
$(NODE_STAMP):
	@mkdir -p $(VENV)/node
	command -v npm >/dev/null || { \
	  SUDO=$$(test "$$(id -u)" -eq 0 || echo sudo); \
	  $$SUDO apt-get update && \
	  $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends nodejs npm; }
	npm install --silent --no-audit --no-fund --prefix $(VENV)/node gltf-validator@$(GLTF_VALIDATOR_VERSION)
	touch $@

test: $(STAMP) $(SYSTEM_STAMP) $(NODE_STAMP)
	NODE_PATH=$(CURDIR)/$(VENV)/node/node_modules $(BIN)/python -m pytest -q tests

bench: $(STAMP)
	$(BIN)/python benchmarks/reconstruct.py
	$(BIN)/python benchmarks/commands.py
	$(BIN)/python benchmarks/synth.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/fit.py

clean-venv:
	rm -rf $(VENV)
