"""Builds vkdps._vkdps and the vkdps command with the project's CMake (pyproject.toml has the rest).

The extension has no sources of its own for setuptools: CMake compiles the
library and the module, and the module is copied to where setuptools wants it.
"""
import os
import pathlib
import shutil
import subprocess
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = pathlib.Path(__file__).resolve().parent


class CMakeBuild(build_ext):
    def build_extension(self, ext):
        build = pathlib.Path(self.build_temp).resolve() / "cmake"
        configure = [
            "cmake", "-S", str(ROOT), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
            "-DVKDPS_BUILD_TESTS=OFF", "-DVKDPS_BUILD_EXAMPLES=OFF", f"-DPython3_EXECUTABLE={sys.executable}",
        ]
        jobs = os.cpu_count() or 1
        # pip shows this (and CMake's [ NN%] lines) with -v; without it, a spinner only.
        print(f"vkdps: configuring with CMake in {build}", file=sys.stderr, flush=True)
        subprocess.run(configure, check=True)
        print(f"vkdps: building the library and the module with {jobs} job(s); a few minutes on 2 cores",
              file=sys.stderr, flush=True)
        subprocess.run(["cmake", "--build", str(build), "--target", "vkdps_python", "vkdps", "-j", str(jobs)],
                       check=True)
        built = build / "python" / "vkdps" / pathlib.Path(self.get_ext_filename(ext.name)).name
        target = pathlib.Path(self.get_ext_fullpath(ext.name))
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(built, target)
        # The command line ships inside the package; the `vkdps` entry point (vkdps._cli) runs it.
        (target.parent / "bin").mkdir(exist_ok=True)
        shutil.copy2(build / "vkdps", target.parent / "bin" / "vkdps")


setup(ext_modules=[Extension("vkdps._vkdps", sources=[])], cmdclass={"build_ext": CMakeBuild})
