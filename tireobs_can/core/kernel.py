"""The compiled observer kernel (``_smo.c``, loaded with ctypes): the 1 kHz tick and the replay.

``_smo.c`` is observer.py and observer_fixed.py written again in C, line by line, with the
four-wheel fusion of vehicle.py; its fixed-point step is ``fxp.c``, which the MCU firmware builds
too. The Python classes stay the reference: the tests check that the
kernel gives the same numbers bit for bit, float and fixed point. The kernel is optional: a
machine without a C compiler at install time runs the Python observers, with the same results,
about 20 times slower (``available()`` says which).

    vehicle = CompiledVehicle(params, brake_gain, fixed=False)   # if available()
    estimate = vehicle.step(dt, wheel_speeds, brake_pressures, drive_torques)

:func:`tireobs_can.make_estimator` picks it when it is built, else the Python reference.
"""

from __future__ import annotations

import ctypes
import importlib.util
import math
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import cast

import numpy as np

from tireobs_can.core.observer import DESIGNS, Gains, ObserverParams
from tireobs_can.core.observer_fixed import FixedGains, q
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate
from tireobs_can.core.vehicle import DEFAULT_BRAKE_GAIN, FixedFusion, FusionParams, run_columns

D, I64, I32 = ctypes.c_double, ctypes.c_int64, ctypes.c_int32


# the per-design tables (one entry per learned interval), float and fixed
TABLES = {"l2": 3 * DESIGNS, "l3": 2 * DESIGNS, "layer": DESIGNS, "stale": DESIGNS,
          "k_s": DESIGNS, "stale_steps": DESIGNS, "hold_steps": DESIGNS}


def _int32s(n: int) -> type[ctypes.c_int32] | type[ctypes.Array[ctypes.c_int32]]:
    """An int32, or an array of ``n`` (a table)."""
    return I32 * n if n else I32


class SmoParams(ctypes.Structure):
    _fields_ = [(n, D) for n in (
        "radius", "low_speed", "free_roll_force", "deep_slip", "lock_speed",
        "standstill_speed", "max_step", "max_gap", "divergence_time", "reset_hold",
        "theta1_init", "theta2_init", "theta2_min", "theta2_max", "consistency_window",
        "inv_j", "fw", "r", "kappa", "lambda1", "e3_gain")] + [
        (n, D * TABLES[n]) for n in ("l2", "l3", "layer", "stale")] + [(n, D) for n in (
        "q1", "q2", "f_max", "a_max", "inv_m", "cx_over_m", "inv_hold", "inv_r", "j_over_r",
        "f_tol", "valid_v", "valid_rw", "jump_w", "jump_f", "jump_t", "jump_v", "jump_a", "free_t",
        "jump_k", "f_slew")]


class SmoState(ctypes.Structure):
    _fields_ = [(n, D) for n in ("w", "v", "f", "f_held", "th1", "th2", "s", "torque",
                                 "since_meas", "saturated_for", "reset_for", "v_init",
                                 "y_last", "y_win", "win_t", "sf", "sf2", "sd", "sd2",
                                 "unconverged_for", "f_sample")] + [("prev", D * 6)] + [
        (n, I32) for n in ("iv1", "iv2", "ema8", "initialised", "locked", "deep", "has_last",
                           "has_win", "converged", "design", "has_prev", "too_slow", "anchored")]


class FxpParams(ctypes.Structure):  # fxp_gains (FixedGains in its field order), then floats
    _fields_ = [*((f.name, _int32s(TABLES.get(f.name, 0))) for f in fields(FixedGains)),
                ("th1_init", I32), ("th2_init", I32), ("radius", D), ("low_speed", D),
                ("max_step", D)]


