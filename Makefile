# Plain entry points for a fresh machine: `make demo` and `make test` create .venv themselves.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench benchmarks repro vcan-test vcan-figures container-test clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(STAMP)

## demo: the main job on the embedded default (drive in-process on python-can's virtual bus, lockstep)
demo: $(STAMP)
	$(BIN)/pmsm-host run case2_step --controller ptasmsc-v2 --log out/demo/run.log --out out/demo

## test: lint and the whole test suite
test: lint
	$(BIN)/python -m pytest -q

## lint: ruff over the whole tree
lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/pmsm-drive bench

## benchmarks: the host figures of the README (start-up, simulate output, analyze throughput)
benchmarks: $(STAMP)
	$(BIN)/python benchmarks/startup.py
	$(BIN)/python benchmarks/simulate_output.py
	$(BIN)/python benchmarks/analyze_throughput.py

repro: $(STAMP)
	$(BIN)/pmsm-host repro --out docs/repro

## vcan-test: the integration suite on real vcan0 (inside a qemu VM where the kernel lacks CAN; the VM's
## emulated CPU runs ~16x slower, so its whole-run timeout is 40 min: PMSM_VM_TIMEOUT overrides it)
PMSM_VM_TIMEOUT ?= 2400
export PMSM_VM_TIMEOUT
vcan-test: $(STAMP)
	docker/with-vcan.sh $(abspath $(BIN))/python -m pytest -q tests/vcan

## vcan-figures: real-time figures of drive and host as two processes on vcan0 (benchmarks/can_figures.py
## --transport socketcan) in the same VM; printed, not checked (the VM runs code ~16x slower than the host)
RT_SECONDS ?= 30
vcan-figures: $(STAMP)
	docker/with-vcan.sh $(abspath $(BIN))/python benchmarks/can_figures.py --transport socketcan --channel vcan0 \
		--seconds $(RT_SECONDS) --changes 200 --memory-minutes 0 --ready-timeout 900 --watchdog-ms 5000

## container-test: build docker/Dockerfile with podman and check the image (docker/README.md, section 5; root)
container-test: $(STAMP)
	docker/container-lane.sh

## clean: the venv, outputs, caches (pytest, ruff, numba, __pycache__) and build output
clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache build dist *.egg-info
	find . -path ./.git -prune -o \( -name __pycache__ -o -name '*.nbi' -o -name '*.nbc' \) -print \
		| xargs rm -rf
