"""systemd's notification protocol: one datagram per message to ``$NOTIFY_SOCKET`` (adapter).

Written by hand: the protocol is a datagram of ``KEY=VALUE`` lines to a Unix socket, a dozen
lines with no dependency, and it must never raise into the 1 kHz loop (a library would not add
anything but a dependency). A no-op when ``NOTIFY_SOCKET`` is unset (not started by systemd);
``@name`` is an abstract socket address. ``WATCHDOG_USEC`` (with ``WATCHDOG_PID``, if set,
naming this process) says how often systemd wants ``WATCHDOG=1``; :meth:`watchdog_due` paces
the pings at half that interval, called from the loop itself so a stalled loop stops pinging.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping


class SystemdNotifier:
    def __init__(self, env: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        env = os.environ if env is None else env
        self.clock = clock
        self.address: str | None = None
        self.sock: socket.socket | None = None
        self.errors = 0  # messages that could not be sent (never raised)
        path = env.get("NOTIFY_SOCKET", "")
        if path.startswith("@"):
            path = "\0" + path[1:]
        if path:
            try:
                self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self.address = path
            except OSError:
                self.errors += 1
        self.watchdog_interval: float | None = None  # s between pings systemd asks for
        usec, pid = env.get("WATCHDOG_USEC", ""), env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            self.watchdog_interval = int(usec) / 1e6
        self._next_ping = -1.0

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def notify(self, message: str) -> bool:
        """Send one message; False (counted, never raised) if it could not be sent."""
        if self.sock is None or self.address is None:
            return False
        try:
            self.sock.sendto(message.encode(), self.address)
            return True
        except OSError:
            self.errors += 1
            return False

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def watchdog_due(self) -> bool:
        """Ping ``WATCHDOG=1`` if half the interval has passed; True if a ping was sent."""
        if self.watchdog_interval is None or self.sock is None:
            return False
        now = self.clock()
        if now < self._next_ping:
            return False
        self._next_ping = now + self.watchdog_interval / 2
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
