"""The ECU's step: the fixed-point estimator with raw DBC integers in and out (pure, integers only).

What an ECU's 1 ms task calls straight from its frame buffers, and the reference of the firmware's
``fxp_ecu_step`` (``fxp.c``), bit for bit:

    ecu = EcuEstimator(EcuGains.from_params(ObserverParams()))
    out = ecu.step_raw(dt_us, wheel_speed_raw, brake_pressure_raw, drive_torque_raw)

Inputs are the raw values of the WheelSpeeds, BrakePressures and DriveTorque signals and the
microseconds since the previous call; outputs are the raw values of TireForce_*, Slip_*, Health_*,
VehicleSpeed and SpeedValid (the signal's invalid raw value where the estimate is not VALID).
Bad input saturates and is flagged per wheel (:class:`Fault`), never overflows:

- a wheel speed that is the invalid raw value, or out of the DBC's range, is a lost sample;
- a brake pressure or drive torque out of range saturates to the range; the invalid raw value
  keeps the wheel's last torque; either way that wheel's outputs are not VALID (STALE) this call;
- dt is 0 .. 2^32-1 us: 0 is a measurement without prediction, anything beyond the gap limit
  restarts the wheel (RESET) as the float boundary does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntFlag

from tireobs_can.core.observer import ObserverParams
from tireobs_can.core.observer_fixed import (
    STEP_CAP,
    FixedGains,
    FixedPointObserver,
    clip,
    mul,
    sat32,
)
from tireobs_can.core.types import Health
from tireobs_can.core.vehicle import DEFAULT_BRAKE_GAIN, FixedFusion, FusionParams, fuse_fixed

U32_MAX = 2**32 - 1


class Fault(IntFlag):
    """Per-wheel input faults of one call (fxp_ecu_out.faults)."""

    SPEED_INVALID = 1  # the wheel speed is the DBC's invalid raw value: a lost sample
    SPEED_RANGE = 2  # the wheel speed is outside the DBC's range: a lost sample
    PRESSURE = 4  # brake pressure invalid (last torque kept) or out of range (saturated)
    TORQUE = 8  # drive torque invalid (last torque kept) or out of range (saturated)


@dataclass(frozen=True)
class RawSignal:
    """A signal's raw encoding: physical = factor * raw; valid raws in [lo, hi]; ``invalid``."""

    factor: float
    lo: int
    hi: int
    invalid: int


@dataclass(frozen=True)
class EcuScaling:
    """The DBC's encodings of the ECU's inputs and outputs (defaults: tireobs.dbc, checked
    against it by the tests; :func:`tireobs_can.protocol.network.ecu_scaling` reads any)."""

    wheel_speed: RawSignal = RawSignal(0.0625, 0, 8000, 8191)  # rad/s
    brake_pressure: RawSignal = RawSignal(0.1, 0, 2500, 4095)  # bar
    drive_torque: RawSignal = RawSignal(1.0, -4000, 4000, -4096)  # N m
    force: RawSignal = RawSignal(4.0, -4095, 4095, -4096)  # N
    speed: RawSignal = RawSignal(0.01, 0, 65534, 65535)  # m/s
    slip: RawSignal = RawSignal(0.005, -255, 255, -256)  # 1


def _k(x: float, shift: int) -> int:
    """A conversion constant: x in units of 2^-shift, which must fit an int32."""
    k = round(x * 2**shift)
    if not -(2**31) <= k < 2**31:
        raise ValueError(f"conversion constant {x} does not fit an int32 at shift {shift}")
    return k


@dataclass(frozen=True)
class EcuGains:
    """Everything the ECU's step needs, as int32 (fxp_ecu_gains): made offline, flashed."""

    params: ObserverParams
    obs: FixedGains
    fusion: FixedFusion
    k_n: int  # dt_us -> steps, shift 32
    k_ws: int  # wheel speed raw -> Q16 rad/s, shift 8
    k_bp: int  # brake pressure raw -> Q4 N m of brake torque, shift 8
    k_dq: int  # drive torque raw -> Q4 N m, shift 8
    k_fo: int  # Q4 N -> force raw, shift 24
    k_vo: int  # Q16 m/s -> speed raw, shift 24
    k_so: int  # Q15 slip -> slip raw, shift 24
    scaling: EcuScaling

    @classmethod
    def from_params(cls, params: ObserverParams | None = None,
                    brake_gain: float = DEFAULT_BRAKE_GAIN, fusion: FusionParams | None = None,
                    scaling: EcuScaling | None = None) -> EcuGains:
        p = params or ObserverParams()
        sc = scaling or EcuScaling()
        return cls(
            params=p,
            obs=FixedGains.from_params(p),
            fusion=FixedFusion.from_params(fusion or FusionParams(), p.max_step),
            k_n=_k(1e-6 / p.max_step, 32),
            k_ws=_k(sc.wheel_speed.factor * 2**16, 8),
            k_bp=_k(brake_gain * sc.brake_pressure.factor * 16, 8),
            k_dq=_k(sc.drive_torque.factor * 16, 8),
            k_fo=_k(1.0 / (16 * sc.force.factor), 24),
            k_vo=_k(1.0 / (65536 * sc.speed.factor), 24),
            k_so=_k(1.0 / (32768 * sc.slip.factor), 24),
            scaling=sc,
        )


