# Toyota TNGA / new_mc family (RAV4 2017-2018, Corolla, C-HR ...): opendbc's composed DBC.
# WHEEL_SPEEDS 0xAA: four 16-bit Motorola signals, 0.01 km/h with an offset of -67.67 km/h
# (a negative speed is the car reversing), no checksum, no counter, about 83 Hz.
# BRAKE_MODULE's BRAKE_PRESSURE is a raw number without a scale and no message carries the
# wheel or drive torque: no force can be estimated on this bus.
name: toyota
description: Toyota TNGA / new_mc powertrain bus (RAV4 2017-18 and relatives)
dbc: toyota_new_mc_pt_generated
vehicle:
  rolling_radius: 0.355   # m, 225/65 R17
  wheel_load: [4400, 3700]  # N per wheel, front and rear
  wheel_inertia: 1.6
inputs:
  wheel_speed:
    message: WHEEL_SPEEDS
    signals: {FL: WHEEL_SPEED_FL, FR: WHEEL_SPEED_FR, RL: WHEEL_SPEED_RL, RR: WHEEL_SPEED_RR}
    unit: km/h
    cycle_ms: 12
