# Entry points: `make setup demo` (set-up plus the main job) and `make test`.
PYTHON ?= python3
VENV := .venv
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
APT_PACKAGES := cmake g++ make git libgtest-dev python3-venv python3-dev qemu-system-arm \
                gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib clang \
                libclang-rt-dev chromium chromium-driver

.PHONY: setup system-packages venv demo test test-native test-sanitize arm lint test-python fuzz fuzz-build bench clean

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

test: test-native test-sanitize arm fuzz lint test-python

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

# libFuzzer targets (clang, with AddressSanitizer and UndefinedBehaviorSanitizer) for the
# frame decoder, the command parser and the log scanner. `make test` runs a short pass;
# `make fuzz FUZZ_RUNS=1000000` is the long one. Corpora grow in build/fuzz/corpus_*.
FUZZ_RUNS ?= 100000
FUZZ_TARGETS := frame_decoder command_parser log_reader
FUZZ_SOURCES := $(wildcard firmware/app/src/*.cpp firmware/core/src/*.cpp firmware/drivers/src/*.cpp) \
                firmware/board/teensy41/lpspi_timing.cpp
FUZZ_FLAGS := -std=c++17 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
              -fno-sanitize=vptr -fno-exceptions -fno-rtti \
              -Ifirmware/core/include -Ishared -Ifirmware/hal/include -Ifirmware/drivers/include \
              -Ifirmware/app/include -Ifirmware/native/include -Ifirmware/board/teensy41

fuzz-build: $(FUZZ_TARGETS:%=build/fuzz/%)

build/fuzz/%: tests/fuzz/fuzz_%.cpp $(FUZZ_SOURCES) $(wildcard firmware/*/include/avc/*/*.hpp shared/avc/*.h)
	@mkdir -p build/fuzz
	@command -v clang++ >/dev/null || { echo "clang++ not found: make system-packages installs clang"; exit 1; }
	clang++ $(FUZZ_FLAGS) $< $(FUZZ_SOURCES) -o $@

fuzz: fuzz-build
	@for t in $(FUZZ_TARGETS); do \
	  mkdir -p build/fuzz/corpus_$$t; \
	  echo "fuzz $$t: $(FUZZ_RUNS) inputs"; \
	  build/fuzz/$$t -runs=$(FUZZ_RUNS) -max_len=4096 -timeout=10 -print_final_stats=1 \
	    -artifact_prefix=build/fuzz/$$t- build/fuzz/corpus_$$t \
	    2>build/fuzz/$$t.log || { tail -40 build/fuzz/$$t.log; exit 1; }; \
	  grep -E "stat::number_of_executed_units|stat::peak_rss_mb|Done" build/fuzz/$$t.log; \
	done

lint:
	$(VENV)/bin/ruff check host sim tests
	$(VENV)/bin/mypy

test-python:
	$(VENV)/bin/pytest -q

bench:
	$(VENV)/bin/avc bench core

clean:
	rm -rf build
