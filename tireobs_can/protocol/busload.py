"""Worst-case load of a DBC's cyclic messages on classic CAN (pure, given the database).

A classic frame with an 11-bit ID and ``s`` data bytes takes at most

    34 + 8 s + 13 + floor((34 + 8 s - 1) / 4)   bit times

(Davis, Burns, Bril, Lukkien 2007: 34 bits of header and CRC exposed to stuffing, 13 bits of
delimiters, end of frame and interframe space, one stuff bit per 4 bits in the worst case);
54 instead of 34 for a 29-bit ID. 8 data bytes: 135 bit times, 135 us at 1 Mbit/s.
A multiplexed message sends one frame per multiplexer value every cycle (as the estimator's
EstimatorDiag pages do).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass

from cantools.database.can import Database

from tireobs_can.protocol.network import mux_pages


def frame_bits(data_bytes: int, extended: bool = False) -> int:
    g = 54 if extended else 34
    return g + 8 * data_bytes + 13 + (g + 8 * data_bytes - 1) // 4


@dataclass(frozen=True)
class LoadRow:
    name: str
    frame_id: int
    length: int
    cycle_ms: float
    frames_per_cycle: int
    bits: int  # worst case, per frame

    def load(self, bitrate: float) -> float:
        """Fraction of the bus this message takes at ``bitrate`` bit/s."""
        return self.frames_per_cycle * self.bits / (self.cycle_ms * 1e-3) / bitrate


def bus_load(db: Database, periods_ms: Mapping[str, float] | None = None,
             only: Collection[str] | None = None) -> list[LoadRow]:
    """One row per cyclic message (of ``only``'s names); ``periods_ms`` overrides cycle times
    by message name."""
    periods_ms = periods_ms or {}
    rows = []
    for m in db.messages:
        if only is not None and m.name not in only:
            continue
        cycle = periods_ms.get(m.name, m.cycle_time)
        if not cycle:
            continue
        rows.append(LoadRow(m.name, m.frame_id, m.length, float(cycle), len(mux_pages(m)),
                            frame_bits(m.length, m.is_extended_frame)))
    return rows


def bus_load_table(db: Database, periods_ms: Mapping[str, float] | None = None,
                   bitrates: tuple[float, ...] = (500e3, 1e6),
                   only: Collection[str] | None = None) -> str:
    rows = bus_load(db, periods_ms, only)
    head = "| message | ID | bytes | cycle ms | frames/cycle | worst bits |" + "".join(
        f" load @ {b / 1e3:g} kbit/s |" for b in bitrates)
    lines = [head, "|" + "---|" * (6 + len(bitrates))]
    for r in rows:
        lines.append(f"| {r.name} | 0x{r.frame_id:03X} | {r.length} | {r.cycle_ms:g} | "
                     f"{r.frames_per_cycle} | {r.bits} |"
                     + "".join(f" {100 * r.load(b):.1f} % |" for b in bitrates))
    lines.append("| **total** | | | | | |" + "".join(
        f" **{100 * sum(r.load(b) for r in rows):.1f} %** |" for b in bitrates))
    return "\n".join(lines)
