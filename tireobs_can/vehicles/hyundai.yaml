# Hyundai / Kia (CAN, not CAN FD): opendbc's hyundai_kia_generic.dbc.
# WHL_SPD11 0x386: four 14-bit Intel signals, 0.03125 km/h, 20 ms; a 4-bit alive counter split
# in two 2-bit fields (low bits first) and a split checksum opendbc does not implement (not
# checked). ESP12 0x220: master-cylinder pressure CYL_PRES, 0.1 bar, with a 4-bit counter;
# TCS11 0x153 says when the ABS modulates (ABS_ACT) or the ESC brakes (ESP_CTL).
# EMS11 0x316: TQI_ACOR, the engine's actual torque in % of EMS12's TQ_STND (multiplexed, page
# 3, x 10 N m), and the engine speed N x 0.25 rpm; TCU11 N_TC the converter's turbine speed;
# TCU12 CUR_GR the gear (1-8 forward). Front-wheel drive. A percentage cannot be negative: the
# engine's drag on a lifted throttle reads as zero.
name: hyundai
description: Hyundai / Kia CAN bus (hyundai_kia_generic)
dbc: hyundai_kia_generic
# on the car's 500 kbit/s bus: 4.9 % worst case, the grip's 0.4 (tireobs-can busload --vehicle ...)
estimate_cycle_ms: {TireForces: 10, VehicleSpeedEst: 20, EstimatorStatus: 100,
                    EstimatorDiag: 1000, RoadGrip: 200, GripFront: 200, GripRear: 200}
vehicle:
  rolling_radius: 0.33
  wheel_load: [4300, 3300]
  wheel_inertia: 1.1
  drag: 0.42                # N s^2/m^2: 0.5 rho cd A (cd 0.30, 2.3 m^2), nominal
  rolling_resistance: 180   # N: 0.012 M g, nominal (tireobs-can calibrate)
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
    unknown_when:
      - {message: TCS11, signal: ABS_ACT, value: 1, means: abs}
      - {message: TCS11, signal: ESP_CTL, value: 1, means: esc}
  acceleration:               # in the brake pressure's message
    message: ESP12
    signal: LONG_ACCEL
    unit: m/s^2
  drive_torque:
    message: EMS11
    signal: TQI_ACOR
    unit: N.m
    at: percent
    split: [0.5, 0.5, 0, 0]   # front-wheel drive, open differential
    efficiency: 0.9
    delay_ms: 50
    reference: {message: EMS12, signal: TQ_STND}
    engine_speed: {message: EMS11, signal: N}
    turbine_speed: {message: TCU11, signal: N_TC}
    gear: {message: TCU12, signal: CUR_GR, forward: [1, 2, 3, 4, 5, 6, 7, 8]}
