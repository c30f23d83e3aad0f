name: abs_cycling
description: >
  ABS stop on a dry road from 30 m/s: the driver asks for 120 bar in 0.1 s and the bench ECU's
  ABS cycles each wheel's pressure (hold when the wheel dives, dump past -20 % slip, beyond the peak, hold while it
  spins up, rebuild slowly), so the tire force cycles through and past its peak a few times a
  second until the car stops.
duration: 4.0
initial: {speed: 30.0}
road:
  - {t: 0.0, surface: dry}
brake_pressure:
  all: [[0.0, 0.0], [0.2, 0.0], [0.3, 120.0]]
abs: {release_slip: -0.2}  # dry asphalt peaks at -18 % slip
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
