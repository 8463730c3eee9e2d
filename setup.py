"""Build step of the package: the SEP magnet plugin for MuJoCo (``donuts_mj/native/sep_plugin.c``).

Project metadata lives in ``pyproject.toml``; this file only adds the C library, compiled against
the headers and ``libmujoco`` of the ``mujoco`` wheel found at build time (a build requirement).
The library is loaded at run time with ``mujoco.mj_loadPluginLibrary`` (``donuts_mj.native``),
never imported. The extension is optional: without a C compiler the install still succeeds and
the simulator uses its numba/numpy magnet path (with a one-line notice).
"""

from __future__ import annotations

import glob
import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


def _mujoco_paths() -> tuple[str, str]:
    """(include directory, libmujoco shared library) of the installed mujoco wheel."""
    import mujoco

    root = os.path.dirname(mujoco.__file__)
    libs = sorted(
        glob.glob(os.path.join(root, "libmujoco.so*"))
        + glob.glob(os.path.join(root, "libmujoco*.dylib"))
        + glob.glob(os.path.join(root, "mujoco.lib"))
    )
    if not libs:
        raise RuntimeError(f"no libmujoco next to {mujoco.__file__}")
    return os.path.join(root, "include"), libs[0]


class BuildSEPPlugin(build_ext):
    """build_ext with mujoco's include directory and library, and strict floating point."""

    def build_extension(self, ext: Extension) -> None:
        include, lib = _mujoco_paths()
        ext.include_dirs.append(include)
        if self.compiler.compiler_type == "msvc":
            ext.extra_compile_args += ["/O2", "/fp:precise"]
            ext.extra_link_args += [lib]
        else:
            # no fused multiply-add: the plugin repeats the reference kernel's arithmetic
            ext.extra_compile_args += ["-O2", "-ffp-contract=off", "-fno-fast-math"]
            ext.extra_link_args += [lib]  # DT_NEEDED is libmujoco's soname, already loaded by mujoco
        super().build_extension(ext)

    def get_export_symbols(self, ext: Extension) -> list[str]:
        return []  # a MuJoCo plugin library, not a Python module: no PyInit_ symbol to export


setup(
    ext_modules=[Extension("donuts_mj.native._sep_plugin", ["donuts_mj/native/sep_plugin.c"], optional=True)],
    cmdclass={"build_ext": BuildSEPPlugin},
)
