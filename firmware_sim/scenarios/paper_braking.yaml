name: paper_braking
description: >
  Section V of the paper: straight-line braking on a dry road from 30 m/s, initial wheel speed
  91 rad/s and tire force -1000 N, with the total wheel torque of Fig. 3 (digitised approximately:
  a light drag torque, a ramp to about -750 N m, a partial release, and a small drive torque at the
  end). The brake torque is given as pressure through the brake gain (25 N m/bar), so -750 N m is
  30 bar. Ideal wheel-speed sensor, as in the paper.
duration: 5.0
initial: {speed: 30.0, omega: 91.0, force: -1000.0}
road:
  - {t: 0.0, surface: dry}
brake_pressure:
  all: [[0.0, 4.0], [0.3, 4.0], [0.8, 30.0], [2.5, 30.0], [3.0, 18.0], [4.0, 18.0], [4.5, 0.0]]
drive_torque:
  all: [[0.0, 0.0], [4.5, 0.0], [4.7, 100.0]]
sensors:
  wheel_speed: {model: ideal}
