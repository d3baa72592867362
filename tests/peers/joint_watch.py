"""Watches joint_states and reports every change of one field element.

Emits ``first`` with the first message, then a ``change`` event (value, receive time, header
stamp) whenever ``<field>[<index>]`` (default: effort[0], the applied motor torque) differs
from the last value reported.
"""

import time

import rclpy

import peerlib
from sensor_msgs.msg import JointState


def main(node, args):
    last = {}

    def on_msg(msg):
        values = getattr(msg, args.field)
        if len(values) <= args.index:
            peerlib.fail(f"joint_states.{args.field} has {len(values)} elements, "
                         f"need index {args.index}")
        value = float(values[args.index])
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if "value" not in last:
            peerlib.emit("first", value=value, stamp=stamp, names=list(msg.name))
        elif value != last["value"]:
            peerlib.emit("change", value=value, t=time.monotonic(), stamp=stamp)
        last["value"] = value

    node.create_subscription(JointState, args.topic, on_msg, peerlib.qos())
    while True:
        rclpy.spin_once(node, timeout_sec=0.1)


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--topic", default="joint_states")
    p.add_argument("--field", default="effort", choices=["position", "velocity", "effort"])
    p.add_argument("--index", type=int, default=0)
    a = p.parse_args()
    peerlib.run(main, a, "joint_watch")
