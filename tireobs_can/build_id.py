"""What a compiled library was built from: a hash of its C sources (standard library only).

``setup.py`` embeds it in each library at build time; the bindings compare it with the sources
installed beside the library and refuse a library built from other sources (an editable install
whose C changed since the build). A wheel ships the sources it was built from, so its libraries
always load, whatever the files' times.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
from pathlib import Path

PACKAGE = Path(__file__).parent
# each library's sources, relative to the package directory
SOURCES = {
    "core/_kernel": ("core/_kernel.c", "core/fxp.c", "core/fxp_ecu.c", "core/fxp.h",
                     "core/fxp_ops.h", "core/fxp_abi.h", "core/host_abi.h", "core/aid.c",
                     "core/torque_frames.c", "core/host_ops.h", "core/friction.c"),
    # the daemon's tick in C: the kernel's sources in one translation unit with it
    "daemon/_tick": ("daemon/_tick.c", "core/_kernel.c", "core/fxp.c", "core/fxp_ecu.c",
                     "core/fxp.h", "core/fxp_ops.h", "core/fxp_abi.h", "core/host_abi.h",
                     "core/aid.c", "core/torque_frames.c", "core/host_ops.h", "core/friction.c"),
    "offline/_csvfmt": ("offline/_csvfmt.c",),
}


def source_hash(package_dir: Path, library: str) -> str | None:
    """The hash of ``library``'s sources under ``package_dir``, None when one is missing."""
    digest = hashlib.sha256()
    for name in SOURCES[library]:
        path = package_dir / name
        if not path.is_file():
            return None
        digest.update(name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def load(library: str, origin: str | None = None, package_dir: Path = PACKAGE
         ) -> tuple[ctypes.CDLL | None, str]:
    """The compiled ``library`` ("core/_kernel"), or None and why it is not used; ``origin``
    (the built file) and ``package_dir`` (where its sources are) default to the installed."""
    if origin is None:
        spec = importlib.util.find_spec("tireobs_can." + library.replace("/", "."))
        origin = spec.origin if spec is not None else None
    if not origin:
        return None, "not built (no C compiler at install?)"
    lib = ctypes.CDLL(origin)
    lib.tireobs_source_hash.restype = ctypes.c_char_p
    built = lib.tireobs_source_hash().decode()
    here = source_hash(package_dir, library)
    if here is not None and here != built:
        # built from other sources than those installed beside it (an editable install whose
        # C changed since): it may compute something else than they say
        return None, (f"{Path(origin).name} was built from other sources "
                      f"({built}, the sources are {here}): rebuild with pip install -e .")
    return lib, ""
