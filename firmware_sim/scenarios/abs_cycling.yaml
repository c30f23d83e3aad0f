name: abs_cycling
description: >
  ABS stop on a dry road from 30 m/s: the driver asks for 120 bar and the bench ECU's ABS
  modulates each wheel's pressure around the friction peak (dump below -12 % slip, rebuild above
  -5 %), so the tire force cycles through and past its peak several times a second.
duration: 4.0
initial: {speed: 30.0}
road:
  - {t: 0.0, surface: dry}
brake_pressure:
  all: [[0.0, 0.0], [0.2, 0.0], [0.4, 120.0]]
abs: {release_slip: -0.12, reapply_slip: -0.05, dump_rate: 600.0, build_rate: 250.0}
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
