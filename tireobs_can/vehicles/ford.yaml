# Ford / Lincoln (the base powertrain DBC of opendbc: Bronco Sport, Escape, Maverick ...).
# WheelSpeed 0x217: four 15-bit Motorola angular speeds, 0.01 rad/s, 10 ms (the DBC's cycle).
# VehicleOperatingModes 0x167 PrplWhlTot2_Tq_Actl: the propulsion torque at the wheels, all of
# them, 4 N m - 131072 N m, 10 ms: no ratio to measure. Front-wheel drive.
# BrakeSnData_4 0x7D: BrkTot_Tq_Actl, the total brake torque of the car, 4 N m, 20 ms, split
# here over the wheels by a fixed brake balance; DesiredTorqBrk 0x213 says when the ABS
# modulates (AbsActv_B_Actl) or the stability control brakes single wheels
# (StabCtlBrkActv_B_Actl): the balance does not hold then. No checksum opendbc implements.
name: ford
description: Ford / Lincoln base powertrain bus
dbc: ford_lincoln_base_pt
# on the car's 500 kbit/s bus: 4.9 % worst case, the grip's 0.4 (tireobs-can busload --vehicle ...)
estimate_cycle_ms: {TireForces: 10, VehicleSpeedEst: 20, EstimatorStatus: 100,
                    EstimatorDiag: 1000, RoadGrip: 200, GripFront: 200, GripRear: 200}
vehicle:
  rolling_radius: 0.36
  wheel_load: [4800, 3800]
  wheel_inertia: 1.4
  drag: 0.55                # N s^2/m^2: 0.5 rho cd A (cd 0.35, 2.6 m^2), nominal
  rolling_resistance: 205   # N: 0.012 M g, nominal (tireobs-can calibrate)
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
    invalid_raw: [8191, 8190]        # Fault, Unknown
    unknown_when:
      - {message: DesiredTorqBrk, signal: AbsActv_B_Actl, value: 1, means: abs}
      - {message: DesiredTorqBrk, signal: StabCtlBrkActv_B_Actl, value: 1, means: esc}
  acceleration:               # compensated longitudinal acceleration, 20 ms
    message: BrakeSnData_3
    signal: VehLongComp_A_Actl
    unit: m/s^2
  drive_torque:
    message: VehicleOperatingModes
    signal: PrplWhlTot2_Tq_Actl
    unit: N.m
    split: [0.5, 0.5, 0, 0]          # front-wheel drive, open differential
    invalid_raw: [65535, 65534]      # Fault, NoDataExists
