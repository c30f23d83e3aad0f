"""The compiled kernel (``_kernel.c`` with ``fxp.c``, loaded with ctypes): the one observer the
daemon's tick, the replay and the MCU firmware all run.

``fxp.c`` is the integer step; ``_kernel.c`` puts a float boundary around it for the host. The
structs come from one table (:mod:`tireobs_can.core.abi`); a library built from other sources
than those installed beside it is refused (:mod:`tireobs_can.build_id`), and so is one whose
struct sizes disagree with the table. Without it the float reference runs instead, much slower
(``available()`` and ``WHY_NOT`` say which and why).

    vehicle = CompiledVehicle(params, brake_gain)                  # if available()
    estimate = vehicle.step(dt, wheel_speeds, brake_pressures, drive_torques)
    ecu = CompiledEcu(EcuGains.from_params(params))                # the firmware's raw step
    aid = CompiledAid(accel_params(params))        # the accelerometer aid (aid.c), same bits
    grip = CompiledFriction(FrictionParams())      # the road's grip (friction.c), same bits
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import fields
from typing import cast

import numpy as np

from tireobs_can.core import abi
from tireobs_can.core.abi import WHEELS, ctypes_struct
from tireobs_can.core.abi import load as abi_load
from tireobs_can.core.acceleration import AccelParams
from tireobs_can.core.ecu import EcuGains, EcuOutput
from tireobs_can.core.fixed import FixedFusion, FixedGains
from tireobs_can.core.friction import (
    GRIP_COLUMNS,
    SURFACE_EDGES,
    FrictionParams,
    Grip,
    curve_family,
    grip_of,
)
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, FusionParams, ObserverParams
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate
from tireobs_can.core.vehicle import run_columns

D, I64 = ctypes.c_double, ctypes.c_int64
HostParams, HostState = ctypes_struct("host_params"), ctypes_struct("host_state")
VehicleOut, EcuGainsC = ctypes_struct("host_vehicle_out"), ctypes_struct("fxp_ecu_gains")
FxpState, EcuOut = ctypes_struct("fxp_state"), ctypes_struct("fxp_ecu_out")
AidParams, AidState = ctypes_struct("host_aid_params"), ctypes_struct("host_aid_state")
TorqueFramesState = ctypes_struct("host_torque_frames")
FrictionParamsC = ctypes_struct("host_friction_params")
FrictionStateC = ctypes_struct("host_friction_state")
OUT_LEN = ctypes.sizeof(VehicleOut) // 8  # v, v_valid, wheels_used, 7 values a wheel
_HEALTH = tuple(Health(i) for i in range(256))  # every combination of the bits, made once


def _load() -> tuple[ctypes.CDLL | None, str]:
    """The library, or None and why not (the float reference then runs)."""
    lib, why = abi_load("core/_kernel")
    if lib is None:
        return None, why
    vp = ctypes.c_void_p
    lib.host_init.argtypes = [vp, vp]
    lib.host_vehicle_step.argtypes = [vp, vp, D, vp, vp, vp, vp, vp]
    lib.host_vehicle_run.argtypes = [vp, vp, I64, I64, D, *[vp] * 9]
    lib.fxp_ecu_init.argtypes = [vp, vp]
    lib.fxp_ecu_step.argtypes = [vp, vp, ctypes.c_uint32, vp, vp, vp, vp]
    lib.host_aid_init.argtypes = [vp, vp]
    lib.host_aid_step.argtypes = [vp, vp, D, D, vp, vp, vp]
    lib.host_aid_run.argtypes = [vp, vp, I64, D, *[vp] * 10]
    lib.host_torque_frames_init.argtypes = [vp]
    lib.host_torque_frames_run.argtypes = [vp, I64, D, vp, vp, vp, vp]
    lib.host_friction_run.argtypes = [vp, vp, I64, D, *[vp] * 13]
    lib.host_friction_step.argtypes = [vp, vp, D, vp, vp, vp, D, D]
    for fn in (lib.host_friction_init, lib.host_friction_step, lib.host_friction_run,
               lib.host_init, lib.host_vehicle_step, lib.host_vehicle_run, lib.fxp_ecu_init,
               lib.fxp_ecu_step, lib.host_aid_init, lib.host_aid_step, lib.host_aid_run,
               lib.host_torque_frames_init, lib.host_torque_frames_run):
        fn.restype = None
    return lib, ""


_LIB, WHY_NOT = _load()


def available() -> bool:
    """Whether the compiled kernel was built and loads (else the float reference runs)."""
    return _LIB is not None


def _fill(target: ctypes.Structure, values: object) -> None:
    """A struct's fields from a dataclass's of the same names (tuples into arrays)."""
    for f in fields(values):  # type: ignore[arg-type]
        value = getattr(values, f.name)
        setattr(target, f.name, (ctypes.c_int32 * len(value))(*value)
                if isinstance(value, tuple) else value)


def _require() -> ctypes.CDLL:
    if _LIB is None:
        raise RuntimeError(f"the compiled kernel is unavailable ({WHY_NOT})")
    return _LIB


_NONE = (0.0,) * WHEELS  # no torque frames' ages given (D30)


class CompiledVehicle:
    """The car's four wheels and their fused speed in the kernel's integers, floats at the
    boundary (the interface of :class:`~tireobs_can.core.vehicle.VehicleEstimator`). One
    ``step`` is one C call on buffers made once here; the result is read back in one copy."""

    def __init__(self, params: ObserverParams | None = None,
                 brake_gain: float = DEFAULT_BRAKE_GAIN, fusion: FusionParams | None = None
                 ) -> None:
        self.lib = _require()
        self.params = p = params or ObserverParams()
        self.hp = HostParams(radius=p.radius, low_speed=p.low_speed, max_step=p.max_step,
                             brake_gain=brake_gain)
        _fill(self.hp.gains, FixedGains.from_params(p))
        _fill(self.hp.fusion, FixedFusion.from_params(fusion or FusionParams(), p.max_step))
        self.state = HostState()
        self._in = (D * (4 * WHEELS))()
        self._out = VehicleOut()
        self._out_view = memoryview((D * OUT_LEN).from_buffer(self._out)).cast("B").cast("d")
        a = ctypes.addressof
        self._args = (a(self.hp), a(self.state))
        self._io = (a(self._in), a(self._in) + 32, a(self._in) + 64, a(self._in) + 96,
                    a(self._out))
        self.reset()

    def reset(self) -> None:
        """Every wheel back to waiting for its first wheel speed."""
        self.lib.host_init(*self._args)

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float],
             unseen: Sequence[float] | None = None) -> VehicleEstimate:
        buf = self._in
        try:
            buf[0:4] = wheel_speed  # type: ignore[call-overload]  # NaN-free: straight in
        except TypeError:  # None is a missing sample: NaN in C
            buf[0:4] = [math.nan if w is None else w for w in wheel_speed]
        buf[4:8] = brake_pressure  # type: ignore[call-overload]  # ctypes takes any sequence
        buf[8:12] = drive_torque  # type: ignore[call-overload]
        buf[12:16] = unseen if unseen is not None else _NONE  # type: ignore[call-overload]
        ws, bp, dtq, un, out = self._io
        self.lib.host_vehicle_step(*self._args, dt, ws, bp, dtq, un, out)
        o = cast("list[float]", self._out_view.tolist())
        h = _HEALTH
        # omega, v, force, slip, theta1, theta2, health of each wheel (unrolled: the 1 kHz path)
        wheels = (WheelEstimate(o[3], o[4], o[5], o[6], o[7], o[8], h[int(o[9])]),
                  WheelEstimate(o[10], o[11], o[12], o[13], o[14], o[15], h[int(o[16])]),
                  WheelEstimate(o[17], o[18], o[19], o[20], o[21], o[22], h[int(o[23])]),
                  WheelEstimate(o[24], o[25], o[26], o[27], o[28], o[29], h[int(o[30])]))
        return VehicleEstimate(o[0], o[1] != 0.0, int(o[2]), wheels)

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None, unseen: np.ndarray | None = None
            ) -> dict[str, np.ndarray]:
        """:meth:`VehicleEstimator.run` in one C call: ``omega``, ``torque`` and ``unseen``
        (None: none) are (wheels, rows) with 1 or 4 wheels."""
        nw, n = omega.shape
        t = np.ascontiguousarray(t, dtype=np.float64)
        omega = np.ascontiguousarray(omega, dtype=np.float64)
        torque = np.ascontiguousarray(torque, dtype=np.float64)
        un = None if unseen is None else np.ascontiguousarray(unseen, dtype=np.float64)
        out = run_columns(nw, n)
        self.lib.host_vehicle_run(*self._args, nw, n, math.nan if t_prev is None else t_prev,
                                  *(a.ctypes.data for a in (t, omega, torque)),
                                  None if un is None else un.ctypes.data,
                                  *(a.ctypes.data for a in (out["v_hat"], out["F_hat"],
                                                            out["v_wheel"], out["slip_hat"],
                                                            out["health"])))
        return out


class CompiledEcu:
    """``fxp_ecu_step``, the firmware's own call, on the host: raw DBC integers in and out."""

    def __init__(self, gains: EcuGains) -> None:
        self.lib = _require()
        self.gains = gains
        self.c = EcuGainsC(**gains.io())
        _fill(self.c.obs, gains.obs)
        _fill(self.c.fusion, gains.fusion)
        self.wheels = (FxpState * WHEELS)()
        self._in = (ctypes.c_int32 * (3 * WHEELS))()
        self._out = EcuOut()
        self.reset()

    def reset(self) -> None:
        """fxp_ecu_init: every wheel waits for its first wheel speed."""
        self.lib.fxp_ecu_init(ctypes.byref(self.c), self.wheels)

    def step_raw(self, dt_us: int, wheel_speed: Sequence[int], brake_pressure: Sequence[int],
                 drive_torque: Sequence[int]) -> EcuOutput:
        """One call; raw values beyond int32 saturate to it, dt to 0 .. 2^32-1 us."""
        self._in[:] = [max(min(int(x), 2**31 - 1), -(2**31))
                       for x in (*wheel_speed, *brake_pressure, *drive_torque)]
        a = ctypes.addressof(self._in)
        self.lib.fxp_ecu_step(ctypes.byref(self.c), self.wheels, max(min(dt_us, 2**32 - 1), 0),
                              a, a + 16, a + 32, ctypes.byref(self._out))
        o = self._out
        return EcuOutput(tuple(o.force), tuple(o.slip), tuple(o.health), tuple(o.faults),
                         o.speed, bool(o.speed_valid), o.wheels_used)


