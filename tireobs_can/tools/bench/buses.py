"""The bench's test buses: a bus without I/O, and a link between two processes (stand-in for
vcan0 on a kernel without CAN). Never on the daemon's import path."""

from __future__ import annotations

import contextlib
import os
import select
import socket
import struct
import time
from typing import Any

import can


class NullBus(can.BusABC):
    """A bus that accepts every frame and receives none: a tick without I/O."""

    def __init__(self) -> None:
        super().__init__(channel="null")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


class UnixSocketBus(can.BusABC):
    """A CAN link between two processes over AF_UNIX sequenced packets (stamp, ID, DLC, data).

    The bench's stand-in for vcan0 on a kernel without CAN: like a SocketCAN raw socket it
    costs one system call per frame and one poll per wait, keeps sender and estimator in
    separate processes, as they are deployed (no shared interpreter lock), and buffers frames
    by the byte (no datagram-count limit, as SocketCAN's receive buffer). The stamp is the
    sender's wall clock, as the kernel stamps a SocketCAN frame on arrival. Each bus listens on
    ``channel`` for one sender and sends to the bus listening on ``peer``.
    """

    FRAME = struct.Struct("<dIB8s")

    def __init__(self, channel: str, peer: str | None = None, **kwargs: Any) -> None:
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.listener.bind(channel)
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.rx: socket.socket | None = None  # the sender's connection, once it connects
        self.tx: socket.socket | None = None
        self.path, self.peer = channel, peer
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = self.FRAME.pack(time.time(), msg.arbitration_id, msg.dlc, bytes(msg.data))
        try:
            if self.tx is None:
                tx = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
                tx.connect(self.peer)  # type: ignore[arg-type]
                tx.setblocking(False)
                self.tx = tx
            if not select.select([], [self.tx], [], 0.005 if timeout is None else timeout)[1]:
                raise can.CanOperationError("send: the receiver's buffer stays full")
            self.tx.send(data)
        except OSError as err:  # no receiver (yet, or any more)
            raise can.CanOperationError(f"send: {err}") from err

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # select, as python-can's socketcan does: its timeout has microseconds, where a socket
        # timeout is rounded up to whole milliseconds (poll)
        sock = self.rx if self.rx is not None else self.listener
        if not select.select([sock], [], [], timeout)[0]:
            return None, False
        if self.rx is None:
            self.rx = self.listener.accept()[0]
            self.rx.setblocking(False)
            return None, False
        try:
            raw = self.rx.recv(64)
        except BlockingIOError:
            return None, False
        if not raw:  # the sender went away; wait for the next one
            self.rx.close()
            self.rx = None
            return None, False
        stamp, can_id, dlc, data = self.FRAME.unpack(raw)
        return can.Message(timestamp=stamp, arbitration_id=can_id, is_extended_id=False,
                           dlc=dlc, data=data[:dlc], is_rx=True), False

    def c_tick_fds(self) -> tuple[int, int, str]:
        """The sockets the C tick reads and writes (daemon/ctick.py), connected as recv and
        send connect them (-1: not yet), and their frames' format."""
        if self.rx is None:
            with contextlib.suppress(BlockingIOError):
                self.rx = self.listener.accept()[0]
                self.rx.setblocking(False)
        if self.tx is None and self.peer is not None:
            tx = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                tx.connect(self.peer)
                tx.setblocking(False)
                self.tx = tx
            except OSError:  # no receiver yet
                tx.close()
        return (self.rx.fileno() if self.rx is not None else -1,
                self.tx.fileno() if self.tx is not None else -1, "record")

    def c_tick_closed(self) -> None:
        """The C tick read the sender's end: wait for the next one."""
        if self.rx is not None:
            self.rx.close()
            self.rx = None

    def shutdown(self) -> None:
        super().shutdown()
        for sock in (self.rx, self.tx, self.listener):
            if sock is not None:
                sock.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)
