"""Four-wheel longitudinal vehicle plant (pure numpy, no I/O, no clock).

Each wheel is the paper's one-wheel model; the four share one vehicle speed (a rigid body of four
quarter-car masses), so a split-mu or single-wheel event is felt by the whole car:

    J w_i'  = T_drive_i - T_brake_i - fw w_i - r F_i        (eq. 1, brake opposes rotation)
    M v'    = sum_i F_i - Cx v^2 - M g sin(grade)             (eq. 2 summed, M = 4 m, Cx = 4 cx)
    sigma s_i' = (r w_i - v) - max(|v|, |r w_i|, v_low) s_i  (eq. 5, transient slip)
    F_i     = Fz_i * mu_i(s_i)                               (Magic Formula)

Slip and force are signed with the slip velocity vs = r*w - v: braking is negative.
The relaxation term is integrated implicitly, so the step stays stable at any speed; v_low keeps the
slip denominator away from zero (standstill relaxes the force to zero instead of dividing by 0).
A brake is friction: it can stop the wheel but never turn it backwards (w >= 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tireobs_can.core.tire import magic_formula

N_WHEELS = 4
G = 9.81  # m/s^2


@dataclass(frozen=True)
class VehicleParams:
    """Physical truth of the emulated car (Table I of the paper for one quarter car)."""

    quarter_mass: float = 400.0  # m, kg
    inertia: float = 1.3  # J, kg m^2
    radius: float = 0.3  # r, m
    drag: float = 0.3  # cx per quarter car, N s^2/m^2
    viscous: float = 0.0  # fw, N m s
    normal_load: float = 4000.0  # Fz per wheel, N
    relaxation_length: float = 0.09  # sigma, m
    low_speed: float = 0.5  # v_low, m/s: slip-denominator floor


class AngleWatcher(Protocol):
    """What sees the wheels turn between samples (the tone-wheel sensor): every step of a batch
    of cars, or each wheel of one car that crossed a multiple of ``pitch`` (rad)."""

    pitch: float

    def on_substep(self, t0: float, angle0: np.ndarray, st: PlantState) -> None: ...

    def crossed(self, wheel: int, t0: float, t1: float, angle0: float, angle1: float
                ) -> None: ...


@dataclass
class PlantState:
    """Mutable state of the plant; arrays hold one entry per wheel (FL, FR, RL, RR)."""

    t: float
    v: float | np.ndarray  # one car's speed, or one per car of a batch (arrays (cars, wheels))
    omega: np.ndarray
    slip: np.ndarray  # transient slip state s_i of eq. 5
    angle: np.ndarray = field(default_factory=lambda: np.zeros(N_WHEELS))  # wheel angle, rad

    def copy(self) -> PlantState:
        return PlantState(self.t, np.copy(self.v) if np.ndim(self.v) else self.v,
                          self.omega.copy(), self.slip.copy(), self.angle.copy())


class Plant:
    """Fixed-step integrator of the four-wheel model.

    ``advance`` integrates one sample period in ``substeps`` equal steps with the inputs held, the
    way a zero-order-hold ECU output drives the real car.
    """

    def __init__(self, params: VehicleParams, state: PlantState) -> None:
        self.p = params
        self.state = state
        self.force = np.zeros(N_WHEELS)

    def update_force(self, tire: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Tire force of the current slip state on the given surface (sets ``self.force``)."""
        self.force = self.p.normal_load * magic_formula(self.state.slip, *tire)

    def advance(
        self,
        h: float,
        substeps: int,
        brake_torque: np.ndarray,
        drive_torque: np.ndarray,
        tire: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        watcher: AngleWatcher | None = None,
        slope: float | np.ndarray = 0.0,
    ) -> None:
        """Integrate ``substeps`` steps of ``h`` seconds with the given per-wheel inputs.

        ``brake_torque`` is the brake's torque magnitude (>= 0), ``tire`` the per-wheel Magic
        Formula coefficient arrays, ``slope`` g sin(grade) in m/s^2 (uphill positive, one per
        car). A ``watcher`` (the tone-wheel sensor, timing its tooth edges) sees every step.
        """
        p, st = self.p, self.state
        B, C, D, E = tire
        inv_sigma = 1.0 / p.relaxation_length
        batch = np.ndim(st.v) > 0  # one car (a float) or many (an array, one per car)
        if not batch:
            self._advance_car(h, substeps, brake_torque, drive_torque, tire, float(slope),
                              watcher)
            return
        v = np.asarray(st.v, dtype=float)
        for _ in range(substeps):
            rw = p.radius * st.omega
            vs = rw - v[..., None]
            denom = np.maximum(np.maximum(np.abs(v)[..., None], np.abs(rw)), p.low_speed)
            # sigma s' = vs - denom s, implicit in the stiff decay term       (eq. 5)
            st.slip = (st.slip + h * inv_sigma * vs) / (1.0 + h * inv_sigma * denom)
            self.force = p.normal_load * magic_formula(st.slip, B, C, D, E)
            # J w' = T_drive - T_brake - fw w - r F, the brake stops but never reverses the wheel
            net = drive_torque - brake_torque - p.viscous * st.omega - p.radius * self.force
            omega_new = np.maximum(st.omega + h * net / p.inertia, 0.0)
            angle0 = st.angle.copy() if watcher is not None else st.angle
            st.angle = st.angle + 0.5 * h * (st.omega + omega_new)
            st.omega = omega_new
            # M v' = sum F - Cx v^2 - M g sin(grade); no reversing under braking      (eq. 2)
            v = np.maximum(v + h * (_specific_force(p, self.force, v) - slope), 0.0)
            # stopped, wheel and car: no motion, no slip, no force (the brake only holds)
            st.slip = np.where((v[..., None] == 0.0) & (st.omega == 0.0), 0.0, st.slip)
            st.v = v if batch else float(v)
            t0 = st.t
            st.t = t0 + h
            if watcher is not None:
                watcher.on_substep(t0, angle0, st)

    def _advance_car(self, h: float, substeps: int, brake_torque: np.ndarray,
                     drive_torque: np.ndarray, tire: tuple[np.ndarray, ...], slope: float,
                     watcher: AngleWatcher | None) -> None:
        """:meth:`advance` for one car in Python floats: the same operations in the same order
        (so the same numbers: the tests compare them), without numpy's cost per call on arrays
        of four, which is most of a simulation's time."""
        p, st = self.p, self.state
        radius, low, fz, inertia, viscous = (p.radius, p.low_speed, p.normal_load, p.inertia,
                                             p.viscous)
        k_slip = h * (1.0 / p.relaxation_length)
        half_h, drag4, mass4 = 0.5 * h, N_WHEELS * p.drag, N_WHEELS * p.quarter_mass
        wheels = range(N_WHEELS)
        B, C, D, E = (c.tolist() for c in tire)
        net_torque = (np.asarray(drive_torque, float) - brake_torque).tolist()
        omega, slip, angle = st.omega.tolist(), st.slip.tolist(), st.angle.tolist()
        force = [0.0] * N_WHEELS
        v, t = float(st.v), st.t
        sin, atan, floor = math.sin, math.atan, math.floor
        pitch = watcher.pitch if watcher is not None else math.inf
        for _ in range(substeps):
            av = abs(v)
            for i in wheels:
                w = omega[i]
                rw = radius * w
                denom = max(max(av, abs(rw)), low)
                s = (slip[i] + k_slip * (rw - v)) / (1.0 + k_slip * denom)  # eq. 5, implicit
                bs = B[i] * s
                f = fz * (D[i] * sin(C[i] * atan(bs - E[i] * (bs - atan(bs)))))
                w_new = max(w + h * (net_torque[i] - viscous * w - radius * f) / inertia, 0.0)
                a0 = angle[i]
                a1 = angle[i] = a0 + half_h * (w + w_new)
                if floor(a1 / pitch) > floor(a0 / pitch):  # (never without a watcher: inf)
                    watcher.crossed(i, t, t + h, a0, a1)  # type: ignore[union-attr]
                omega[i], slip[i], force[i] = w_new, s, f
            total = force[0] + force[1] + force[2] + force[3]
            v = max(v + h * ((total - drag4 * v * av) / mass4 - slope), 0.0)
            if v == 0.0:
                for i in wheels:
                    if omega[i] == 0.0:
                        slip[i] = 0.0
            t = t + h
        st.omega, st.slip, st.angle = np.array(omega), np.array(slip), np.array(angle)
        st.v, st.t = v, t
        self.force = np.array(force)

    def specific_force(self) -> float | np.ndarray:
        """What an accelerometer on the body reads, v' + g sin(grade) = (sum F - Cx v^2) / M."""
        a = _specific_force(self.p, self.force, np.asarray(self.state.v))
        return a if np.ndim(a) else float(a)

    def kinematic_slip(self) -> np.ndarray:
        """Slip ratio (r w - v)/max(|v|, |r w|, v_low) of the current state."""
        rw = self.p.radius * self.state.omega
        v = np.asarray(self.state.v)[..., None]
        denom = np.maximum(np.maximum(np.abs(v), np.abs(rw)), self.p.low_speed)
        return (rw - v) / denom


def _specific_force(p: VehicleParams, force: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(sum F - Cx v^2) / M: the car's acceleration but the grade's, what an accelerometer
    reads (M = 4 m, Cx = 4 cx)."""
    return (force.sum(axis=-1) - N_WHEELS * p.drag * v * np.abs(v)) / (N_WHEELS * p.quarter_mass)