class CompiledAid:
    """:class:`~tireobs_can.core.acceleration.AccelerationAid` in ``aid.c``, the same numbers
    bit for bit: ``reading``, ``step`` (one tick, the estimate copied in and out) and
    ``run_columns`` (a whole run in one call, :func:`~tireobs_can.core.acceleration.aid_columns`'
    twin)."""

    def __init__(self, params: AccelParams | None = None) -> None:
        self.lib = _require()
        self.p = params or AccelParams()
        self.cp = AidParams()
        _fill(self.cp, self.p)
        self.state = AidState()
        self._a = math.nan  # the reading to take at the next step
        self._est = VehicleOut()
        self._arr = (D * OUT_LEN).from_buffer(self._est)
        self._view = memoryview(self._arr).cast("B").cast("d")
        self._ws = (D * WHEELS)()
        self._tq = (D * WHEELS)()
        a = ctypes.addressof
        self._args = (a(self.cp), a(self.state))
        self._ptrs = (a(self._est), a(self._ws), a(self._tq))
        self.reset()

    def reset(self) -> None:
        self.lib.host_aid_init(*self._args)
        self._a = math.nan

    def reading(self, a: float) -> None:
        """A reading of the accelerometer, m/s^2 (forward positive); NaN: not available."""
        if math.isfinite(a):
            self._a = a

    def step(self, dt: float, est: VehicleEstimate, wheel_speed: Sequence[float],
             torque: Sequence[float] | None = None) -> VehicleEstimate:
        """AccelerationAid.step."""
        o = self._arr
        o[0], o[1], o[2] = est.v, 1.0 if est.v_valid else 0.0, float(est.wheels_used)
        for i, e in enumerate(est.wheels):
            j = 3 + 7 * i
            o[j:j + 7] = [e.omega, e.v, e.force, e.slip, e.theta1, e.theta2, float(e.health)]
        self._ws[:] = wheel_speed  # type: ignore[call-overload]
        if torque is not None:
            self._tq[:] = torque  # type: ignore[call-overload]
        out, ws, tq = self._ptrs
        self.lib.host_aid_step(*self._args, dt, self._a, out, ws,
                               None if torque is None else tq)
        self._a = math.nan
        r = cast("list[float]", self._view.tolist())
        h = _HEALTH
        wheels = tuple(WheelEstimate(r[j], r[j + 1], r[j + 2], r[j + 3], r[j + 4], r[j + 5],
                                     h[int(r[j + 6])]) for j in (3, 10, 17, 24))
        return VehicleEstimate(r[0], r[1] != 0.0, est.wheels_used, wheels)

    def run_columns(self, t: np.ndarray, accel: np.ndarray, omega: np.ndarray,
                    res: dict[str, np.ndarray], t_prev: float | None = None,
                    torque: np.ndarray | None = None) -> None:
        """aid_columns in one C call: ``res`` (``v_hat, v_valid, F_hat, v_wheel, slip_hat,
        health``) changed in place."""
        n = len(t)
        args = [np.ascontiguousarray(x, dtype=np.float64) for x in (t, accel, omega)]
        tq = None if torque is None else np.ascontiguousarray(torque, dtype=np.float64)
        out: dict[str, type[np.generic]] = {
            "v_hat": np.float64, "v_valid": np.bool_, "F_hat": np.float64,
            "v_wheel": np.float64, "slip_hat": np.float64, "health": np.int64}
        cols: dict[str, np.ndarray] = {k: np.ascontiguousarray(res[k], dtype=kind)
                                       for k, kind in out.items()}
        rows, wheels = (n,), (WHEELS, n)  # t accel omega, v_hat v_valid, then per wheel
        want = [rows, rows, wheels, rows, rows, wheels, wheels, wheels, wheels]
        shapes = [a.shape for a in (*args, *cols.values())]
        if shapes != want or (tq is not None and tq.shape != wheels):
            raise ValueError(f"run_columns: {shapes}: rows of {n}, (4, {n}) per wheel")
        self.lib.host_aid_run(*self._args, n, math.nan if t_prev is None else t_prev,
                              *(a.ctypes.data for a in args),
                              None if tq is None else tq.ctypes.data,
                              *(cols[k].ctypes.data for k in out))
        for k in ("v_hat", "v_valid", "v_wheel", "slip_hat", "health"):
            if cols[k] is not res[k]:
                res[k][...] = cols[k]


