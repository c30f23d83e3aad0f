"""tireobs-can: longitudinal tire force and vehicle speed of a car from its wheel speeds and
torques (the sliding-mode observer of El Hadri et al.), as a library, a CAN daemon and offline.

    import tireobs_can as to

    est = to.make_estimator()                    # compiled kernel if built; fixed=True: integer
    e = est.step(0.001, wheel_speeds, brake_pressures, drive_torques)   # rad/s, bar, N m
    e.v, e.wheels[0].force, e.wheels[0].health & to.Health.VALID

    columns = to.estimate_columns({"t": t, "omega": omega, "torque": torque})

Layers (docs/architecture.md): ``core`` (numpy only) <- ``protocol`` (DBC, E2E, frame checks)
<- ``config``, ``runtime`` <- ``daemon`` | ``offline`` <- ``tools`` <- ``cli``.
"""

from tireobs_can.core.estimator import Backend, Estimator, make_estimator
from tireobs_can.core.params import DEFAULT_BRAKE_GAIN, FusionParams, ObserverParams
from tireobs_can.core.types import Health, VehicleEstimate, WheelEstimate
from tireobs_can.core.vehicle import WHEELS
from tireobs_can.errors import (
    BusError,
    ColumnsError,
    ConfigError,
    DbcError,
    FrameError,
    InputDataError,
    LogError,
    OutputError,
    Reject,
    ScenarioError,
    TireobsError,
    UsageError,
)
from tireobs_can.offline.estimation import estimate_columns

__version__ = "0.2.0"

__all__ = [
    "DEFAULT_BRAKE_GAIN",
    "WHEELS",
    "Backend",
    "BusError",
    "ColumnsError",
    "ConfigError",
    "DbcError",
    "Estimator",
    "FrameError",
    "FusionParams",
    "Health",
    "InputDataError",
    "LogError",
    "ObserverParams",
    "OutputError",
    "Reject",
    "ScenarioError",
    "TireobsError",
    "UsageError",
    "VehicleEstimate",
    "WheelEstimate",
    "__version__",
    "estimate_columns",
    "make_estimator",
]
