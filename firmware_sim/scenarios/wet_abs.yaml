name: wet_abs
description: >
  ABS stop on a wet road from 25 m/s: the driver asks for 100 bar in 0.1 s; the bench ECU's ABS
  cycles each wheel through and past the wet tire's peak (-9 % slip; dump past -15 %) a few
  times a second down to its 2.5 m/s cut-out speed, where the wheels lock and the car stops.
duration: 4.0
initial: {speed: 25.0}
road:
  - {t: 0.0, surface: wet}
brake_pressure:
  all: [[0.0, 0.0], [0.2, 0.0], [0.3, 100.0]]
abs: {}
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
