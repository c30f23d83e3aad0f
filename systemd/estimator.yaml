# /etc/tireobs/estimator.yaml: the estimator daemon's configuration (tireobs-can run --config).
# Any observer parameter (tireobs_can/core/observer.py: ObserverParams) may be set here too.
brake_gain: 25.0        # N m per bar of brake pressure
fixed_point: false      # true: the compiled kernel or nothing (no slow fallback)
service:
  interface: socketcan
  channel: vcan0        # can0 on a vehicle
  # dbc: /etc/tireobs/tireobs.dbc   # default: the DBC shipped with the package
  # vehicle: vw_mqb     # read a car's own frames (tireobs-can vehicles; docs/vehicles.md)
  # base_id: 0x600      # the estimate frames' first ID, where the car uses 0x0C0-0x0C9
  # output_channel: can1       # the estimates on a second bus; none: listen-only. With a
  # transmit_on_car_bus: true  # vehicle, they go on its own bus only when this says so
  tick_rate: 1000.0     # Hz
  rt_priority: 50       # SCHED_FIFO priority, granted with the realtime.conf drop-in
  lock_memory: true
  log_interval: 60.0    # s between statistics lines in the journal
  compiled_kernel: true # the observers in C (bit-identical to the Python reference)
