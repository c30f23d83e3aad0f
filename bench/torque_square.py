"""VALID on a brake torque that modulates: a 3 Hz square between -200 and -700 N m per wheel.

    PYTHONPATH=. python3 bench/torque_square.py

The run and its scoring are tireobs_can.tools.bench.square's: dry road from 30 m/s, every wheel
braked alike with rounded edges (20 ms), one wheel scored; wheel speed and torque sampled
together every 1, 10, 12 (+-20 % jitter) and 20 ms, and with the observer's mass and inertia
25 % off. Scored at the wheel-speed samples (what VALID claims: the estimate corrected by a
sample) and, in the last column, at every 1 ms tick (between two samples the estimate is a
prediction with the held torque): F RMSE over every sample and over the VALID ones, the share
VALID, and the false-valid share (VALID with the force off by more than 10 % of Fz or the speed
by more than 1 m/s).
"""

from __future__ import annotations

from tireobs_can.tools.bench.square import score_square, square_run

CASES = [(1, 0.0, 1.0), (10, 0.0, 1.0), (12, 0.2, 1.0), (20, 0.0, 1.0), (20, 0.2, 1.0),
         (10, 0.0, 1.25), (20, 0.0, 1.25), (10, 0.0, 0.75)]  # ms, jitter, m and J factor


def main() -> None:
    cols = square_run()
    print("| inputs | model | F RMSE (N) | F RMSE if VALID (N) | VALID | false VALID "
          "| false VALID, every tick |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for period, jitter, k in CASES:
        s = score_square(cols, period * 1e-3, jitter, k)
        model = "exact" if k == 1.0 else f"m, J x{k:g}"
        print(f"| {period} ms{f' +-{jitter:.0%}' if jitter else ''} | {model} "
              f"| {s.f_rmse:.0f} | {s.f_rmse_valid:.0f} | {s.valid:.0%} "
              f"| {s.false_valid:.2%} | {s.false_valid_ticks:.2%} |")


if __name__ == "__main__":
    main()
