# d2d_deploy — the two commands a new user needs: `make demo` and `make test`.
VENV   := .venv
PY     := $(VENV)/bin/python
CLI    := $(VENV)/bin/d2d-deploy
STAMP  := $(VENV)/.installed
SYSPKG := gcc-riscv64-unknown-elf picolibc-riscv64-unknown-elf qemu-system-misc
DEMO   := demo_out

.PHONY: setup system-packages test demo host-test budget clean gvsoc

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

setup: $(STAMP) system-packages

# torch is pinned (==2.13.0) in pyproject.toml: that is the CPU build.
$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[dev]'
	touch $@

# RISC-V cross compiler, picolibc and QEMU for the rv32 backend, from the system's packages.
system-packages:
	@missing=""; \
	command -v riscv64-unknown-elf-gcc >/dev/null || missing="$$missing gcc-riscv64-unknown-elf"; \
	[ -d /usr/lib/picolibc/riscv64-unknown-elf ] || missing="$$missing picolibc-riscv64-unknown-elf"; \
	command -v qemu-system-riscv32 >/dev/null || missing="$$missing qemu-system-misc"; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

test: setup
	@$(GVSOC_RUNG); $(PY) -m pytest

# The main job end to end on a small embedded default (a few minutes on 2 cores):
# synth -> train -> evaluate -> quantize (float vs int8 table) -> report -> codegen -> verify (host).
demo: setup
	mkdir -p $(DEMO)
	$(CLI) synth --n 3000 --seed 1 --out $(DEMO)/train.h5
	$(CLI) synth --n 400 --seed 2 --out $(DEMO)/test.h5
	$(CLI) train --arch fcnn --data $(DEMO)/train.h5 --epochs 4 --seed 0 --out $(DEMO)/fcnn.pt
	$(CLI) evaluate --checkpoint $(DEMO)/fcnn.pt --data $(DEMO)/test.h5 --json $(DEMO)/metrics.json --plots $(DEMO)/plots
	$(CLI) quantize --checkpoint $(DEMO)/fcnn.pt --calib $(DEMO)/train.h5 --calib-frames 128 \
	    --eval-data $(DEMO)/test.h5 --out $(DEMO)/fcnn.q.onnx --report $(DEMO)/quant.json
	$(CLI) report $(DEMO)/fcnn.q.onnx --target gap8 --json $(DEMO)/report.json --md $(DEMO)/report.md \
	    --plan $(DEMO)/plan.json --plots $(DEMO)/plots
	$(CLI) codegen $(DEMO)/fcnn.q.onnx --target gap8 --plan $(DEMO)/plan.json --out $(DEMO)/gap8
	$(CLI) verify $(DEMO)/fcnn.q.onnx --build $(DEMO)/gap8 --backend host --inputs 8 --data $(DEMO)/test.h5
	@echo "demo done: generated GAP8 project in $(DEMO)/gap8 (make -C $(DEMO)/gap8 for the GAP SDK build)"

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
