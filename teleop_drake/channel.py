"""The channel abstraction: what crosses the network, and which kind of channel carries it (docs/network.md).

What crosses is declared by the controller (:class:`teleop_drake.controllers.ControllerSpec`):

* ``network=None`` (IDA-PBC, P+d, PD+gravity): each arm's state [q; q̇] crosses and the receiving
  controller reads ``delayed_position`` = q(t − T).
* ``network(config, n) -> (w, Ts)`` (wave variables, TDPA): each controller's ``outgoing`` vector (size
  w: wave variables, flow, effort, cumulative energies, ...) crosses and the receiving controller reads
  ``incoming`` = [the held packet (w); its send time].  A packet starts with the sender's q (n entries),
  which the 3-D view draws as the ghost.  Such controllers are sampled-data laws with
  period Ts = :func:`channel_period`.

Which kind carries it is ``TeleopConfig.channel``: ``continuous`` (default; :class:`teleop_drake.delay.
DelayChannel`, u(t − T(t)) with cubic Hermite history, bit-identical to the station without this
module), a preset name of ``presets/channels/`` (``lan``, ``wan``, ``bursty``, ...), a YAML path holding a
:class:`teleop_drake.packet.Packet`, or a ``!Packet {...}`` itself.  A controller that sends its own
signals over ``continuous`` gets a packet channel at its period with the run's delay profiles, no jitter
and no loss: the continuous delay sampled as packets.
"""

from __future__ import annotations

import os
from importlib import resources

import numpy as np

from .delay import DelayChannel
from .errors import ConfigError
from .packet import Packet, PacketChannel
from .typed_yaml import load_typed

CHANNELS_DIR = resources.files("teleop_drake") / "presets" / "channels"
CONTINUOUS = "continuous"


def preset_names() -> list[str]:
    """The packet presets shipped in ``presets/channels/``."""
    return sorted(p.name[:-5] for p in CHANNELS_DIR.iterdir() if p.name.endswith(".yaml"))


def load_channel(value, field: str = "channel"):
    """``TeleopConfig.channel`` resolved: the string ``continuous``, or a validated :class:`Packet`
    (a Packet passes through; a preset name or YAML path is read).  ConfigError naming ``field``."""
    if isinstance(value, Packet):
        value.validate(field)
        return value
    if not isinstance(value, str):
        raise ConfigError(field, f"must be 'continuous', a preset name, a YAML path or a !Packet, got {value!r}")
    if value == CONTINUOUS:
        return CONTINUOUS
    path = str(CHANNELS_DIR / f"{value}.yaml") if (CHANNELS_DIR / f"{value}.yaml").is_file() else value
    if not os.path.isfile(path):
        raise ConfigError(field, f"unknown channel {value!r}: 'continuous', a preset ({', '.join(preset_names())}) "
                                 f"or a YAML file of a Packet")
    packet = load_typed(Packet, path, field)
    packet.validate(field)
    return packet


def channel_period(config, default: float) -> float:
    """The sample period of a controller that sends its own signals: the packet channel's period, or
    ``default`` (the controller's own ``period`` parameter) over the continuous channel."""
    channel = load_channel(config.channel)
    return default if channel == CONTINUOUS else channel.period


def channel_name(config) -> str:
    """A short label of the configured channel (``continuous``, the preset name or file, or ``packet``)."""
    return config.channel if isinstance(config.channel, str) else "packet"


def packet_seeds(config) -> dict:
    """The seeds of the two directions' packet schedules: the 5th and 6th streams of simulation.seed
    (the first four are the station's masses and delay profiles, :func:`teleop_drake.station.run_seeds`)."""
    streams = np.random.SeedSequence(config.simulation.seed).spawn(6)
    return {"forward": int(streams[4].generate_state(1)[0]), "backward": int(streams[5].generate_state(1)[0])}


def make_channel(config, spec, n: int, profiles: dict):
    """The channel System for ``config`` and the controller ``spec``; returns (system, size received per
    direction).  ``profiles``: the run's forward/backward delay profiles."""
    channel = load_channel(config.channel)
    duration = config.simulation.duration
    if spec.network is None:
        if channel == CONTINUOUS:
            return DelayChannel(n, profiles), n
        system = PacketChannel(2 * n, channel.schedules(profiles, duration, packet_seeds(config)),
                               mode="state", receiver=channel.receiver)
        return system, n
    width, period = spec.network(config, n)
    if channel == CONTINUOUS:
        channel = Packet(period=period)
    elif channel.receiver != "hold":
        raise ConfigError("channel.receiver", f"the {spec.name} controller sends its own signals; only 'hold' "
                                              f"applies to them (extrapolate moves an arm state)")
    system = PacketChannel(int(width), channel.schedules(profiles, duration, packet_seeds(config)), mode="signal")
    return system, int(width) + 1


def write_traces(station, directory: str) -> dict:
    """Write a packet run's schedules as ``packets_forward.csv`` and ``packets_backward.csv`` in ``directory``
    (replayable with ``forward_trace``/``backward_trace``, docs/network.md §1.4); {} for the continuous channel."""
    from .packet_schedule import write_trace

    system = station.delays["forward"].system
    if not isinstance(system, PacketChannel):
        return {}
    paths = {}
    for direction, sched in system.schedules.items():
        paths[direction] = os.path.join(directory, f"packets_{direction}.csv")
        write_trace(sched, paths[direction])
    return paths
