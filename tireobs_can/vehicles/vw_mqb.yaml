# Volkswagen MQB (Golf 7, Passat B8, Tiguan II ...): opendbc's vw_mqb.dbc.
# ESP_19 0xB2: four 16-bit Intel signals, 0.0075 km/h, 100 Hz, no checksum.
# ESP_05 0x106: master-cylinder pressure, 10 bit (0.3 bar, -30 bar), 50 Hz, CRC-8H2F with the
# message's magic byte (opendbc's volkswagen_mqb_meb_checksum) and a 4-bit counter; its quality
# bit marks the pressure not available, and it carries the ESP's reverse detection.
# No message gives the drive torque at the wheels: no force can be estimated on this bus.
name: vw_mqb
description: Volkswagen MQB powertrain bus (Golf 7 and relatives)
dbc: vw_mqb
vehicle:
  rolling_radius: 0.316   # m, 205/55 R16
  wheel_load: [4300, 3000]
  wheel_inertia: 0.9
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
