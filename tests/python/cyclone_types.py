"""The furuta-mobo messages as Cyclone DDS (Python) types: the DDS names ROS 2 uses (`rt/` topics,
`pkg::msg::dds_::Type_` types), final extensibility, XCDR1 (what RustDDS / ros2-client speak), no key.
Field order and types mirror msgs/msg/*.msg."""

import os
from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as t
from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration


@dataclass
@annotate.final
@annotate.cdrv0
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32
    nanosec: t.uint32


@dataclass
@annotate.final
@annotate.cdrv0
class QubeState(IdlStruct, typename="furuta_msgs::msg::dds_::QubeState_"):
    stamp: Time
    episode_id: t.uint32
    step: t.uint32
    alpha: t.float64
    beta: t.float64
    voltage: t.float64
    status: t.uint8


@dataclass
@annotate.final
@annotate.cdrv0
class QubeCommand(IdlStruct, typename="furuta_msgs::msg::dds_::QubeCommand_"):
    stamp: Time
    episode_id: t.uint32
    step: t.uint32
    voltage: t.float64


@dataclass
@annotate.final
@annotate.cdrv0
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
@annotate.final
@annotate.cdrv0
class Candidate(IdlStruct, typename="furuta_msgs::msg::dds_::Candidate_"):
    candidate_id: t.uint32
    gains: t.array[t.float64, 4]
    method: str


@dataclass
@annotate.final
@annotate.cdrv0
class Evaluation(IdlStruct, typename="furuta_msgs::msg::dds_::Evaluation_"):
    candidate_id: t.uint32
    gains: t.array[t.float64, 4]
    performance_raw: t.float64
    performance: t.float64
    robustness_raw: t.float64
    robustness: t.float64
    robustness_kind: str
    episodes: t.uint32
    stable_nominal: bool
    outlier: bool
    margins_raw: t.sequence[t.float64]
    margins: t.sequence[t.float64]
    episode_time: t.float64
    reset_time: t.float64
    rig: str


@dataclass
@annotate.final
@annotate.cdrv0
class Log(IdlStruct, typename="rcl_interfaces::msg::dds_::Log_"):
    stamp: Time
    level: t.uint8
    name: str
    msg: str
    file: str
    function: str
    line: t.uint32


def qos(depth=None):
    """Reliable, volatile, XCDR1; keep last `depth` or keep all."""
    history = Policy.History.KeepLast(depth) if depth else Policy.History.KeepAll
    return Qos(
        Policy.Reliability.Reliable(duration(seconds=2)),
        Policy.Durability.Volatile,
        history,
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def check_loopback_only():
    """Refuse to run unless CYCLONEDDS_URI points at a config (tests stay on 127.0.0.1)."""
    uri = os.environ.get("CYCLONEDDS_URI", "")
    if "cyclone_loopback.xml" not in uri:
        raise SystemExit("CYCLONEDDS_URI must point at tests/python/cyclone_loopback.xml (loopback only)")


def take_data(reader, n):
    """Up to `n` samples that carry data: a writer that goes away (or unregisters) queues an
    InvalidSample, an instance-state change with no data, which a slow reader takes after the data."""
    from cyclonedds.sub import InvalidSample

    return [s for s in reader.take(N=n) if not isinstance(s, InvalidSample)]


def as_json(sample):
    """A sample as a JSON-ready dict (floats keep their exact value through repr)."""
    out = {}
    for name in sample.__dataclass_fields__:
        value = getattr(sample, name)
        if isinstance(value, Time):
            value = {"sec": value.sec, "nanosec": value.nanosec}
        elif isinstance(value, (list, tuple)):
            value = list(value)
        out[name] = value
    return out
