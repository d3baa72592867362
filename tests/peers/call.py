"""Calls one service with a list of requests, in order, from a fresh client.

Emits ``ready`` when the service is available, then one ``response`` event per request
(its index, the plain response fields and the call's wall time in seconds).
"""

import json
import time

import rclpy

import peerlib


def main(node, args):
    cls = peerlib.interface(args.type)
    requests = json.loads(args.requests)
    client = node.create_client(cls, args.service)
    t0 = time.monotonic()
    if not client.wait_for_service(timeout_sec=args.wait_timeout):
        peerlib.fail(f"service {client.service_name} not available after {args.wait_timeout} s")
    peerlib.emit("ready", service=client.service_name, waited_s=time.monotonic() - t0)
    if args.settle > 0:
        peerlib.settle(node, args.settle)
    for i, fields in enumerate(requests):
        request = peerlib.fill(cls.Request(), fields)
        start = time.monotonic()
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.call_timeout)
        if not future.done():
            peerlib.fail(f"request {i} to {client.service_name} unanswered after "
                         f"{args.call_timeout} s", index=i)
        peerlib.emit("response", index=i, elapsed_s=time.monotonic() - start,
                     response=peerlib.plain(future.result()))
    peerlib.emit("done", count=len(requests))


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--service", required=True)
    p.add_argument("--type", required=True, help="e.g. sff_twin_msgs/srv/SetTorque")
    p.add_argument("--requests", required=True, help="JSON list of request field dicts")
    p.add_argument("--wait-timeout", type=float, default=20.0)
    p.add_argument("--call-timeout", type=float, default=15.0)
    p.add_argument("--settle", type=float, default=0.0,
                   help="seconds to spin between the service appearing and the first call")
    a = p.parse_args()
    peerlib.run(main, a, "call")
