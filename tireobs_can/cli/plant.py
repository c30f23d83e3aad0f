"""``tireobs-plant``: the plant emulator's command line (offline to CSV, or live on a CAN bus).

    tireobs-plant --scenario S -o run.csv                     offline: measurements + truth
    tireobs-plant --channel vcan0 --scenario S --truth t.csv  real time on the bus

Exit codes: 0 success, 2 bad command line, 3 bad scenario, option or output path, 4 internal
error, 5 the bus cannot be opened.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from firmware_sim.bus_node import PlantNode
from firmware_sim.faults import FaultInjector, parse_fault
from firmware_sim.scenario import Scenario, load_scenario, shipped_scenarios
from firmware_sim.simulate import run
from tireobs_can.cli.common import (
    add_bus_arguments,
    add_common_arguments,
    parse_periods,
    positive,
    run_main,
)
from tireobs_can.config import load_profile
from tireobs_can.errors import writing
from tireobs_can.offline.columns import write_columns
from tireobs_can.protocol.lockstep import LockstepCodec
from tireobs_can.protocol.network import Network, load_database
from tireobs_can.protocol.vehicle_network import Binding, bind_profile
from tireobs_can.runtime.bus import open_bus

log = logging.getLogger("firmware_sim")


def plant_vehicle(args: argparse.Namespace, sc: Scenario) -> Binding | None:
    """``--vehicle``: the car's profile bound for the plant, with the scenario's wheel (the
    car's linear wheel speeds stay the plant's true ones)."""
    if not args.vehicle:
        return None
    return bind_profile(load_profile(args.vehicle), sc.vehicle.radius, sc.brake_gain, args.dbc)


def run_on_bus(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.sample_period:  # a slower plant for slow machines: same physics step
        sc = sc.resampled(args.sample_period / 1e3)
    net = Network(load_database(args.dbc))
    vehicle = plant_vehicle(args, sc)
    faults = FaultInjector([parse_fault(f) for f in args.fault], seed=args.seed)
    # lockstep: the plant receives the estimator's acks only (a kernel filter)
    acks = [LockstepCodec(net).ack.frame_id] if args.lockstep else None
    bus = open_bus(args.interface, args.channel, acks)
    node = PlantNode(bus, sc, net, faults if args.fault else None,
                     parse_periods(args.period, args.input_period),
                     loop=args.loop, truth=not args.no_truth_frame, precompute=args.precompute,
                     record=bool(args.truth),
                     opener=lambda: open_bus(args.interface, args.channel, acks),
                     vehicle=vehicle, all_traffic=args.all_traffic, lap_cache=args.lap_cache,
                     lockstep=args.lockstep, ack_timeout=args.ack_timeout,
                     lockstep_window=args.lockstep_window)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    log.info("plant %s on %s %s, sample period %g ms%s%s", sc.name, args.interface,
             args.channel, sc.sample_period * 1e3, ", looping" if args.loop else "",
             ", LOCKSTEP: each sample waits for the estimator's BenchSyncAck (a test mode)"
             if args.lockstep else "")
    try:
        node.run(stop, args.duration)
    finally:
        node.link.shutdown()  # the bus in use: it may have been reopened
    if args.truth:
        write_columns(args.truth, node.truth_columns())
    report = {"scenario": sc.name, "samples": node.samples, "sent": node.sent,
              "vehicle": args.vehicle or "tireobs", "other_traffic_sent": node.traffic_sent,
              "reopens": node.link.reopens,
              "frames_on_bus": node.frames_on_bus, "faults": faults.injected,
              "deadline_misses": node.missed, "tx_errors": node.tx_errors,
              **({"syncs": node.syncs} if args.lockstep else {}),
              "lateness_us": node.lateness.figures_us()}
    if args.report:
        with writing(args.report):
            Path(args.report).write_text(json.dumps(report, indent=1))
    log.info("plant stopped: %d samples, frames sent %s, faults %s, late ticks %d, "
             "lateness us [%s]", node.samples, node.sent, faults.totals() or "none",
             node.missed, node.lateness.summary())
    return 0


def _window(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number of samples >= 1")
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tireobs-plant", description=__doc__.splitlines()[0]
                                 .replace("``", ""))
    ap.add_argument("--scenario", default="paper_braking", help="YAML file or shipped name")
    ap.add_argument("-o", "--output", help="offline: CSV for measurements and truth")
    ap.add_argument("--log", help="offline: the frames of the run as a bus log (.log candump "
                    "-L, .asc, .blf), in the car's format with --vehicle; --truth beside it")
    ap.add_argument("--list", action="store_true", help="list the shipped scenarios")
    add_bus_arguments(ap, channel_help="run in real time on this CAN channel (e.g. vcan0)")
    bus = ap.add_argument_group("in real time on the bus")
    bus.add_argument("--loop", action="store_true", help="repeat the scenario until stopped")
    bus.add_argument("--duration", type=positive, help="stop after this many seconds of plant time")
    bus.add_argument("--truth", help="CSV of the truth, with each sample's bus time t_bus")
    bus.add_argument("--report", help="JSON of frames sent and faults injected, at exit")
    bus.add_argument("--fault", action="append", default=[], metavar="KIND:RATE[:MSGS]",
                     help="inject faults: drop, delay, duplicate, crc, counter, dlc, burst, "
                     "outage; "
                     "RATE per frame; MSGS default WheelSpeeds,BrakePressures (repeatable)")
    bus.add_argument("--vehicle", metavar="NAME|FILE",
                     help="send the car's own frames (a vehicle profile: tireobs-can vehicles)")
    bus.add_argument("--all-traffic", action="store_true",
                     help="with --vehicle: also send every other message of the car's DBC")
    bus.add_argument("--seed", type=int, default=1, help="seed of the fault injector")
    bus.add_argument("--period", action="append", default=[], metavar="NAME=MS",
                     help="send message NAME every MS ms instead of its DBC cycle time")
    bus.add_argument("--input-period", type=positive, metavar="MS",
                     help="WheelSpeeds and BrakePressures every MS ms (production: 10-20)")
    bus.add_argument("--no-truth-frame", action="store_true",
                     help="do not send the test-only VehicleSpeedRef frame")
    bus.add_argument("--sample-period", type=positive, metavar="MS",
                     help="plant sample period instead of the scenario's (frames at most this "
                     "often; for machines that cannot hold 1 kHz)")
    bus.add_argument("--precompute", action="store_true",
                     help="compute the scenario before starting the clock (less CPU per tick)")
    bus.add_argument("--lap-cache", type=Path, metavar="DIR",
                     help="precompute, keeping the lap in DIR to start at once next time (named "
                     "by a hash of the scenario and the plant's code)")
    bus.add_argument("--lockstep", action="store_true",
                     help="a test bench's run paced by the estimator, not the wall clock: after "
                     "each sample a BenchSync frame, then wait for its BenchSyncAck (the daemon "
                     "runs with --clock bus); every sample sent, the same run on any machine")
    bus.add_argument("--ack-timeout", type=positive, default=120.0, metavar="S",
                     help="with --lockstep: give up (exit 5) when an ack takes longer")
    bus.add_argument("--lockstep-window", type=_window, default=8, metavar="N",
                     help="with --lockstep: samples sent ahead of the last ack (the estimator's "
                     "run is the same for any N; 1 waits for each)")
    add_common_arguments(ap, "tireobs-plant")
    return ap


def run_offline(args: argparse.Namespace) -> int:
    if args.list:
        for p in shipped_scenarios():
            print(p.stem)
        return 0
    if args.channel:
        return run_on_bus(args)
    if args.log:
        return write_log(args)
    sc = load_scenario(args.scenario)
    cols = run(sc)
    if args.output:
        write_columns(args.output, cols)
    print(f"{sc.name}: {len(cols['t'])} samples, final speed {cols['v_true'][-1]:.2f} m/s"
          + (f" -> {args.output}" if args.output else ""))
    return 0


def write_log(args: argparse.Namespace) -> int:
    """Offline: the frames a run puts on the bus (in a car's format with --vehicle), with the
    bus time of each, as a log python-can writes by its suffix (.log candump -L, .asc, .blf)."""
    import can

    sc = load_scenario(args.scenario)
    vehicle = plant_vehicle(args, sc)
    faults = FaultInjector([parse_fault(f) for f in args.fault], seed=args.seed)
    node = PlantNode(None, sc, Network(load_database(args.dbc)),  # type: ignore[arg-type]
                     faults if args.fault else None,
                     parse_periods(args.period, args.input_period), vehicle=vehicle,
                     all_traffic=args.all_traffic, lap_cache=args.lap_cache)
    frames = node.record_offline()
    with writing(args.log):
        writer = can.Logger(args.log)
        try:
            for msg in frames:
                writer.on_message_received(msg)
        finally:
            writer.stop()
    if args.truth:
        write_columns(args.truth, node.truth_columns())
    name = vehicle.profile.name if vehicle is not None else "tireobs"
    print(f"{sc.name}: {len(frames)} frames ({name} format"
          f"{', faults ' + str(faults.totals()) if args.fault else ''}) -> {args.log}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    ap.set_defaults(func=run_offline)
    return run_main("tireobs-plant", ap, argv)


if __name__ == "__main__":
    sys.exit(main())
