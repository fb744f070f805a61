# Set-up and the two entry points. Both targets create the virtual environment if it is missing.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= results

.PHONY: demo test bench clean-venv

$(BIN)/swimbench: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

demo: $(BIN)/swimbench
	$(BIN)/swimbench evaluate bfg --swimmer low --task distance
	$(BIN)/swimbench evaluate bfg --swimmer low --task energy
	$(BIN)/swimbench evaluate bfg --swimmer high --task distance
	$(BIN)/swimbench evaluate bfg --swimmer high --task energy
	$(BIN)/swimbench plot curvature --swimmer low -o $(OUT)/maps/curvature-low.png
	$(BIN)/swimbench plot curvature --swimmer high -o $(OUT)/maps/curvature-high.png

test: $(BIN)/swimbench
	$(BIN)/python -m pytest -q

bench: $(BIN)/swimbench
	$(BIN)/python benchmarks/run.py

clean-venv:
	rm -rf $(VENV)
