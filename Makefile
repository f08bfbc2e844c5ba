# vtbench: the two commands are `make install` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip

.PHONY: install test test-slow demo lint bench clean system-deps report-check

install: system-deps
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install -e '.[test,dask,interop]'
	$(PY) -c "import open3d, cv2, fcl, pupil_apriltags; print('vtbench installed: open3d', open3d.__version__, 'opencv', cv2.__version__)"

# open3d needs libusb-1.0.so.0 (Debian package libusb-1.0-0) to import.
system-deps:
	@if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  echo "system library libusb-1.0 present"; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; \
	else \
	  echo "open3d needs the system library libusb-1.0. Run as root:"; \
	  echo "    sudo apt-get install -y libusb-1.0-0    (Debian/Ubuntu)"; \
	  echo "    sudo dnf install -y libusbx             (Fedora)"; \
	  echo "then run 'make install' again."; exit 1; \
	fi

test:
	$(PY) -m pytest -q

test-slow:
	$(PY) -m pytest -q -m slow

demo:
	$(VENV)/bin/vtbench demo

# The demo report as a reader sees it: every image and link resolves, and headless chromium
# renders it (screenshot next to the page). Needs a browser: sudo apt-get install -y chromium
REPORT ?= reports/demo
report-check:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || command -v google-chrome >/dev/null 2>&1 || { \
	  echo "report-check needs a headless browser. Install Debian's chromium (as root):"; \
	  echo "    apt-get update && apt-get install -y chromium"; exit 2; }
	$(PY) -m vtbench.report.check $(REPORT)/index.html --screenshot $(REPORT)/screenshot.png

bench:
	$(VENV)/bin/vtbench bench

lint:
	$(VENV)/bin/ruff check vtbench tests
	$(VENV)/bin/mypy

clean:
	rm -rf build *.egg-info .pytest_cache
