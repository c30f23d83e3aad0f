"""Build of the compiled libraries (everything else is in pyproject.toml).

``tireobs_can/core/_kernel.c`` with ``fxp.c`` (the fixed-point step the MCU firmware builds too)
is the one compiled observer, and ``offline/_csvfmt.c`` the CSV writer's formatter: plain C
libraries loaded with ctypes (no Python API). Each embeds the hash of its sources
(tireobs_can/build_id.py), which the bindings check at load. Both are optional: without a C
compiler the package installs anyway, the float reference observer runs instead and says so.
"""

import importlib.util
from pathlib import Path

from setuptools import Extension, setup

PACKAGE = Path(__file__).parent / "tireobs_can"
_spec = importlib.util.spec_from_file_location("build_id", PACKAGE / "build_id.py")
build_id = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(build_id)
FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]


def library(name: str) -> Extension:
    sources = [f"tireobs_can/{s}" for s in build_id.SOURCES[name]]
    digest = build_id.source_hash(PACKAGE, name)
    return Extension(f"tireobs_can.{name.replace('/', '.')}", sources[:1], depends=sources[1:],
                     libraries=["m"], optional=True, extra_compile_args=FLAGS,
                     define_macros=[("TIREOBS_SOURCE_HASH", f'"{digest}"')])


setup(ext_modules=[library(name) for name in build_id.SOURCES])
