"""Locate, and in a source checkout (re)build, the native control-core library.

In a checkout the library is built with CMake into ``build/python-native`` and rebuilt
whenever a firmware source, the shared header or the CMake files change (a content
fingerprint, not timestamps). An installed wheel carries a prebuilt copy next to this
file. ``AVC_CORE_LIB`` overrides both.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

LIBRARY_NAME = "libavc_core.so"
SIM_LIBRARY_NAME = "libavc_sim.so"
TARGETS = ("avc_core", "avc_sim")
_MARKER = Path("firmware") / "abi" / "avc_core.h"
_SOURCE_DIRS = (
    "firmware/core",
    "firmware/abi",
    "firmware/hal",
    "firmware/drivers",
    "firmware/app",
    "firmware/native",
    "shared/avc",
    "sim/kernel",
)
_SOURCE_SUFFIXES = {".h", ".hpp", ".cpp", ".cmake"}


class NativeBuildError(RuntimeError):
    """The native library is missing and could not be built."""


def repo_root() -> Path | None:
    """The source checkout this package sits in, or None for an installed wheel."""
    for parent in Path(__file__).resolve().parents:
        if (parent / _MARKER).is_file() and (parent / "CMakeLists.txt").is_file():
            return parent
    return None


def source_files(root: Path) -> list[Path]:
    files = [root / "CMakeLists.txt"]
    for folder in _SOURCE_DIRS:
        files += [p for p in (root / folder).rglob("*") if p.suffix in _SOURCE_SUFFIXES]
    return sorted(files)


def fingerprint(root: Path) -> str:
    digest = hashlib.sha256()
    for path in source_files(root):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


HEADERS = ("config.h", "protocol.h", "log_format.h", "avc_core.h", "avc_sim.h")


def header_paths() -> tuple[Path, ...]:
    """The headers cffi reads, in dependency order (HEADERS), checkout or package.

    shared/avc holds the definitions both sides use: the config, the wire protocol and
    the log format."""
    root = repo_root()
    if root is not None:
        shared = root / "shared" / "avc"
        return (
            shared / "config.h",
            shared / "protocol.h",
            shared / "log_format.h",
            root / _MARKER,
            root / "sim" / "kernel" / "avc_sim.h",
        )
    here = Path(__file__).parent / "include"
    return tuple(here / name for name in HEADERS)


def build_library(root: Path, build_dir: Path) -> Path:
    """Configure and build the shared library target only (no tests, no GoogleTest)."""
    cmake = shutil.which("cmake")
    if cmake is None:
        raise NativeBuildError("cmake not found: install cmake and a C++17 compiler (make setup does)")
    commands = [
        [cmake, "-S", str(root), "-B", str(build_dir), "-DAVC_BUILD_TESTS=OFF", "-DCMAKE_BUILD_TYPE=Release"],
        [cmake, "--build", str(build_dir), "--target", *TARGETS, "-j", str(os.cpu_count() or 2)],
    ]
    for command in commands:
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            tail = "\n".join((result.stdout + result.stderr).splitlines()[-30:])
            raise NativeBuildError(f"building the native core failed: {' '.join(command)}\n{tail}")
    return build_dir


def library_path(name: str = LIBRARY_NAME) -> Path:
    """Path of an up-to-date native library, building it first if needed."""
    override = os.environ.get("AVC_CORE_LIB" if name == LIBRARY_NAME else "AVC_SIM_LIB")
    if override:
        return Path(override)
    root = repo_root()
    if root is None:
        packaged = Path(__file__).parent / name
        if not packaged.is_file():
            raise NativeBuildError(f"{packaged} is missing: reinstall the avc package")
        return packaged
    build_dir = root / "build" / "python-native"
    build_dir.mkdir(parents=True, exist_ok=True)
    library = build_dir / name
    stamp = build_dir / "avc_native.fingerprint"
    # Several processes (pytest workers, a CLI beside a notebook) may import at once.
    with open(build_dir / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        wanted = fingerprint(root)
        if not library.is_file() or not stamp.is_file() or stamp.read_text() != wanted:
            build_library(root, build_dir)
            stamp.write_text(wanted)
    return library
