"""Watches the twin over a long run and reports, per wall-clock window, the envelope of its
state and what its diagnostics say.

Subscribes to ``joint_states``, ``tip_deflection`` and ``/diagnostics``; every ``--window``
seconds emits ``window``: the number of joint_states received, the largest |motor rate|,
|hub rate| and |tip deflection| seen in the window, whether any value was non-finite, the
latest simulation stamp, and the latest diagnostics values (real-time factor, overruns,
resyncs, model errors). Runs ``--duration`` seconds, then emits ``done``.
"""

import math
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

import peerlib
from sff_twin_msgs.msg import TipDeflection

KEYS = ("real_time_factor", "loop_overruns", "loop_resyncs", "model_errors", "sim_time_s",
        "commands_received")


def fresh():
    return {"count": 0, "motor_rate": 0.0, "hub_rate": 0.0, "tip": 0.0, "non_finite": False,
            "stamp": None}


def main(node, args):
    w = fresh()
    diag = {}

    def on_joint(msg):
        values = list(msg.position) + list(msg.velocity) + list(msg.effort)
        if not all(math.isfinite(v) for v in values):
            w["non_finite"] = True
        w["count"] += 1
        w["motor_rate"] = max(w["motor_rate"], abs(msg.velocity[0]))
        w["hub_rate"] = max(w["hub_rate"], abs(msg.velocity[1]))
        w["stamp"] = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec

    def on_tip(msg):
        values = [msg.deflection, msg.deflection_rate, msg.slope] + list(msg.modal_coordinates)
        if not all(math.isfinite(v) for v in values):
            w["non_finite"] = True
        w["tip"] = max(w["tip"], abs(msg.deflection))

    def on_diag(msg):
        for kv in msg.status[0].values:
            if kv.key in KEYS:
                diag[kv.key] = kv.value

    node.create_subscription(JointState, "joint_states", on_joint, peerlib.qos(depth=1000))
    node.create_subscription(TipDeflection, "tip_deflection", on_tip, peerlib.qos(depth=1000))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, peerlib.qos())
    peerlib.emit("ready")
    start = time.monotonic()
    k = 1
    while time.monotonic() - start < args.duration:
        edge = start + k * args.window
        while time.monotonic() < edge:
            rclpy.spin_once(node, timeout_sec=max(0.0, min(0.02, edge - time.monotonic())))
        peerlib.emit("window", index=k, t=time.monotonic() - start, diagnostics=dict(diag), **w)
        w.update(fresh())
        k += 1
    peerlib.emit("done")


if __name__ == "__main__":
    p = peerlib.parser(__doc__)
    p.add_argument("--window", type=float, default=5.0)
    p.add_argument("--duration", type=float, required=True)
    a = p.parse_args()
    peerlib.run(main, a, "envelope_watch")
