# Plain entry points for a fresh machine: `make demo` and `make test` create .venv themselves.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench repro vcan-test container-test clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(STAMP)

## demo: the main job on the embedded default (drive in-process on python-can's virtual bus, lockstep)
demo: $(STAMP)
	$(BIN)/pmsm-host run scenarios/case2_step.toml --controller ptasmsc-v2 --log out/demo/run.log --out out/demo

## test: lint and the whole test suite
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/pmsm-drive bench

repro: $(STAMP)
	$(BIN)/pmsm-host repro --out docs/repro

## vcan-test: the integration suite on real vcan0 (inside a qemu VM where the kernel lacks CAN)
vcan-test: $(STAMP)
	docker/with-vcan.sh $(abspath $(BIN))/python -m pytest -q tests/vcan

## container-test: build docker/Dockerfile with podman and check the image (docker/README.md, section 5; root)
container-test: $(STAMP)
	docker/container-lane.sh

clean:
	rm -rf $(VENV) out .pytest_cache
