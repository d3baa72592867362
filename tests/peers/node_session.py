"""Drives the twin through a script of ROS operations and reports each result as JSON.

``--script`` is a JSON list of steps, run in order; each writes one event line:

- ``{"op": "subscribe", "topic": T, "type": "pkg/msg/Name", "durability": "volatile"}``:
  starts recording T (every message is kept with its receive time);
- ``{"op": "wait_service", "name": S}``: waits until service S is available;
- ``{"op": "wait_topic", "topic": T, "count": N}``: spins until N messages of T arrived;
- ``{"op": "call", "name": S, "type": "pkg/srv/Name", "request": {...}}``: one service call,
  event ``reply`` with the response fields and the call's duration;
- ``{"op": "publish", "topic": T, "type": ..., "messages": [{...}, ...], "period": s}``:
  waits for the twin's subscription to match, settles ``settle`` s, publishes each message;
  with ``"stamps_from_wall_clock": true`` each ``header.stamp`` is taken as an offset from
  the wall clock (the ROS clock a driver stamps with) at the first publication, and the
  ``published`` event carries that instant as ``wall_clock_ns``;
- ``{"op": "spin", "seconds": s}``: processes callbacks for s seconds;
- ``{"op": "last", "topic": T}``: event ``message`` with the latest message of T and the
  peer's monotonic time ``t``;
- ``{"op": "until", "topic": T, "field": "a.b", "index": i, "equals": v, "timeout": s}``:
  spins until the latest message has that value, then reports it;
- ``{"op": "dump", "topic": T}``: event ``messages`` with every message recorded (and clears);
- ``{"op": "params_list"}``, ``{"op": "params_get", "names": [...]}``,
  ``{"op": "params_set", "values": {"name": value, ...}}``: the rcl_interfaces services of the
  twin's node (``--twin``), reporting names, values, and per-parameter success and reason.

The twin's node is ``--twin`` (default ``/sff_twin``); service names in the script are absolute.
"""

import json
import time

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters

import peerlib


def value_of(pv):
    """A plain Python value from an rcl_interfaces ParameterValue."""
    t = pv.type
    if t == ParameterType.PARAMETER_BOOL:
        return pv.bool_value
    if t == ParameterType.PARAMETER_INTEGER:
        return pv.integer_value
    if t == ParameterType.PARAMETER_DOUBLE:
        return peerlib.plain(pv.double_value)
    if t == ParameterType.PARAMETER_STRING:
        return pv.string_value
    return {"type": t}


def to_value(v):
    """An rcl_interfaces ParameterValue from a JSON value (ints stay integers)."""
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float) or v in ("NaN", "inf", "-inf"):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                              double_value=float(str(v).replace("NaN", "nan")))
    if isinstance(v, list):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                              double_array_value=[float(x) for x in v])
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(v))


def field(msg, path, index=None):
    value = peerlib.plain(msg)
    for part in path.split("."):
        value = value[part]
    return value[index] if index is not None else value


