# Two entry points: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   := out
DATUMARO := .venv-datumaro

.PHONY: demo test lint install clean browser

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

test: $(STAMP) browser $(DATUMARO)/.installed
	$(BIN)/python -m pytest -q

# datumaro, which the tests read label's COCO and CVAT files back with as users do, pins OpenCV
# below 5: it lives in a venv of its own (DATUMARO) and the tests run it as a subprocess.
$(DATUMARO)/.installed:
	$(PYTHON) -m venv $(DATUMARO)
	$(DATUMARO)/bin/python -m pip install --quiet "datumaro==1.13.12"
	touch $@

# The tune page's browser tests drive the system chromium (Playwright downloads no browser):
# installed with apt-get when missing and we are root, else one line saying what to install.
CHROMIUM ?= chromium
APT_GET  ?= apt-get
browser:
	@command -v $(CHROMIUM) >/dev/null || \
	if [ "$$(id -u)" = 0 ] && command -v $(APT_GET) >/dev/null; then \
		echo "make test: installing chromium for the tune page's browser tests ($(APT_GET))"; \
		$(APT_GET) update -qq && DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y -qq chromium; \
	else \
		echo "make test: the tune page's browser tests need chromium: apt-get install chromium (as root)" >&2; \
		exit 1; \
	fi

lint: $(STAMP)
	$(BIN)/ruff check otas_logs tests
	$(BIN)/python -m mypy otas_logs
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) $(DATUMARO) $(DEMO)
