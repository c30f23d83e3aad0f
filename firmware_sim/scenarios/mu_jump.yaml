name: mu_jump
description: >
  Steady braking at 25 bar from 28 m/s; at 1.5 s all wheels run from dry asphalt onto a wet
  patch and at 3.0 s the left wheels reach snow (split-mu) while the right wheels stay wet.
duration: 4.0
initial: {speed: 28.0}
road:
  - {t: 0.0, surface: dry}
  - {t: 1.5, surface: wet}
  - {t: 3.0, surface: snow, wheels: [fl, rl]}
brake_pressure:
  all: [[0.0, 0.0], [0.2, 0.0], [0.6, 25.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
