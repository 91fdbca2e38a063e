# The two commands of the README: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test install bench diagram screenshot clean sysdeps

# open3d needs libusb-1.0 from the system.  Installed here when run as root; otherwise we stop with the line to run.
sysdeps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = "0" ]; then \
	    echo "Installing libusb-1.0-0 (needed by open3d)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; \
	  else \
	    echo "open3d needs libusb-1.0. Run:  sudo apt-get update && sudo apt-get install -y libusb-1.0-0"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml | sysdeps
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "Python 3.11 is required ($(PYTHON) not found)"; exit 1; }
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test,bench]"
	@touch $(STAMP)

install: sysdeps $(STAMP)

# The whole assembly, one trial: lead-through, Ch. 2 alignment, learned (certified) GMR insertion (≈ 2 min).
demo: install
	$(PY) -m scenarios.assembly --quick
	@echo "Replay (open in a browser): out/assembly/replay.html   plots: out/assembly/*.png   results: out/assembly/results.json"

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) -m benchmarks.station_rtf
	$(PY) -m benchmarks.registration_speed
	$(PY) -m benchmarks.gmr_speed
	$(PY) -m benchmarks.gmr_stable_fit

# Regenerates docs/station.svg from Drake's GetGraphvizString() (needs Debian's graphviz for `dot`).
diagram: install
	$(PY) -m diagrams.render_graphviz docs/station.svg

# Renders a replay (default out/assembly/replay.html, e.g. `make screenshot REPLAY=out/peg_alignment/replay.html`) to
# out/screenshot.png in headless Chromium (Debian's chromium package; the tests do not need it).
REPLAY     ?= out/assembly/replay.html
SCREENSHOT ?= out/screenshot.png
CHROMIUM   ?= chromium
screenshot:
	@command -v $(CHROMIUM) >/dev/null 2>&1 || { \
	  echo "make screenshot needs Chromium ($(CHROMIUM) not found). Run:"; \
	  echo "  sudo apt-get update && sudo apt-get install -y chromium"; exit 1; }
	@[ -f "$(REPLAY)" ] || { echo "no $(REPLAY): run a scenario first (make demo), or pass REPLAY=path"; exit 1; }
	@mkdir -p $(dir $(SCREENSHOT))
	@profile=$$(mktemp -d); \
	$(CHROMIUM) --headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking \
	  --disable-component-update --disable-sync --user-data-dir=$$profile --window-size=1280,800 \
	  --virtual-time-budget=8000 --screenshot=$(abspath $(SCREENSHOT)) "file://$(abspath $(REPLAY))"; \
	status=$$?; rm -rf $$profile; [ $$status -eq 0 ] && echo "screenshot: $(SCREENSHOT)"; exit $$status

clean:
	rm -rf $(VENV) out .pytest_cache
