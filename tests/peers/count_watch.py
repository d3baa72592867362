"""Counts the messages of one topic per fixed window, for as long as it runs.

Subscribes (reliable, volatile, keep-last ``--depth``) without waiting for a publisher, emits
``ready``, then one ``window`` event per ``--window`` seconds: the count received in it and
the latest header stamp. It never re-creates its subscription, so a publisher that goes away
and comes back must be found again by discovery alone.
"""

import time

import rclpy

import peerlib


def main(node, args):
    cls = peerlib.interface(args.type)
    state = {"count": 0, "stamp": None}

    def on_msg(msg):
        state["count"] += 1
        state["stamp"] = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec

    node.create_subscription(cls, args.topic, on_msg, peerlib.qos(depth=args.depth))
    peerlib.emit("ready")
    start = time.monotonic()
    k = 1
    while args.duration <= 0 or time.monotonic() - start < args.duration:
        edge = start + k * args.window
        while time.monotonic() < edge:
            rclpy.spin_once(node, timeout_sec=max(0.0, min(0.02, edge - time.monotonic())))
        peerlib.emit("window", index=k, t=time.monotonic(), count=state["count"],
                     stamp=state["stamp"])
        state["count"] = 0
        k += 1


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", default="joint_states")
    p.add_argument("--type", default="sensor_msgs/msg/JointState")
    p.add_argument("--window", type=float, default=0.5)
    p.add_argument("--duration", type=float, default=0.0)
    p.add_argument("--depth", type=int, default=100)
    a = p.parse_args()
    peerlib.run(main, a, "count_watch")
