# One virtual environment for the demo, the tests, the docs and the benchmarks.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.optas-installed

.PHONY: setup system-deps demo test lint bench docs wheel-check clean

system-deps:
	bash scripts/system-deps.sh

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test,all,docs]"
	# Debian's ROS 1 (rospy) lives in Debian's dist-packages; append it to the venv's path (venv packages win).
	# Written after pip install, so pip never counts a Debian package as installed in the venv.
	$(BIN)/python -c 'import pathlib, sysconfig; pathlib.Path(sysconfig.get_paths()["purelib"], "debian-dist.pth").write_text("/usr/lib/python3/dist-packages\n")'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/optas demo

test: system-deps $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

# Lint (ruff: pyproject's [tool.ruff]) and type-check (mypy: [tool.mypy]); no formatter.
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts examples
	$(BIN)/mypy src/optas

bench: $(STAMP)
	$(BIN)/pip install -q -e ".[bench]"
	$(BIN)/python benchmarks/run.py

# The documentation site, offline, into site/: every example is run (--quick) for its page's plots,
# then MkDocs builds with warnings as errors.
docs: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python scripts/docs_examples.py docs/generated
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) build dist site docs/generated *.egg-info src/*.egg-info
