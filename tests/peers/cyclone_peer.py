"""A raw Cyclone DDS peer of the twin, with the names and the wire format of rmw_cyclonedds_cpp.

One participant per process, on ``ROS_DOMAIN_ID``, configured by ``CYCLONEDDS_URI``. Every
event is a JSON line with ``mono``, the CLOCK_MONOTONIC time it was written at. Modes:

graph   reads the DCPS built-in publication and subscription topics until every DDS topic of
        ``--expect`` is offered by another participant; emits ``graph`` (topic → type names of
        the other participants' writers and readers).
watch   subscribes to ``rt/joint_states``: ``participant`` once its participant exists (its
        discovery has started), ``ready`` once the reader exists, ``first`` at the
        first sample (names, effort), then ``change`` whenever effort[0] (the applied torque)
        changes; runs until stopped.
pub     publishes ``std_msgs::msg::dds_::Float64_`` on ``rt/<--topic>`` once the twin's reader
        is matched (``matched``): ``--count`` samples at ``--rate``, then stays ``--linger`` s
        and emits ``done``. ``--count 1 --linger 0.1`` is ``ros2 topic pub --once`` from a new
        participant.
call    calls ``get_natural_frequencies`` as rmw_cyclonedds does: a request with the 16-byte
        (guid, seq) header on ``rq/…Request``, the reply taken from ``rr/…Reply`` when its
        header echoes them; emits ``matched`` and one ``response`` per call.
"""

import argparse
import json
import os
import random
import time

from cyclonedds.builtin import (BuiltinDataReader, BuiltinTopicDcpsPublication,
                                BuiltinTopicDcpsSubscription)
from cyclonedds.core import ReadCondition, SampleState, ViewState, InstanceState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

import cyclonelib as cl


def participant():
    return DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))


def graph(args):
    dp = participant()
    own = cl.guid_hex(dp.guid) if hasattr(dp, "guid") else None
    readers = {
        "publications": BuiltinDataReader(dp, BuiltinTopicDcpsPublication),
        "subscriptions": BuiltinDataReader(dp, BuiltinTopicDcpsSubscription),
    }
    seen = {"publications": {}, "subscriptions": {}}
    expect = json.loads(args.expect)
    deadline = time.monotonic() + args.timeout
    while True:
        for kind, reader in readers.items():
            for e in reader.take(N=256):
                if own is not None and cl.guid_hex(e.participant_key)[:24] == own[:24]:
                    continue
                types = seen[kind].setdefault(e.topic_name, [])
                if e.type_name not in types:
                    types.append(e.type_name)
        offered = set(seen["publications"]) | set(seen["subscriptions"])
        if all(t in offered for t in expect):
            break
        if time.monotonic() > deadline:
            cl.fail(f"timed out after {args.timeout} s waiting for topics",
                    missing=sorted(t for t in expect if t not in offered), seen=seen)
        time.sleep(0.02)
    cl.emit("graph", **seen)


def watch(args):
    dp = participant()
    cl.emit("participant")
    tp = Topic(dp, cl.topic(args.topic), cl.JointState)
    reader = DataReader(dp, tp, qos=cl.ros_qos(args.depth))
    cl.emit("ready")
    cond = ReadCondition(reader, ViewState.Any | InstanceState.Any | SampleState.NotRead)
    ws = WaitSet(dp)
    ws.attach(cond)
    last = None
    count = 0
    while True:
        ws.wait(duration(milliseconds=200))
        for msg in reader.take(N=64, condition=cond):
            count += 1
            value = float(msg.effort[0]) if msg.effort else float("nan")
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            if last is None:
                cl.emit("first", names=list(msg.name), effort=[cl.finite(x) for x in msg.effort],
                        position=[cl.finite(x) for x in msg.position], stamp=stamp)
            elif value != last:
                cl.emit("change", value=cl.finite(value), stamp=stamp, count=count)
            last = value


def wait_matched(what, count_of, timeout):
    deadline = time.monotonic() + timeout
    while count_of() == 0:
        if time.monotonic() > deadline:
            cl.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.001)


