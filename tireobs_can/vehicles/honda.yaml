# Honda (Civic 2016-2018 and the Nidec family): opendbc's composed DBC.
# WHEEL_SPEEDS 0x1D0: four 15-bit Motorola signals, 0.01 km/h, 50 Hz, the 4-bit Honda checksum
# (opendbc's honda_checksum), no counter in this message.
# GAS_PEDAL_2 0x130 ENGINE_TORQUE_ESTIMATE: the engine's (crank) torque, 16 bit signed, N m;
# ENGINE_DATA 0x158 ENGINE_RPM; GEARBOX_AUTO 0x1A3 TRANS_TARGET_GEAR (1-10 forward). No turbine
# speed: the converter counts as locked above a lock-up speed only. Front-wheel drive.
# BRAKE_PRESSURE 0x1E7 BRAKE_PRESSURE1 has no unit (x 0.015625 - 103): uncalibrated, the brake
# is known only while POWERTRAIN_DATA BRAKE_PRESSED says released (then it is zero), and
# not while the cruise control asks the brakes for a deceleration (BRAKE_COMMAND 0x1FA
# COMPUTER_BRAKE_REQUEST: the pedal stays up). No signal here says the VSA brakes on its own.
name: honda
description: Honda Civic 2016-18 (Nidec) bus
dbc: honda_civic_touring_2016_can_generated
# on the car's 500 kbit/s bus: 4.9 % worst case, the grip's 0.4 (tireobs-can busload --vehicle ...)
estimate_cycle_ms: {TireForces: 10, VehicleSpeedEst: 20, EstimatorStatus: 100,
                    EstimatorDiag: 1000, RoadGrip: 200, GripFront: 200, GripRear: 200}
vehicle:
  rolling_radius: 0.322   # m, 215/55 R16
  wheel_load: [4000, 2800]
  wheel_inertia: 1.0
  drag: 0.37                # N s^2/m^2: 0.5 rho cd A (cd 0.27, 2.3 m^2), nominal
  rolling_resistance: 165   # N: 0.012 M g, nominal (tireobs-can calibrate)
inputs:
  wheel_speed:
    message: WHEEL_SPEEDS
    signals: {FL: WHEEL_SPEED_FL, FR: WHEEL_SPEED_FR, RL: WHEEL_SPEED_RL, RR: WHEEL_SPEED_RR}
    unit: km/h
    checks: [checksum]
    cycle_ms: 20
  brake_pressure:
    message: BRAKE_PRESSURE
    signal: BRAKE_PRESSURE1
    unit: raw
    brake_gain: [22, 10]      # N m per bar, front and rear wheel (nominal)
    checks: [checksum, counter]
    unknown_when:
      - {message: POWERTRAIN_DATA, signal: BRAKE_PRESSED, value: 1, means: pedal,
         checks: [checksum, counter]}
      - {message: BRAKE_COMMAND, signal: COMPUTER_BRAKE_REQUEST, value: 1, means: esc,
         checks: [checksum, counter]}
  acceleration:               # the DBC's factor -0.02 gives it forward positive
    message: KINEMATICS
    signal: LONG_ACCEL
    unit: m/s^2
    checks: [checksum, counter]
  drive_torque:
    message: GAS_PEDAL_2
    signal: ENGINE_TORQUE_ESTIMATE
    unit: N.m
    checks: [checksum, counter]
    at: crank
    split: [0.5, 0.5, 0, 0]   # front-wheel drive, open differential
    efficiency: 0.9
    delay_ms: 100
    engine_speed: {message: ENGINE_DATA, signal: ENGINE_RPM, checks: [checksum, counter]}
    gear: {message: GEARBOX_AUTO, signal: TRANS_TARGET_GEAR, checks: [checksum, counter],
           forward: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]}
    lock_speed: 10            # m/s: the converter is locked above it
