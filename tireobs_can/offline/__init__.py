"""Offline use: the replay of recorded columns, bus-log readers and writers, column files,
scoring against the plant's truth, plots. Imports the core, the protocol and the config; no bus
is opened here."""
