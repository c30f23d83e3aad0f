"""The estimator daemon: the 1 kHz tick loop, its phase lock, telemetry snapshots, sd_notify and
the real-time requests. Imports the core, the protocol, the runtime and the config; never the
plant emulator, the offline tools or the bench."""
