# d2d_deploy: a new user needs `make demo` and `make test` (README, "Set-up" and "make targets").
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
CLI    := $(VENV)/bin/d2d-deploy
STAMP  := $(VENV)/.installed
CHECK  := PYTHON=$(PYTHON) sh tools/check_system.sh
# pyproject.toml gives torch a floor (the `torch` extra); setup installs the release the project
# is tested with. Where pip would pick a CUDA build, add the CPU index:
#   make setup TORCH_PIP="--index-url https://download.pytorch.org/whl/cpu"
TORCH     ?= torch==2.13.0
TORCH_PIP ?=
# the FCNN shipped with the package (provenance: fcnn.provenance.json beside it)
PRETRAINED := d2d_drone/models/pretrained/fcnn.pt
CHECKPOINT ?= $(PRETRAINED)
DEMO   := demo_out
TRAIN  := build/train-demo

.PHONY: setup venv system-python system-host system-all test test-fast demo train-demo host-test budget clean gvsoc

# GVSoC (GreenWaves' GAP8 virtual platform) for the gvsoc verify rung: built once into
# ~/.cache/d2d-deploy by tools/build_gvsoc.sh from $(SHARED)/third_party/gap_sdk, or taken
# from a user's GAP SDK ($$GAP_SDK_HOME). GVSOC_RUNG prints the launcher path when GVSoC is
# available (building it if needed), nothing when neither source is there (an error under CI).
SHARED ?= ../shared
GVSOC_TARBALL := $(wildcard $(SHARED)/third_party/gap_sdk/gap_sdk-*-gvsoc-subset.tar.xz)
define GVSOC_RUNG
if [ -n "$$GAP_SDK_HOME" ] || [ -n "$(GVSOC_TARBALL)" ]; then \
  cache=$$(D2D_SHARED=$(SHARED) nice tools/build_gvsoc.sh) || exit 1; \
  export D2D_GVSOC_RUN=$$cache/bin/gvsoc-run; \
elif [ "$$CI" = true ]; then \
  echo "error: gvsoc rung: no $(SHARED)/third_party/gap_sdk and GAP_SDK_HOME unset (CI must run it)" >&2; exit 1; \
else \
  echo "gvsoc rung not run: no $(SHARED)/third_party/gap_sdk and GAP_SDK_HOME unset"; \
fi
endef

gvsoc:
	@$(GVSOC_RUNG); [ -n "$$D2D_GVSOC_RUN" ] && echo "GVSoC: $$D2D_GVSOC_RUN" || true

setup: system-all venv

venv: $(STAMP)

$(STAMP): pyproject.toml | system-python
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q $(TORCH_PIP) '$(TORCH)'
	$(VENV)/bin/pip install -q -e '.[torch,dev]'
	touch $@

# System packages (installed when root, else the exact apt-get command and exit 1): tools/check_system.sh
system-python:
	@$(CHECK) python
system-host:
	@$(CHECK) python host
system-all:
	@$(CHECK) python host rv32

# The whole suite.
test: setup
	@$(GVSOC_RUNG); $(PY) -m pytest

# The edit loop: the suite without the slow end-to-end and the cross-compile (QEMU) tests.
test-fast: system-host venv
	$(PY) -m pytest -m "not slow and not cross"

# The shipped FCNN end to end (README, "make demo"): render the README's test set (2,000 frames,
# seed 2), quantize (float vs int8 table on its first 400 frames), evaluate on all of it with
# the pictures, report, codegen, verify the generated C on the host (and on GVSoC where built).
demo: system-host venv
	mkdir -p $(DEMO)
	$(CLI) synth --n 2000 --seed 2 --out $(DEMO)/test.h5
	$(CLI) synth --n 128 --seed 3 --out $(DEMO)/calib.h5
	$(CLI) quantize --checkpoint $(CHECKPOINT) --calib $(DEMO)/calib.h5 --calib-frames 128 \
	    --eval-data $(DEMO)/test.h5 --eval-frames 400 --out $(DEMO)/fcnn.q.onnx --report $(DEMO)/quant.json
	$(CLI) evaluate --checkpoint $(CHECKPOINT) --data $(DEMO)/test.h5 --json $(DEMO)/metrics.json \
	    --plots $(DEMO)/plots --int8 $(DEMO)/fcnn.q.onnx
	$(CLI) report $(DEMO)/fcnn.q.onnx --target gap8 --json $(DEMO)/report.json --md $(DEMO)/report.md \
	    --plan $(DEMO)/plan.json --plots $(DEMO)/plots
	$(CLI) codegen $(DEMO)/fcnn.q.onnx --target gap8 --plan $(DEMO)/plan.json --out $(DEMO)/gap8
	$(CLI) verify $(DEMO)/fcnn.q.onnx --build $(DEMO)/gap8 --backend host --inputs 8 --data $(DEMO)/test.h5
	@# GVSoC rung where GVSoC is built already (the demo never builds it: `make gvsoc`, once, ~10 min)
	@if cache=$$(D2D_GVSOC_QUERY=1 D2D_SHARED=$(SHARED) tools/build_gvsoc.sh 2>/dev/null); then \
	  D2D_GVSOC_RUN=$$cache/bin/gvsoc-run $(CLI) verify $(DEMO)/fcnn.q.onnx --build $(DEMO)/gap8 --backend gvsoc \
	      --inputs 2 --data $(DEMO)/test.h5; \
	else echo "verify gvsoc: not run: GVSoC is not built here (make gvsoc builds it once, about 10 min)"; fi
	@echo "demo done: pictures in $(DEMO)/plots, generated GAP8 project in $(DEMO)/gap8"

