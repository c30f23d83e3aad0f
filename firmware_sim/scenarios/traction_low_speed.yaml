name: traction_low_speed
description: >
  Pulling away on snow from 1 m/s with front-wheel drive: 500 N m on each front wheel spins
  them up past the traction peak for a while (a TCS case), then the torque is cut back to
  150 N m. Rear wheels roll freely.
duration: 4.0
initial: {speed: 1.0}
road:
  - {t: 0.0, surface: snow}
drive_torque:
  all: [[0.0, 0.0]]
  fl: [[0.0, 0.0], [0.3, 0.0], [0.6, 500.0], [2.0, 500.0], [2.3, 150.0]]
  fr: [[0.0, 0.0], [0.3, 0.0], [0.6, 500.0], [2.0, 500.0], [2.3, 150.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
