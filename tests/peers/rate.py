"""Measures the receive rate and the gaps of a topic over a fixed window.

Waits for a publisher and the first message, lets ``--warmup`` seconds pass, then records the
receive time (monotonic clock) and header stamp of every message for ``--duration`` seconds
and emits one ``stats`` event. Only a timestamp is stored per message, so the callback stays
short at 1 kHz.
"""

import time

import rclpy

import peerlib


def gap_stats(times, long_gap):
    gaps = sorted(b - a for a, b in zip(times, times[1:]))
    if not gaps:
        return {"max_gap_s": None, "p50_gap_s": None, "p99_gap_s": None, "long_gaps": 0}
    return {
        "long_gaps": sum(g > long_gap for g in gaps),
        "max_gap_s": gaps[-1],
        "p50_gap_s": gaps[len(gaps) // 2],
        "p99_gap_s": gaps[min(len(gaps) - 1, int(0.99 * len(gaps)))],
    }


def main(node, args):
    cls = peerlib.interface(args.type)
    recv, stamps = [], []
    state = {"recording": False}

    def on_msg(msg):
        if state["recording"]:
            recv.append(time.monotonic())
            stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        else:
            state["first"] = True

    sub = node.create_subscription(cls, args.topic, on_msg, peerlib.qos(depth=args.depth))
    peerlib.wait_for_publishers(node, sub, args.match_timeout)
    peerlib.wait_until(node, lambda: state.get("first"), args.match_timeout, "the first message")
    peerlib.settle(node, args.warmup)
    state["recording"] = True
    end = time.monotonic() + args.duration
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    state["recording"] = False
    span = recv[-1] - recv[0] if len(recv) > 1 else 0.0
    stamp_span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    long_gap = args.long_gap_periods / args.nominal_hz if args.nominal_hz else float("inf")
    recv_gaps = gap_stats(recv, long_gap)
    stamp_gaps = gap_stats(stamps, long_gap)
    peerlib.emit(
        "stats", count=len(recv), span_s=span,
        rate_hz=(len(recv) - 1) / span if span > 0 else 0.0,
        stamp_span_s=stamp_span,
        stamp_rate_hz=(len(stamps) - 1) / stamp_span if stamp_span > 0 else 0.0,
        stamps_increasing=all(b > a for a, b in zip(stamps, stamps[1:])),
        **recv_gaps,
        **{"stamp_" + k: v for k, v in stamp_gaps.items()},
    )


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", default="joint_states")
    p.add_argument("--type", default="sensor_msgs/msg/JointState")
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--warmup", type=float, default=1.0)
    p.add_argument("--depth", type=int, default=10)
    p.add_argument("--nominal-hz", type=float, default=0.0,
                   help="the set rate: gaps over --long-gap-periods of it are counted")
    p.add_argument("--long-gap-periods", type=float, default=3.0)
    p.add_argument("--match-timeout", type=float, default=20.0)
    a = p.parse_args()
    peerlib.run(main, a, "rate")
