# The two commands of the README: `make demo` (main job on a bundled photograph) and `make test`.
PYTHON ?= python3
PIP    ?= $(PYTHON) -m pip
OUT    ?= out

.PHONY: setup demo test test-slow bench

setup:
	$(PIP) install --quiet --disable-pip-version-check -e ".[test]"

demo: setup
	mkdir -p $(OUT)
	orbacc detect skimage:astronaut --set width=512 height=512 --backend model \
	    --json $(OUT)/astronaut.model.json --overlay $(OUT)/astronaut.model.png
	orbacc detect skimage:astronaut --set width=512 height=512 --backend opencv \
	    --json $(OUT)/astronaut.opencv.json --overlay $(OUT)/astronaut.opencv.png
	orbacc detect skimage:astronaut --set width=512 height=512 --backend verilator \
	    --json $(OUT)/astronaut.verilator.json --overlay $(OUT)/astronaut.verilator.png
	$(PYTHON) scripts/compare_detect.py $(OUT)/astronaut.model.json $(OUT)/astronaut.verilator.json
	$(PYTHON) scripts/bench_model.py --runs 9

test: setup
	PYTHONWARNINGS=error $(PYTHON) -m pytest -n 2 -q --durations=30

test-slow: setup
	PYTHONWARNINGS=error $(PYTHON) -m pytest -n 2 -q -m slow

bench: setup
	$(PYTHON) scripts/bench_model.py
