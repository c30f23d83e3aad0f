"""Programs that need both sides, the plant emulator and the estimator: the demo and the bench
(with its test buses). Above the daemon and offline layers; the daemon never imports them."""
