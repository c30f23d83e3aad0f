"""The one DBC loader (adapter): a file, or an opendbc name, to a cantools database.

    db = load_dbc("dbc/tireobs.dbc")                      # ours: strict, comments kept
    db = load_dbc("vw_mqb_2010", strict=False)            # a car's, from opendbc

``strict=False`` is for the DBCs of real cars: cantools' consistency checks are relaxed and the
comments dropped (they carry nothing the estimator needs, and some of opendbc's are malformed).
Every failure is a DbcError that names the file and the reason.
"""

from __future__ import annotations

import re
from pathlib import Path

import cantools
from cantools.database.can import Database

from tireobs_can.errors import DbcError

_COMMENT = re.compile(r'(?ms)^CM_\s.*?";[ \t]*$')  # opendbc comments cantools cannot all parse
EXTRA = "pip install 'tireobs-can[vehicles]'"


def opendbc_text(name: str) -> str | None:
    """The text of an opendbc DBC by name (generated or shipped); None if opendbc has none."""
    try:
        import opendbc
    except ImportError:
        raise DbcError(f"DBC {name!r} comes from opendbc, which is not installed "
                       f"({EXTRA})") from None
    generated = opendbc.get_generated_dbcs()
    if name in generated:
        return str(generated[name])
    path = Path(opendbc.DBC_PATH) / f"{name}.dbc"
    return path.read_text() if path.is_file() else None


def load_dbc(source: str | Path, *, strict: bool = True) -> Database:
    """The database of a DBC file, or of the opendbc DBC of that name."""
    path = Path(source)
    if path.suffix.lower() == ".dbc" or path.is_file():
        try:
            text = path.read_text()
        except OSError as err:
            raise DbcError(f"{source}: cannot read DBC ({err.strerror})") from err
    else:
        found = opendbc_text(str(source))
        if found is None:
            raise DbcError(f"{source}: no such DBC file, and not a DBC opendbc has")
        text = found
    try:
        db = cantools.database.load_string(text if strict else _COMMENT.sub("", text), "dbc",
                                           strict=strict)
    except Exception as err:  # cantools raises its own parse and consistency errors
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DbcError(f"{source}: not a usable DBC ({reason})") from err
    if not isinstance(db, Database):
        raise DbcError(f"{source}: not a CAN database")
    return db
