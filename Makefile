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

.PHONY: setup venv build demo test browser blender bench clean fuzz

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

test: setup browser blender
	cargo test --release --locked

# The Blender interop test imports the tool's layers with Blender's own USD
# importer: bpy from PyPI in its own virtualenv (pinned, idempotent; needs a
# CPython 3.13 or 3.11, see the script).
BLENDER_VENV := .venv-blender

blender:
	@sh tests/support/setup_blender.sh $(BLENDER_VENV)

# Benchmarks of issues 6, 13 and 16 (never part of `make test`): scenes in bench/out/, tables.
bench: setup
	$(VPY) bench/run.py
	$(VPY) bench/drawn.py
	$(VPY) bench/scaling.py
	$(VPY) bench/city_infinite.py
	$(VPY) bench/rig.py
	$(VPY) bench/review.py

# The report test loads the page in a real headless browser (Debian's).
browser:
	command -v chromium >/dev/null || (apt-get update && apt-get install -y chromium)

# Fuzzing (not part of `make test`): each cargo-fuzz target of fuzz/ for
# FUZZ_SECONDS seconds. cargo-fuzz needs nightly features; the stable
# toolchain allows them with RUSTC_BOOTSTRAP=1. New corpus entries go to
# fuzz/corpus/ (not committed), crashes to fuzz/artifacts/.
FUZZ_SECONDS ?= 60
FUZZ_TARGETS := protocol_decode clip_triangle

fuzz:
	command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
	cd fuzz && for t in $(FUZZ_TARGETS); do \
		mkdir -p corpus/$$t && \
		RUSTC_BOOTSTRAP=1 cargo fuzz run -O $$t corpus/$$t seeds/$$t -- \
			-max_total_time=$(FUZZ_SECONDS) -rss_limit_mb=2048 -malloc_limit_mb=1024 -print_final_stats=1 || exit 1; \
	done

clean:
	cargo clean
	rm -rf $(VENV) $(BLENDER_VENV) $(OUT)
