"""The set-up installs everything the test command uses: every program `make test`
runs, every compiler and runtime file they reach, comes from a Debian package that
`make setup` installs (APT_PACKAGES in the Makefile) or one that those depend on
(Depends/Pre-Depends only: set-up installs with --no-install-recommends, so a file that
only a Recommends brings, like clang's fuzzer runtime, is missing on a fresh machine),
or from the base system (Essential or Priority required)."""

from __future__ import annotations

import re
import shutil
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    shutil.which("dpkg") is None or shutil.which("apt-cache") is None, reason="needs a Debian-style system"
)


def apt_packages() -> list[str]:
    text = (ROOT / "Makefile").read_text()
    match = re.search(r"^APT_PACKAGES\s*:=\s*((?:.*\\\n)*.*)$", text, re.M)
    assert match, "Makefile: APT_PACKAGES not found"
    return match.group(1).replace("\\\n", " ").split()


@cache
def installed_closure() -> frozenset[str]:
    """The Makefile's packages and everything they depend on (not recommend)."""
    out = subprocess.run(
        [
            "apt-cache",
            "depends",
            "--recurse",
            "--no-recommends",
            "--no-suggests",
            "--no-conflicts",
            "--no-breaks",
            "--no-replaces",
            "--no-enhances",
            *apt_packages(),
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    names = {line.strip() for line in out.splitlines() if line and not line.startswith(" ")}
    names |= {line.split(":", 1)[1].strip() for line in out.splitlines() if "Depends:" in line}
    return frozenset(n.split(":")[0] for n in names if not n.startswith("<"))


@cache
def base_system() -> frozenset[str]:
    out = subprocess.run(
        ["dpkg-query", "-W", "-f", "${Package} ${Essential} ${Priority}\\n"], capture_output=True, text=True, check=True
    ).stdout
    return frozenset(
        p
        for p, ess, prio in (line.split() for line in out.splitlines() if line.count(" ") == 2)
        if ess == "yes" or prio == "required"
    )


def owner(path: str) -> str:
    resolved = str(Path(path).resolve())
    for candidate in (path, resolved):
        found = subprocess.run(["dpkg", "-S", candidate], capture_output=True, text=True)
        if found.returncode == 0:
            return found.stdout.split(":")[0].split(",")[0].strip()
    raise AssertionError(f"{path}: no Debian package owns it (installed by hand?)")


def programs_of_make_test() -> set[str]:
    """The first word of every command `make test` runs, as make itself prints them."""
    out = subprocess.run(["make", "-n", "test"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    words = {line.split()[0] for line in out.splitlines() if line.strip()}
    shell = {"mkdir", "command", "grep", "for", "echo", "done", "if", "then", "fi", "true", "set"}
    return {w for w in words if re.fullmatch(r"[a-z][a-z0-9+._-]*", w) and w not in shell}


# What the programs reach that make -n does not show: the compilers CMake picks and the
# Arm toolchain file's, the size report, the emulator the M7 benchmark test runs, the
# unit-test library, and the fuzzer and sanitizer runtimes clang links.
REACHED = ["g++", "arm-none-eabi-g++", "arm-none-eabi-size", "qemu-system-arm"]


def clang_runtime_files() -> list[str]:
    # Named by the machine's architecture (x86_64, aarch64, ...), as clang names them.
    triple = subprocess.run(["clang++", "-print-target-triple"], capture_output=True, text=True).stdout.strip()
    arch = triple.split("-")[0] or "x86_64"
    files = []
    for name in (
        f"libclang_rt.fuzzer-{arch}.a",
        f"libclang_rt.asan-{arch}.a",
        f"libclang_rt.ubsan_standalone-{arch}.a",
    ):
        out = subprocess.run(["clang++", f"-print-file-name={name}"], capture_output=True, text=True).stdout.strip()
        files.append(out)
    return files


def test_the_makefile_lists_packages() -> None:
    assert {"cmake", "g++", "clang", "libclang-rt-dev", "qemu-system-arm", "libgtest-dev"} <= set(apt_packages())


@pytest.mark.parametrize("program", sorted(programs_of_make_test() | set(REACHED)))
def test_every_program_the_tests_run_comes_from_the_setup(program: str) -> None:
    path = shutil.which(program)
    assert path is not None, f"{program}: not installed"
    package = owner(path)
    assert package in installed_closure() or package in base_system(), (
        f"{program} ({path}) comes from {package}, which `make setup` does not install"
    )


def test_the_fuzzer_and_sanitizer_runtimes_come_from_the_setup() -> None:
    for path in clang_runtime_files():
        assert Path(path).is_file(), f"{path}: missing (clang's runtimes: libclang-rt-dev)"
        package = owner(path)
        assert package in installed_closure(), f"{path} comes from {package}, which `make setup` does not install"


def test_the_unit_test_library_comes_from_the_setup() -> None:
    found = [
        p
        for p in (
            "/usr/lib/x86_64-linux-gnu/libgtest.a",
            "/usr/lib/aarch64-linux-gnu/libgtest.a",
            "/usr/lib/libgtest.a",
        )
        if Path(p).exists()
    ]
    assert found, "GoogleTest library missing: libgtest-dev"
    assert owner(found[0]) in installed_closure()
