name: noisy_dropouts
description: >
  The paper's braking run measured by a poor sensor chain: 0.2 rad/s white noise on every
  wheel-speed sample, 2 % of the samples lost, and 0.3 bar noise on the brake pressures.
duration: 5.0
seed: 7
initial: {speed: 30.0, omega: 91.0, force: -1000.0}
road:
  - {t: 0.0, surface: dry}
brake_pressure:
  all: [[0.0, 4.0], [0.3, 4.0], [0.8, 30.0], [2.5, 30.0], [3.0, 18.0], [4.0, 18.0], [4.5, 0.0]]
drive_torque:
  all: [[0.0, 0.0], [4.5, 0.0], [4.7, 100.0]]
sensors:
  wheel_speed: {model: ideal, noise_std: 0.2, dropout: 0.02}
  pressure_noise: 0.3