class Session:
    def __init__(self, node, args):
        self.node = node
        self.args = args
        self.recorded = {}
        self.subs = {}
        self.clients = {}
        self.publishers = {}

    def client(self, name, srv_type):
        key = (name, srv_type)
        if key not in self.clients:
            self.clients[key] = self.node.create_client(peerlib.interface(srv_type), name)
        return self.clients[key]

    def call(self, name, srv_type, request, timeout):
        cls = peerlib.interface(srv_type)
        c = self.client(name, srv_type)
        if not c.wait_for_service(timeout_sec=timeout):
            peerlib.fail(f"service {name} not available after {timeout} s")
        t0 = time.monotonic()
        future = c.call_async(peerlib.fill(cls.Request(), request))
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=timeout)
        if not future.done():
            peerlib.fail(f"no reply from {name} after {timeout} s")
        return future.result(), time.monotonic() - t0

    def subscribe(self, step):
        topic = step["topic"]
        cls = peerlib.interface(step["type"])
        self.recorded[topic] = []
        qos = peerlib.qos(step.get("reliability", "reliable"), step.get("durability", "volatile"),
                          step.get("depth", 100))
        self.subs[topic] = self.node.create_subscription(
            cls, topic, lambda m, t=topic: self.recorded[t].append((time.monotonic(), m)), qos)

    def latest(self, topic):
        got = self.recorded.get(topic) or []
        return got[-1][1] if got else None

    def run(self, step):
        op = step["op"]
        timeout = step.get("timeout", 20.0)
        if op == "subscribe":
            self.subscribe(step)
            peerlib.emit("subscribed", topic=step["topic"])
        elif op == "wait_service":
            c = self.client(step["name"], step.get("type", "std_srvs/srv/Trigger"))
            if not c.wait_for_service(timeout_sec=timeout):
                peerlib.fail(f"service {step['name']} not available after {timeout} s")
            peerlib.emit("service", name=step["name"])
        elif op == "wait_topic":
            n = step.get("count", 1)
            peerlib.wait_until(self.node, lambda: len(self.recorded[step["topic"]]) >= n,
                               timeout, f"{n} messages on {step['topic']}")
            peerlib.emit("topic", topic=step["topic"], count=len(self.recorded[step["topic"]]))
        elif op == "call":
            resp, dt = self.call(step["name"], step["type"], step.get("request", {}), timeout)
            peerlib.emit("reply", name=step["name"], response=peerlib.plain(resp), seconds=dt)
        elif op == "publish":
            topic = step["topic"]
            cls = peerlib.interface(step["type"])
            pub = self.publishers.get(topic)
            if pub is None:
                pub = self.node.create_publisher(
                    cls, topic, peerlib.qos(step.get("reliability", "reliable")))
                self.publishers[topic] = pub
                peerlib.wait_for_subscribers(self.node, pub, timeout)
                peerlib.settle(self.node, step.get("settle", 0.5))
            wall_clock_ns = time.time_ns() if step.get("stamps_from_wall_clock") else None
            for fields in step["messages"]:
                if wall_clock_ns is not None:
                    offset = fields["header"]["stamp"]
                    ns = wall_clock_ns + offset["sec"] * 1_000_000_000 + offset["nanosec"]
                    stamp = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
                    fields = {**fields, "header": {**fields["header"], "stamp": stamp}}
                pub.publish(peerlib.fill(cls(), fields))
                peerlib.settle(self.node, step.get("period", 0.02))
            peerlib.emit("published", topic=topic, count=len(step["messages"]),
                         wall_clock_ns=wall_clock_ns)
        elif op == "spin":
            peerlib.settle(self.node, step["seconds"])
            peerlib.emit("spun", seconds=step["seconds"])
        elif op == "last":
            m = self.latest(step["topic"])
            peerlib.emit("message", topic=step["topic"], t=time.monotonic(),
                         message=None if m is None else peerlib.plain(m))
        elif op == "until":
            def ok():
                m = self.latest(step["topic"])
                if m is None:
                    return False
                v = field(m, step["field"], step.get("index"))
                want = step["equals"]
                if isinstance(want, float):
                    return isinstance(v, float) and abs(v - want) <= step.get("tol", 0.0)
                return v == want
            peerlib.wait_until(self.node, ok, timeout,
                               f"{step['topic']} {step['field']} == {step['equals']}")
            peerlib.emit("message", topic=step["topic"],
                         message=peerlib.plain(self.latest(step["topic"])))
        elif op == "dump":
            got = self.recorded.get(step["topic"], [])
            peerlib.emit("messages", topic=step["topic"],
                         messages=[{"t": t, "m": peerlib.plain(m)} for t, m in got])
            self.recorded[step["topic"]] = []
        elif op == "params_list":
            resp, _ = self.call(self.args.twin + "/list_parameters",
                                "rcl_interfaces/srv/ListParameters", {}, timeout)
            peerlib.emit("params", names=list(resp.result.names))
        elif op == "params_get":
            c = self.client(self.args.twin + "/get_parameters", "rcl_interfaces/srv/GetParameters")
            c.wait_for_service(timeout_sec=timeout)
            f = c.call_async(GetParameters.Request(names=step["names"]))
            rclpy.spin_until_future_complete(self.node, f, timeout_sec=timeout)
            values = [value_of(v) for v in f.result().values]
            peerlib.emit("values", values=dict(zip(step["names"], values)))
        elif op == "params_set":
            c = self.client(self.args.twin + "/set_parameters", "rcl_interfaces/srv/SetParameters")
            c.wait_for_service(timeout_sec=timeout)
            names = list(step["values"].keys())
            req = SetParameters.Request(parameters=[
                Parameter(name=n, value=to_value(step["values"][n])) for n in names])
            f = c.call_async(req)
            rclpy.spin_until_future_complete(self.node, f, timeout_sec=timeout)
            results = {n: {"successful": r.successful, "reason": r.reason}
                       for n, r in zip(names, f.result().results)}
            peerlib.emit("set", results=results)
        else:
            peerlib.fail(f"unknown op {op!r}")


def main(node, args):
    session = Session(node, args)
    for step in json.loads(args.script):
        session.run(step)
    peerlib.emit("done")


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--script", required=True, help="JSON list of steps")
    p.add_argument("--twin", default="/sff_twin", help="the twin's fully qualified node name")
    a = p.parse_args()
    peerlib.run(main, a, "node_session")
