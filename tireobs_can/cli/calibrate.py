"""``tireobs-can calibrate LOG... --vehicle X -o my_car.yaml``: a car's profile fitted to its
drives (the driveline efficiency, the rolling resistance, the brake's scale) against its
accelerometer, written as an overlay ``--vehicle`` takes."""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from tireobs_can.errors import writing
from tireobs_can.offline.calibration import Fit, calibrate


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit a car's profile to its drives (bus logs)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="bus logs of the car (candump, "
                   ".asc, .blf, ...): drives that pull, coast and brake")
    p.add_argument("--vehicle", required=True, help="the car's profile (a name or file)")
    p.add_argument("-o", "--output", required=True, help="the overlay profile to write (YAML)")
    p.set_defaults(func=run)


def _said(name: str, value: float | None, fmt: str) -> str:
    return f"{name} {format(value, fmt)}" if value is not None else f"{name} not excited"


def report(fit: Fit) -> str:
    return (f"fitted on {fit.samples} samples: "
            f"{_said('drive torque x', fit.drive_scale, '.3f')}, "
            f"{_said('brake x', fit.brake_scale, '.3f')}, rolling resistance "
            f"{fit.rolling:.0f} N; the four forces against M a + drag: {fit.rms_before:.0f} N "
            f"rms with the profile as it was, {fit.rms_after:.0f} N fitted (R^2 {fit.r2:.3f})"
            + "".join(f"; {k} at its bound, not written (the drive or the profile is wrong "
                      "in a way no scale fixes)" for k in fit.bounded if k != "rolling"
                      or fit.rolling > 0.0))


def run(args: argparse.Namespace) -> int:
    fit, overlay = calibrate(args.logs, args.vehicle)
    print(report(fit))
    out = Path(args.output)
    head = (f"# tireobs-can calibrate --vehicle {args.vehicle}: "
            f"{', '.join(Path(p).name for p in args.logs)}\n# {report(fit)}\n")
    with writing(out):
        out.write_text(head + yaml.safe_dump(overlay, sort_keys=False))
    print(f"overlay -> {out} (use it with --vehicle {out})")
    return 0
