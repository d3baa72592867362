"""Reports what the ROS graph shows of one node: its publishers, subscriptions and services.

Waits for the node, then until every name in ``--expect`` is offered by it (or the timeout),
and emits one ``graph`` event with name -> [types] maps (the node's, and ``topics``: every topic
of the domain) and whether all expected names came.
"""

import json
import time

import peerlib


def main(node, args):
    expect = set(json.loads(args.expect))
    peerlib.wait_for_node(node, args.node, args.namespace, args.timeout)
    peerlib.emit("node_seen")

    def snapshot():
        get = {
            "publishers": node.get_publisher_names_and_types_by_node,
            "subscriptions": node.get_subscriber_names_and_types_by_node,
            "services": node.get_service_names_and_types_by_node,
        }
        return {k: {name: list(types) for name, types in f(args.node, args.namespace)}
                for k, f in get.items()}

    deadline = time.monotonic() + args.timeout
    while True:
        graph = snapshot()
        offered = set().union(*(set(v) for v in graph.values()))
        missing = sorted(expect - offered)
        if not missing or time.monotonic() > deadline:
            break
        peerlib.settle(node, 0.1)
    # Late entries of the same node (e.g. parameter services) settle in a moment.
    peerlib.settle(node, args.settle)
    graph = snapshot()
    offered = set().union(*(set(v) for v in graph.values()))
    topics = {name: list(types) for name, types in node.get_topic_names_and_types()}
    peerlib.emit("graph", complete=not (expect - offered), missing=sorted(expect - offered),
                 nodes=[list(n) for n in node.get_node_names_and_namespaces()],
                 topics=topics, **graph)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--node", required=True, help="node name, e.g. sff_twin")
    p.add_argument("--namespace", default="/", help="node namespace, e.g. /arm1")
    p.add_argument("--expect", default="[]", help="JSON list of absolute names to wait for")
    p.add_argument("--timeout", type=float, default=30.0)
    p.add_argument("--settle", type=float, default=0.5)
    a = p.parse_args()
    peerlib.run(main, a, "graph")
