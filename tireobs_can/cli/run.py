"""``tireobs-can run``: the estimator daemon on a CAN bus (the vehicle computer's program).

Imports the daemon and the protocol only: never the plant emulator or the bench.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
from dataclasses import replace
from pathlib import Path

import can

from tireobs_can.cli.common import add_bus_arguments
from tireobs_can.config import CLOCKS, load_config
from tireobs_can.daemon.bus import bind, open_estimator_bus
from tireobs_can.daemon.realtime import request_realtime
from tireobs_can.daemon.sdnotify import SystemdNotifier
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.errors import writing
from tireobs_can.runtime.bus import open_bus

log = logging.getLogger("tireobs_can")


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="the estimator daemon on a CAN bus (SocketCAN by default)")
    add_bus_arguments(p, channel_help="CAN channel (default from the config: vcan0)",
                      default_interface=None)
    p.add_argument("--config", help="YAML: observer parameters and the service: section")
    p.add_argument("--fixed", action="store_true",
                   help="the compiled kernel or an error (no slow fallback)")
    p.add_argument("--vehicle", metavar="NAME|FILE",
                   help="read a car's own frames: a vehicle profile (tireobs-can vehicles)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--stats", help="write the run's counters and timing to this JSON at exit")
    p.add_argument("--output-channel", metavar="NAME|none",
                   help="send the estimates on this channel (same interface), or none "
                   "(listen-only); default: the input channel, not a car's own bus")
    p.add_argument("--transmit-on-car-bus", action="store_true",
                   help="with a vehicle profile, send the estimates on the car's own bus")
    p.add_argument("--clock", choices=CLOCKS,
                   help="tick clock: monotonic (real time, the default) or bus (a lockstep test "
                   "run: ticks paced by tireobs-plant --lockstep's sync frames, never on a car)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    over = {k: v for k, v in (("interface", args.interface), ("channel", args.channel),
                              ("dbc", args.dbc), ("vehicle", args.vehicle),
                              ("clock", args.clock), ("output_channel", args.output_channel))
            if v is not None}
    if args.transmit_on_car_bus:
        over["transmit_on_car_bus"] = True
    cfg = replace(cfg, service=replace(cfg.service, **over),
                  fixed_point=cfg.fixed_point or args.fixed)
    scfg = cfg.service
    net = bind(cfg)  # the profile and its DBC are checked before the bus is opened
    lockstep = scfg.clock == "bus"
    bus = open_estimator_bus(scfg.interface, scfg.channel, net, lockstep)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.duration:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    notifier = SystemdNotifier()
    out = scfg.output_channel or scfg.channel
    second = out not in ("none", scfg.channel)  # a second bus: it receives nothing

    def open_output() -> can.BusABC:
        return open_bus(scfg.interface, out, receive_ids=())

    svc = EstimatorService(cfg, bus, net,
                           opener=lambda: open_estimator_bus(scfg.interface, scfg.channel, net,
                                                             lockstep),
                           output=open_output() if second else None,
                           output_opener=open_output if second else None)
    try:
        rt = request_realtime(scfg.rt_priority, scfg.lock_memory)
        log.info("estimating on %s %s at %g Hz%s (%s; %s; vehicle %s; %s); %s%s",
                 scfg.interface, scfg.channel, scfg.tick_rate,
                 ", LOCKSTEP: ticks paced by the plant's sync frames (a test mode)"
                 if lockstep else "", svc.tick_name(), svc.kernel_name(), net.profile.name,
                 svc.destination(),
                 rt,
                 f"; systemd watchdog every {notifier.watchdog_interval:g} s"
                 if notifier.watchdog_interval else "")
        svc.run(stop, notifier=notifier)
    finally:
        svc.link.shutdown()
        if svc.out_link is not svc.link:
            svc.out_link.shutdown()
        notifier.close()
    stats = svc.stats()
    log.info("stopped: %s", stats.summary())
    if args.stats:
        with writing(args.stats):
            Path(args.stats).write_text(json.dumps(stats.as_json(), indent=1))
    return 0
