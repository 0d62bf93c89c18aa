# Entry points: `make setup demo` (set-up plus the main job) and `make test`.
PYTHON ?= python3
VENV := .venv
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
APT_PACKAGES := cmake g++ make git libgtest-dev python3-venv qemu-system-arm \
                gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib

.PHONY: setup system-packages venv demo test test-native test-sanitize arm lint test-python bench clean

setup: system-packages venv

# Debian/Ubuntu packages the build and tests need; installs only what is missing.
system-packages:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  sudo=""; [ "$$(id -u)" -eq 0 ] || sudo=sudo; \
	  echo "installing:$$missing"; \
	  $$sudo apt-get update -q && \
	  $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; \
	fi

venv:
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip setuptools wheel
	$(VENV)/bin/pip install -q -e '.[dev]'
	@# First import builds the native core (and proves it loads).
	$(VENV)/bin/avc version

demo:
	$(VENV)/bin/avc demo

test: test-native test-sanitize arm lint test-python

test-native:
	cmake -S . -B build/native -DCMAKE_BUILD_TYPE=Release
	cmake --build build/native -j $(JOBS)
	ctest --test-dir build/native --output-on-failure -j $(JOBS)

# The same C++ tests with AddressSanitizer and UndefinedBehaviorSanitizer (no vptr
# check: it needs RTTI, which the firmware is built without).
test-sanitize:
	cmake -S . -B build/sanitize -DCMAKE_BUILD_TYPE=Debug \
	  -DCMAKE_CXX_FLAGS="-O1 -fsanitize=address,undefined -fno-sanitize=vptr -fno-sanitize-recover=all -fno-omit-frame-pointer" \
	  -DAVC_LONG_TEST_SAMPLES=200000
	cmake --build build/sanitize -j $(JOBS) --target core_tests
	ctest --test-dir build/sanitize --output-on-failure -j $(JOBS)

# Cross-build of the core for the Teensy's Cortex-M7 (Debian's arm-none-eabi), with a size report.
arm:
	cmake -S firmware/arm -B build/arm -DCMAKE_TOOLCHAIN_FILE=$(CURDIR)/firmware/arm/toolchain.cmake
	cmake --build build/arm -j $(JOBS)

lint:
	$(VENV)/bin/ruff check host sim tests
	$(VENV)/bin/mypy

test-python:
	$(VENV)/bin/pytest -q

bench:
	$(VENV)/bin/avc bench core

clean:
	rm -rf build
