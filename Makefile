# Two entry points: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   := out

.PHONY: demo test lint install clean

install: $(STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# torch first, pinned to the wheels on the development machines' disk, so nothing
# later pulls a second torch. sam2 ships only an sdist whose build needs torch: build it
# against the torch just installed (no isolation) and skip its optional CUDA extension.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet "torch==2.14.1" "torchvision==0.29.1"
	$(BIN)/python -m pip install --quiet "setuptools>=69" wheel
	SAM2_BUILD_CUDA=0 $(BIN)/python -m pip install --quiet --no-build-isolation "sam2>=1.1"
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	@mkdir -p $(DEMO)
	$(BIN)/otas-logs sample $(DEMO)/sample.mcap --overwrite
	$(BIN)/otas-logs info $(DEMO)/sample.mcap
	$(BIN)/otas-logs frames $(DEMO)/sample.mcap --max-frames 5
	$(BIN)/otas-logs annotate $(DEMO)/sample.mcap -o $(DEMO)/sample.otas.mcap --rrd $(DEMO)/sample.rrd \
		--preset small --weights auto --overwrite \
		--prompt "gravel road" --prompt "dirt path" --negative sky --negative grass --negative tree

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check otas_logs tests
	$(BIN)/python -m mypy otas_logs

clean:
	rm -rf $(VENV) $(DEMO)