class FxpState(ctypes.Structure):  # fxp.h's fxp_state
    _fields_ = [*((n, I64) for n in ("sf", "sf2", "sd", "sd2", "psf", "psf2", "psd", "psd2")),
                *((n, I32) for n in (
                    "w", "v", "f", "f_held", "th1", "th2", "s", "torque", "since_meas",
                    "saturated_for", "reset_for", "y_last", "y_win", "win_n", "unconverged_for",
                    "f_sample", "prev_y", "prev_n", "v_init", "iv1", "iv2", "ema8", "design",
                    "initialised", "locked", "deep", "has_last", "has_win", "converged",
                    "has_prev", "too_slow", "anchored", "has_v_init"))]


class VehicleParams(ctypes.Structure):
    _fields_ = [("brake_gain", D), ("outlier_abs", D), ("outlier_rel", D), ("speed_time", D),
                ("fixed", I64), ("outlier_abs_q", I32), ("outlier_rel_q", I32), ("k_pull", I32)]


WHEEL_OUT = 7  # omega, v, force, slip, theta1, theta2, health
_HEALTH = tuple(Health(i) for i in range(256))  # every combination of the bits, made once
OUT_LEN = 3 + 4 * WHEEL_OUT  # v, v_valid, wheels_used, then the four wheels

_SIZES = ((SmoParams, 0), (SmoState, 1), (FxpParams, 2), (FxpState, 3), (VehicleParams, 4))


def _load() -> tuple[ctypes.CDLL | None, str]:
    """The library, or None and why not (the Python observers then run)."""
    spec = importlib.util.find_spec("tireobs_can.core._smo")
    if spec is None or not spec.origin:
        return None, "not built (no C compiler at install?)"
    built = Path(spec.origin)
    for name in ("_smo.c", "fxp.c", "fxp.h"):
        source = built.with_name(name)
        if source.exists() and source.stat().st_mtime > built.stat().st_mtime:
            # an editable install whose C source changed since the build: the library may
            # compute something else than the Python reference now
            return None, f"{built.name} is older than {name}: rebuild with pip install -e ."
    lib = ctypes.CDLL(str(built))
    lib.smo_sizeof.restype = I64
    lib.smo_sizeof.argtypes = [ctypes.c_int]
    for struct, which in _SIZES:  # a layout that disagrees with the C one is never used
        if lib.smo_sizeof(which) != ctypes.sizeof(struct):
            return None, f"_smo.c and kernel.py disagree on {struct.__name__}"
    if lib.smo_sizeof(5) != OUT_LEN * 8:
        return None, "_smo.c and kernel.py disagree on vehicle_out"
    vp = ctypes.c_void_p
    lib.smo_init.argtypes = lib.fxp_host_init.argtypes = [vp, vp]
    lib.vehicle_step.argtypes = [vp, vp, vp, D, vp, vp, vp, vp]
    lib.vehicle_run.argtypes = [vp, vp, vp, I64, I64, D, *[vp] * 8]
    for fn in (lib.smo_init, lib.fxp_host_init, lib.vehicle_step, lib.vehicle_run):
        fn.restype = None
    return lib, ""


_LIB, WHY_NOT = _load()


def available() -> bool:
    """Whether the compiled kernel was built and loads (else the Python observers run)."""
    return _LIB is not None


def smo_params(p: ObserverParams) -> SmoParams:
    g = Gains.from_params(p)
    out = SmoParams()
    for name, _ in SmoParams._fields_:
        value = getattr(g, name) if hasattr(g, name) else getattr(p, name)
        setattr(out, name, (D * len(value))(*value) if isinstance(value, tuple) else value)
    return out


def fxp_params(p: ObserverParams) -> FxpParams:
    g = FixedGains.from_params(p)
    out = FxpParams()
    for f in fields(FixedGains):
        value = getattr(g, f.name)
        setattr(out, f.name, (I32 * len(value))(*value) if isinstance(value, tuple) else value)
    out.th1_init, out.th2_init = q(p.theta1_init, 4), q(p.theta2_init, 16)
    out.radius, out.low_speed, out.max_step = p.radius, p.low_speed, p.max_step
    return out


