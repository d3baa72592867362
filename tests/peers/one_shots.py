"""Repeats ``ros2 topic pub --once``, each time from a fresh DDS participant.

Every trial makes a new rclpy context (a new DDS participant, which is what a new process
brings on the wire), a node and a publisher of std_msgs/Float64 (reliable, volatile,
keep-last 1: the command line tool's defaults), waits for one matched subscription (``-w 1``,
the tool's default with ``--once``), publishes once, stays ``--keep-alive`` seconds (the
tool's default 0.1 s) and shuts the context down. Trial ``k`` publishes
``--first + k * --step`` and emits ``published`` (trial, value, monotonic time); ``done``
ends the run.

With ``--from-stdin`` the trials are driven by the test instead: after ``ready`` each input
line ``k value`` runs trial ``k`` publishing ``value`` and emits ``closed`` once its context
is shut down (its participant gone); end of input ends the run with ``done``. A test that
starts a new twin per trial so pays Python's start-up once, not per trial; each trial is still
a new DDS participant.
"""

import sys
import time

import rclpy
from rclpy.context import Context

import peerlib
from std_msgs.msg import Float64


def one_shot(args, k, value):
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f"one_shot_{k}", context=context)
        try:
            publisher = node.create_publisher(Float64, args.topic, peerlib.qos(depth=1))
            deadline = time.monotonic() + args.match_timeout
            while publisher.get_subscription_count() == 0:
                if time.monotonic() > deadline:
                    peerlib.fail(f"trial {k}: no subscriber on {publisher.topic_name} "
                                 f"after {args.match_timeout} s", trial=k)
                rclpy.spin_once(node, timeout_sec=0.01)
            publisher.publish(Float64(data=value))
            peerlib.emit("published", trial=k, value=value, t=time.monotonic())
            end = time.monotonic() + args.keep_alive
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=max(0.0, min(0.02, end - time.monotonic())))
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def from_stdin(args):
    peerlib.emit("ready")
    count = 0
    for line in sys.stdin:
        if not line.strip():
            continue
        k, value = line.split()
        one_shot(args, int(k), float(value))
        peerlib.emit("closed", trial=int(k))
        count += 1
    peerlib.emit("done", count=count)


def main(_node, args):
    if args.from_stdin:
        from_stdin(args)
        return
    for k in range(args.count):
        one_shot(args, k, args.first + k * args.step)
        if args.pause > 0:
            time.sleep(args.pause)
    peerlib.emit("done", count=args.count)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", default="torque_cmd")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--first", type=float, default=0.0)
    p.add_argument("--step", type=float, default=0.001)
    p.add_argument("--keep-alive", type=float, default=0.1)
    p.add_argument("--pause", type=float, default=0.0,
                   help="seconds between the end of one trial and the next")
    p.add_argument("--match-timeout", type=float, default=20.0)
    p.add_argument("--from-stdin", action="store_true",
                   help="run one trial per input line `k value` (module docs)")
    a = p.parse_args()
    peerlib.run(main, a, "one_shots")
