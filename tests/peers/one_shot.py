"""Publishes one std_msgs/Float64 the way ``ros2 topic pub --once`` does, from a fresh process.

Creates its node and publisher (reliable, volatile, keep-last 1, as the command line tool's
defaults), waits for one matched subscription (``-w 1``, the tool's default with ``--once``),
publishes once, stays ``--keep-alive`` seconds (the tool's default 0.1 s) and exits.
"""

import time

import peerlib
from std_msgs.msg import Float64


def main(node, args):
    publisher = node.create_publisher(Float64, args.topic, peerlib.qos(depth=1))
    if args.wait_matching:
        peerlib.wait_for_subscribers(node, publisher, args.match_timeout)
    publisher.publish(Float64(data=args.value))
    peerlib.emit("published", value=args.value, t=time.monotonic())
    peerlib.settle(node, args.keep_alive)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", default="torque_cmd")
    p.add_argument("--value", type=float, required=True)
    p.add_argument("--keep-alive", type=float, default=0.1)
    p.add_argument("--no-wait-matching", dest="wait_matching", action="store_false")
    p.add_argument("--match-timeout", type=float, default=20.0)
    a = p.parse_args()
    peerlib.run(main, a, "one_shot")