def pub(args):
    dp = participant()
    tp = Topic(dp, cl.topic(args.topic), cl.Float64)
    writer = DataWriter(dp, tp, qos=cl.ros_qos())
    wait_matched(f"a reader of {cl.topic(args.topic)}",
                 lambda: writer.get_publication_matched_status().current_count,
                 args.match_timeout)
    cl.emit("matched")
    for i in range(args.count):
        writer.write(cl.Float64(data=args.value))
        cl.emit("published", index=i)
        if i + 1 < args.count:
            time.sleep(1.0 / args.rate)
    time.sleep(args.linger)
    cl.emit("done", count=args.count)


def call(args):
    dp = participant()
    service = args.service
    req_tp = Topic(dp, cl.request_topic(service), cl.GetNaturalFrequenciesRequest)
    rep_tp = Topic(dp, cl.reply_topic(service), cl.GetNaturalFrequenciesResponse)
    writer = DataWriter(dp, req_tp, qos=cl.ros_qos(1000))
    reader = DataReader(dp, rep_tp, qos=cl.ros_qos(1000))
    # Like rmw_cyclonedds's service_is_available: both halves of the service are matched.
    wait_matched(f"the server's reader of {cl.request_topic(service)}",
                 lambda: writer.get_publication_matched_status().current_count,
                 args.match_timeout)
    wait_matched(f"the server's writer of {cl.reply_topic(service)}",
                 lambda: reader.get_subscription_matched_status().current_count,
                 args.match_timeout)
    cl.emit("matched")
    guid = random.getrandbits(64)
    cond = ReadCondition(reader, ViewState.Any | InstanceState.Any | SampleState.NotRead)
    ws = WaitSet(dp)
    ws.attach(cond)
    request = json.loads(args.request)
    for seq in range(1, args.calls + 1):
        t0 = time.monotonic()
        writer.write(cl.GetNaturalFrequenciesRequest(
            guid=guid, seq=seq, hub_speed=float(request.get("hub_speed", 0.0)),
            use_current_speed=bool(request.get("use_current_speed", False)),
            boundary=int(request.get("boundary", 0)),
            centrifugal_model=int(request.get("centrifugal_model", 0)),
            num_modes=int(request.get("num_modes", 0))))
        deadline = t0 + args.reply_timeout
        reply = None
        others = 0
        while reply is None:
            left = deadline - time.monotonic()
            if left <= 0:
                cl.fail(f"no reply to request {seq} within {args.reply_timeout} s",
                        other_replies=others)
            ws.wait(duration(milliseconds=max(1, int(left * 1e3))))
            for r in reader.take(N=64, condition=cond):
                if r.guid == guid and r.seq == seq:
                    reply = r
                else:
                    others += 1
        cl.emit("response", index=seq, elapsed_s=time.monotonic() - t0, other_replies=others,
                response={
                    "success": reply.success, "message": reply.message,
                    "hub_speed": cl.finite(reply.hub_speed), "stable": reply.stable,
                    "frequencies_hz": [cl.finite(f) for f in reply.frequencies_hz],
                    "nonrotating_frequencies_hz":
                        [cl.finite(f) for f in reply.nonrotating_frequencies_hz],
                    "model": reply.model})
    cl.emit("done", calls=args.calls)


def main():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--max-seconds", type=float, default=120.0,
                   help="watchdog: exit with an error after this long")
    sub = p.add_subparsers(dest="mode", required=True)
    g = sub.add_parser("graph")
    g.add_argument("--expect", required=True, help="JSON list of DDS topic names")
    g.add_argument("--timeout", type=float, default=30.0)
    w = sub.add_parser("watch")
    w.add_argument("--topic", default="joint_states")
    w.add_argument("--depth", type=int, default=10)
    u = sub.add_parser("pub")
    u.add_argument("--topic", default="torque_cmd")
    u.add_argument("--value", type=float, required=True)
    u.add_argument("--count", type=int, default=1)
    u.add_argument("--rate", type=float, default=50.0)
    u.add_argument("--linger", type=float, default=0.1)
    u.add_argument("--match-timeout", type=float, default=20.0)
    c = sub.add_parser("call")
    c.add_argument("--service", default="get_natural_frequencies")
    c.add_argument("--request", default="{}", help="JSON of the request's fields")
    c.add_argument("--calls", type=int, default=1)
    c.add_argument("--reply-timeout", type=float, default=10.0)
    c.add_argument("--match-timeout", type=float, default=20.0)
    args = p.parse_args()
    cl.watchdog(args.max_seconds)
    {"graph": graph, "watch": watch, "pub": pub, "call": call}[args.mode](args)
    os._exit(0)


if __name__ == "__main__":
    main()
