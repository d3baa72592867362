"""Reports every /diagnostics message of every twin on the domain as one JSON line.

Subscribes (reliable, volatile) to ``/diagnostics``, emits ``ready``, then for each message
an event ``diag`` with the peer's receive time ``t`` (monotonic clock, the same clock as the
test's), the first status's ``hardware_id``, level and message, its ``sim_time_s`` and its
``recording`` value (``null`` when the twin records nothing). Several twins in one domain
publish on the same topic; ``hardware_id`` tells them apart.

Every ``--graph-every`` seconds it also emits ``graph``: the nodes (namespace and name) whose
``/diagnostics`` publishers this peer has discovered, so that a twin never heard from can be
told apart as undiscovered or discovered and silent.
"""

import time

import rclpy

import peerlib


def main(node, args):
    cls = peerlib.interface("diagnostic_msgs/msg/DiagnosticArray")

    def on_msg(msg):
        t = time.monotonic()
        if not msg.status:
            return
        s = msg.status[0]
        values = {kv.key: kv.value for kv in s.values}
        peerlib.emit("diag", t=t, hw=s.hardware_id, level=int.from_bytes(s.level, "little")
                     if isinstance(s.level, bytes) else int(s.level), message=s.message,
                     sim=float(values.get("sim_time_s", "nan")),
                     recording=values.get("recording"),
                     rate_hz=float(values.get("achieved_publish_rate_hz", "nan")))

    node.create_subscription(cls, "/diagnostics", on_msg, peerlib.qos(depth=100))
    peerlib.emit("ready")
    next_graph = time.monotonic() + args.graph_every
    while True:
        rclpy.spin_once(node, timeout_sec=0.1)
        if time.monotonic() >= next_graph:
            next_graph += args.graph_every
            infos = node.get_publishers_info_by_topic("/diagnostics")
            peerlib.emit("graph", t=time.monotonic(), publishers=sorted(
                f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--graph-every", type=float, default=5.0,
                   help="period of the graph events [s]")
    a = p.parse_args()
    peerlib.run(main, a, "diag_watch")
