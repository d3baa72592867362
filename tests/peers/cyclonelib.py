"""What every raw Cyclone DDS peer shares: the ROS 2 names, types and QoS of `rmw_cyclonedds_cpp`.

The peers talk to the twin with the `cyclonedds` Python package (Eclipse Cyclone DDS, the DDS
under `rmw_cyclonedds_cpp`) and no ROS layer, so they see exactly what rmw_cyclonedds puts on
the wire:

- topics: the ROS name with the prefix ``rt/`` (``/joint_states`` is ``rt/joint_states``);
  services: ``rq/<name>Request`` and ``rr/<name>Reply``;
- types: ``<pkg>::msg::dds_::<Name>_``, ``<pkg>::srv::dds_::<Name>_Request_`` / ``_Response_``;
- QoS: reliable, volatile, keep-last 10, plain CDR (XCDR1), as rmw_cyclonedds sets them;
- service requests and replies carry, before the message, the 16-byte header of
  rmw_cyclonedds (``cdds_request_header_t``): ``uint64 guid`` (the client's 64-bit id; the
  server echoes it) and ``int64 seq`` (the client's request counter). No related-sample-identity
  inline QoS is sent.

The discovery configuration (``CYCLONEDDS_URI``) comes from the environment the test gives.
"""

import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, int64, sequence, uint8, uint32, uint64
from cyclonedds.util import duration


def emit(event, **fields):
    """Writes one JSON line on stdout (``mono``: CLOCK_MONOTONIC now [s]) and flushes it."""
    sys.stdout.write(json.dumps({"event": event, "mono": time.monotonic(), **fields},
                                allow_nan=False) + "\n")
    sys.stdout.flush()


def fail(reason, **fields):
    """Reports an error event and exits with status 2."""
    emit("error", reason=reason, **fields)
    os._exit(2)


def watchdog(seconds):
    """Ends the process with an error event after ``seconds``, whatever happens; SIGTERM and
    SIGINT end it quietly (status 0)."""

    def on_alarm(_sig, _frame):
        fail(f"watchdog: still running after {seconds} s")

    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    signal.signal(signal.SIGINT, lambda *_: os._exit(0))


def finite(x):
    """A float for JSON: NaN and ±inf as strings."""
    if math.isfinite(x):
        return x
    return "NaN" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def topic(name):
    """The DDS topic of the ROS topic ``name`` (absolute, or relative to ``/``)."""
    return "rt/" + name.lstrip("/")


def request_topic(service):
    return "rq/" + service.lstrip("/") + "Request"


def reply_topic(service):
    return "rr/" + service.lstrip("/") + "Reply"


def ros_qos(depth=10):
    """ROS's default QoS as rmw_cyclonedds sets it: reliable, volatile, keep-last, XCDR1."""
    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: float64


@dataclass
class GetNaturalFrequenciesRequest(
        IdlStruct, typename="sff_twin_msgs::srv::dds_::GetNaturalFrequencies_Request_"):
    """The request as rmw_cyclonedds writes it: its 16-byte header, then the message."""
    guid: uint64
    seq: int64
    hub_speed: float64
    use_current_speed: bool
    boundary: uint8
    centrifugal_model: uint8
    num_modes: uint32


@dataclass
class GetNaturalFrequenciesResponse(
        IdlStruct, typename="sff_twin_msgs::srv::dds_::GetNaturalFrequencies_Response_"):
    """The reply as rmw_cyclonedds reads it: the echoed header, then the message."""
    guid: uint64
    seq: int64
    success: bool
    message: str
    hub_speed: float64
    stable: bool
    frequencies_hz: sequence[float64]
    nonrotating_frequencies_hz: sequence[float64]
    model: str


def guid_hex(key):
    """A DCPS built-in topic key (a UUID of the 16-byte GUID) as 32 hex digits."""
    return key.bytes.hex()
