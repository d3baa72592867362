"""Calls a service many times, each time from a new client of one long-running node.

The node (and its DDS participant) lives for the whole run, as in an application that has
been running for a while. One warm-up call (its answer may need computing) comes first. Then
each trial creates a new client (a new request writer and reply reader), waits for the
service (polling ``service_is_ready`` every millisecond, as an application spinning an
executor would) or not at all (``--wait``), calls it once, times that call from the request
to the answer, and destroys the client. Emits ``warm`` after the warm-up, one ``call`` per trial (index, whether it waited,
elapsed_s, the plain response) and ``done``.
"""

import json
import time

import rclpy

import peerlib


def call_once(node, cls, service, fields, args, trial, wait):
    client = node.create_client(cls, service)
    try:
        # Polled as often as an executor would, not at wait_for_service's 0.25 s steps, so
        # the call goes out as soon as the client's side of the match is complete.
        deadline = time.monotonic() + args.wait_timeout
        while wait and not client.service_is_ready():
            if time.monotonic() > deadline:
                peerlib.fail(f"trial {trial}: service {service} not available after "
                             f"{args.wait_timeout} s", trial=trial)
            rclpy.spin_once(node, timeout_sec=0.001)
        request = peerlib.fill(cls.Request(), fields)
        start = time.monotonic()
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.call_timeout)
        elapsed = time.monotonic() - start
        if not future.done():
            peerlib.fail(f"trial {trial}: {service} unanswered after {args.call_timeout} s",
                         trial=trial)
        return elapsed, peerlib.plain(future.result())
    finally:
        node.destroy_client(client)


def main(node, args):
    cls = peerlib.interface(args.type)
    fields = json.loads(args.request)
    # The warm-up client waits the way rclpy's own wait_for_service does.
    client = node.create_client(cls, args.service)
    if not client.wait_for_service(timeout_sec=args.wait_timeout):
        peerlib.fail(f"service {args.service} not available after {args.wait_timeout} s")
    node.destroy_client(client)
    elapsed, response = call_once(node, cls, args.service, fields, args, -1, True)
    peerlib.emit("warm", elapsed_s=elapsed, response=response)
    for k in range(args.count):
        peerlib.settle(node, args.pause)
        wait = {"ready": True, "none": False, "alternate": k % 2 == 0}[args.wait]
        elapsed, response = call_once(node, cls, args.service, fields, args, k, wait)
        peerlib.emit("call", index=k, waited=wait, elapsed_s=elapsed, response=response)
    peerlib.emit("done", count=args.count)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--service", required=True)
    p.add_argument("--type", required=True, help="e.g. sff_twin_msgs/srv/GetNaturalFrequencies")
    p.add_argument("--request", required=True, help="JSON dict of request fields")
    p.add_argument("--count", type=int, default=100)
    p.add_argument("--pause", type=float, default=0.05,
                   help="seconds spun between one trial's end and the next client")
    p.add_argument("--wait", choices=["ready", "none", "alternate"], default="alternate",
                   help="ready: call once service_is_ready() holds; none: call right after "
                        "creating the client; alternate: ready on even trials, none on odd")
    p.add_argument("--wait-timeout", type=float, default=20.0)
    p.add_argument("--call-timeout", type=float, default=10.0)
    a = p.parse_args()
    peerlib.run(main, a, "first_calls")
