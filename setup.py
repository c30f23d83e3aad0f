"""Build of the compiled observer kernel (everything else is in pyproject.toml).

``tireobs_can/core/_smo.c`` with ``fxp.c`` (the fixed-point step the MCU firmware builds too) is a
plain C library loaded with ctypes (no Python API). It is optional:
without a C compiler the package installs anyway and the Python observers run instead.
No FMA contraction, so the float kernel rounds exactly like the Python reference.
"""

from setuptools import Extension, setup

setup(ext_modules=[
    Extension(
        "tireobs_can.core._smo", ["tireobs_can/core/_smo.c"],
        depends=["tireobs_can/core/fxp.c", "tireobs_can/core/fxp.h"], libraries=["m"],
        optional=True,
        extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]),
    # the CSV writer's formatter (offline/columns.py; a numpy fallback without a compiler)
    Extension(
        "tireobs_can.offline._csvfmt", ["tireobs_can/offline/_csvfmt.c"], libraries=["m"],
        optional=True,
        extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]),
])
