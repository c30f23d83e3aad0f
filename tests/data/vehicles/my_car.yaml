# A car of our own making (docs/vehicles.md walks through it): its DBC puts the wheel speeds in
# km/h Motorola signals, the master-cylinder pressure and a front-axle drive torque in their own
# messages with a 4-bit counter each, and one message on 0x0C0, where the estimates would go.
name: my_car
description: the walk-through car of docs/vehicles.md
dbc: my_car.dbc              # relative to this file
estimates_base_id: 0x600      # 0x0C0 is BrakeInfo on this car
vehicle:
  rolling_radius: 0.3
  wheel_load: 4000
  wheel_inertia: 1.3
inputs:
  wheel_speed:
    message: WheelSpd
    signals: {FL: WhlSpd_FL, FR: WhlSpd_FR, RL: WhlSpd_RL, RR: WhlSpd_RR}
    unit: km/h
    invalid_raw: [65535]
  brake_pressure:
    message: BrakeInfo
    signal: MasterCylPressure
    unit: bar
    brake_gain: [25, 25]      # N m per bar at each front and rear wheel
    checks: [counter]
    counter: BrakeCounter
    invalid_when: {PressureInvalid: 1}
    reverse_when: {Reverse: 1}
  drive_torque:
    message: MotorTorque
    signal: AxleTorque
    unit: N.m
    split: [0.5, 0.5, 0, 0]    # front-wheel drive, open differential
    checks: [counter]
    counter: TorqueCounter
