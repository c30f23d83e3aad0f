# Ford / Lincoln (the base powertrain DBC of opendbc: Bronco Sport, Escape, Maverick ...).
# WheelSpeed 0x217: four 15-bit Motorola angular speeds, 0.01 rad/s, 10 ms (the DBC's cycle).
# BrakeSnData_4 0x7D: BrkTot_Tq_Actl, the total brake torque of the car, 4 N m, 20 ms, split
# here over the wheels by a fixed brake balance. No checksum opendbc implements for these, no
# drive torque: the brake torque alone does not make the wheel torque known, so no force.
name: ford
description: Ford / Lincoln base powertrain bus
dbc: ford_lincoln_base_pt
vehicle:
  rolling_radius: 0.36
  wheel_load: [4800, 3800]
  wheel_inertia: 1.4
inputs:
  wheel_speed:
    message: WheelSpeed
    signals: {FL: WhlFl_W_Meas, FR: WhlFr_W_Meas, RL: WhlRl_W_Meas, RR: WhlRr_W_Meas}
    unit: rad/s
  brake_torque:
    message: BrakeSnData_4
    signal: BrkTot_Tq_Actl
    unit: N.m
    split: [0.35, 0.35, 0.15, 0.15]  # brake balance FL FR RL RR
