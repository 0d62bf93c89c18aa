"""Wheel builds bundle the native control core built from firmware/ with CMake.

Editable installs (``pip install -e .``, what ``make setup`` does) skip this: the package
then builds the library on first import into build/python-native and rebuilds it
whenever the C++ sources change (host/avc/native/builder.py).
"""

import shutil
import sys
import tempfile
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

ROOT = Path(__file__).parent.resolve()


class BuildPyWithNativeCore(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        sys.path.insert(0, str(ROOT / "host" / "avc" / "native"))
        import builder as native_build  # the same builder the package uses at import

        target = Path(self.build_lib) / "avc" / "native"
        (target / "include").mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            built = native_build.build_library(ROOT, Path(tmp))
            for name in (native_build.LIBRARY_NAME, native_build.SIM_LIBRARY_NAME):
                shutil.copy2(built / name, target / name)
        for shared_header in ("config.h", "protocol.h", "log_format.h"):
            shutil.copy2(ROOT / "shared" / "avc" / shared_header, target / "include" / shared_header)
        shutil.copy2(ROOT / "firmware" / "abi" / "avc_core.h", target / "include" / "avc_core.h")
        shutil.copy2(ROOT / "sim" / "kernel" / "avc_sim.h", target / "include" / "avc_sim.h")


class BinaryDistribution(Distribution):
    """The wheel carries native libraries: tag it for the platform, not py3-none-any."""

    def has_ext_modules(self) -> bool:
        return True


setup(cmdclass={"build_py": BuildPyWithNativeCore}, distclass=BinaryDistribution)