# Trains the FCNN as the shipped one was trained (README, "The shipped FCNN"; 17-35 min on one
# thread), evaluates it, and writes it with its provenance to $(TRAIN)/pretrained.
# Then: make demo CHECKPOINT=$(TRAIN)/pretrained/fcnn.pt
train-demo: venv
	mkdir -p $(TRAIN)
	$(CLI) synth --n 8000 --seed 1 --out $(TRAIN)/train.h5 --val-frac 0.05
	$(CLI) synth --n 2000 --seed 2 --out $(TRAIN)/test.h5
	$(CLI) train --arch fcnn --data $(TRAIN)/train.h5 --epochs 15 --batch 32 --lr 0.01 --seed 0 --threads 1 --out $(TRAIN)/fcnn.pt
	$(CLI) evaluate --checkpoint $(TRAIN)/fcnn.pt --data $(TRAIN)/test.h5 --json $(TRAIN)/fcnn_metrics.json > $(TRAIN)/eval.log
	cat $(TRAIN)/eval.log
	$(PY) tools/ship_checkpoint.py --checkpoint $(TRAIN)/fcnn.pt --train-data $(TRAIN)/train.h5 \
	    --test-data $(TRAIN)/test.h5 --metrics $(TRAIN)/fcnn_metrics.json --eval-log $(TRAIN)/eval.log \
	    --commit "$$(git rev-parse --short HEAD)" --out $(TRAIN)/pretrained

# Rungs 4, 5 and 6 on the FCNN: generated C on the host (ASan+UBSan, 32 frames), on RV32
# under QEMU (2 frames) and bare metal on GVSoC gap8_revc (2 frames, 8 cores, cluster DMA,
# Xpulp), every layer bit-exact against the numpy simulator.
HT := build/host-test
host-test: setup
	mkdir -p $(HT)
	$(CLI) quantize --model d2d_drone.models.fcnn:FCNN --calib random --calib-frames 16 --seed 0 --quiet --out $(HT)/fcnn.q.onnx
	$(CLI) codegen $(HT)/fcnn.q.onnx --target gap8 --out $(HT)/gap8
	$(CLI) verify $(HT)/fcnn.q.onnx --build $(HT)/gap8 --backend host --inputs 32
	$(CLI) verify $(HT)/fcnn.q.onnx --build $(HT)/gap8 --backend rv32 --inputs 2 --json $(HT)/verify_rv32.json
	@$(GVSOC_RUNG); if [ -n "$$D2D_GVSOC_RUN" ]; then \
	  $(CLI) verify $(HT)/fcnn.q.onnx --build $(HT)/gap8 --backend gvsoc --inputs 2 --json $(HT)/verify_gvsoc.json; fi

# The L2 budget check CI enforces: the FCNN (random init) must fit the GAP8 preset, first with the
# plan's estimate of the code (the target's reserve), then with the rv32 build's measured image.
budget: setup
	mkdir -p build/budget
	$(CLI) quantize --model d2d_drone.models.fcnn:FCNN --calib random --calib-frames 8 --seed 0 --quiet --out build/budget/fcnn.q.onnx
	$(CLI) report build/budget/fcnn.q.onnx --target gap8 --json build/budget/report.json
	$(CLI) codegen build/budget/fcnn.q.onnx --target gap8 --out build/budget/gap8
	$(MAKE) -s -C build/budget/gap8 -f Makefile.rv32
	$(CLI) report build/budget/fcnn.q.onnx --target gap8 --build build/budget/gap8 --backend rv32 --json build/budget/report_measured.json

clean:
	rm -rf $(DEMO) build
