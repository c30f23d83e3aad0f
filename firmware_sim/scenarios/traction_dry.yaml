name: traction_dry
description: >
  Pulling away on a dry road from 5 m/s with front-wheel drive: 300 N m on each front wheel from
  0.5 s (about 1 kN of traction each, well below the peak: no spin), eased off to 100 N m at
  3.0 s. Rear wheels roll freely.
duration: 4.0
initial: {speed: 5.0}
road:
  - {t: 0.0, surface: dry}
drive_torque:
  all: [[0.0, 0.0]]
  fl: [[0.0, 0.0], [0.3, 0.0], [0.5, 300.0], [3.0, 300.0], [3.2, 100.0]]
  fr: [[0.0, 0.0], [0.3, 0.0], [0.5, 300.0], [3.0, 300.0], [3.2, 100.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
