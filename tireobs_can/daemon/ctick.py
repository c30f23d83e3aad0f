"""The daemon's tick in C (``_tick.c``, loaded with ctypes): the per-tick work of
:class:`~tireobs_can.daemon.service.EstimatorService` on the project's own network.

One C call a tick reads the socket's queued frames (``recvmmsg``), checks them, steps the
kernel and the accelerometer aid, encodes the due estimate frames and sends them
(``sendmmsg``); the frames are the Python tick's bit for bit (tests/daemon/test_ctick.py). The
service keeps the rest: pacing, the bus and its reopening, the diag pages, the calibration
(fed from the tick's records), telemetry and systemd. Where the C tick cannot run (a car's
profile, a lockstep run, a bus without a socket, the float reference) the Python tick runs and
:func:`why_not` says why, for the start line.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from tireobs_can.core import kernel
from tireobs_can.core.abi import CONSTANTS, ctypes_struct
from tireobs_can.core.abi import load as abi_load
from tireobs_can.core.calibration import UNUSABLE, OnlineCalibration
from tireobs_can.core.friction import Grip, grip_of
from tireobs_can.core.types import VehicleEstimate, WheelEstimate
from tireobs_can.errors import Reject
from tireobs_can.protocol.network import (
    GRIP_MESSAGES,
    OUTPUT_MESSAGES,
    MessageCodec,
    grip_signals,
    wheel_signals,
)

if TYPE_CHECKING:
    from tireobs_can.daemon.phase import PhaseLock
    from tireobs_can.daemon.service import EstimatorService
    from tireobs_can.runtime.timing import Histogram, Pacer

__all__ = ["TX_BUFFER", "TX_FD", "TX_NONE", "CTick", "Codec", "bus_fds", "why_not"]

TickParams, TickState = ctypes_struct("tick_params"), ctypes_struct("tick_state")
TickFrame, TickMessage = ctypes_struct("tick_frame"), ctypes_struct("tick_message")
TickClock = ctypes_struct("tick_clock")
TX_NONE, TX_FD, TX_BUFFER = 0, 1, 2
FORMATS = {"socketcan": 0, "record": 1}  # struct can_frame; the bench's AF_UNIX record
SLOTS = ("wheel_speed", "brake_pressure", "drive_torque", "acceleration")  # _tick.c's IN_*
OUTPUTS = (*OUTPUT_MESSAGES, *GRIP_MESSAGES)  # _tick.c's OUT_*
DIAG = OUTPUTS.index("EstimatorDiag")  # the diag pages are Python's
FLAGS = {"remote": 1, "error": 2, "fd": 4}
I64, D, VP = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
DRAIN = 200  # ticks of calibration records before they are fed to it (the ring holds 256)


def _load() -> tuple[ctypes.CDLL | None, str]:
    lib, why = abi_load("daemon/_tick")
    if lib is None:
        return None, why
    lib.tick_init.argtypes = [VP, VP]
    lib.tick_init.restype = None
    lib.tick_run.argtypes = [VP, VP, D, D, I64, I64, ctypes.c_int, VP, I64, ctypes.c_int,
                             ctypes.c_int, VP, VP, VP]
    lib.tick_run.restype = I64
    lib.tick_loop.argtypes = [VP, VP, VP, I64, ctypes.c_int, ctypes.c_int, ctypes.c_int, VP]
    lib.tick_loop.restype = I64
    lib.tick_decode.argtypes = [VP, ctypes.c_char_p, ctypes.c_int, VP]
    lib.tick_decode.restype = ctypes.c_int
    lib.tick_encode.argtypes = [VP, VP, ctypes.c_int, VP]
    lib.tick_encode.restype = None
    return lib, ""


_LIB, WHY_NOT = _load()


def _signal_names(codec: MessageCodec) -> tuple[str, ...]:
    """The signals _tick.c reads or writes, in its order."""
    if codec.name == "VehicleSpeedEst":
        return ("VehicleSpeed", *wheel_signals(codec.name))
    if codec.name == "EstimatorStatus":
        return (*wheel_signals(codec.name), "SpeedValid", "Mode", "DeadlineMisses",
                "RejectedFrames")
    if codec.name in GRIP_MESSAGES:
        return grip_signals(codec.name)
    return wheel_signals(codec.name)


def _message(codec: MessageCodec) -> Any:
    """The table of a message for _tick.c: ValueError where its layout is not one it packs."""
    layout = codec.layout
    if layout is None or codec.length > 8 or codec.mux is not None:
        raise ValueError(f"{codec.name}: not a plain message of integer signals")
    fields = {f.name: f for f in layout.fields}
    names = _signal_names(codec)
    if set(codec.specs) != set(names) or len(names) > len(TickMessage().signal):
        raise ValueError(f"{codec.name}: signals {sorted(codec.specs)}, _tick.c knows {names}")
    m = TickMessage(frame_id=codec.frame_id, length=codec.length, n_signals=len(names),
                    cycle_time=codec.cycle_time)
    m.data_ids[:] = list(codec.data_ids)
    for i, name in enumerate(names):
        f, spec, s = fields[name], codec.specs[name], m.signal[i]
        if f.big:
            raise ValueError(f"{codec.name}.{name}: big-endian")
        s.shift, s.bits, s.is_signed = f.shift, f.mask.bit_length(), int(f.sign_bit != 0)
        s.scale, s.offset, s.lo, s.hi, s.tol = (spec.scale, spec.offset, spec.minimum,
                                                spec.maximum, spec.tol)
        if spec.invalid is not None:
            s.has_invalid = 1
            s.invalid_raw = round((spec.invalid - spec.offset) / spec.scale)
        elif codec.name in OUTPUTS[:2] or (codec.name in GRIP_MESSAGES and "State" not in name
                                           and name != "Surface"):
            # an estimate not VALID, a grip not known, must have a value to go out as
            raise ValueError(f"{codec.name}.{name}: no invalid value")
    return m


class Codec:
    """_tick.c's codec of one message (``decode``, ``encode``): the tests hold it against
    :class:`~tireobs_can.protocol.network.MessageCodec`."""

    def __init__(self, codec: MessageCodec) -> None:
        assert _LIB is not None
        self.lib, self.m = _LIB, _message(codec)
        self.names = _signal_names(codec)
        self._x = (D * len(self.names))()
        self._frame = (ctypes.c_uint8 * 8)()

    def decode(self, data: bytes) -> dict[str, float] | Reject:
        """The signals' values (NaN: invalid), or why the frame is rejected."""
        why = self.lib.tick_decode(ctypes.byref(self.m), bytes(data), len(data),
                                   ctypes.byref(self._x))
        return Reject(why) if why >= 0 else dict(zip(self.names, self._x))

    def encode(self, values: dict[str, float | None], counter: int) -> bytes:
        xs: list[Any] = []
        for n in self.names:
            x = values[n]
            xs.append(math.nan if x is None else x)
        self._x[:] = xs
        self.lib.tick_encode(ctypes.byref(self.m), ctypes.byref(self._x), counter,
                             ctypes.byref(self._frame))
        return bytes(self._frame[:self.m.length])


