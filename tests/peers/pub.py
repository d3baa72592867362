"""Publishes a list of messages on one topic once a subscriber has matched.

Emits ``matched`` when a subscription is matched, ``published`` per message (with its index),
then stays alive ``--linger`` seconds so that reliable retransmissions can complete.
"""

import json
import time

import rclpy

import peerlib


def main(node, args):
    cls = peerlib.interface(args.type)
    messages = json.loads(args.messages)
    publisher = node.create_publisher(cls, args.topic, peerlib.qos(args.reliability, args.durability))
    peerlib.wait_for_subscribers(node, publisher, args.match_timeout)
    peerlib.emit("matched", topic=publisher.topic_name)
    peerlib.settle(node, args.settle)
    for i, fields in enumerate(messages):
        publisher.publish(peerlib.fill(cls(), fields))
        peerlib.emit("published", index=i, t=time.monotonic())
        peerlib.settle(node, args.period)
    peerlib.settle(node, args.linger)
    peerlib.emit("done", count=len(messages))


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", required=True)
    p.add_argument("--type", required=True, help="e.g. std_msgs/msg/String")
    p.add_argument("--messages", required=True, help="JSON list of field dicts")
    p.add_argument("--reliability", default="reliable", choices=["reliable", "best_effort"])
    p.add_argument("--durability", default="volatile", choices=["volatile", "transient_local"])
    p.add_argument("--match-timeout", type=float, default=20.0)
    p.add_argument("--settle", type=float, default=0.5,
                   help="seconds between the match and the first publish")
    p.add_argument("--period", type=float, default=0.05)
    p.add_argument("--linger", type=float, default=1.0)
    a = p.parse_args()
    peerlib.run(main, a, "pub")
