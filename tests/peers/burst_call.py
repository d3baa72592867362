"""Sends many requests to one service at once and reports every answer.

One client; after the service is available and ``--settle`` seconds, all ``--requests`` (a
JSON list of field dicts) are sent with ``call_async`` before any answer is awaited, then
the executor spins until all are answered or ``--call-timeout`` passes. The client's queues
are ``--depth`` deep (keep-last). Emits one ``answers``
event: the responses in request order, the time of the first and last answer, and how many
went unanswered.
"""

import json
import time

import rclpy

import peerlib


def main(node, args):
    cls = peerlib.interface(args.type)
    # A client that means to have many calls in flight needs a reply queue that holds them
    # all: with the services default (keep-last 10) replies arriving faster than this loop
    # takes them overwrite each other.
    client = node.create_client(cls, args.service, qos_profile=peerlib.qos(depth=args.depth))
    if not client.wait_for_service(timeout_sec=args.wait_timeout):
        peerlib.fail(f"service {client.service_name} not available after {args.wait_timeout} s")
    peerlib.settle(node, args.settle)
    requests = json.loads(args.requests)
    t0 = time.monotonic()
    futures = [client.call_async(peerlib.fill(cls.Request(), fields)) for fields in requests]
    done_at = {}
    deadline = t0 + args.call_timeout
    while len(done_at) < len(futures) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)
        for i, f in enumerate(futures):
            if i not in done_at and f.done():
                done_at[i] = time.monotonic() - t0
    responses = [peerlib.plain(f.result()) if f.done() else None for f in futures]
    peerlib.emit("answers", responses=responses,
                 unanswered=sum(r is None for r in responses),
                 first_s=min(done_at.values()) if done_at else None,
                 last_s=max(done_at.values()) if done_at else None)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--service", default="get_natural_frequencies")
    p.add_argument("--type", default="sff_twin_msgs/srv/GetNaturalFrequencies")
    p.add_argument("--requests", required=True, help="JSON list of request field dicts")
    p.add_argument("--depth", type=int, default=1000, help="the client's queue depth")
    p.add_argument("--settle", type=float, default=0.5)
    p.add_argument("--wait-timeout", type=float, default=30.0)
    p.add_argument("--call-timeout", type=float, default=60.0)
    a = p.parse_args()
    peerlib.run(main, a, "burst_call")
