"""cffi binding of the control core's C ABI (firmware/abi/avc_core.h).

The declarations are read from the headers themselves (the block between the
``cffi:begin`` and ``cffi:end`` markers), so the binding cannot drift from the C side.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path
from typing import Any

import cffi

from .builder import SIM_LIBRARY_NAME, NativeBuildError, header_paths, library_path

__all__ = ["NativeBuildError", "constants", "ffi", "lib"]

_BLOCK = re.compile(r"/\* cffi:begin \*/(.*?)/\* cffi:end \*/", re.DOTALL)


def _declarations(path: Path) -> str:
    match = _BLOCK.search(path.read_text())
    if match is None:
        raise NativeBuildError(f"{path} has no cffi:begin/cffi:end block")
    # Comments are fine for cffi; only the marker-delimited text is used.
    return match.group(1)


ffi = cffi.FFI()
for _header in header_paths():
    ffi.cdef(_declarations(_header))


@lru_cache(maxsize=1)
def _load() -> Any:
    return ffi.dlopen(str(library_path()))


@lru_cache(maxsize=1)
def _load_sim() -> Any:
    return ffi.dlopen(str(library_path(SIM_LIBRARY_NAME)))


class _LazyLib:
    """Loads (and if needed builds) a library on first use, not at import."""

    def __init__(self, loader: Any) -> None:
        self._loader = loader

    def __getattr__(self, name: str) -> Any:
        return getattr(self._loader(), name)


lib: Any = _LazyLib(_load)
sim_lib: Any = _LazyLib(_load_sim)


@lru_cache(maxsize=1)
def constants() -> dict[str, int]:
    """Every AVC_* integer constant of the shared headers, by name."""
    text = "".join(_declarations(path) for path in header_paths()[:3])
    names = re.findall(r"#define\s+(AVC_[A-Z0-9_]+)\s", text)
    return {name: int(getattr(_load(), name)) for name in names}
