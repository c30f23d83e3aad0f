"""The daemon's network and bus (adapter): the configured car bound to its DBC, and a bus that
receives that car's input IDs only."""

from __future__ import annotations

import can

from tireobs_can.config import Config, load_profile, observer_params
from tireobs_can.protocol.lockstep import LockstepCodec
from tireobs_can.protocol.network import Network
from tireobs_can.protocol.vehicle_network import Binding, bind_profile
from tireobs_can.runtime.bus import open_bus


def open_estimator_bus(interface: str, channel: str, network: Network | Binding,
                       lockstep: bool = False) -> can.BusABC:
    """The estimator's bus, receiving its input IDs only (a kernel filter: the rest of a car's
    traffic never reaches the process); ``lockstep``: the test bench's sync frame too."""
    ids = network.input_ids()
    if lockstep:
        net = network.network if isinstance(network, Binding) else network
        ids = [*ids, LockstepCodec(net).sync.frame_id]
    return open_bus(interface, channel, ids)


def bind(cfg: Config) -> Binding:
    """The configured vehicle profile (service.vehicle; the project's network by default)
    bound to its DBC, with the estimate messages on IDs checked against it."""
    profile = load_profile(cfg.service.vehicle)
    params = observer_params(cfg.observer, profile)
    return bind_profile(profile, params.radius, cfg.brake_gain, cfg.service.dbc,
                        cfg.service.base_id)
