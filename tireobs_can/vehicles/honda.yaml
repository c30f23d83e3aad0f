# Honda (Civic 2016-2018 and the Nidec family): opendbc's composed DBC.
# WHEEL_SPEEDS 0x1D0: four 15-bit Motorola signals, 0.01 km/h, 50 Hz, the 4-bit Honda checksum
# (opendbc's honda_checksum), no counter in this message. No brake pressure and no torque.
name: honda
description: Honda Civic 2016-18 (Nidec) bus
dbc: honda_civic_touring_2016_can_generated
vehicle:
  rolling_radius: 0.322   # m, 215/55 R16
  wheel_load: [4000, 2800]
  wheel_inertia: 1.0
inputs:
  wheel_speed:
    message: WHEEL_SPEEDS
    signals: {FL: WHEEL_SPEED_FL, FR: WHEEL_SPEED_FR, RL: WHEEL_SPEED_RL, RR: WHEEL_SPEED_RR}
    unit: km/h
    checks: [checksum]
    cycle_ms: 20
