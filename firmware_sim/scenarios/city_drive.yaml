name: city_drive
description: >
  Thirty seconds of a front-wheel-drive car in town, from 12 m/s on a dry road that climbs
  3 % and falls 2 %: it pulls (250 N m on each front wheel), lifts off (the engine drags,
  -30 N m), brakes with the pedal (10 bar), pulls again, harder, lifts off and brakes harder
  (15 bar), pulls away. Every wheel rolls: the torque and the accelerometer excite what
  tireobs-can calibrate fits, and a car's bus knows the wheel torque on most of the drive.
duration: 30.0
initial: {speed: 12.0}
road:
  - {t: 0.0, surface: dry}
grade: [[0.0, 0.0], [3.0, 3.0], [12.0, 3.0], [16.0, -2.0], [26.0, -2.0], [28.0, 0.0]]
drive_torque:
  all: [[0.0, 0.0]]
  fl: &pull [[0.0, 250.0], [5.0, 250.0], [5.3, -30.0], [7.0, -30.0], [7.1, 0.0], [10.0, 0.0],
             [10.3, 150.0], [15.0, 150.0], [15.3, 300.0], [20.0, 300.0], [20.3, -30.0],
             [22.0, -30.0], [22.1, 0.0], [25.0, 0.0], [25.3, 200.0]]
  fr: *pull
brake_pressure:
  all: [[0.0, 0.0], [7.2, 0.0], [7.6, 10.0], [9.0, 10.0], [9.4, 0.0], [22.2, 0.0],
        [22.6, 15.0], [24.0, 15.0], [24.4, 0.0]]
sensors:
  wheel_speed: {model: tone_wheel, teeth: 48}
  accelerometer: {noise: 0.05, bias: 0.05}