class CompiledVehicle:
    """:class:`~tireobs_can.core.vehicle.VehicleEstimator` with its observers and fusion in C.

    One ``step`` is one C call on buffers made once here; the result is read back in one copy.
    """

    def __init__(self, params: ObserverParams | None = None,
                 brake_gain: float = DEFAULT_BRAKE_GAIN, fusion: FusionParams | None = None,
                 fixed: bool = False) -> None:
        if _LIB is None:
            raise RuntimeError(f"the compiled kernel is unavailable ({WHY_NOT})")
        self.lib = _LIB
        self.params = params or ObserverParams()
        self.fixed = fixed
        fusion = fusion or FusionParams()
        fq = FixedFusion.from_params(fusion, self.params.max_step)
        self.vp = VehicleParams(brake_gain, fusion.outlier_abs, fusion.outlier_rel,
                                fusion.speed_time, int(fixed), fq.outlier_abs, fq.outlier_rel,
                                fq.k_pull)
        self.gains = fxp_params(self.params) if fixed else smo_params(self.params)
        self.states = ((FxpState if fixed else SmoState) * 4)()
        self.reset()
        self._in = (D * 12)()
        self._out = (D * OUT_LEN)()
        self._out_view = memoryview(self._out).cast("B").cast("d")
        a = ctypes.addressof
        self._args = (a(self.vp), a(self.gains), a(self.states))
        self._io = (a(self._in), a(self._in) + 32, a(self._in) + 64, a(self._out))

    def reset(self) -> None:
        init = self.lib.fxp_host_init if self.fixed else self.lib.smo_init
        for s in self.states:
            init(ctypes.addressof(self.gains), ctypes.addressof(s))

    def step(self, dt: float, wheel_speed: Sequence[float | None],
             brake_pressure: Sequence[float], drive_torque: Sequence[float]) -> VehicleEstimate:
        buf = self._in
        try:
            buf[0:4] = wheel_speed  # type: ignore[call-overload]  # NaN-free: straight in
        except TypeError:  # None is a missing sample: NaN in C
            buf[0:4] = [math.nan if w is None else w for w in wheel_speed]
        buf[4:8] = brake_pressure  # type: ignore[call-overload]  # ctypes takes any sequence
        buf[8:12] = drive_torque  # type: ignore[call-overload]
        vp, gains, states = self._args
        ws, bp, dtq, out = self._io
        self.lib.vehicle_step(vp, gains, states, dt, ws, bp, dtq, out)
        o = cast("list[float]", self._out_view.tolist())
        h = _HEALTH
        # omega, v, force, slip, theta1, theta2, health of each wheel (unrolled: the 1 kHz path)
        wheels = (WheelEstimate(o[3], o[4], o[5], o[6], o[7], o[8], h[int(o[9])]),
                  WheelEstimate(o[10], o[11], o[12], o[13], o[14], o[15], h[int(o[16])]),
                  WheelEstimate(o[17], o[18], o[19], o[20], o[21], o[22], h[int(o[23])]),
                  WheelEstimate(o[24], o[25], o[26], o[27], o[28], o[29], h[int(o[30])]))
        return VehicleEstimate(o[0], o[1] != 0.0, int(o[2]), wheels)

    def run(self, t: np.ndarray, omega: np.ndarray, torque: np.ndarray,
            t_prev: float | None = None) -> dict[str, np.ndarray]:
        """:meth:`VehicleEstimator.run` in one C call: ``omega`` and ``torque`` are
        (wheels, rows) with 1 or 4 wheels; the same numbers, bit for bit."""
        nw, n = omega.shape
        t = np.ascontiguousarray(t, dtype=np.float64)
        omega = np.ascontiguousarray(omega, dtype=np.float64)
        torque = np.ascontiguousarray(torque, dtype=np.float64)
        out = run_columns(nw, n)
        vp, gains, states = self._args
        self.lib.vehicle_run(vp, gains, states, nw, n, math.nan if t_prev is None else t_prev,
                             *(a.ctypes.data for a in (t, omega, torque, out["v_hat"],
                                                       out["F_hat"], out["v_wheel"],
                                                       out["slip_hat"], out["health"])))
        return out
