"""A bus that keeps what the estimator service sends and receives nothing: its tick driven by
hand, frames handed to it directly (no clock, no threads)."""

from __future__ import annotations

import can


class CaptureBus(can.BusABC):
    """Keeps what the service sends; receives nothing (frames are handed to it directly)."""

    def __init__(self) -> None:
        super().__init__(channel="capture")
        self.sent: list[tuple[int, bytes]] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((msg.arbitration_id, bytes(msg.data)))

    def _recv_internal(self, timeout: float | None):
        return None, False