class CompiledTorqueFrames:
    """:class:`~tireobs_can.core.torque_frames.TorqueFrames` (two sources: brake, drive) in
    ``torque_frames.c``, the same numbers bit for bit, over a run's rows in one call."""

    def __init__(self, wheels: int = WHEELS) -> None:
        if not 1 <= wheels <= WHEELS:
            raise ValueError(f"CompiledTorqueFrames: 1 to {WHEELS} wheels, not {wheels}")
        self.lib = _require()
        self.wheels = wheels
        self.state = TorqueFramesState()
        self.lib.host_torque_frames_init(ctypes.byref(self.state))

    def run(self, t: np.ndarray, brake: np.ndarray, drive: np.ndarray,
            t_prev: float | None = None) -> np.ndarray:
        """Each wheel's unseen torque move (wheels, rows) from the brake's and the drive's
        frames (wheels, rows; NaN: none in that row), TorqueFrames.step row by row."""
        n = len(t)
        pad = np.full((WHEELS - self.wheels, n), np.nan)  # (unused wheels: never a frame)
        b = np.ascontiguousarray(np.vstack([brake, pad]), dtype=np.float64)
        d = np.ascontiguousarray(np.vstack([drive, pad]), dtype=np.float64)
        if b.shape != (WHEELS, n) or d.shape != (WHEELS, n):
            raise ValueError(f"run: brake {brake.shape} and drive {drive.shape} must be "
                             f"({self.wheels}, {n})")
        tt = np.ascontiguousarray(t, dtype=np.float64)
        out = np.empty((WHEELS, n))
        self.lib.host_torque_frames_run(ctypes.byref(self.state), n,
                                        math.nan if t_prev is None else t_prev,
                                        tt.ctypes.data, b.ctypes.data, d.ctypes.data,
                                        out.ctypes.data)
        return out[:self.wheels]