def why_not(svc: EstimatorService) -> str:
    """Why the C tick cannot run this service ("" where it can)."""
    if _LIB is None:
        return f"the C tick is unavailable ({WHY_NOT})"
    if not svc.cfg.service.c_tick:
        return "service.c_tick is false"
    if svc.binding.vehicle is not None:
        return f"the {svc.binding.profile.name} profile's inputs are the Python tick's"
    if svc.lockstep is not None:
        return "a lockstep run"
    if not isinstance(getattr(svc.vehicle, "_impl", None), kernel.CompiledVehicle):
        return "the observers are the float reference"
    if svc.aid is not None and not isinstance(svc.aid, kernel.CompiledAid):
        return "the accelerometer aid is the Python reference"
    if svc.grip is not None and not isinstance(svc.grip, kernel.CompiledFriction):
        return "the road's grip is the Python reference"
    try:
        for codec, *_rest in svc.schedule:
            if codec.name != "EstimatorDiag":
                _message(codec)
    except ValueError as err:
        return str(err)
    return ""


def bus_fds(bus: Any) -> tuple[int, int, str] | None:
    """(receive socket, send socket, frame format) of a bus the C tick can read and write:
    python-can's SocketCAN bus, or one that says (``c_tick_fds()``); None otherwise."""
    fds = getattr(bus, "c_tick_fds", None)
    if fds is not None:
        rx, tx, kind = fds()
        return int(rx), int(tx), str(kind)
    sock = getattr(bus, "socket", None)
    if sock is not None and type(bus).__name__ == "SocketcanBus":
        return sock.fileno(), sock.fileno(), "socketcan"
    return None


