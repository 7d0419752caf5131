# usdstereo. On a fresh machine, `make demo` and `make test` set up by
# themselves: a project-local virtualenv with the pinned Python packages
# (python_bridge/requirements.txt) and the release build.

# The interpreter the virtualenv is made from. pyo3 embeds it, so it must be
# a CPython 3.11 with a shared libpython (pyenv's is).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.requirements.stamp
BIN    := target/release/usdstereo
OUT    := out

.PHONY: setup venv build demo test browser bench clean

setup: venv build

venv: $(STAMP)

# Re-made when the pins change or the virtualenv no longer runs.
$(STAMP): python_bridge/requirements.txt
	@$(VPY) -c "import sys" 2>/dev/null || { rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); }
	$(VPY) -m pip install --disable-pip-version-check --no-input -q -r python_bridge/requirements.txt
	@touch $(STAMP)

build: venv
	cargo build --release --locked

demo: setup
	@mkdir -p $(OUT)
	$(BIN) annotate sample_stages/street_offaxis.usda -o $(OUT)/street_offaxis.stereo.usda \
		--review $(OUT)/street_offaxis.review.usda --report $(OUT)/street_offaxis.report.json
	@echo
	@echo "Open the shot with its floating windows:  usdview $(OUT)/street_offaxis.review.usda"

test: setup browser
	cargo test --release --locked

# The report test loads the page in a real headless browser (Debian's).
browser:
	command -v chromium >/dev/null || (apt-get update && apt-get install -y chromium)

clean:
	cargo clean
	rm -rf $(VENV) $(OUT)
