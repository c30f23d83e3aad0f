"""What a real-time node on a CAN bus needs, the estimator daemon and the plant node alike: the bus
link with its reopen policy, absolute-deadline pacing, fixed-size histograms, rate-limited
warnings. May import ``can`` and the errors; nothing of the protocol, the core or the daemon."""
