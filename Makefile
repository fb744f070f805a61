# Set-up and the two entry points. Both targets create the virtual environment if it is missing.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= results

.PHONY: demo test perf docs pages clean-venv

# constraints.txt holds the exact pins of this machine's set-up (torch's CPU wheel); the package
# metadata only states ranges
# the package alone: what `make demo` needs (the Ray backend is an extra that only `bench
# --backend ray` and its tests use)
$(BIN)/swimbench: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e .
	touch $@

# the test and Ray extras on top, for `make test`
$(VENV)/.test-extras: $(BIN)/swimbench
	$(BIN)/pip install --quiet -c constraints.txt -e '.[test,ray]'
	touch $@

demo: $(BIN)/swimbench
	$(BIN)/swimbench optimise --harmonics 3 --out $(OUT)/optimise
	$(BIN)/swimbench bench configs/quick.toml --out $(OUT)/quick
	$(BIN)/swimbench report $(OUT)/quick -o $(OUT)/report.pdf \
	    --convergence benchmarks/results/optim_convergence.json
	@echo "report: $(OUT)/report.pdf (optimal gaits: $(OUT)/optimise/)"

# one test process per core (pytest-xdist); --dist loadfile keeps a file's tests in one process, so
# a module fixture (the quick grid's bench run) runs once
test: $(VENV)/.test-extras
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# the docs site (mkdocs-material) into site/
docs: $(VENV)/.test-extras
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# the generated pages: the results pages of the docs site and the README's headline block, from
# the committed results folders, and the performance page from benchmarks/results/ (the tests
# regenerate them and fail on a difference)
pages: $(BIN)/swimbench
	$(BIN)/swimbench report published/paper --no-pdf --markdown docs/results/paper.md \
	    --convergence benchmarks/results/optim_convergence.json \
	    --headline README.md --headline-image docs/images/headline.png \
	    --animation docs/command-line.md --animation-image docs/images/swim-low-distance.gif
	$(BIN)/swimbench report published/sensitivity --no-pdf --markdown docs/results/sensitivity.md \
	    --reference published/paper
	$(BIN)/python benchmarks/performance_page.py

# the performance benchmarks (benchmarks/); `swimbench bench` is the experiment-grid runner
perf: $(BIN)/swimbench
	$(BIN)/python benchmarks/run.py

clean-venv:
	rm -rf $(VENV)
