"""Plays a recorded arm to a shadow twin as a robot driver and a controller would.

Reads ``--truth``, a CSV of ``t_s,torque_nm,motor_angle_rad,hub_angle_rad`` rows at a fixed
rate (the encoder readings, noise included), and in real time publishes each row's readings
as a ``sensor_msgs/JointState`` of ``motor_joint`` and ``hub_joint`` on
``measured/joint_states`` and, at the same instant, its torque on ``torque_cmd``
(``std_msgs/Float64``). The stamps are the wall clock (``--epoch wall``: the row's time plus
the wall time at the first row, taken down to a multiple of 5 ms, as a driver stamping with the
ROS clock does) or the row's
time plus a fixed offset (``--epoch 100``).

Meanwhile it keeps every ``estimate`` the twin publishes. When the rows are played (and
``--linger`` s more) it writes them to ``--out`` as JSON, ``{"epoch": s, "estimates":
[[t, tip_deflection, tip_deflection_std, agreement], ...]}`` with ``t`` the stamp less the
epoch, and emits ``done`` with the counts and the achieved rate.
"""

import json
import time

import peerlib
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from sff_twin_msgs.msg import Estimate


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def main(node, args):
    rows = []
    with open(args.truth) as f:
        header = f.readline().strip().split(",")
        if header != ["t_s", "torque_nm", "motor_angle_rad", "hub_angle_rad"]:
            peerlib.fail(f"unexpected header {header} in {args.truth}")
        for line in f:
            t, tau, motor, hub = (float(v) for v in line.split(","))
            rows.append((t, tau, motor, hub))
    ns = args.namespace
    readings = node.create_publisher(JointState, peerlib.full_name(ns, "measured/joint_states"),
                                     peerlib.qos("reliable", depth=200))
    torque = node.create_publisher(Float64, peerlib.full_name(ns, "torque_cmd"),
                                   peerlib.qos("reliable", depth=50))
    estimates = []
    epoch_ns = [0]

    def on_estimate(m):
        estimates.append((stamp_ns(m), m.tip_deflection, m.tip_deflection_std, int(m.agreement)))

    node.create_subscription(Estimate, peerlib.full_name(ns, "estimate"), on_estimate,
                             peerlib.qos("reliable", depth=200))
    peerlib.wait_for_subscribers(node, readings, args.match_timeout)
    peerlib.wait_for_subscribers(node, torque, args.match_timeout)
    peerlib.settle(node, args.settle)
    if args.epoch == "wall":
        # On the 5 ms grid, so that the twin's publish instants fall on the rows' times.
        epoch_ns[0] = time.time_ns() // 5_000_000 * 5_000_000
    else:
        epoch_ns[0] = round(float(args.epoch) * 1e9)
    peerlib.emit("playing", rows=len(rows), epoch_ns=epoch_ns[0])
    start = time.monotonic()
    js = JointState()
    js.name = ["motor_joint", "hub_joint"]
    cmd = Float64()
    late = 0
    for t, tau, motor, hub in rows:
        due = start + t
        while True:
            left = due - time.monotonic()
            if left <= 0:
                break
            rclpy.spin_once(node, timeout_sec=min(left, 0.002))
        if time.monotonic() - due > 0.005:
            late += 1
        s = epoch_ns[0] + round(t * 1e9)
        js.header.stamp.sec = s // 1_000_000_000
        js.header.stamp.nanosec = s % 1_000_000_000
        js.position = [motor, hub]
        readings.publish(js)
        cmd.data = tau
        torque.publish(cmd)
    played = time.monotonic() - start
    peerlib.settle(node, args.linger)
    with open(args.out, "w") as f:
        json.dump({"epoch_ns": epoch_ns[0],
                   "estimates": [[(s - epoch_ns[0]) * 1e-9, w, sd, a]
                                 for s, w, sd, a in estimates]}, f)
    peerlib.emit("done", rows=len(rows), seconds=played, late_rows=late,
                 estimates=len(estimates))


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--truth", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--namespace", default="")
    p.add_argument("--epoch", default="wall", help="wall, or a fixed offset of the stamps [s]")
    p.add_argument("--match-timeout", type=float, default=30.0)
    p.add_argument("--settle", type=float, default=1.0)
    p.add_argument("--linger", type=float, default=0.5)
    peerlib.run(main, p.parse_args(), "arm_player")
