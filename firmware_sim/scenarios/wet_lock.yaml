name: wet_lock
description: >
  Panic braking on a wet road from 25 m/s without ABS: the pressure ramps to 80 bar in 0.3 s,
  past the friction peak, and the wheels lock; the driver releases at 2.0 s, the wheels spin
  up again and the car rolls on.
duration: 3.0
initial: {speed: 25.0}
road:
  - {t: 0.0, surface: wet}
brake_pressure:
  all: [[0.0, 0.0], [0.2, 0.0], [0.5, 80.0], [2.0, 80.0], [2.1, 0.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
