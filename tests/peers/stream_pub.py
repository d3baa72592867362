"""Streams std_msgs/Float64 commands on one topic at a fixed rate, as a controller would.

Waits for a matched subscription and ``--settle`` seconds, emits ``streaming``, then publishes
for ``--duration`` seconds (0: until killed) at ``--rate`` Hz. Each message carries
``--value``, or with ``--random-amplitude A`` a uniform random value in [-A, A] from
``--seed``. The last message carries ``--final`` when given. Emits ``done`` with the count,
the achieved rate, the last value sent and the monotonic time after it, then stays ``--linger`` seconds so that reliable
retransmissions can complete.

At rates above a few kHz the loop does not spin the executor between messages (nothing is
received here) and waits for each deadline by polling the monotonic clock, so the achieved
rate is limited only by the cost of one publish.
"""

import random
import time

import peerlib
from std_msgs.msg import Float64


def main(node, args):
    publisher = node.create_publisher(Float64, args.topic, peerlib.qos(args.reliability))
    peerlib.wait_for_subscribers(node, publisher, args.match_timeout)
    peerlib.settle(node, args.settle)
    rng = random.Random(args.seed)
    period = 1.0 / args.rate
    msg = Float64()
    start = time.monotonic()
    end = start + args.duration if args.duration > 0 else float("inf")
    peerlib.emit("streaming", t=start)
    count, value = 0, 0.0
    next_t = start
    while True:
        now = time.monotonic()
        if now >= end:
            break
        if now < next_t:
            if next_t - now > 0.002:
                time.sleep(next_t - now - 0.001)
            continue
        if args.random_amplitude > 0:
            value = rng.uniform(-args.random_amplitude, args.random_amplitude)
        else:
            value = args.value
        msg.data = value
        publisher.publish(msg)
        count += 1
        next_t += period
        if next_t < now - 0.1:  # fell far behind: do not burst to catch up
            next_t = now
    if args.final is not None:
        value = args.final
        msg.data = value
        publisher.publish(msg)
        count += 1
    elapsed = time.monotonic() - start
    peerlib.emit("done", count=count, seconds=elapsed, rate_hz=count / elapsed if elapsed else 0.0,
                 last=value, t_end=time.monotonic())
    peerlib.settle(node, args.linger)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", default="torque_cmd")
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--duration", type=float, default=0.0)
    p.add_argument("--value", type=float, default=0.0)
    p.add_argument("--random-amplitude", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--final", type=float, default=None)
    p.add_argument("--reliability", default="reliable", choices=["reliable", "best_effort"])
    p.add_argument("--settle", type=float, default=0.5)
    p.add_argument("--linger", type=float, default=1.0)
    p.add_argument("--match-timeout", type=float, default=20.0)
    a = p.parse_args()
    peerlib.run(main, a, "stream_pub")
