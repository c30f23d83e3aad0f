"""The ECU's boundary: the constants of ``fxp_ecu_step`` (fxp.c), raw DBC integers in and out.

What an ECU's 1 ms task calls straight from its frame buffers; the host runs the same C
(:class:`tireobs_can.core.kernel.CompiledEcu`):

    ecu = CompiledEcu(EcuGains.from_params(ObserverParams()))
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

from dataclasses import dataclass
from enum import IntFlag

from tireobs_can.core.fixed import FixedFusion, FixedGains
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, FusionParams, ObserverParams

# fxp_ecu_gains after the observer's gains and the fusion: each conversion's constant, then the
# signal's largest valid raw value and its invalid one
IO_FIELDS = ("k_n", "k_ws", "ws_max", "ws_invalid", "k_bp", "bp_max", "bp_invalid", "k_dq",
             "dq_max", "dq_invalid", "k_fo", "force_max", "force_invalid", "k_vo", "speed_max",
             "speed_invalid", "k_so", "slip_max", "slip_invalid")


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

    def io(self) -> dict[str, int]:
        """The conversions and raw bounds of fxp_ecu_gains, by IO_FIELDS' names."""
        sc = self.scaling
        return {"k_n": self.k_n,
                "k_ws": self.k_ws, "ws_max": sc.wheel_speed.hi,
                "ws_invalid": sc.wheel_speed.invalid,
                "k_bp": self.k_bp, "bp_max": sc.brake_pressure.hi,
                "bp_invalid": sc.brake_pressure.invalid,
                "k_dq": self.k_dq, "dq_max": sc.drive_torque.hi,
                "dq_invalid": sc.drive_torque.invalid,
                "k_fo": self.k_fo, "force_max": sc.force.hi, "force_invalid": sc.force.invalid,
                "k_vo": self.k_vo, "speed_max": sc.speed.hi, "speed_invalid": sc.speed.invalid,
                "k_so": self.k_so, "slip_max": sc.slip.hi, "slip_invalid": sc.slip.invalid}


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
