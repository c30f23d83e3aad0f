name: drive_shifts
description: >
  Pulling away on a dry road from 3 m/s with front-wheel drive: 450 N m on each front wheel
  from 0.3 s accelerates the car through the gearbox's upshifts (at 5.5, 9.5 and 13.5 m/s on a
  car's bus, with the converter locking at 7 m/s); the throttle is lifted at 7.0 s (the engine
  drags, -40 N m at each front wheel), taken up again to 150 N m at 8.5 s. Rear wheels roll
  freely. On a car's bus the torque at the wheels is known only in a gear with the converter
  locked and the ratio steady: the force's VALID follows that, not the road.
duration: 10.0
initial: {speed: 3.0}
road:
  - {t: 0.0, surface: dry}
drive_torque:
  all: [[0.0, 0.0]]
  fl: [[0.0, 0.0], [0.3, 0.0], [0.6, 450.0], [7.0, 450.0], [7.3, -40.0], [8.5, -40.0], [8.8, 150.0]]
  fr: [[0.0, 0.0], [0.3, 0.0], [0.6, 450.0], [7.0, 450.0], [7.3, -40.0], [8.5, -40.0], [8.8, 150.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
