"""The twin as a user would write it in rclpy: subscribe ``torque_cmd``, advance the same reduced
model (the crate's exported tensors, ``reduced.Model``) one 1 ms step with the numpy RK4 loop
in a 1 kHz ``create_timer`` callback, publish ``joint_states`` (same names, fields and units as
the node: position ``[θm, θ]``, velocity ``[θ̇m, θ̇]``, effort ``[τ, k(θm − θ)]``, stamp =
simulation time).

Usage: twin_rclpy.py MODEL.json
"""

import json
import sys

import numpy as np
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from reduced import Model

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def main():
    with open(sys.argv[1]) as f:
        model = Model(json.load(f)["reduced"])
    rclpy.init()
    node = rclpy.create_node("sff_twin_py")
    d = model.n + 2
    state = {"y": np.zeros(2 * d), "tau": 0.0, "steps": 0}
    hs = model.h / model.substeps
    pub = node.create_publisher(JointState, "joint_states", QOS)

    def on_torque(msg):
        state["tau"] = msg.data

    node.create_subscription(Float64, "torque_cmd", on_torque, QOS)
    msg = JointState()
    msg.name = ["motor_joint", "hub_joint"]

    def tick():
        y, tau = state["y"], state["tau"]
        for _ in range(model.substeps):
            k1 = model.rhs(y, tau)
            k2 = model.rhs(y + 0.5 * hs * k1, tau)
            k3 = model.rhs(y + 0.5 * hs * k2, tau)
            k4 = model.rhs(y + hs * k3, tau)
            y = y + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        state["y"] = y
        state["steps"] += 1
        v = model.velocities(y[:d], y[d:])
        t = state["steps"] * model.h
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
        msg.position = [float(y[0]), float(y[1])]
        msg.velocity = [float(v[0]), float(v[1])]
        msg.effort = [float(tau), float(model.k * (y[0] - y[1]))]
        pub.publish(msg)

    node.create_timer(model.h, tick)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
