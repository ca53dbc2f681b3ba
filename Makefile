# One virtual environment for the demo, the tests and the benchmarks.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.optas-installed

.PHONY: setup system-deps demo test bench clean

system-deps:
	bash scripts/system-deps.sh

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test,all]"
	# Debian's ROS 1 (rospy) lives in Debian's dist-packages; append it to the venv's path (venv packages win).
	# Written after pip install, so pip never counts a Debian package as installed in the venv.
	$(BIN)/python -c 'import pathlib, sysconfig; pathlib.Path(sysconfig.get_paths()["purelib"], "debian-dist.pth").write_text("/usr/lib/python3/dist-packages\n")'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/optas demo

test: system-deps $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
