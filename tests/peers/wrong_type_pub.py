"""Publishes messages of a type other than the topic's on one of the twin's command topics.

Creates a publisher of ``--type`` on ``--topic`` (one per process: a Fast DDS participant
refuses two types on one topic name), spins ``--settle`` seconds (discovery; it does not wait
for a match, which a type-checking middleware refuses), publishes ``--repeat`` messages
``--period`` apart, and reports ``published`` with the number of subscriptions the publisher
matched, then ``done``.
"""

import json

import peerlib


def main(node, args):
    cls = peerlib.interface(args.type)
    pub = node.create_publisher(cls, args.topic, peerlib.qos())
    peerlib.settle(node, args.settle)
    fields = json.loads(args.fields)
    for _ in range(args.repeat):
        pub.publish(peerlib.fill(cls(), fields))
        peerlib.settle(node, args.period)
    peerlib.emit("published", topic=args.topic, type=args.type, count=args.repeat,
                 matched=pub.get_subscription_count())
    peerlib.settle(node, args.linger)
    peerlib.emit("done")


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", required=True)
    p.add_argument("--type", required=True, help="e.g. std_msgs/msg/String")
    p.add_argument("--fields", required=True, help="JSON dict of message fields")
    p.add_argument("--settle", type=float, default=2.0)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--period", type=float, default=0.05)
    p.add_argument("--linger", type=float, default=1.0)
    a = p.parse_args()
    peerlib.run(main, a, "wrong_type_pub")
