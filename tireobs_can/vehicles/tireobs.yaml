# The project's own network (dbc/tireobs.dbc): every input per wheel, AUTOSAR E2E profile 2.
name: tireobs
description: the estimator's own network (the plant emulator's default), 1 ms frames
dbc: tireobs.dbc
own_network: true
inputs:
  wheel_speed:
    message: WheelSpeeds
    signals: {FL: WheelSpeed_FL, FR: WheelSpeed_FR, RL: WheelSpeed_RL, RR: WheelSpeed_RR}
    unit: rad/s
    checks: [e2e]
  brake_pressure:
    message: BrakePressures
    signals: {FL: BrakePressure_FL, FR: BrakePressure_FR, RL: BrakePressure_RL, RR: BrakePressure_RR}
    unit: bar
    checks: [e2e]
  drive_torque:
    message: DriveTorque
    signals: {FL: DriveTorque_FL, FR: DriveTorque_FR, RL: DriveTorque_RL, RR: DriveTorque_RR}
    unit: N.m
    checks: [e2e]
