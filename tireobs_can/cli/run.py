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

from tireobs_can.cli.common import add_bus_arguments
from tireobs_can.config import CLOCKS, load_config
from tireobs_can.daemon.bus import bind, open_estimator_bus
from tireobs_can.daemon.realtime import request_realtime
from tireobs_can.daemon.sdnotify import SystemdNotifier
from tireobs_can.daemon.service import EstimatorService
from tireobs_can.errors import writing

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
    p.add_argument("--clock", choices=CLOCKS,
                   help="tick clock: monotonic (real time, the default) or bus (a lockstep test "
                   "run: ticks paced by tireobs-plant --lockstep's sync frames, never on a car)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    over = {k: v for k, v in (("interface", args.interface), ("channel", args.channel),
                              ("dbc", args.dbc), ("vehicle", args.vehicle),
                              ("clock", args.clock)) if v is not None}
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
    svc = EstimatorService(cfg, bus, net,
                           opener=lambda: open_estimator_bus(scfg.interface, scfg.channel, net,
                                                             lockstep))
    try:
        rt = request_realtime(scfg.rt_priority, scfg.lock_memory)
        log.info("estimating on %s %s at %g Hz%s (%s; vehicle %s); %s%s", scfg.interface,
                 scfg.channel, scfg.tick_rate,
                 ", LOCKSTEP: ticks paced by the plant's sync frames (a test mode)"
                 if lockstep else "", svc.kernel_name(), net.profile.name, rt,
                 f"; systemd watchdog every {notifier.watchdog_interval:g} s"
                 if notifier.watchdog_interval else "")
        svc.run(stop, notifier=notifier)
    finally:
        svc.link.shutdown()
        notifier.close()
    stats = svc.stats()
    log.info("stopped: %s", stats.summary())
    if args.stats:
        with writing(args.stats):
            Path(args.stats).write_text(json.dumps(stats.as_json(), indent=1))
    return 0
