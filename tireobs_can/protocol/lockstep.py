"""The test bench's lockstep handshake on the bus (docs/can.md#lockstep), both ends' codec.

In a lockstep run the plant emulator, not the wall clock, paces the estimator: after the frames
of each sample it sends ``BenchSync`` with the sample's plant time, and sends the next sample
only once the estimator has ticked up to that time and answered ``BenchSyncAck`` with the same
time. Both frames are E2E protected as every message of the network; the time is an unsigned
32-bit count of microseconds from the run's start (it wraps after 71 minutes).
"""

from __future__ import annotations

from tireobs_can.errors import DbcError
from tireobs_can.protocol.network import SYNC_ACK_MESSAGE, SYNC_MESSAGE, MessageCodec, Network

WRAP_US = 1 << 32


def to_us(t: float) -> int:
    """A plant time (s) as the handshake's microsecond count."""
    return round(t * 1e6) % WRAP_US


class LockstepCodec:
    """Encode and decode the two handshake frames of a network's DBC."""

    def __init__(self, network: Network) -> None:
        try:
            self.sync: MessageCodec = network[SYNC_MESSAGE]
            self.ack: MessageCodec = network[SYNC_ACK_MESSAGE]
        except KeyError:
            raise DbcError(f"a lockstep run needs the messages {SYNC_MESSAGE} and "
                           f"{SYNC_ACK_MESSAGE} in the DBC (dbc/tireobs.dbc has them)") from None

    def sync_frame(self, t_us: int) -> bytearray:
        return self.sync.encode({"BenchSyncTime": t_us})

    def ack_frame(self, t_us: int) -> bytearray:
        return self.ack.encode({"BenchSyncAckTime": t_us})

    def sync_time(self, data: bytes | bytearray) -> int:
        """The time a sync frame carries; FrameError when it fails its checks."""
        return int(self.sync.decode(data)["BenchSyncTime"])

    def ack_time(self, data: bytes | bytearray) -> int:
        return int(self.ack.decode(data)["BenchSyncAckTime"])