class CTick:
    """The C tick of ``svc``: its parameters and state, and the counters the service reports."""

    def __init__(self, svc: EstimatorService, frame_format: str = "socketcan") -> None:
        assert _LIB is not None
        self.lib = _LIB
        self.svc = svc
        p = self.p = TickParams()
        impl = svc.vehicle._impl  # type: ignore[union-attr]
        assert isinstance(impl, kernel.CompiledVehicle)  # (why_not: the kernel's observers)
        p.kernel = impl.hp
        inputs = svc.inputs
        s = self.s = TickState()
        for i, slot in enumerate(SLOTS):
            name = inputs.name_of.get(slot)
            if name is None:
                continue
            codec = svc.net[name]
            p.input[i] = _message(codec)
            s.input[i].dbc_budget = inputs.dbc_budget[name]
            s.input[i].cm_timeout = inputs.monitors[codec.frame_id].timeout
            s.input[i].optional = int(name in inputs.optional)
        for k, (codec, _msg, every, phase) in enumerate(svc.schedule):
            assert codec.name == OUTPUTS[k]
            if k != DIAG:
                p.output[k] = _message(codec)
            else:  # the diag pages: Python's (p.output[DIAG] only says it is scheduled)
                p.output[k].frame_id, p.output[k].length = codec.frame_id, codec.length
            p.every[k], p.phase[k] = every, phase
        if svc.grip is not None:
            assert isinstance(svc.grip, kernel.CompiledFriction)
            p.grip = svc.grip.cp
            p.has_grip = 1
        if svc.aid is not None:
            assert isinstance(svc.aid, kernel.CompiledAid)
            p.aid = svc.aid.cp
            p.has_aid = 1
        p.frame_format = FORMATS[frame_format]
        p.gaps_on_stamps = int(inputs.gaps_on_stamps)
        p.transmit = int(svc.transmit)
        p.unusable = int(UNUSABLE)
        p.brake_gain = svc.cfg.brake_gain
        self.lib.tick_init(ctypes.byref(p), ctypes.byref(s))
        self._out = (TickFrame * int(CONSTANTS["TICK_OUTPUTS"]))()
        self._in = (TickFrame * int(CONSTANTS["TICK_BATCH"]))()
        self._n_out, self._closed = I64(), ctypes.c_int()
        a = ctypes.addressof
        self._args = (a(p), a(s))
        self._tail = (a(self._out), a(self._n_out), a(self._closed))
        self.closed = False  # the last run's sender went away (a record socket's EOF)
        self.clock = TickClock()

    def loop(self, pacer: Pacer, phase: PhaseLock | None, max_ticks: int, rx_fd: int, tx: int,
             tx_fd: int, lateness: Histogram, latency: Histogram) -> int:
        """Up to ``max_ticks`` ticks paced in C on ``pacer``'s grid (its twin, and the phase
        lock's where ``phase``): returns after a tick whose diag page is due, a failed read
        (-errno), the sender's end, or ``max_ticks``; the ticks run. ``pacer`` and ``phase``
        are left as their Python loop would leave them; what was measured goes to
        ``lateness`` and ``latency``."""
        c = self.clock
        c.period, c.spin, c.deadline, c.last_tick = (pacer.period, pacer.spin, pacer.deadline,
                                                     pacer.last_tick)
        c.shifted, c.ticks, c.missed = pacer.shifted, pacer.ticks, pacer.missed
        c.phase_lock = int(phase is not None)
        if phase is not None:
            c.margin, c.target, c.jitter, c.mean, c.frames = (
                phase.margin, phase.target, phase.jitter, phase.mean, phase.frames)
        n = self.lib.tick_loop(*self._args, ctypes.addressof(c), max_ticks, rx_fd, tx, tx_fd,
                               ctypes.addressof(self._closed))
        self.closed = bool(self._closed.value)
        pacer.deadline, pacer.last_tick, pacer.shifted = c.deadline, c.last_tick, c.shifted
        pacer.ticks, pacer.missed = int(c.ticks), int(c.missed)
        if phase is not None:
            phase.target, phase.jitter, phase.mean, phase.frames = (
                c.target, c.jitter, c.mean, int(c.frames))
        for x in c.lateness[:c.n_lateness]:
            lateness.add(x)
        for x in c.latency[:c.n_latency]:
            latency.add(x)
        self._drain_when_full()
        return int(n)

    def run_frames(self, now: float, dt: float, slot: int, misses: int,
                   frames: Sequence[tuple[int, bytes | bytearray, float | None, int]]
                   ) -> list[tuple[int, bytes]]:
        """One tick on frames in memory ``(frame ID, data, stamp or None, flags)`` (at most
        64): the frames it sends, ``(frame ID, data)``."""
        buf = self._in
        for k, (fid, data, stamp, flags) in enumerate(frames):
            f = buf[k]
            f.frame_id, f.flags, f.length = fid, flags, min(len(data), 8)
            f.stamp = stamp if stamp else math.nan
            f.data[:f.length] = list(data[:8])
        self.lib.tick_run(*self._args, now, dt, slot, misses, -1, ctypes.addressof(buf),
                          len(frames), TX_BUFFER, -1, *self._tail)
        self._drain_when_full()
        return [(self._out[j].frame_id, bytes(self._out[j].data[:self._out[j].length]))
                for j in range(self._n_out.value)]

    # -- what the service reports ----------------------------------------------------------

    def _drain_when_full(self) -> None:
        if self.s.n_calibration >= DRAIN:
            self.drain_calibration(self.svc.calibration)

    def drain_calibration(self, calibration: OnlineCalibration | None) -> None:
        """The ticks' calibration inputs since the last drain, into ``calibration``."""
        s = self.s
        if calibration is not None:
            for c in s.calibration[:s.n_calibration]:
                calibration.add(c.dt, c.a, c.v, c.usable != 0.0, c.wheel_speed, c.drive,
                                c.brake, c.torque_known != 0.0)
        s.n_calibration = 0

    def estimate(self) -> VehicleEstimate:
        """The last tick's estimate (after the aid)."""
        e = self.s.est
        h = kernel._HEALTH
        wheels = tuple(WheelEstimate(w.omega, w.v, w.force, w.slip, w.theta1, w.theta2,
                                     h[int(w.health)]) for w in e.wheel)
        return VehicleEstimate(e.v, e.v_valid != 0.0, int(e.wheels_used), wheels)

    def grip(self) -> Grip:
        """The last tick's road grip."""
        g = self.s.grip
        return grip_of(g.mu_used, g.mu_max, g.mu_lo, g.mu_hi, g.state)

    def sync(self) -> None:
        """The service's counters and mirrors from the C state (for its reports)."""
        svc, s, inp = self.svc, self.s, self.svc.inputs
        inp.rejected[:] = [int(x) for x in s.rejected]
        for i, slot in enumerate(SLOTS):
            name = inp.name_of.get(slot)
            if name is None:
                continue
            src = s.input[i]
            inp.accepted[name] = int(src.accepted)
            inp.received_at[name] = src.received_at
            inp.budget[name] = src.budget
            inp.monitors[svc.net[name].frame_id].lost = int(src.cm_lost)
        inp.superseded = int(s.superseded)
        inp.wheel_speed[:] = list(s.wheel_speed)
        inp.brake_pressure[:] = list(s.brake_pressure)
        inp.drive_torque[:] = list(s.drive_torque)
        for k, (codec, *_rest) in enumerate(svc.schedule):
            if k != DIAG:
                svc.sent[codec.name] = int(s.sent[k])
        svc.tx_errors = int(s.tx_errors)
        svc.withheld = int(s.withheld)
        svc.health = [int(h) for h in s.health]
        svc.torque_ok = bool(s.torque_ok)
        svc.estimate = self.estimate()
        if svc.grip is not None:
            svc.grip_estimate = self.grip()
        self.drain_calibration(svc.calibration)

    @property
    def rejected_total(self) -> int:
        return sum(int(x) for x in self.s.rejected)

    @staticmethod
    def reason(rejected_before: Sequence[int], rejected_now: Sequence[int]) -> str:
        """The reasons whose count rose, for a warning."""
        return ", ".join(r.name.lower() for r in Reject
                         if rejected_now[r] != rejected_before[r]) or "none"