class CompiledFriction:
    """:class:`~tireobs_can.core.friction.FrictionEstimator` in ``friction.c``, the same numbers
    bit for bit: ``run_columns`` (a run's rows in one call) and ``step`` (one tick)."""

    def __init__(self, params: FrictionParams | None = None, wheels: int = WHEELS) -> None:
        self.lib = _require()
        self.p = params or FrictionParams()
        fam = curve_family(self.p)
        k, n = fam.mu.shape
        if k > abi.CONSTANTS["FRICTION_CURVES"] or k * n > abi.CONSTANTS["FRICTION_TABLE"] \
                or not 1 <= wheels <= WHEELS:
            raise ValueError(f"CompiledFriction: {k} curves of {n} slips, {wheels} wheels: at "
                             f"most {abi.CONSTANTS['FRICTION_CURVES']} curves, "
                             f"{abi.CONSTANTS['FRICTION_TABLE']} points, {WHEELS} wheels")
        self.wheels = wheels
        self.cp = FrictionParamsC(n_curves=k, n_slips=n, wheels=wheels)
        for f in fields(self.p):
            setattr(self.cp, f.name, getattr(self.p, f.name))
        self.cp.d[:k] = fam.d.tolist()
        self.cp.peak_slip[:k] = fam.peak_slip.tolist()
        self.cp.mu[:k * n] = fam.mu.ravel().tolist()
        self.cp.slope[:k * n] = fam.slope.ravel().tolist()
        self.cp.edges[:] = SURFACE_EDGES
        self.state = FrictionStateC()
        self._args = (ctypes.byref(self.cp), ctypes.byref(self.state))
        self._in = [(D * WHEELS)() for _ in range(3)]
        self.reset()

    def reset(self) -> None:
        self.lib.host_friction_init(*self._args)

    def step(self, dt: float, force: Sequence[float], wheel_speed: Sequence[float],
             health: Sequence[int], v: float, accel: float = math.nan) -> Grip:
        """FrictionEstimator.step."""
        f, ws, h = self._in
        w = self.wheels
        f[:w], ws[:w] = list(force[:w]), list(wheel_speed[:w])
        h[:w] = [float(x) for x in health[:w]]
        self.lib.host_friction_step(*self._args, dt, f, ws, h, v, accel)
        s = self.state
        return grip_of(s.mu_used[:w], s.mu_max[:w], s.mu_lo[:w], s.mu_hi[:w], s.state[:w])

    def run_columns(self, t: np.ndarray, force: np.ndarray, wheel_speed: np.ndarray,
                    health: np.ndarray, v: np.ndarray, accel: np.ndarray | None = None,
                    t_prev: float | None = None) -> dict[str, np.ndarray]:
        """FrictionEstimator.run_columns in one C call."""
        n, w = len(t), self.wheels
        ins = [np.ascontiguousarray(x, dtype=np.float64) for x in (force, wheel_speed, health)]
        if any(x.shape != (w, n) for x in ins) or len(v) != n or \
                (accel is not None and len(accel) != n):
            raise ValueError(f"run_columns: per wheel ({w}, {n}), rows of {n}")
        tt, vv = (np.ascontiguousarray(x, dtype=np.float64) for x in (t, v))
        acc = None if accel is None else np.ascontiguousarray(accel, dtype=np.float64)
        out: dict[str, np.ndarray] = {k: np.empty((w, n)) for k in GRIP_COLUMNS}
        out["car_surface"] = np.empty(n)
        self.lib.host_friction_run(*self._args, n, math.nan if t_prev is None else t_prev,
                                   tt.ctypes.data, *(x.ctypes.data for x in ins),
                                   vv.ctypes.data, None if acc is None else acc.ctypes.data,
                                   *(out[k].ctypes.data for k in (*GRIP_COLUMNS,
                                                                  "car_surface")))
        return out
