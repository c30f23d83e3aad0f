# Toyota TNGA / new_mc family (RAV4 2017-2018, Corolla, C-HR ...): opendbc's composed DBC.
# WHEEL_SPEEDS 0xAA: four 16-bit Motorola signals, 0.01 km/h with an offset of -67.67 km/h
# (a negative speed is the car reversing), no checksum, no counter, about 83 Hz.
# GAS_PEDAL 0x2C1 ETQREAL: the engine's actual (crank) torque, 16 bit signed x 0.03125 N m,
# about 31 Hz; ENGINE_RPM 0x1C4 RPM x 0.78125 rpm, 42 Hz; GEAR_PACKET 0x3BC GEAR only says
# P/R/N/D/S (0 is D, 1 S) and no turbine speed is sent, so the converter counts as locked
# above a lock-up speed only. The torque reaches the wheels about 100 ms after its frame (a
# RAV4 drive: accelerometer against crank torque). Front-wheel drive (the AWD versions send
# the same signals; their rear share is not on this bus).
# BRAKE_MODULE 0x224 BRAKE_PRESSURE is a raw number without a scale: uncalibrated, the brake
# is known only while BRAKE_PRESSED says released (then it is zero); `tireobs-can calibrate`
# is what gives it a scale. The ESC brakes on its own for the cruise control (PCM_CRUISE
# ACC_BRAKING: BRAKE_PRESSURE stays 0 there) and modulates under ABS (VSC1S07 FABS): the
# brake torque is unknown then.
name: toyota
description: Toyota TNGA / new_mc powertrain bus (RAV4 2017-18 and relatives)
dbc: toyota_new_mc_pt_generated
# on the car's 500 kbit/s bus: 4.9 % worst case, the grip's 0.4 (tireobs-can busload --vehicle ...)
estimate_cycle_ms: {TireForces: 10, VehicleSpeedEst: 20, EstimatorStatus: 100,
                    EstimatorDiag: 1000, RoadGrip: 200, GripFront: 200, GripRear: 200}
vehicle:
  rolling_radius: 0.355   # m, 225/65 R17
  wheel_load: [4400, 3700]  # N per wheel, front and rear
  wheel_inertia: 1.6
  drag: 0.52                # N s^2/m^2: 0.5 rho cd A (cd 0.33, 2.6 m^2), nominal
  rolling_resistance: 190   # N: 0.012 M g, nominal (tireobs-can calibrate)
inputs:
  wheel_speed:
    message: WHEEL_SPEEDS
    signals: {FL: WHEEL_SPEED_FL, FR: WHEEL_SPEED_FR, RL: WHEEL_SPEED_RL, RR: WHEEL_SPEED_RR}
    unit: km/h
    cycle_ms: 12
  brake_pressure:
    message: BRAKE_MODULE
    signal: BRAKE_PRESSURE
    unit: raw
    brake_gain: [24, 12]      # N m per bar, front and rear wheel (nominal)
    unknown_when:
      - {message: BRAKE_MODULE, signal: BRAKE_PRESSED, value: 1, means: pedal}
      - {message: PCM_CRUISE, signal: ACC_BRAKING, value: 1, means: esc, checks: [checksum]}
      - {message: VSC1S07, signal: FABS, value: 1, means: abs}
  acceleration:               # the body's; it decodes with the opposite sign (braking +)
    message: KINEMATICS
    signal: ACCEL_X
    unit: m/s^2
    sign: -1
  drive_torque:
    message: GAS_PEDAL
    signal: ETQREAL
    unit: N.m
    checks: [checksum]
    at: crank
    split: [0.5, 0.5, 0, 0]   # front-wheel drive, open differential
    efficiency: 0.9
    delay_ms: 100
    engine_speed: {message: ENGINE_RPM, signal: RPM}
    gear: {message: GEAR_PACKET, signal: GEAR, forward: [0, 1]}
    lock_speed: 10            # m/s: the converter is locked above it in D
