"""The CAN protocol: the DBC network and its codec, bit layouts, AUTOSAR E2E profile 2, the checks
of input frames and the payloads of output frames, the bus load. Imports the core's types and
cantools; no bus, no clock."""
