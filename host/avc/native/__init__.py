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

from .builder import NativeBuildError, header_paths, library_path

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


class _LazyLib:
    """Loads (and if needed builds) the library on first use, not at import."""

    def __getattr__(self, name: str) -> Any:
        return getattr(_load(), name)


lib: Any = _LazyLib()


@lru_cache(maxsize=1)
def constants() -> dict[str, int]:
    """Every AVC_* integer constant of the shared header, by name."""
    config_header, _ = header_paths()
    text = _declarations(config_header)
    names = re.findall(r"#define\s+(AVC_[A-Z0-9_]+)\s", text)
    return {name: int(getattr(_load(), name)) for name in names}
