"""One DBC holding a car's network and the estimator's messages (adapter, cantools).

``tireobs-can dbc --vehicle NAME -o merged.dbc`` writes it, so that ``cantools monitor
--no-strict`` and ``cantools decode --no-strict`` show the car's signals and the estimates
together.
"""

from __future__ import annotations

import copy

from cantools.database.can import Database

from tireobs_can.protocol.network import BENCH_MESSAGES, OWN_MESSAGES, Network


def merged_database(vehicle: Database, network: Network) -> Database:
    """The car's database with the estimate messages (on the network's IDs) and the test
    bench's frames (truth, lockstep sync) added, their nodes and attribute definitions with
    them. opendbc's DBCs have overlapping signals: cantools reads them (and this) with
    ``--no-strict``."""
    out = copy.deepcopy(vehicle)
    ours = network.db
    taken = {m.frame_id for m in out.messages}
    for m in ours.messages:
        if (m.name in OWN_MESSAGES or m.name in BENCH_MESSAGES) and m.frame_id not in taken:
            out.messages.append(copy.deepcopy(m))
    names = {n.name for n in out.nodes}
    out.nodes.extend(copy.deepcopy(n) for n in ours.nodes if n.name not in names)
    if out.dbc is not None and ours.dbc is not None:
        for key, definition in ours.dbc.attribute_definitions.items():
            out.dbc.attribute_definitions.setdefault(key, definition)
    elif ours.dbc is not None:
        out.dbc = copy.deepcopy(ours.dbc)
    out.refresh()
    return out
