"""Subscribes to one topic and emits every message received as a ``msg`` event.

Emits ``matched`` once a publisher is matched; exits after ``--count`` messages if given.
"""

import time

import rclpy

import peerlib


def main(node, args):
    cls = peerlib.interface(args.type)
    received = []

    def on_msg(msg):
        received.append(1)
        peerlib.emit("msg", t=time.monotonic(), data=peerlib.plain(msg))

    sub = node.create_subscription(
        cls, args.topic, on_msg, peerlib.qos(args.reliability, args.durability, args.depth))
    peerlib.emit("subscribed", topic=sub.topic_name)
    if args.wait_publisher:
        peerlib.wait_for_publishers(node, sub, args.match_timeout)
        peerlib.emit("matched", topic=sub.topic_name)
    while args.count is None or len(received) < args.count:
        rclpy.spin_once(node, timeout_sec=0.1)
    peerlib.emit("done", count=len(received))


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", required=True)
    p.add_argument("--type", required=True)
    p.add_argument("--count", type=int, default=None)
    p.add_argument("--depth", type=int, default=10)
    p.add_argument("--reliability", default="reliable", choices=["reliable", "best_effort"])
    p.add_argument("--durability", default="volatile", choices=["volatile", "transient_local"])
    p.add_argument("--wait-publisher", action="store_true")
    p.add_argument("--match-timeout", type=float, default=20.0)
    a = p.parse_args()
    peerlib.run(main, a, "echo")
