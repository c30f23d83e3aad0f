name: cruise_brake
description: >
  Cruising at 22 m/s on a dry road, 90 N m on each front wheel; from 2.0 s to 3.5 s the cruise
  control slows the car with the brakes, through the ESC (12 bar at every wheel, the drive
  torque cut to zero): the wheels' own pressure sensors see it, a car's master cylinder does
  not (its bus flags it: Toyota's ACC_BRAKING). Then the cruise control pulls again.
duration: 6.0
initial: {speed: 22.0}
road:
  - {t: 0.0, surface: dry}
drive_torque:
  all: [[0.0, 0.0]]
  fl: [[0.0, 90.0], [1.9, 90.0], [2.0, 0.0], [3.5, 0.0], [3.7, 90.0]]
  fr: [[0.0, 90.0], [1.9, 90.0], [2.0, 0.0], [3.5, 0.0], [3.7, 90.0]]
esc_brake:
  all: [[0.0, 0.0], [2.0, 0.0], [2.2, 12.0], [3.3, 12.0], [3.5, 0.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
