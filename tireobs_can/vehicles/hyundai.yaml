# Hyundai / Kia (CAN, not CAN FD): opendbc's hyundai_kia_generic.dbc.
# WHL_SPD11 0x386: four 14-bit Intel signals, 0.03125 km/h, 20 ms; a 4-bit alive counter split
# in two 2-bit fields (low bits first) and a split checksum opendbc does not implement (not
# checked). ESP12 0x220: master-cylinder pressure CYL_PRES, 0.1 bar, with a 4-bit counter.
# No drive torque at the wheels: no force can be estimated on this bus.
name: hyundai
description: Hyundai / Kia CAN bus (hyundai_kia_generic)
dbc: hyundai_kia_generic
vehicle:
  rolling_radius: 0.33
  wheel_load: [4300, 3300]
  wheel_inertia: 1.1
inputs:
  wheel_speed:
    message: WHL_SPD11
    signals: {FL: WHL_SPD_FL, FR: WHL_SPD_FR, RL: WHL_SPD_RL, RR: WHL_SPD_RR}
    unit: km/h
    checks: [counter]
    counter: [WHL_SPD_AliveCounter_LSB, WHL_SPD_AliveCounter_MSB]
    cycle_ms: 20
  brake_pressure:
    message: ESP12
    signal: CYL_PRES
    unit: bar
    brake_gain: [24, 11]
    checks: [counter]
    counter: ESP12_AliveCounter
    cycle_ms: 20
