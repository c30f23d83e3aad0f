"""Loop gain of the sampled-data observer against the wheel-speed interval (docs/observer.md, D14).

    PYTHONPATH=. python3 bench/stability.py

For an interval of n ticks the error of the estimate (omega, v, F and the held injection s) from
one wheel-speed sample to the next is a map; its Jacobian, taken by finite differences on the
float observer itself around a trajectory of its own model (adaptation off, so the error system
is the observer's alone), has a spectral radius rho: below 1 the error shrinks at every sample,
and rho^(1/T) is the decay per second. Printed for the paper's design at every rate (poles
500/300 /s, 20 ms layer) and for the design scheduled on the measured interval (the default),
at braking and traction operating points.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from tireobs_can.core.observer import SlidingModeObserver
from tireobs_can.core.params import ObserverParams

INTERVALS = (1, 2, 5, 10, 20, 35, 50)  # ms
POINTS = ((30.0, -2400.0, 15.0), (10.0, -2400.0, 15.0), (5.0, 1000.0, 15.0),
          (15.0, -1000.0, 60.0))  # v m/s, F N, theta2 1/m (15 dry, 60 a softer, wetter tire)
PAPER = ObserverParams(q1=0.0, q2=0.0, pole_rate=1e9, pole_floor=800.0, layer_intervals=1e-6)
SCHEDULED = ObserverParams(q1=0.0, q2=0.0)


def _truth_step(p: ObserverParams, x: np.ndarray, torque: float, th1: float, th2: float,
                h: float) -> np.ndarray:
    """The observer's own model (eq. 14), one explicit step."""
    w, v, f = x
    k = p.kappa
    return np.array([w + h * (torque - p.radius * f) / p.inertia,
                     v + h * (f / p.mass - p.drag / p.mass * v * v),
                     f + h * (k * (p.radius * w - v) + th1 * v - th2 * v * f)])


def spectral_radius(p: ObserverParams, n: int, v: float, force: float, th2: float) -> float:
    h = p.max_step
    th1 = th2 * force * 0.5  # F0 halfway to F: inside the projection
    slip_v = (th2 * v * force - th1 * v) / p.kappa  # the slip velocity of a steady force
    x = np.array([(v + slip_v) / p.radius, v, force])
    torque = p.radius * force + p.inertia * (force / p.mass) / p.radius  # wheel decelerates too
    obs = SlidingModeObserver(p)
    obs.reset(float(x[0]), float(x[1]), float(x[2]))
    obs.th1, obs.th2 = th1, th2
    obs.converged = True
    obs.design = n - 1

    def interval(o: SlidingModeObserver, x0: np.ndarray) -> np.ndarray:
        xt = x0
        for k in range(n):
            xt = _truth_step(p, xt, torque, th1, th2, h)
            o.step(h, float(xt[0]) if k == n - 1 else None, torque)
        return xt

    for _ in range(3):  # onto the sampling grid
        x = interval(obs, x)
    ref = copy.deepcopy(obs)
    interval(ref, x)
    names = ("w", "v", "f", "s")
    delta = (1e-3, 1e-3, 1.0, 1e-3)  # rad/s, m/s, N, 1
    jac = np.zeros((4, 4))
    for j, (name, d) in enumerate(zip(names, delta)):
        o = copy.deepcopy(obs)
        setattr(o, name, getattr(o, name) + d)
        interval(o, x)
        jac[:, j] = [(getattr(o, k) - getattr(ref, k)) / d for k in names]
    return float(max(abs(np.linalg.eigvals(jac))))


def main() -> None:
    print("| v, F, theta2 | design |" + "".join(f" {n} ms |" for n in INTERVALS))
    print("|---|---|" + "---|" * len(INTERVALS))
    for v, f, th2 in POINTS:
        for label, p in (("paper", PAPER), ("scheduled", SCHEDULED)):
            cells = []
            for n in INTERVALS:
                q = p if label == "scheduled" else replace(p, boundary_layer=0.02)
                rho = spectral_radius(q, n, v, f, th2)
                cells.append(f" {rho:.3f}{' **unstable**' if rho >= 1.0 else ''} |")
            print(f"| {v:g} m/s, {f:g} N, {th2:g} | {label} |" + "".join(cells))


if __name__ == "__main__":
    main()