@dataclass(frozen=True)
class EcuOutput:
    """One call's raw output signals, per wheel FL FR RL RR."""

    force: tuple[int, ...]
    slip: tuple[int, ...]
    health: tuple[int, ...]
    faults: tuple[int, ...]
    speed: int
    speed_valid: bool
    wheels_used: int


class EcuEstimator:
    """Four fixed-point wheel observers and the integer fusion behind raw DBC integers."""

    def __init__(self, gains: EcuGains) -> None:
        self.gains = gains
        self.observers = [FixedPointObserver(gains.params) for _ in range(4)]

    def reset(self) -> None:
        """fxp_ecu_init: every wheel waits for its first wheel speed."""
        for o in self.observers:
            o.reset(None)

    def step_raw(self, dt_us: int, wheel_speed: Sequence[int], brake_pressure: Sequence[int],
                 drive_torque: Sequence[int]) -> EcuOutput:
        """fxp_ecu_step. Raw values beyond int32 saturate to it (what C's int32 could hold)."""
        c = self.gains
        sc = c.scaling
        ws_s, bp_s, dq_s = sc.wheel_speed, sc.brake_pressure, sc.drive_torque
        n = min((clip(dt_us, 0, U32_MAX) * c.k_n + (1 << 31)) >> 32, STEP_CAP)
        health, faults, force, slip, trusted = [], [], [], [], []
        for i, o in enumerate(self.observers):
            ws, bp, dq = sat32(wheel_speed[i]), sat32(brake_pressure[i]), sat32(drive_torque[i])
            fault = Fault(0)
            y: int | None = None
            if ws == ws_s.invalid:
                fault |= Fault.SPEED_INVALID
            elif ws < 0 or ws > ws_s.hi:
                fault |= Fault.SPEED_RANGE
            else:
                y = mul(ws, c.k_ws, 8)
            if bp == bp_s.invalid or bp < 0 or bp > bp_s.hi:
                fault |= Fault.PRESSURE
            if dq == dq_s.invalid or dq < -dq_s.hi or dq > dq_s.hi:
                fault |= Fault.TORQUE
            if bp == bp_s.invalid or dq == dq_s.invalid:
                torque = o.torque
            else:  # T = drive torque - brake gain x pressure, Q4
                torque = sat32(mul(clip(dq, -dq_s.hi, dq_s.hi), c.k_dq, 8)
                               - mul(clip(bp, 0, bp_s.hi), c.k_bp, 8))
            o.step_n(n, y, torque)
            h = o.health_bits()
            if fault & (Fault.PRESSURE | Fault.TORQUE):
                h = (h & ~Health.VALID) | Health.STALE
            trusted.append(o.speed_trusted and bool(h & (Health.VALID | Health.STANDSTILL)))
            health.append(int(h))
            faults.append(int(fault))
            force.append(clip(mul(o.f, c.k_fo, 24), -sc.force.hi, sc.force.hi))
            slip.append(clip(mul(o.slip_q15(), c.k_so, 24), -sc.slip.hi, sc.slip.hi))
        v, used, valid = fuse_fixed(self.observers, trusted, c.fusion, n)
        speed = clip(mul(v, c.k_vo, 24), 0, sc.speed.hi) if valid else sc.speed.invalid
        for i in range(4):
            if not valid:
                health[i] = int((health[i] & ~Health.VALID) | Health.DEAD_RECKONED)
            if not health[i] & Health.VALID:
                force[i], slip[i] = sc.force.invalid, sc.slip.invalid
        return EcuOutput(tuple(force), tuple(slip), tuple(health), tuple(faults), speed, valid,
                         used)
