"""``tireobs-can vehicles`` (the shipped vehicle profiles) and ``tireobs-can dbc`` (one DBC
holding a car's network and the estimates)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tireobs_can.config import load_profile, observer_params, shipped_profiles
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, ObserverParams
from tireobs_can.errors import writing
from tireobs_can.protocol.profile import VehicleProfile


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicles", help="the shipped vehicle profiles: what each maps and "
                       "what can be estimated from it")
    p.add_argument("--check", action="store_true",
                   help="also load each profile's DBC and bind it (needs the vehicles extra)")
    p.set_defaults(func=run)
    d = sub.add_parser("dbc", help="write one DBC with a car's network and the estimates")
    d.add_argument("--vehicle", required=True, metavar="NAME|FILE", help="vehicle profile")
    d.add_argument("-o", "--output", required=True, help="DBC file to write")
    d.add_argument("--base-id", type=lambda x: int(x, 0), metavar="ID",
                   help="frame ID of the first estimate message (default: the profile's)")
    d.set_defaults(func=write_dbc)


def _inputs(profile: VehicleProfile) -> list[str]:
    out = []
    for kind, m in profile.inputs.items():
        how = "per wheel" if not m.shared else f"one signal {m.signals[0]}"
        checks = ", ".join(m.checks) or "no checks"
        out.append(f"{kind} <- {m.message} ({how}, {m.unit}; {checks})")
        for role, ref in m.signal_refs:  # what brings a crank torque to the wheels
            out.append(f"  {role} <- {ref.message}.{ref.signal}")
    return out


def run(args: argparse.Namespace) -> int:
    for name in shipped_profiles():
        profile = load_profile(name)
        print(f"{name}: {profile.description} [DBC {profile.dbc}]")
        for line in _inputs(profile):
            print(f"    input   {line}")
        for line in profile.can_estimate():
            print(f"    gives   {line}")
        for line in profile.cannot_estimate():
            print(f"    not     {line}")
        if args.check:
            from tireobs_can.protocol.vehicle_network import bind_profile

            params = observer_params(ObserverParams(), profile)
            b = bind_profile(profile, params.radius, DEFAULT_BRAKE_GAIN)
            ids = ", ".join(f"0x{i:03X}" for i in b.input_ids())
            print(f"    checked the DBC: input IDs {ids}; estimates from "
                  f"0x{b.network['TireForces'].frame_id:03X}")
    return 0


def write_dbc(args: argparse.Namespace) -> int:
    from tireobs_can.protocol.merged import merged_database
    from tireobs_can.protocol.vehicle_network import bind_profile

    profile = load_profile(args.vehicle)
    params = observer_params(ObserverParams(), profile)
    b = bind_profile(profile, params.radius, DEFAULT_BRAKE_GAIN, base_id=args.base_id)
    db = merged_database(b.vehicle.db, b.network) if b.vehicle is not None else b.network.db
    with writing(args.output):
        Path(args.output).write_text(db.as_dbc_string())
    print(f"{args.output}: {len(db.messages)} messages ({profile.name}'s network and the "
          f"estimates from 0x{b.network['TireForces'].frame_id:03X})")
    return 0
