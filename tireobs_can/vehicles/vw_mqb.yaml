# Volkswagen MQB (Golf 7, Passat B8, Tiguan II ...): opendbc's vw_mqb.dbc.
# ESP_19 0xB2: four 16-bit Intel signals, 0.0075 km/h, 100 Hz, no checksum.
# ESP_05 0x106: master-cylinder pressure, 10 bit (0.3 bar, -30 bar), 50 Hz, CRC-8H2F with the
# message's magic byte (opendbc's volkswagen_mqb_meb_checksum) and a 4-bit counter; its quality
# bit marks the pressure not available, and it carries the ESP's reverse detection. ESP_21
# 0xFD says when the ABS modulates (ABS_Bremsung) or the ESP brakes on its own (ESP_Eingriff):
# the master cylinder does not give the wheels' pressure then.
# Motor_11 0xA7 MO_Mom_Ist_Summe: the engine's actual (crank) torque, 10 bit - 509 N m;
# Motor_12 0xA8 MO_Drehzahl_01 the engine speed x 0.25 rpm; Getriebe_13 GE_Eingangsdrehz the
# gearbox's input speed (a DSG's clutch or a converter's turbine: it slips when the two differ);
# Getriebe_11 GE_Fahrstufe the selector (8 D, 9 S, 10 E, 13/14 Tiptronic). Front-wheel drive.
# The delay is nominal: `tireobs-can calibrate` fits it.
name: vw_mqb
description: Volkswagen MQB powertrain bus (Golf 7 and relatives)
dbc: vw_mqb
# on the car's 500 kbit/s bus: 4.9 % worst case, the grip's 0.4 (tireobs-can busload --vehicle ...)
estimate_cycle_ms: {TireForces: 10, VehicleSpeedEst: 20, EstimatorStatus: 100,
                    EstimatorDiag: 1000, RoadGrip: 200, GripFront: 200, GripRear: 200}
vehicle:
  rolling_radius: 0.316   # m, 205/55 R16
  wheel_load: [4300, 3000]
  wheel_inertia: 0.9
  drag: 0.36                # N s^2/m^2: 0.5 rho cd A (cd 0.27, 2.2 m^2), nominal
  rolling_resistance: 175   # N: 0.012 M g, nominal (tireobs-can calibrate)
inputs:
  wheel_speed:
    message: ESP_19
    signals: {FL: ESP_VL_Radgeschw_02, FR: ESP_VR_Radgeschw_02, RL: ESP_HL_Radgeschw_02,
              RR: ESP_HR_Radgeschw_02}
    unit: km/h
    cycle_ms: 10
  brake_pressure:
    message: ESP_05
    signal: ESP_Bremsdruck
    unit: bar
    brake_gain: [22, 10]  # N m per bar of master-cylinder pressure, front and rear wheel
    checks: [checksum, counter]
    invalid_when: {ESP_QBit_Bremsdruck: 1}
    reverse_when: {ESP_Rueckwaertsfahrt_erkannt: 1}
    cycle_ms: 20
    unknown_when:
      - {message: ESP_21, signal: ABS_Bremsung, value: 1, means: abs,
         checks: [checksum, counter]}
      - {message: ESP_21, signal: ESP_Eingriff, value: 1, means: esc,
         checks: [checksum, counter]}
  acceleration:
    message: ESP_02
    signal: ESP_Laengsbeschl
    unit: m/s^2
    checks: [checksum, counter]
  drive_torque:
    message: Motor_11
    signal: MO_Mom_Ist_Summe
    unit: N.m
    at: crank
    split: [0.5, 0.5, 0, 0]   # front-wheel drive, open differential
    efficiency: 0.92
    delay_ms: 50
    engine_speed: {message: Motor_12, signal: MO_Drehzahl_01}
    turbine_speed: {message: Getriebe_13, signal: GE_Eingangsdrehz}
    gear: {message: Getriebe_11, signal: GE_Fahrstufe, checks: [checksum],
           forward: [8, 9, 10, 13, 14]}
